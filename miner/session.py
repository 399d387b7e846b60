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
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from m2core.environment import DeviceError, Environment, Observation, Task
from m2core.uitree import parse_uiautomator_xml, to_uiautomator_xml
from m2store import Store, queries, runs
from m2store import events as E
from m2store.errors import StoreFull
from m2store.reducer import TreeState, commit, fold
from m2store.store import new_tree_id
from miner.search import Agents, SearchConfig, SearchContext, iteration, stop_reason

# where m2's own modules live: tracebacks name frames relative to it
_ROOT = Path(__file__).resolve().parents[1]
_SEARCH_FILE = str(Path(__file__).with_name("search.py").resolve())


class UIXmlCodec:
    """Observations stored as a screenshot blob plus a uiautomator XML blob."""

    def encode_ui(self, obs: Observation) -> bytes:
        """The observation's UI elements as uiautomator XML, UTF-8."""
        return to_uiautomator_xml(obs.elements).encode("utf-8")

    def decode(self, ref: dict[str, Any], screenshot: bytes, ui: bytes) -> Observation:
        """The observation from its reference's size, app and image format, its screenshot and its XML."""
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
    error: str | None = None  # one line: what ended an errored tree
    skipped: bool = False  # an errored tree a resumed run left alone (no --retry-errored)

    @property
    def success(self) -> bool:
        """The tree holds a node judged success and did not end in an error."""
        return bool(self.successes) and not self.errored

    @property
    def errored(self) -> bool:
        """The search ended in an error (outcome ``errored``)."""
        return self.outcome == "errored"


