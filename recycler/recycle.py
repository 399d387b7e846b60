"""Intent recycling over finished trees (paper, section 3.3 and appendix A.5).

For every finished tree, :func:`candidates` lists the root-to-node paths of executed nodes
worth a look (see its rules); for each one not yet considered, :class:`Recycler` runs

1. the **filter** (quality and relevance score against a threshold),
2. for a path that passes, **intent generation** (the describer),
3. for a non-empty, new intent, **verification**: the JudgeAgent's outcome on the path's
   last node against the generated intent must be ``success``,

and appends what happened as one batch to the tree's stream (one transaction per
candidate: a crash loses at most the candidate in flight, and a rerun redoes only that
one).  The fold knows which nodes were considered (``RecyclingState.stage``), so
running the recycler again appends nothing.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from m2agents import backends
from m2core import configfile
from m2core.actions import Action
from m2core.agents import Step
from m2core.environment import Observation
from m2core.errors import UsageError
from m2store import Store, queries
from m2store import events as store_events
from m2store.errors import ConcurrencyConflict
from m2store.reducer import ROOT, TreeState
from miner import search
from miner.session import UIXmlCodec
from recycler import events as recycling_events
from recycler.agents import DEFAULT_MIN_SCORE, Describer, Filter, make_describer, make_filter
from recycler.path_reading import CandidatePath, PathStep, norm, read_path, read_screen

SKIP_REASONS = {
    "original": "the original intent's own success path",
    "failed": "the device could not carry the last action out",
    "unchanged": "the last step did not change the screen (the shorter path is the candidate)",
    "undo": "the last step is Back / Home / Navigate up (its effect is a shorter path's)",
    "loading": "the last screen is loading (the path through the wait is the candidate)",
    "opening": "a one-step app opening on the way of a longer kept trajectory (which says more)",
}


class RecycleError(UsageError):
    """A recycling configuration or request the user must fix."""


@dataclass(frozen=True)
class RecycleConfig:
    min_score: float = DEFAULT_MIN_SCORE
    filter: Mapping[str, Any] = field(default_factory=lambda: {"backend": "offline"})
    describer: Mapping[str, Any] = field(default_factory=lambda: {"backend": "offline"})
    judge: Mapping[str, Any] = field(default_factory=lambda: {"backend": "offline"})
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_score <= 1.0:
            raise RecycleError(f"the minimum filter score must be between 0 and 1, not {self.min_score}")

    @classmethod
    def load(cls, path: str | Path, **overrides: Any) -> "RecycleConfig":
        """A TOML file: ``[recycle]`` min_score, seed; ``[recycle.filter]``,
        ``[recycle.describer]``, ``[recycle.judge]`` backend tables (as for ``m2 mine``)."""
        p = Path(path)
        data = configfile.read_toml(p, RecycleError)
        sec = data.get("recycle")
        if not isinstance(sec, dict) or set(data) - {"recycle"}:
            raise RecycleError(f"{p}: expected one [recycle] section (min_score, seed, filter, describer, judge)")
        bad = sorted(set(sec) - {"min_score", "seed", "filter", "describer", "judge"})
        if bad:
            raise RecycleError(f"{p}: unknown key recycle.{bad[0]}; expected min_score, seed, filter, describer, judge")
        kw: dict[str, Any] = {k: sec[k] for k in ("filter", "describer", "judge") if k in sec}
        for k, v in kw.items():
            if not isinstance(v, dict) or "backend" not in v:
                raise RecycleError(f'{p}: recycle.{k} needs a backend, e.g. backend = "offline"')
        if "min_score" in sec:
            kw["min_score"] = float(sec["min_score"])
        if "seed" in sec:
            kw["seed"] = int(sec["seed"])
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**kw)


@dataclass
class Summary:
    trees: int = 0
    unfinished: int = 0  # trees skipped because they have not finished
    candidates: int = 0  # paths considered in this run
    already: int = 0  # candidates considered by an earlier run
    skipped: Counter = field(default_factory=Counter)  # reason -> paths not considered
    filtered_out: int = 0
    generated: int = 0
    recycled: int = 0
    rejected: Counter = field(default_factory=Counter)  # reason -> count
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """The counts as a dict (skipped and rejected by reason too)."""
        return {"trees": self.trees, "unfinished": self.unfinished, "candidates": self.candidates,
                "already_considered": self.already, "skipped": dict(self.skipped), "filtered_out": self.filtered_out,
                "generated": self.generated, "verified": self.recycled, "recycled": self.recycled,
                "rejected": sum(self.rejected.values()), "rejected_by_reason": dict(self.rejected),
                "wall_s": round(self.wall_s, 3)}


# -- which paths --------------------------------------------------------------------------
def _is_undo(action: Action | None, description: str) -> bool:
    if action is None:
        return False
    if action.action == "system_button" and action.button in ("Back", "Home"):
        return True
    if action.action == "key" and (action.text or "").casefold() in ("back", "home"):
        return True
    m = re.search(r"'(.+)'", description or "")
    return action.action == "click" and bool(m and re.fullmatch(r"(?i)navigate up|back", m.group(1)))


def candidates(state: TreeState, loading: Callable[[int], bool] | None = None) -> list[tuple[int, str | None]]:
    """Every executed node but the root, shallowest first, with the reason it is skipped
    (None: it is a candidate).  The rules (:data:`SKIP_REASONS`): the original intent's own
    success paths are not recycled; a path whose last step changed nothing, or undid the
    screen before (Back), is a longer copy of a shorter candidate; a path that ends on a
    loading screen is a shorter, unfinished copy of the one through the wait after it.
    ``loading(node_id)`` says whether a node's screen is loading (reads the observation)."""
    out: list[tuple[int, str | None]] = []
    original = set(state.successes)
    for node in sorted(state.nodes.values(), key=lambda n: (n.depth, n.node_id)):
        if node.node_id == ROOT or not node.expanded:
            continue
        parent = state.nodes[node.parent_id]
        reason: str | None = None
        if node.node_id in original:
            reason = "original"
        elif node.ok is False or node.observation is None:
            reason = "failed"
        elif (node.observation or {}).get("ui_hash") == (parent.observation or {}).get("ui_hash"):
            reason = "unchanged"
        elif node.action is not None and node.action.action == "terminate":
            reason = "unchanged"
        elif _is_undo(node.action, node.description):
            reason = "undo"
        elif loading is not None and loading(node.node_id):
            reason = "loading"
        out.append((node.node_id, reason))
    return out


