"""Mining on a pool of devices: several trees at once, one writer.

Each device (a virtual phone, an ADB device or emulator) has its own environment, its own
agents and its own :class:`~miner.session.MiningSession`, and works on one tree at a time
in a thread of its own: model calls and device calls are I/O, so the threads overlap where
it matters.  The search is the session's own loop (``MiningSession.search`` over
``miner.search.iteration``), unchanged: a tree mined in a pool is the tree mined alone.

One writer owns the store (:mod:`m2store.writer`; by default a process of its own, to which the
store is handed over for the run): every append of every device goes through it, one
transaction per iteration, with the tree's expected version checked as always.
The run stream records the pool (``pool_started``), which device works on which tree
(``tree_assigned``) and which device left the pool (``device_quarantined``); ``m2 status``
reads the live state back from these and the trees' own events.

A device is health-checked (:func:`environments.devices.healthy`) before it takes a tree and
whenever an iteration it produced holds an environment failure or an error.  If the check
keeps failing, the iteration in flight is dropped (it was never appended), the device is
quarantined, and its tree goes back to the queue: the next device folds it from the log
and continues it (the search restores the environment from the logged snapshot, or resets
and replays the path with the divergence check).  When no device is left the run stops
with :class:`PoolExhausted`; ``m2 mine --resume`` continues it later.
"""

from __future__ import annotations

import sys
import threading
import time
import uuid
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from environments.devices import DeviceSpec, DeviceUnreachable, UnreachableDevice, healthy
from m2core.environment import Environment, Task
from m2core.errors import PoolError
from m2store import Store
from m2store import events as store_events
from m2store.reducer import TreeState
from m2store.store import new_tree_id
from m2store.writer import Writer, WriterProcess, WriterView
from miner import config as mconfig
from miner.search import Agents, SearchConfig
from miner.session import MiningSession, RunSummary, TreeResult, trees_of_run

SWITCH_INTERVAL_S = 0.0001


class DeviceLost(BaseException):
    """Raised in a device's search when the device failed its health check.  Not an
    ``Exception``, so the session's per-tree loop does not record it as the tree's error:
    it unwinds the search, dropping the iteration in flight."""


class RunStopped(BaseException):
    """The run is stopping (Ctrl-C, SIGTERM, a fatal error elsewhere): stop between iterations."""


class PoolExhausted(PoolError):
    """Every device of the pool was quarantined before the run finished."""


def _suspicious(batch: Sequence[store_events.Event]) -> bool:
    """A batch that may show a failing device rather than a failing action."""
    return any(isinstance(ev, (store_events.EnvironmentFailed, store_events.TreeErrored))
               or (isinstance(ev, store_events.TreeStarted) and ev.root is None)
               for ev in batch)


@dataclass
class Device:
    """One device of the pool, with what mines on it."""

    spec: DeviceSpec
    env: Environment
    agents: Agents
    quarantined: str | None = None
    tree_id: str | None = None

    @property
    def name(self) -> str:
        """The device's name, from its spec."""
        return self.spec.name


class PooledSession(MiningSession):
    """A device's session: checks the device before committing a batch that may be its
    fault, and stops between iterations when the run is stopping."""

    def __init__(self, pool: "DevicePool", device: Device, view: WriterView, **kw: Any) -> None:
        super().__init__(view, device.env, device.agents, pool.config, **kw)  # type: ignore[arg-type]
        self.pool = pool
        self.device = device

    def commit(self, tree: TreeState, batch: Sequence[store_events.Event], run_id: str | None) -> None:
        """Commit a batch; RunStopped if the run stops, DeviceLost if a device that may be at fault fails its check."""
        if self.pool.stopping.is_set():
            raise RunStopped()
        if _suspicious(batch):
            fit, reason, checks = healthy(self.device.env, self.pool.health_attempts, self.pool.health_delay_s)
            if not fit:
                raise DeviceLost(reason, checks)
        super().commit(tree, batch, run_id)


@dataclass
class _Work:
    index: int
    task: Task
    tree_id: str | None = None  # set once assigned; the tree may not have started yet