@dataclass
class RunSummary:
    run_id: str
    trees: list[TreeResult] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def successes(self) -> int:
        """How many of the run's trees succeeded."""
        return sum(t.success for t in self.trees)

    @property
    def success_ratio(self) -> float:
        """Successful trees over all trees (0.0 for a run without trees): the mining success ratio."""
        return self.successes / len(self.trees) if self.trees else 0.0

    @property
    def errored(self) -> list[TreeResult]:
        """The trees that ended in an error."""
        return [t for t in self.trees if t.errored]

    def totals(self) -> dict[str, float]:
        """The run's totals: trees, successes, errored, success ratio, model calls, env steps, iterations, seconds."""
        return {
            "trees": len(self.trees),
            "successes": self.successes,
            "errored": len(self.errored),
            "mining_success_ratio": round(self.success_ratio, 4),
            "model_calls": sum(t.model_calls for t in self.trees),
            "env_steps": sum(t.env_steps for t in self.trees),
            "iterations": sum(t.iterations for t in self.trees),
            "wall_s": round(self.wall_s, 3),
            "store_s": round(sum(t.store_s for t in self.trees), 3),
        }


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
        commit(tree, result.first_seq, batch, run_id)

    # -- one tree ------------------------------------------------------------------
    def start(self, task: Task, *, run_id: str | None = None, run_index: int | None = None,
              tree_id: str | None = None) -> tuple[TreeState, SearchContext]:
        """Reset the environment to the task's start and record ``tree_started``.  If that
        fails unexpectedly the tree is recorded all the same — without a root observation —
        and ends ``errored`` (see :meth:`search`)."""
        ctx = self._context(task)
        tree = TreeState(tree_id or new_tree_id())
        started = dict(intent=task.intent, task=task.to_dict(), environment=self.environment_info,
                       config=self.config.to_dict(), agents=self.agents.describe(), seed=self.seed,
                       run_id=run_id, run_index=run_index)
        try:
            obs, root, snap = self._reset(ctx, task)
        except StoreFull:
            raise  # the store cannot take the tree's error either: the run stops, --resume continues
        except Exception as err:
            self.commit(tree, [E.TreeStarted(root=None, **started)], run_id)
            self._record_error(tree, err, phase="start")
            return tree, ctx
        self.commit(tree, [E.TreeStarted(root=root, snapshot=snap, **started)], run_id)
        ctx.observations[0] = obs
        ctx.at_node = 0
        return tree, ctx

    def _reset(self, ctx: SearchContext, task: Task) -> tuple[Observation, E.ObservationRef, str | None]:
        """The task's start, observed and recorded; a DeviceError is retried as a node's
        execution is (there is no node yet to record it on)."""
        for attempt in range(self.config.retries + 1):
            try:
                obs = self.env.reset(task)
                return obs, ctx.record(obs), ctx.save_snapshot()
            except DeviceError:
                if attempt == self.config.retries:
                    raise
        raise AssertionError("unreachable")

    def _context(self, task: Task) -> SearchContext:
        return SearchContext(task=task, env=self.env, agents=self.agents, config=self.config,
                             blobs=self.store.blobs, codec=self.codec, seed=self.seed)

    def search(self, tree: TreeState, ctx: SearchContext) -> TreeResult:
        """Iterate until a stop condition, then append TreeFinished.

        An unexpected exception (any ``Exception``: the environment, an agent backend, the
        parser, m2's own code) ends this tree only: the iteration in flight is dropped —
        its events were never appended — and ``tree_errored`` records the cause.
        ``KeyboardInterrupt`` and ``SystemExit`` (SIGTERM in ``m2 mine``) are not caught:
        they stop the run between two committed iterations, and ``--resume`` continues it."""
        started = time.perf_counter()
        store_before = self.store.store_seconds
        while not tree.finished:
            try:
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
            except StoreFull:
                raise  # no tree's fault, and nothing can be recorded: the run stops, --resume continues
            except Exception as err:
                self._record_error(tree, err)
        return self._result(tree, ctx.task, time.perf_counter() - started, self.store.store_seconds - store_before)

    @staticmethod
    def _result(tree: TreeState, task: Task, wall_s: float = 0.0, store_s: float = 0.0,
                skipped: bool = False) -> TreeResult:
        err = tree.error
        line = f"{err['kind']}: {err['message']} ({err['phase']}, {err['where']})" if err else None
        return TreeResult(tree.tree_id, task, tree.outcome or "", tree.success_nodes(), tree.iterations,
                          tree.model_calls, tree.env_steps, wall_s, store_s, error=line, skipped=skipped)

    def _record_error(self, tree: TreeState, err: Exception, phase: str | None = None) -> None:
        """Append ``tree_errored`` for ``err``.  If even that cannot be written (the store
        itself is failing) the run cannot go on: the recording error is raised, from ``err``."""
        tb = "".join(traceback.format_exception(err))
        where, search_phase, node_id = _locate(err)
        kind = type(err).__qualname__
        if type(err).__module__ not in ("builtins", "__main__"):
            kind = f"{type(err).__module__}.{kind}"
        message = (str(err).strip().splitlines() or [""])[0][:500]
        try:
            digest = self.store.blobs.put(tb.encode("utf-8"))
            self.commit(tree, [E.TreeErrored(
                kind=kind, message=message, where=where, phase=phase or search_phase, node_id=node_id,
                iterations=tree.iterations, traceback=digest)], tree.run_id)
        except Exception as record_err:
            raise record_err from err

    def _stop_reason(self, tree: TreeState) -> str | None:
        return stop_reason(tree, self.config)

    def _finished(self, tree: TreeState, reason: str, started: float) -> E.TreeFinished:
        return E.TreeFinished(outcome=reason, success_nodes=tree.success_nodes(), best_path=tree.best_path(),
                              totals={"iterations": tree.iterations, "model_calls": tree.model_calls,
                                      "tokens": tree.tokens, "env_steps": tree.env_steps,
                                      "wall_s": round(time.perf_counter() - started, 3)})

    def mine(self, task: Task, **kw: Any) -> TreeResult:
        """Start a tree for the task (``kw`` as :meth:`start` takes) and search it to its end."""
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
        """Mine the tasks one after another as a run (a new ``r-`` id unless given), recorded in its stream."""
        run_id = run_id or "r-" + uuid.uuid4().hex[:12]
        stream = runs.stream_of(run_id)
        if self.store.stream_version(stream) == 0:
            self.store.append(stream, 0, [E.RunStarted(run_id=run_id, config=config_record,
                                                       tasks=[t.to_dict() for t in tasks], seed=self.seed)],
                              run_id=run_id)
        return self._run_tasks(run_id, tasks, progress)

    def _run_tasks(self, run_id: str, tasks: Sequence[Task], progress, retry_errored: bool = False) -> RunSummary:
        started = time.perf_counter()
        summary = RunSummary(run_id)
        existing = trees_of_run(self.store, run_id)
        for i, task in enumerate(tasks):
            tid = existing.get(i)
            if tid is None:
                result = self.mine(task, run_id=run_id, run_index=i)
            else:
                tree = fold(self.store.events(tid), tid)
                if tree.outcome != "errored":
                    result = self.resume_tree(tid, task)
                elif retry_errored:  # a fresh tree for the task; the errored one stays in the log
                    result = self.mine(task, run_id=run_id, run_index=i)
                else:
                    result = self._result(tree, task, skipped=True)
            summary.trees.append(result)
            if progress:
                progress(i, result)
        summary.wall_s = time.perf_counter() - started
        stream = runs.stream_of(run_id)
        trees = [t.tree_id for t in summary.trees]
        run = runs.fold(self.store.events(stream))
        if not run.ended or run.trees != trees:
            self.store.append(stream, run.version, [E.RunFinished(
                run_id=run_id, trees=trees, totals=summary.totals())], run_id=run_id)
        return summary

    def resume(self, run_id: str, tasks: Sequence[Task], progress=None, *, retry_errored: bool = False) -> RunSummary:
        """Continue a run: unfinished trees go on from their logs, trees never started are
        mined; an errored tree is left as it is unless ``retry_errored`` (then a new tree is
        mined for its task)."""
        return self._run_tasks(run_id, tasks, progress, retry_errored)