def _on_kept_path(state: recycling_events.RecyclingState, node_id: int) -> bool:
    """Whether a longer trajectory of the tree (a success path or a recycled one) starts with the
    node's step: passes through it, or through a sibling that reached the same screen."""
    tree = state.tree
    screen = (tree.nodes[node_id].observation or {}).get("ui_hash")
    for k in (*tree.successes, *state.recycled):
        path = tree.path_to(k)
        if len(path) > 2 and (path[1] == node_id or (tree.nodes[path[1]].observation or {}).get("ui_hash") == screen):
            return True
    return False


# -- reading a tree's observations ---------------------------------------------------------
class TreeReader:
    """Observations of a tree's nodes, decoded from the blobs (cached per tree).  The history
    a judge is shown is the search's own (:func:`miner.search.history`): the same steps and
    screens as when the tree was mined."""

    def __init__(self, store: Store, state: TreeState) -> None:
        self.store = store
        self.state = state
        self.codec = UIXmlCodec()
        self._obs: dict[int, Observation] = {}

    def observation(self, tree: TreeState, node_id: int) -> Observation:
        """The observation of ``node_id`` in ``tree``, decoded from the store once."""
        obs = self._obs.get(node_id)
        if obs is None:
            ref = tree.nodes[node_id].observation
            if ref is None:
                raise ValueError(f"node {node_id} has no observation")
            obs = self.codec.decode(ref, self.store.get_blob(ref["screenshot"]), self.store.get_blob(ref["ui"]))
            self._obs[node_id] = obs
        return obs

    def loading(self, node_id: int) -> bool:
        """Whether the screen at ``node_id`` is still loading."""
        return read_screen(self.observation(self.state, node_id)).loading

    def opening(self, node_id: int) -> bool:
        """Whether the path to the node is one step that only opened an app (from the screens)."""
        if self.state.nodes[node_id].depth != 1:
            return False
        signs = read_path(self.trajectory(node_id)).signs
        return len(signs) == 1 and signs[0].kind == "opened"

    def trajectory(self, node_id: int) -> CandidatePath:
        """The candidate path from the root to ``node_id``: its steps and the screen before and after each."""
        path = self.state.path_to(node_id)
        steps = tuple(PathStep(self.state.nodes[n].action, self.state.nodes[n].description)
                      for n in path[1:])
        return CandidatePath(steps=steps, observations=tuple(self.observation(self.state, n) for n in path))

    def history(self, node_id: int) -> list[Step]:
        """The steps to the node, each with the screen it was taken on (what the judge sees)."""
        return search.history(self, self.state, node_id)


