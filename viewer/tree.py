"""What the tree page shows, computed by the reducers (:mod:`m2store.reducer` for the
tree, :mod:`recycler.events` for its recycling).

The page never interprets events itself.  It receives

* **records**: one dict per node of a folded tree stream (a
  :class:`~recycler.events.RecyclingState`: the tree reducer's fields, the node's recycling
  stage, plus the screenshot hash of the node's observation);
* **marks**: the nodes on success paths, on recycled paths and on the best path;
* **frames** (``m2 view``'s file, which has no server to fold for it): per event, the
  records of the nodes that event changed, *after* the reducer applied it
  (``last_touched``), and the tree-level fields.  Replacing records frame by frame
  gives exactly ``fold(events[:v])`` (a property test proves it);
* **details**: per node, what the agents said there (candidates and raw outputs, merge
  groups, ranking queries, judgments with rationales, environment errors, recycling).
"""

from __future__ import annotations

from typing import Any, Iterable, Sequence

from m2core.actions import Action
from m2store import readers
from m2store.reducer import TreeState
from recycler.events import RecyclingState, apply, fold

# the tree-level fields the page shows (counters of the reducer's state)
_COUNTERS = ("iterations", "model_calls", "tokens", "env_steps", "env_failures", "rollouts")


def describe(ev: Any) -> str:
    """One line for the replay's label: the event's summary (:func:`m2store.readers.summary`)."""
    return readers.line(ev)


def viewed(state: RecyclingState | TreeState) -> RecyclingState:
    """A tree's fold as the page shows it: with its recycling (a bare ``TreeState`` has none)."""
    return state if isinstance(state, RecyclingState) else RecyclingState(state)


def _args(action: Action | None) -> dict[str, Any] | None:
    """An action as the page reads it: its ``mobile_use`` arguments (the JSON the log holds)."""
    return None if action is None else action.to_args()


def node_record(state: RecyclingState | TreeState, node_id: int) -> dict[str, Any]:
    """A node as the page reads it: place, action, search values, screenshot, recycling."""
    state = viewed(state)
    n = state.tree.nodes[node_id]
    obs = n.observation or {}
    return {
        "id": n.node_id, "parent": n.parent_id, "depth": n.depth, "children": list(n.children),
        "action": _args(n.action), "description": n.description, "rank": n.rank, "prior": n.prior,
        "candidate": n.candidate, "expanded": n.expanded, "ok": n.ok, "status": n.status,
        "reward": n.reward, "q": n.q, "n": n.n, "proposed": n.proposed, "valid_proposed": n.valid_proposed,
        "shot": obs.get("screenshot"), "width": obs.get("width"), "height": obs.get("height"),
        "app": obs.get("foreground_app"),
        "recycle_stage": state.stage.get(node_id), "recycled_intent": state.recycled.get(node_id),
    }


def marks(state: RecyclingState | TreeState) -> dict[str, list[int]]:
    """Nodes on a success path, on a recycled path, and the best path."""
    state = viewed(state)
    tree = state.tree
    if not tree.started:
        return {"success_path": [], "recycled_path": [], "best_path": []}
    on_success = {i for s in tree.successes for i in tree.path_to(s)}
    on_recycled = {i for r in state.recycled for i in tree.path_to(r)}
    return {"success_path": sorted(on_success), "recycled_path": sorted(on_recycled),
            "best_path": tree.best_path()}


def tree_progress(state: RecyclingState | TreeState) -> dict[str, Any]:
    """The tree-level fields that change as events are folded."""
    state = viewed(state)
    recycled, state = len(state.recycled), state.tree
    return {
        "version": state.version, "last_seq": state.last_seq, "finished": state.finished,
        "outcome": state.outcome, "successes": list(state.successes), "nodes": len(state.nodes),
        "recycled": recycled, **{k: getattr(state, k) for k in _COUNTERS},
        # why an errored tree ended (tree_errored); the traceback stays in its blob
        "error": {k: v for k, v in state.error.items() if k != "traceback"} if state.error else None,
    }


def tree_fields(state: RecyclingState | TreeState) -> dict[str, Any]:
    """A tree's facts for the page: id, intent, task, config, agents, environment, seed, run, and its progress."""
    state = viewed(state)
    t = state.tree
    return {
        "tree_id": t.tree_id, "intent": t.intent, "task": t.task, "config": t.config,
        "agents": t.agents, "environment": t.environment, "seed": t.seed, "run_id": t.run_id,
        **tree_progress(state),
    }


_COLUMNS = ("id", "parent", "depth", "children", "action", "description", "rank", "prior", "candidate", "expanded",
            "ok", "status", "reward", "q", "n", "proposed", "valid_proposed", "shot", "width", "height", "app",
            "recycle_stage", "recycled_intent")