def _locate(err: BaseException) -> tuple[str, str, int | None]:
    """(where, phase, node) of an exception: its innermost frame as ``path:line in function``;
    the deepest step of :mod:`miner.search` it passed through (``session`` if none); and the
    node that step was working on (its ``node_id`` or ``target`` local), when it has one."""
    where, phase, node_id = "?", "session", None
    tb = err.__traceback__
    while tb is not None:
        code = tb.tb_frame.f_code
        path = Path(code.co_filename).resolve()
        try:
            shown = path.relative_to(_ROOT).as_posix()
        except ValueError:
            shown = "/".join(path.parts[-3:])
        where = f"{shown}:{tb.tb_lineno} in {code.co_name}"
        if str(path) == _SEARCH_FILE:
            phase = code.co_name
            found = next((v for v in (tb.tb_frame.f_locals.get(n) for n in ("node_id", "target"))
                          if isinstance(v, int)), None)
            node_id = found if found is not None else node_id
        tb = tb.tb_next
    return where, phase, node_id


def trees_of_run(store: Store, run_id: str) -> dict[int, str]:
    """run index -> tree id, for the trees a run has started (:func:`m2store.queries.trees_of_run`)."""
    return queries.trees_of_run(store, run_id)


def _runs_newest_first(store: Store):
    """The run streams' states, the latest started first."""
    rows = store.sql("SELECT stream_id FROM events WHERE type = 'run_started' ORDER BY seq DESC")[1]
    for (stream,) in rows:
        yield runs.fold(store.events(stream))


def unfinished_run(store: Store) -> tuple[str, dict[str, Any]] | None:
    """The latest run that started but did not finish: (run id, its RunStarted record)."""
    run = next((r for r in _runs_newest_first(store) if not r.finished), None)
    return None if run is None else (run.run_id, run.record())


def run_to_resume(store: Store, retry_errored: bool = False) -> tuple[str, dict[str, Any]] | None:
    """What ``m2 mine --resume`` continues: the latest unfinished run; with ``retry_errored``,
    the latest run that is unfinished or whose latest tree for some task errored (its
    latest ``run_finished`` counts them)."""
    if not retry_errored:
        return unfinished_run(store)
    run = next((r for r in _runs_newest_first(store) if not r.finished or r.errored), None)
    return None if run is None else (run.run_id, run.record())