@dataclass
class DevicePool:
    """Mines a run's tasks on several devices at once (threads; one writer)."""

    store: Store
    devices: list[Device]
    config: SearchConfig
    seed: int = 0
    environment_info: Callable[[Device], dict[str, Any]] | None = None
    health_attempts: int = 3
    health_delay_s: float = 0.2
    engine: str = "threads"
    # the one writer in a process of its own (False: a thread of this one; see m2store.writer)
    writer_process: bool = True
    stopping: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        if not self.devices:
            raise ValueError("a pool needs at least one device")
        self.writer = WriterProcess(self.store) if self.writer_process else Writer(self.store)
        self._cond = threading.Condition()
        self._queue: deque[_Work] = deque()
        self._busy = 0
        self._results: dict[int, TreeResult] = {}
        self._fatal: BaseException | None = None
        self._progress: Callable[[int, TreeResult], None] | None = None
        self._workers = self._build_workers()

    def _build_workers(self) -> list[Any]:
        """What each device's thread drives: here its session (a Ray pool: its actor)."""
        return [PooledSession(self, d, WriterView(self.writer), seed=self.seed,
                              environment_info=self.environment_info(d) if self.environment_info else None)
                for d in self.devices]

    # -- a run ----------------------------------------------------------------------
    def run(self, tasks: Sequence[Task], *, config_record: dict[str, Any], run_id: str | None = None,
            progress: Callable[[int, TreeResult], None] | None = None) -> RunSummary:
        """Mine the tasks on the pool's devices as a run (a new ``r-`` id unless given); closes the writer."""
        run_id = run_id or "r-" + uuid.uuid4().hex[:12]
        stream = f"run:{run_id}"
        if self.writer.stream_version(stream) == 0:
            self.writer.append_run(stream, [store_events.RunStarted(run_id=run_id, config=config_record,
                                                         tasks=[t.to_dict() for t in tasks], seed=self.seed)], run_id)
        return self._run_tasks(run_id, tasks, progress)

    def resume(self, run_id: str, tasks: Sequence[Task], progress=None, *, retry_errored: bool = False) -> RunSummary:
        """Go on with a run: finished trees kept, unfinished continued, errored ones mined anew if ``retry_errored``."""
        return self._run_tasks(run_id, tasks, progress, retry_errored)

    def _run_tasks(self, run_id: str, tasks: Sequence[Task], progress, retry_errored: bool = False) -> RunSummary:
        started = time.perf_counter()
        stream = f"run:{run_id}"
        self._progress = progress
        self.writer.append_run(stream, [store_events.PoolStarted(engine=self.engine, devices=[
            store_events.DeviceInfo(name=d.name, kind=d.spec.kind) for d in self.devices])], run_id)
        existing = trees_of_run(self.writer, run_id)  # type: ignore[arg-type] - a writer reads as a store does
        for i, task in enumerate(tasks):
            tid = existing.get(i)
            tree = self.writer.fold(tid) if tid is not None else None
            if tree is not None and tree.finished and not (retry_errored and tree.outcome == "errored"):
                self._results[i] = MiningSession._result(tree, task, skipped=tree.outcome == "errored")
                continue
            fresh = tree is None or tree.outcome == "errored"
            self._queue.append(_Work(i, task, None if fresh else tid))
        try:
            self._mine_all(run_id)
            summary = RunSummary(run_id, [self._results[i] for i in sorted(self._results)],
                                 wall_s=time.perf_counter() - started)
            trees = [t.tree_id for t in summary.trees]
            last = self.writer.events(stream)[-1]
            if last.type != "run_finished" or last.payload.get("trees") != trees:
                self.writer.append_run(
                    stream, [store_events.RunFinished(run_id=run_id, trees=trees, totals=summary.totals())], run_id)
            return summary
        finally:
            self.writer.close()  # after every queued append: nothing committed is left behind

    def _mine_all(self, run_id: str) -> None:
        previous = sys.getswitchinterval()
        # The devices' I/O threads (and a writer thread, with writer_process=False) wait for
        # the GIL after every blocking call (a socket read, a commit); at the default 5 ms
        # switch interval a thread busy with a screenshot holds them up that long each time
        # (with the writer thread: ~30 ms a commit with 4 devices; bench_pool: 0.5 ms -> 8.2%,
        # 0.1 ms -> 6.2% store share at 16 devices).
        sys.setswitchinterval(min(previous, SWITCH_INTERVAL_S))
        try:
            self._run_devices(run_id)
        finally:
            sys.setswitchinterval(previous)

    def _run_devices(self, run_id: str) -> None:
        threads = [threading.Thread(target=self._device_loop, args=(w, run_id), name=f"m2-{d.name}", daemon=True)
                   for w, d in zip(self._workers, self.devices)]
        for t in threads:
            t.start()
        try:
            while any(t.is_alive() for t in threads):
                for t in threads:
                    t.join(0.2)  # short joins: Ctrl-C and SIGTERM reach the main thread
        except BaseException:
            self.stopping.set()  # the devices stop between iterations; committed work is kept
            with self._cond:
                self._cond.notify_all()
            for t in threads:
                t.join(60.0)
            raise
        if self._fatal is not None:
            raise self._fatal
        if self._queue:
            lost = [d for d in self.devices if d.quarantined]
            why = "; ".join(f"{d.name}: {d.quarantined}" for d in lost[-3:])
            raise PoolExhausted(f"every device of the pool was quarantined ({why}); {len(self._queue)} trees are "
                                "unfinished: fix the devices, then m2 mine --resume continues the run")

    # -- one device -------------------------------------------------------------------
    def _take(self) -> _Work | None:
        """The next tree to work on; waits while another device may still hand one back."""
        with self._cond:
            while not self._queue and self._busy and not self.stopping.is_set():
                self._cond.wait(0.5)
            if not self._queue or self.stopping.is_set():
                return None
            self._busy += 1
            return self._queue.popleft()

    def _done(self, work: _Work, result: TreeResult | None) -> None:
        with self._cond:
            self._busy -= 1
            if result is None:
                self._queue.appendleft(work)  # its device was lost: another one continues it
            else:
                self._results[work.index] = result
                if self._progress:
                    self._progress(work.index, result)
            self._cond.notify_all()

    def _device_loop(self, worker: Any, run_id: str) -> None:
        """One device's life: health check, take the next tree, mine it, until the work runs
        out, the device is lost, or the run stops.  ``worker`` is what :meth:`_build_workers`
        made for the device; :meth:`_health` and :meth:`_mine` are the two steps an engine
        (threads here, Ray actors in :mod:`miner.ray_engine`) does its own way."""
        dev = worker.device
        while True:
            fit, reason, checks = self._health(worker)
            if not fit:
                self._quarantine(dev, reason, checks, run_id, None)
                return
            work = self._take()
            if work is None:
                return
            try:
                result = self._mine(worker, work, run_id)
            except DeviceLost as lost:
                self._done(work, None)
                self._quarantine(dev, lost.args[0], lost.args[1], run_id, work.tree_id)
                return
            except RunStopped:
                self._done(work, None)
                return
            except BaseException as err:  # noqa: BLE001 - the store failed, or a bug outside the search: stop the run
                self._fatal = self._fatal or err
                self.stopping.set()
                self._done(work, None)
                return
            self._done(work, result)

    def _health(self, session: PooledSession) -> tuple[bool, str, int]:
        return healthy(session.device.env, self.health_attempts, self.health_delay_s)

    def _mine(self, session: PooledSession, work: _Work, run_id: str) -> TreeResult:
        dev = session.device
        if work.tree_id is None:
            work.tree_id = new_tree_id()
        dev.tree_id = work.tree_id
        self.writer.append_run(f"run:{run_id}", [store_events.TreeAssigned(tree_id=work.tree_id, run_index=work.index,
                                                                 device=dev.name)], run_id)
        tree = self.writer.fold(work.tree_id)
        if not tree.started:
            tree, ctx = session.start(work.task, run_id=run_id, run_index=work.index, tree_id=work.tree_id)
        else:  # continue it from the log (after a lost device, or on resume)
            ctx = session._context(work.task)
        try:
            return session.search(tree, ctx)
        finally:
            dev.tree_id = None

    def _quarantine(self, dev: Device, reason: str, checks: int, run_id: str, tree_id: str | None) -> None:
        dev.quarantined = reason or "failed its health check"
        self.writer.append_run(f"run:{run_id}", [store_events.DeviceQuarantined(device=dev.name, reason=dev.quarantined,
                                                                     checks=checks, tree_id=tree_id)], run_id)

    def close(self) -> None:
        """Close every device's environment, ignoring the errors of devices that are gone."""
        for d in self.devices:
            try:
                d.env.close()
            except Exception:  # noqa: BLE001 - a lost device may not close cleanly; the run is over
                pass


def build_pool(store: Store, cfg: Any, specs: Sequence[DeviceSpec], **kw: Any) -> DevicePool:
    """A pool of ``specs`` for a :class:`miner.config.MiningConfig`: an environment and a
    set of agents per device."""
    devices: list[Device] = []
    unreachable: list[DeviceUnreachable] = []
    try:
        for spec in specs:
            try:
                env = mconfig.ENVIRONMENTS[spec.kind](spec.environment, cfg.seed)
            except DeviceUnreachable as err:
                if len(specs) == 1:
                    raise
                # a pool goes on without a device it cannot reach: it fails its health check,
                # and the log says why (device_quarantined)
                unreachable.append(err)
                env = UnreachableDevice(str(err))
            devices.append(Device(spec, env, mconfig.build_agents(cfg, env)))
        if len(unreachable) == len(specs):
            raise unreachable[0]
    except BaseException:
        for d in devices:
            d.env.close()
        raise

    def info(d: Device) -> dict[str, Any]:
        return dict(d.spec.environment, kind=d.spec.kind)

    return DevicePool(store, devices, cfg.search, seed=cfg.seed, environment_info=info, **kw)