# -- the recycler ------------------------------------------------------------------------------
class Recycler:
    def __init__(self, store: Store, config: RecycleConfig = RecycleConfig(), *, filter: Filter | None = None,
                 describer: Describer | None = None, judge: Any = None, include_simulated: bool = False) -> None:
        self.store = store
        self.config = config
        self.include_simulated = include_simulated  # else trees of the simulated backend are skipped
        self.filter = filter or make_filter(config.filter, config.seed)
        self.describer = describer or make_describer(config.describer, config.seed)
        if judge is None:
            spec = dict(config.judge)
            if spec.get("backend") not in backends.BACKENDS or spec.get("backend") == "random":
                raise RecycleError(f"recycle.judge: unknown backend {spec.get('backend')!r}; "
                                   "expected offline, openai or transformers")
            judge = backends.make_agent("judge", spec, config.seed)
        self.judge = judge

    def trees(self, ids: Iterable[str] | None = None) -> list[str]:
        """The ids given (prefixes allowed), or every tree of the store; without
        ``include_simulated``, not the trees mined with the simulated backend."""
        found = self.store.tree_ids() if ids is None else [self.store.resolve_tree(t) for t in ids]
        if self.include_simulated:
            return found
        simulated = queries.simulated_trees(self.store)
        return [t for t in found if t not in simulated]

    def run(self, tree_ids: Iterable[str] | None = None, *,
            progress: Callable[[str, Summary], None] | None = None) -> Summary:
        """Recycle every tree (all by default), calling ``progress`` after each; return the totals."""
        t0 = time.perf_counter()
        summary = Summary()
        for tid in self.trees(tree_ids):
            self.recycle_tree(tid, summary)
            if progress:
                progress(tid, summary)
        summary.wall_s = time.perf_counter() - t0
        return summary

    def recycle_tree(self, tree_id: str, summary: Summary | None = None) -> Summary:
        """Consider each candidate path of a finished tree not considered yet and log what was decided."""
        summary = summary if summary is not None else Summary()
        summary.trees += 1
        state = recycling_events.fold(self.store.events(tree_id), tree_id)
        if not state.tree.finished:
            summary.unfinished += 1
            return summary
        reader = TreeReader(self.store, state.tree)
        found = candidates(state.tree, reader.loading)
        # one-step app openings last: each is kept only if no longer trajectory through it was
        # (an opening is the first step of nearly every path, and tells nearly nothing on its own)
        openings = [n for n, reason in found if reason is None and reader.opening(n)]
        for node_id, reason in [c for c in found if c[0] not in openings] + [(n, None) for n in openings]:
            if reason is not None:
                summary.skipped[reason] += 1
                continue
            if node_id in state.stage:
                summary.already += 1
                continue
            if node_id in openings and _on_kept_path(state, node_id):
                summary.skipped["opening"] += 1
                continue
            batch = self.consider(state, reader, node_id)
            try:
                res = self.store.append(tree_id, state.version, batch, run_id=state.tree.run_id)
            except ConcurrencyConflict:  # another recycler got there first: take its word
                state = recycling_events.fold(self.store.events(tree_id), tree_id)
                reader.state = state.tree
                summary.already += node_id in state.stage
                continue
            recycling_events.commit(state, res.first_seq, batch)
            self._count(summary, batch)
        return summary

    @staticmethod
    def _count(summary: Summary, batch: list[store_events.Event]) -> None:
        summary.candidates += 1
        for ev in batch:
            if isinstance(ev, recycling_events.RecycleFiltered) and not ev.passed:
                summary.filtered_out += 1
            elif isinstance(ev, recycling_events.RecycledIntentGenerated):
                summary.generated += 1
            elif isinstance(ev, recycling_events.TrajectoryRecycled):
                summary.recycled += 1
            elif isinstance(ev, recycling_events.RecycleRejected):
                summary.rejected[ev.reason] += 1

    def consider(self, state: recycling_events.RecyclingState, reader: TreeReader,
                 node_id: int) -> list[store_events.Event]:
        """The events of one candidate: filter, then (if it passes) intent and verification."""
        traj = reader.trajectory(node_id)
        threshold = self.config.min_score
        v = self.filter.score(traj)
        score = min(1.0, max(0.0, float(v.score)))
        passed = score >= threshold
        batch: list[store_events.Event] = [recycling_events.RecycleFiltered(
            node_id=node_id, path=state.tree.path_to(node_id), score=score, threshold=threshold, passed=passed,
            rationale=v.rationale, raw=v.raw, backend=self.filter.name, prompt=v.prompt,
            usage=store_events.Usage.of(v.usage))]
        if not passed:
            return batch
        d = self.describer.describe(traj)
        intent = " ".join(d.intent.split())
        batch.append(recycling_events.RecycledIntentGenerated(node_id=node_id, intent=intent, raw=d.raw,
                                                              backend=self.describer.name,
                                                prompt=d.prompt, usage=store_events.Usage.of(d.usage)))
        if not intent:
            batch.append(recycling_events.RecycleRejected(node_id=node_id, reason="no_intent",
                                                          detail="the describer wrote no intent"))
            return batch
        if norm(intent) == norm(state.tree.intent):
            batch.append(recycling_events.RecycleRejected(node_id=node_id, reason="original_intent",
                                            detail="the intent is the tree's own intent"))
            return batch
        same = next((n for n, i in state.recycled.items() if norm(i) == norm(intent)), None)
        if same is not None:
            batch.append(recycling_events.RecycleRejected(node_id=node_id, reason="duplicate",
                                            detail=f"node {same} was already recycled with this intent"))
            return batch
        out = self.judge.outcome(intent, reader.observation(state, node_id), reader.history(node_id))
        judgment = store_events.OutcomeJudgment(status=out.status, rationale=out.rationale, raw=out.raw,
                                     backend=getattr(self.judge, "name", type(self.judge).__name__),
                                     usage=store_events.Usage.of(out.usage))
        if out.status == "success":
            batch.append(recycling_events.TrajectoryRecycled(node_id=node_id, intent=intent, judgment=judgment))
        else:
            batch.append(recycling_events.RecycleRejected(node_id=node_id, reason="judge", judgment=judgment,
                                            detail=f"the judge says {out.status}: {out.rationale}"))
        return batch


