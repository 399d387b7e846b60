"""The live state of a mining run, derived from the log alone (``m2 status``).

The run stream says which devices the pool has, which device works on which tree
(``tree_assigned``) and which left the pool (``device_quarantined``); the trees' own events
say what was done: an iteration is a ``node_selected``, a device's error its trees'
``environment_failed`` / ``tree_errored``.  An event of a tree is the work of the device of
the tree's latest assignment before it.  Nothing is kept on the side, so the status of a
run read from a snapshot while it is mined is the status of the committed log.
"""

from __future__ import annotations

import bisect
import time
from dataclasses import asdict, dataclass, field
from typing import Any

from m2core.errors import NotFound
from m2store import Store, queries
from m2store.runs import fold as fold_run


class NoRun(NotFound):
    """The store holds no (such) run."""


@dataclass
class DeviceStatus:
    device: str
    kind: str
    tree: str | None
    iterations: int
    iterations_per_s: float
    last_error: str | None
    quarantined: bool
    quarantine_reason: str | None = None
    trees: int = 0


@dataclass
class RunStatus:
    run_id: str
    state: str  # running | finished | stopped (unfinished, nobody writing)
    engine: str
    devices: list[DeviceStatus] = field(default_factory=list)
    tasks: int = 0
    trees_started: int = 0
    trees_finished: int = 0
    trees_errored: int = 0
    iterations: int = 0
    iterations_per_s: float = 0.0
    elapsed_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """The status as a JSON-ready dict, its devices included."""
        return asdict(self)


def latest_run(store: Store) -> str:
    """The id of the run started last; raises NoRun when the store has none."""
    run_id = queries.latest_run(store)
    if run_id is None:
        raise NoRun(f"no mining run in {store.root}; 'm2 mine' starts one")
    return run_id


def run_status(store: Store, run_id: str | None = None, *, writing: bool = False,
               now: float | None = None) -> RunStatus:
    """The status of ``run_id`` (default: the latest run).  ``writing``: a miner holds the
    store now (the caller read a snapshot), so an unfinished run is running, not stopped."""
    run_id = run_id or latest_run(store)
    events = store.events(f"run:{run_id}")
    if not events:
        raise NoRun(f"no run {run_id!r} in {store.root}; m2 status without --run shows the latest")
    pool = fold_run(events)
    tasks = len(pool.tasks)  # the run_started record's task list
    start_s = events[0].recorded_at.timestamp()
    end_s = events[-1].recorded_at.timestamp() if pool.finished else (now if now is not None else time.time())
    assigned_at = {seq: e.recorded_at.timestamp() for e in events if e.type == "tree_assigned" for seq in [e.seq]}

    tree_ids = sorted({t for _, t, _ in pool.assignments})
    by_tree: dict[str, list[tuple[int, str]]] = {}
    for seq, tid, dev in pool.assignments:
        by_tree.setdefault(tid, []).append((seq, dev))
    work: dict[str, dict[str, Any]] = {name: {"iterations": 0, "error": None, "error_seq": 0}
                                       for name in pool.devices}
    finished = errored = iterations = 0
    for tid, seq, kind, error in queries.work(store, tree_ids):
        owners = by_tree[tid]
        i = bisect.bisect_left([s for s, _ in owners], seq) - 1
        dev = owners[max(i, 0)][1]
        w = work.setdefault(dev, {"iterations": 0, "error": None, "error_seq": 0})
        if kind == "iteration":
            w["iterations"] += 1
            iterations += 1
        elif kind == "environment_error":
            w["error"], w["error_seq"] = error, seq
        elif kind == "errored":
            w["error"], w["error_seq"] = error, seq
            errored += 1
        else:
            finished += 1
    status = RunStatus(run_id, "finished" if pool.finished else ("running" if writing else "stopped"), pool.engine,
                       tasks=tasks, trees_started=len(tree_ids), trees_finished=finished, trees_errored=errored,
                       iterations=iterations, elapsed_s=round(max(end_s - start_s, 0.0), 3))
    status.iterations_per_s = round(iterations / status.elapsed_s, 4) if status.elapsed_s > 0 else 0.0
    for name, dev in pool.devices.items():
        w = work[name]
        first = assigned_at.get(dev.first_seq) if dev.first_seq is not None else None
        span = (end_s - first) if first is not None else 0.0
        status.devices.append(DeviceStatus(
            device=name, kind=dev.kind, tree=dev.tree_id, iterations=w["iterations"],
            iterations_per_s=round(w["iterations"] / span, 4) if span > 0 else 0.0,
            last_error=dev.quarantined or w["error"], quarantined=dev.quarantined is not None,
            quarantine_reason=dev.quarantined, trees=len(dev.trees)))
    return status
