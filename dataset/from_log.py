"""Reading the log into the dataset model.

Reading (:func:`read_trajectories`) takes the **success** trajectories of the ``trajectories``
view (every root-to-node path whose last node the JudgeAgent judged ``success``; with
``include_recycled`` also the ``source = 'recycled'`` rows the intent recycler adds), joins
each step with what the log knows about it — the candidate's thought (``candidates`` joined
on the child's candidate index), the UI element the action hit (the step's UI blob parsed
with :func:`m2core.uitree.parse_uiautomator_xml`, then :func:`m2core.environment.element_at`)
— and, for the preference and judge formats, the **wrong branches** beside each step:
siblings that were executed and judged ``failure``, could not be executed, or got a process
reward below :data:`REJECT_BELOW`, and candidates that did not parse.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import orjson

import recycler.events  # noqa: F401  (the recycling catalog: recycled trajectories come from its projection)
from dataset.model import Branch, ScreenRecord, Trajectory, TrajectoryStep
from dataset.options import DEFAULT_SPLIT_NAME, ExportError, ExportOptions, parse_since
from m2core.actions import Action, action_from_json
from m2core.environment import element_at
from m2core.uitree import UITreeError, parse_uiautomator_xml
from m2store import Store, queries
from m2store.errors import UnknownTree
from recycler.events import TrajectoryRecycled

REJECT_BELOW = 0.5
_CLOSING = Action(action="terminate", status="success")  # the step added on the screen judged a success


def _json(v: Any) -> Any:
    if isinstance(v, str):
        return orjson.loads(v)
    return v


class _UICache:
    """Parsed UI dumps by blob name (many steps share a screen)."""

    def __init__(self, store: Store, limit: int = 4096):
        self.store, self.limit, self.cache = store, limit, {}

    def elements(self, digest: str | None):
        if not digest:
            return None
        hit = self.cache.get(digest)
        if hit is None:
            try:
                hit = parse_uiautomator_xml(self.store.get_blob(digest))
            except UITreeError:
                hit = ()
            if len(self.cache) >= self.limit:
                self.cache.clear()
            self.cache[digest] = hit
        return hit


def element_hit(action: Action, elements: Sequence[Any] | None) -> dict[str, Any] | None:
    """The element an action acts on: the smallest clickable (long-clickable, scrollable)
    element under its point, or the focused field for ``type``; None where unknown."""
    if not elements:
        return None
    kind = action.action
    el = None
    if kind in ("click", "long_press", "swipe") and action.coordinate:
        x, y = action.coordinate
        wants = {"click": ("clickable",), "long_press": ("long_clickable", "clickable"),
                 "swipe": ("scrollable",)}[kind]
        for want in wants:
            el = element_at(elements, x, y, want)
            if el is not None:
                break
    elif kind == "type":
        el = next((e for e in elements if e.focused and e.editable), None) or \
            next((e for e in elements if e.focused), None)
    if el is None:
        return None
    return {"bounds": list(el.bounds), "text": el.text, "content_desc": el.content_desc,
            "resource_id": el.resource_id, "class_name": el.class_name}


def _resolve_trees(store: Store, prefixes: Iterable[str]) -> list[str]:
    out = []
    for p in prefixes:
        try:
            out.append(store.resolve_tree(p))
        except UnknownTree as err:
            raise ExportError(str(err)) from None
    return out


def read_trajectories(store: Store, opts: ExportOptions = ExportOptions(), *,
                      branches: bool = False) -> list[Trajectory]:
    """The selected success trajectories, ordered by (tree id, node id, source, intent).

    ``branches``: also read each step's wrong branches (preference and judge formats).
    The store's projections must be current (``m2store.projections.refresh``)."""
    rows = _selected_rows(store, opts)
    tree_ids = sorted({r[0] for r in rows})
    facts = _Facts(opts, branches, _node_facts(store, tree_ids, branches),
                   _invalid_candidates(store, tree_ids) if branches else {}, _UICache(store))
    return [_trajectory(row, facts) for row in rows]


@dataclass
class _Facts:
    """What one reading gathers once for all its trajectories: the options, the trees' node facts and
    invalid candidates (for branches), the parsed UI dumps, and how often each recycled end was seen."""

    opts: ExportOptions
    branches: bool
    nodes: dict[tuple[str, int], dict[str, Any]]
    invalid: dict[tuple[str, int], list[dict[str, Any]]]
    ui: _UICache
    recycled_seen: dict[tuple[str, int], int] = field(default_factory=dict)


