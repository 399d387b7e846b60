"""The mining session: runs the search over tasks and commits its events.

The search (:mod:`miner.search`) returns the events of one iteration; the session appends
them to the tree's stream in one transaction and folds them into the live tree with the
one reducer.  A run is recorded in its own stream (``run:<id>``: the configuration and the
task list), so that ``m2 mine --resume`` can rebuild the same environment and agents, fold
each unfinished tree from its log and carry on: the search is a function of the tree, the
agents are pure functions of their inputs, and the environment is restored from the
snapshots recorded in the log, so a resumed run ends with the same trees.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from m2store import Store
from m2store import events as E
from m2store.events import RecordedEvent
from m2store.reducer import TreeState, apply, fold
from m2store.store import new_tree_id
from miner.environment import Environment, Observation, Task
from miner.search import Agents, SearchConfig, SearchContext, iteration, stop_reason
from miner.uitree import parse_uiautomator_xml, to_uiautomator_xml


class UIXmlCodec:
    """Observations stored as a screenshot blob plus a uiautomator XML blob."""

    def encode_ui(self, obs: Observation) -> bytes:
        return to_uiautomator_xml(obs.elements).encode("utf-8")

    def decode(self, ref: dict[str, Any], screenshot: bytes, ui: bytes) -> Observation:
        return Observation(width=ref["width"], height=ref["height"], elements=parse_uiautomator_xml(ui),
                           foreground_app=ref.get("foreground_app", ""), screenshot=screenshot,
                           image_format=ref.get("image_format", "png"))


@dataclass
class TreeResult:
    tree_id: str
    task: Task
    outcome: str
    successes: list[int]
    iterations: int
    model_calls: int
    env_steps: int
    wall_s: float
    store_s: float

    @property
    def success(self) -> bool:
        return bool(self.successes)


@dataclass
class RunSummary:
    run_id: str
    trees: list[TreeResult] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def successes(self) -> int:
        return sum(t.success for t in self.trees)

    @property
    def success_ratio(self) -> float:
        return self.successes / len(self.trees) if self.trees else 0.0

    def totals(self) -> dict[str, float]:
        return {
            "trees": len(self.trees),
            "successes": self.successes,
            "mining_success_ratio": round(self.success_ratio, 4),
            "model_calls": sum(t.model_calls for t in self.trees),
            "env_steps": sum(t.env_steps for t in self.trees),
            "iterations": sum(t.iterations for t in self.trees),
            "wall_s": round(self.wall_s, 3),
            "store_s": round(sum(t.store_s for t in self.trees), 3),
        }


def _recorded(stream: str, first_seq: int, first_version: int, batch: Sequence[E.Event],
              run_id: str | None) -> list[RecordedEvent]:
    return [RecordedEvent(first_seq + i, ev.event_id, stream, first_version + i, ev.TYPE, ev.payload(), None, run_id)
            for i, ev in enumerate(batch)]


class MiningSession:
    """Mines tasks into a store with one environment and one set of agents."""

    def __init__(self, store: Store, env: Environment, agents: Agents, config: SearchConfig,
                 *, seed: int = 0, environment_info: dict[str, Any] | None = None,
                 on_iteration: Callable[[TreeState], None] | None = None) -> None:
        self.store = store
        self.env = env
        self.agents = agents
        self.config = config
        self.seed = seed
        self.environment_info = environment_info or {"kind": getattr(env, "name", type(env).__name__)}
        self.on_iteration = on_iteration
        self.codec = UIXmlCodec()

    # -- committing --------------------------------------------------------------
    def commit(self, tree: TreeState, batch: Sequence[E.Event], run_id: str | None) -> None:
        """Append one batch (one transaction) and fold it into the live tree."""
        result = self.store.append(tree.tree_id, tree.version, batch, run_id=run_id)
        for ev in _recorded(tree.tree_id, result.first_seq, tree.version + 1, batch, run_id):
            apply(tree, ev)

    # -- one tree ------------------------------------------------------------------
    def start(self, task: Task, *, run_id: str | None = None, run_index: int | None = None,
              tree_id: str | None = None) -> tuple[TreeState, SearchContext]:
        ctx = self._context(task)
        obs = self.env.reset(task)
        root = ctx.record(obs)
        snap = ctx.save_snapshot()
        tree = TreeState(tree_id or new_tree_id())
        self.commit(tree, [E.TreeStarted(
            intent=task.intent, task=task.to_dict(), environment=self.environment_info,
            config=self.config.to_dict(), agents=self.agents.describe(), seed=self.seed, root=root,
            snapshot=snap, run_id=run_id, run_index=run_index)], run_id)
        ctx.observations[0] = obs
        ctx._at = 0
        return tree, ctx

    def _context(self, task: Task) -> SearchContext:
        return SearchContext(task=task, env=self.env, agents=self.agents, config=self.config,
                             blobs=self.store.blobs, codec=self.codec, seed=self.seed)

    def search(self, tree: TreeState, ctx: SearchContext) -> TreeResult:
        """Iterate until a stop condition, then append TreeFinished."""
        started = time.perf_counter()
        store_before = self.store.store_seconds
        while not tree.finished:
            done_reason = self._stop_reason(tree)
            batch = [] if done_reason else iteration(ctx, tree)
            if not batch:
                done_reason = done_reason or ("success" if tree.successes else "exhausted")
            if done_reason:
                self.commit(tree, [self._finished(tree, done_reason, started)], tree.run_id)
                break
            self.commit(tree, batch, tree.run_id)
            if self.on_iteration:
                self.on_iteration(tree)
        return TreeResult(tree.tree_id, ctx.task, tree.outcome or "", tree.success_nodes(), tree.iterations,
                          tree.model_calls, tree.env_steps, time.perf_counter() - started,
                          self.store.store_seconds - store_before)

    def _stop_reason(self, tree: TreeState) -> str | None:
        return stop_reason(tree, self.config)

    def _finished(self, tree: TreeState, reason: str, started: float) -> E.TreeFinished:
        return E.TreeFinished(outcome=reason, success_nodes=tree.success_nodes(), best_path=tree.best_path(),
                              totals={"iterations": tree.iterations, "model_calls": tree.model_calls,
                                      "tokens": tree.tokens, "env_steps": tree.env_steps,
                                      "wall_s": round(time.perf_counter() - started, 3)})

    def mine(self, task: Task, **kw: Any) -> TreeResult:
        tree, ctx = self.start(task, **kw)
        return self.search(tree, ctx)

    def resume_tree(self, tree_id: str, task: Task) -> TreeResult:
        """Continue a tree from its log (after a crash): fold, then search on."""
        tree = fold(self.store.events(tree_id), tree_id)
        ctx = self._context(task)
        return self.search(tree, ctx)

    # -- runs -------------------------------------------------------------------------
    def run(self, tasks: Sequence[Task], *, config_record: dict[str, Any], run_id: str | None = None,
            progress: Callable[[int, TreeResult], None] | None = None) -> RunSummary:
        run_id = run_id or "r-" + uuid.uuid4().hex[:12]
        stream = f"run:{run_id}"
        if self.store.stream_version(stream) == 0:
            self.store.append(stream, 0, [E.RunStarted(run_id=run_id, config=config_record,
                                                       tasks=[t.to_dict() for t in tasks], seed=self.seed)],
                              run_id=run_id)
        return self._run_tasks(run_id, tasks, progress)

    def _run_tasks(self, run_id: str, tasks: Sequence[Task], progress) -> RunSummary:
        started = time.perf_counter()
        summary = RunSummary(run_id)
        existing = trees_of_run(self.store, run_id)
        for i, task in enumerate(tasks):
            tid = existing.get(i)
            if tid is None:
                result = self.mine(task, run_id=run_id, run_index=i)
            else:
                result = self.resume_tree(tid, task)
            summary.trees.append(result)
            if progress:
                progress(i, result)
        summary.wall_s = time.perf_counter() - started
        stream = f"run:{run_id}"
        if not any(ev.type == "run_finished" for ev in self.store.events(stream)):
            self.store.append(stream, self.store.stream_version(stream), [E.RunFinished(
                run_id=run_id, trees=[t.tree_id for t in summary.trees], totals=summary.totals())], run_id=run_id)
        return summary

    def resume(self, run_id: str, tasks: Sequence[Task], progress=None) -> RunSummary:
        return self._run_tasks(run_id, tasks, progress)


def trees_of_run(store: Store, run_id: str) -> dict[int, str]:
    """run index -> tree id, for the trees a run has started."""
    cols, rows = store.sql(
        "SELECT CAST(payload ->> '$.run_index' AS INTEGER), stream_id FROM events "
        "WHERE type = 'tree_started' AND payload ->> '$.run_id' = ? ORDER BY seq", [run_id])
    return {i: tid for i, tid in rows if i is not None}


def unfinished_run(store: Store) -> tuple[str, dict[str, Any]] | None:
    """The latest run that started but did not finish: (run id, its RunStarted payload)."""
    cols, rows = store.sql(
        "SELECT s.payload FROM events s WHERE s.type = 'run_started' AND NOT EXISTS "
        "(SELECT 1 FROM events f WHERE f.type = 'run_finished' AND f.stream_id = s.stream_id) "
        "ORDER BY s.seq DESC LIMIT 1")
    if not rows:
        return None
    import json

    payload = json.loads(rows[0][0])
    return payload["run_id"], payload