def node_columns(state: RecyclingState | TreeState) -> dict[str, list[Any]]:
    """Every node's record as one list per field (the wire format of a whole tree: a large
    tree costs a tenth of the dicts and half the bytes; the page turns it back into records)."""
    cols: dict[str, list[Any]] = {k: [] for k in _COLUMNS}
    state = viewed(state)
    stage, recycled, nodes = state.stage, state.recycled, state.tree.nodes
    add = [cols[k].append for k in _COLUMNS]
    for i in sorted(nodes):
        n = nodes[i]
        obs = n.observation or {}
        for f, v in zip(add, (n.node_id, n.parent_id, n.depth, n.children, _args(n.action), n.description, n.rank,
                              n.prior, n.candidate, n.expanded, n.ok, n.status, n.reward, n.q, n.n, n.proposed,
                              n.valid_proposed, obs.get("screenshot"), obs.get("width"), obs.get("height"),
                              obs.get("foreground_app"), stage.get(i), recycled.get(i))):
            f(v)
    return cols


def records(columns: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """The records of :func:`node_columns` (what the page does with them)."""
    keys = list(columns)
    return [dict(zip(keys, row)) for row in zip(*(columns[k] for k in keys))]


def tree_payload(state: RecyclingState | TreeState, event: Any | None = None, *,
                 columnar: bool = False) -> dict[str, Any]:
    """The whole folded tree as the page draws it (``event``: the last one folded, if known;
    ``columnar``: nodes as :func:`node_columns`)."""
    state = viewed(state)
    out = {"tree": tree_fields(state), "marks": marks(state),
           "nodes": node_columns(state) if columnar else [node_record(state, i) for i in sorted(state.tree.nodes)]}
    if event is not None:
        out["event"] = {"seq": event.seq, "version": event.version, "type": event.type,
                        "summary": describe(event), "touched": list(state.last_touched)}
    return out


def frames(tree_id: str, events: Sequence[Any]) -> list[dict[str, Any]]:
    """One frame per event: what the reducer changed, for replaying without a server."""
    state = fold((), tree_id)
    out: list[dict[str, Any]] = []
    current_marks: dict[str, list[int]] = {}
    for ev in events:
        apply(state, ev)
        frame: dict[str, Any] = {
            "version": ev.version, "seq": ev.seq, "type": ev.type, "summary": describe(ev),
            "touched": list(state.last_touched),
            "nodes": [node_record(state, i) for i in state.last_touched],
            "tree": tree_progress(state),
        }
        if readers.moves_marks(ev.type) or not current_marks:
            current_marks = marks(state)
            frame["marks"] = current_marks
        out.append(frame)
    return out


def replay_frames(frame_list: Sequence[dict[str, Any]], version: int) -> dict[str, Any]:
    """The tree after ``version`` events, rebuilt from frames the way the page does it
    (each frame's records replace the earlier ones; ``tree`` holds the progress fields).
    For the tests that hold the page's replay to the reducer's fold."""
    nodes: dict[int, dict[str, Any]] = {}
    tree: dict[str, Any] = {}
    mk: dict[str, list[int]] = {}
    for f in frame_list[:version]:
        for rec in f["nodes"]:
            nodes[rec["id"]] = rec
        tree = f["tree"]
        mk = f.get("marks", mk)
    return {"tree": tree, "marks": mk, "nodes": [nodes[i] for i in sorted(nodes)]}


def state_at(tree_id: str, events: Sequence[Any], version: int, *, columnar: bool = False) -> dict[str, Any]:
    """The folded tree after its first ``version`` events (0 < version <= len(events))."""
    version = max(1, min(version, len(events)))
    state = fold(events[:version], tree_id)
    return tree_payload(state, events[version - 1], columnar=columnar)


# -- node details: what the agents said at each node ----------------------------------------
def _blank(node_id: int) -> dict[str, Any]:
    out: dict[str, Any] = {"node": node_id}
    for section, kept in readers.SECTIONS.items():
        out[section] = [] if kept == "each" else 0 if kept == "count" else None
    return out


_ADD = {"one": lambda d, k, v: d.__setitem__(k, v), "each": lambda d, k, v: d[k].append(v),
        "count": lambda d, k, v: d.__setitem__(k, d[k] + v)}


def node_details(events: Iterable[Any], only: int | None = None) -> dict[int, dict[str, Any]]:
    """Per node (or for node ``only``): the facts its events tell, as the readers beside the
    reducer prepare them (:func:`m2store.readers.details`; raw outputs included, never
    parsed here), each section kept as :data:`m2store.readers.SECTIONS` says."""
    out: dict[int, dict[str, Any]] = {}
    for ev in events:
        for fact in readers.facts(ev):
            nid = fact.node_id
            if only is not None and nid != only:
                continue
            d = out.get(nid)
            if d is None:
                d = out[nid] = _blank(nid)
            if fact.section is not None:
                _ADD[readers.SECTIONS[fact.section]](d, fact.section, fact.value)
    return out


__all__ = ["viewed", "describe", "frames", "marks", "node_columns", "node_details", "node_record", "records",
           "replay_frames", "state_at", "tree_fields", "tree_payload", "tree_progress"]