def _selected_rows(store: Store, opts: ExportOptions) -> list[tuple]:
    """The rows of the ``trajectories`` view the options select, with their tree's task and intent,
    ordered by (tree id, node id, source, intent); ExportError for an unknown tree or app."""
    where = ["(t.status = 'success'" + (" OR t.source = 'recycled')" if opts.include_recycled else ")")]
    params: list[Any] = []
    if not opts.include_recycled:
        where.append("t.source = 'mined'")
    if not opts.include_simulated:  # see m2agents.simulated: such trees measure the search, not data
        where.append("NOT coalesce(TRY_CAST(p.agents ->> '$.simulated' AS BOOLEAN), false)")
    if opts.trees:
        ids = _resolve_trees(store, opts.trees)
        where.append("t.tree_id IN (SELECT unnest(?))")
        params.append(ids)
    if opts.apps:
        known = {r[0] for r in store.con.execute("SELECT DISTINCT task ->> '$.app' FROM proj_trees").fetchall()}
        bad = [a for a in opts.apps if a not in known]
        if bad:
            have = ", ".join(sorted(a for a in known if a)) or "none"
            raise ExportError(f"no trees of app {bad[0]!r} in the store; apps present: {have}")
        where.append("(p.task ->> '$.app') IN (SELECT unnest(?))")
        params.append(list(opts.apps))
    since = parse_since(opts.since)
    join_since = ""
    if since is not None:
        # a mined trajectory is complete when its last node was executed; a recycled one when
        # the recycler verified it (an event that comes later, in the same stream)
        done = queries.completions({TrajectoryRecycled.TYPE: "recycled"} if opts.include_recycled else None)
        join_since = f"JOIN ({done}) x USING (tree_id, node_id, source)"
        if since[0] == "seq":
            where.append("x.done_seq > ?")
        else:
            where.append("x.done_at > ?")
        params.append(since[1])
    query = f"""
        SELECT t.tree_id, t.node_id, t.source, t.intent, t.path, t.actions, t.descriptions, t.observations,
               p.task ->> '$.app', p.task ->> '$.task_id', p.task ->> '$.template',
               TRY_CAST(p.task ->> '$.length' AS INTEGER), p.intent
        FROM trajectories t LEFT JOIN proj_trees p USING (tree_id) {join_since}
        WHERE {' AND '.join(where)}
        ORDER BY t.tree_id, t.node_id, t.source, t.intent"""
    return store.con.execute(query, params).fetchall()


def _trajectory(row: tuple, facts: _Facts) -> Trajectory:
    """One selected row as a Trajectory: typed actions and screens, its id, steps and split; a recycled
    one without its tree's task (``recycled_from`` says where it comes from)."""
    opts = facts.opts
    (tree_id, node_id, source, intent, path, actions, descriptions, observations,
     app, task_id, template, task_length, tree_intent) = row
    path = [int(p) for p in path]
    acts = [action_from_json(_json(a)) for a in actions]  # the views' JSON, typed once
    obs = [ScreenRecord.from_ref(_json(o)) for o in observations]
    tid = _trajectory_id(tree_id, node_id, source, intent, facts.recycled_seen)
    steps = _steps(facts, tree_id, source == "mined", path, acts, descriptions, obs)
    final = obs[len(acts)] if len(obs) > len(acts) else obs[-1]
    if opts.terminate:
        steps.append(TrajectoryStep(index=len(acts), node_id=None, screen=final,
                          action=_CLOSING,
                          description="the task is complete", thought="", element=None, closing=True))
    split_key = tree_id if opts.split_by == "tree" else tid
    split = opts.split.assign(split_key, opts.seed) if opts.split else DEFAULT_SPLIT_NAME
    recycled_from = None
    if source != "mined":  # another task than the tree's: its template and reference length are not this one's
        recycled_from = {"tree_id": tree_id, "node_id": int(node_id), "tree_intent": tree_intent,
                         "task_id": task_id, "template": template, "task_length": task_length}
        task_id = template = task_length = None
    return Trajectory(id=tid, tree_id=tree_id, node_id=int(node_id), source=source, intent=intent or "",
                      app=app, task_id=task_id, template=template, task_length=task_length,
                      path=tuple(path), steps=tuple(steps), final=final, split=split,
                      recycled_from=recycled_from)


def _trajectory_id(tree_id: str, node_id: int, source: str, intent: str | None,
                   recycled_seen: dict[tuple[str, int], int]) -> str:
    """``tree:node`` for a mined trajectory; a recycled one adds its source and its intent's hash, and a
    count from the second one that ends at the same node (``recycled_seen`` counts them)."""
    if source == "mined":
        return f"{tree_id}:{node_id}"
    k = recycled_seen.get((tree_id, node_id), 0)
    recycled_seen[(tree_id, node_id)] = k + 1
    tid = f"{tree_id}:{node_id}:{source}:{hashlib.sha256((intent or '').encode()).hexdigest()[:8]}"
    if k:
        tid += f":{k}"
    return tid