def recycled_paths(state: recycling_events.RecyclingState) -> dict[int, list[int]]:
    """node -> the path of each recycled trajectory of a folded tree."""
    return {nid: state.tree.path_to(nid) for nid in state.recycled}


__all__ = ["RecycleConfig", "RecycleError", "Recycler", "SKIP_REASONS", "Summary", "TreeReader", "candidates",
           "recycled_paths", "recycled_intents"]


def recycled_intents(store: Store, tree_ids: Iterable[str], *, config: RecycleConfig | None = None,
                     recycle: bool = True) -> list[dict[str, Any]]:
    """The intents the recycler verified on ``tree_ids`` (recycling those trees first unless
    ``recycle`` is false; recycling is idempotent), one per recycled trajectory, in tree order:
    ``{"intent", "tree_id", "node_id", "steps"}``.  What the model-in-the-loop's "recycled" stage mines."""
    ids = list(tree_ids)
    if recycle and ids:
        Recycler(store, config or RecycleConfig()).run(ids)
    out: list[dict[str, Any]] = []
    for tid in ids:
        state = recycling_events.fold(store.events(store.resolve_tree(tid)))
        for node_id, intent in sorted(state.recycled.items()):
            out.append({"intent": intent, "tree_id": tid, "node_id": node_id,
                        "steps": state.tree.nodes[node_id].depth})
    return out