def _steps(facts: _Facts, tree_id: str, mined: bool, path: list[int], acts: list[Action],
           descriptions: Sequence[str], obs: list[ScreenRecord]) -> list[TrajectoryStep]:
    """Each action on its screen with its description and the element it hit; a mined trajectory's also
    with its candidate's thought and (with branches) the wrong branches beside it."""
    steps = []
    for i, a in enumerate(acts):
        child = path[i + 1] if i + 1 < len(path) else None
        node = facts.nodes.get((tree_id, child), {}) if child is not None else {}
        wrong: tuple[Branch, ...] = ()
        # the candidates' thoughts and the judge's verdicts on siblings were about the
        # mined intent: a recycled trajectory (another intent) keeps neither
        if facts.branches and mined:
            wrong = _wrong_branches(facts.nodes, facts.invalid, tree_id, path[i], child, obs[i])
        steps.append(TrajectoryStep(index=i, node_id=child, screen=obs[i], action=a,
                          description=(descriptions[i] if i < len(descriptions) else "") or "",
                          thought=(node.get("thought") or "") if mined else "",
                          element=element_hit(a, facts.ui.elements(obs[i].ui)), wrong=wrong))
    return steps


def _node_facts(store: Store, tree_ids: list[str], branches: bool) -> dict[tuple[str, int], dict[str, Any]]:
    """Per node: the thought of its candidate and (for branches) its judgment and children."""
    if not tree_ids:
        return {}
    rows = store.con.execute("""
        WITH c AS (
            SELECT tree_id, node_id AS parent_id, candidate, arg_max(thought, seq) AS thought, arg_max(raw, seq) AS raw
            FROM candidates WHERE tree_id IN (SELECT unnest(?)) GROUP BY ALL)
        SELECT n.tree_id, n.node_id, n.parent_id, n.action, n.description, n.expanded, n.ok, n.status,
               n.reward, n.observation, c.thought, c.raw
        FROM proj_nodes n
            LEFT JOIN c ON c.tree_id = n.tree_id AND c.parent_id = n.parent_id AND c.candidate = n.candidate
        WHERE n.tree_id IN (SELECT unnest(?))
        ORDER BY n.tree_id, n.node_id""", [tree_ids, tree_ids]).fetchall()
    out: dict[tuple[str, int], dict[str, Any]] = {}
    for tree_id, node_id, parent_id, action, desc, expanded, ok, status, reward, obs, thought, raw in rows:
        f: dict[str, Any] = {"thought": thought, "parent": parent_id}
        if branches:
            # action and observation stay JSON text: only wrong branches need them parsed
            f.update(action=action, description=desc or "", expanded=expanded, ok=ok, status=status,
                     reward=reward, observation=obs, raw=raw or "", children=[])
        out[(tree_id, node_id)] = f
    if branches:
        for (tree_id, node_id), f in out.items():
            if f["parent"] is not None and (tree_id, f["parent"]) in out:
                out[(tree_id, f["parent"])]["children"].append(node_id)
    return out


def _invalid_candidates(store: Store, tree_ids: list[str]) -> dict[tuple[str, int], list[dict[str, Any]]]:
    if not tree_ids:
        return {}
    rows = store.con.execute("""
        SELECT tree_id, node_id, candidate, raw, error, thought FROM candidates
        WHERE NOT valid AND tree_id IN (SELECT unnest(?)) ORDER BY tree_id, node_id, seq, candidate""",
                             [tree_ids]).fetchall()
    out: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for tree_id, node_id, cand, raw, error, thought in rows:
        out.setdefault((tree_id, node_id), []).append(
            {"raw": raw or "", "error": error or "", "thought": thought or ""})
    return out


def _wrong_branches(nodes, invalid, tree_id: str, parent: int, chosen: int | None,
                    screen: ScreenRecord) -> tuple[Branch, ...]:
    p = nodes.get((tree_id, parent))
    out: list[Branch] = []
    if p is not None:
        for sib in sorted(p["children"]):
            if sib == chosen:
                continue
            s = nodes[(tree_id, sib)]
            if not s["expanded"] or s["action"] is None:
                continue
            if s["ok"] is False or s["status"] == "failure":
                kind = "failed"
            elif s["status"] == "intermediate" and s["reward"] is not None and s["reward"] < REJECT_BELOW:
                kind = "low_reward"
            else:
                continue
            result = ScreenRecord.from_ref(_json(s["observation"])) if s["observation"] else None
            out.append(Branch(kind=kind, node_id=sib, action=action_from_json(_json(s["action"])),
                              description=s["description"],
                              thought=s["thought"] or "", raw=s["raw"],
                              status=s["status"] if s["ok"] is not False else "failure",
                              reward=s["reward"], result=result))
    for c in invalid.get((tree_id, parent), []):
        out.append(Branch(kind="invalid_candidate", node_id=None, action=None, description="", thought=c["thought"],
                          raw=c["raw"], status=None, reward=None, result=None))
    return tuple(out)


__all__ = ["REJECT_BELOW", "element_hit", "read_trajectories"]
