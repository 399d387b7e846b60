"""The run stream's reducer: what ``run:<id>`` says about a mining run.

A run records what it was asked to do (``run_started``: the configuration and the task
list, what ``m2 mine --resume`` rebuilds from), who worked on what when it mines on a pool
of devices (``pool_started``, ``tree_assigned``, ``device_quarantined``) and its end
(``run_finished``: the trees in task order and the totals; written again when a resume
changes them).  Their handlers are a ``functools.singledispatch`` over those classes,
folded by the catalogs' one ``apply`` / ``fold`` (:class:`m2store.catalog.Catalog`), like
the tree's (:mod:`m2store.reducer`).

A tree belongs to the device of its latest assignment, and the tree's own events after it
are that device's work; a ``pool_started`` (a resumed run) begins a new pool: devices it
lists are back, others are gone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import singledispatch
from typing import Any

from m2store import events as E
from m2store.catalog import Catalog, register
from m2store.reducer import InvalidStream

PREFIX = "run:"


def stream_of(run_id: str) -> str:
    """The id of a run's stream: ``run:<run_id>``."""
    return PREFIX + run_id


@dataclass
class DeviceState:
    """One device of a run's pool, as its run stream records it."""

    name: str
    kind: str
    tree_id: str | None = None  # the tree it was last assigned (None: idle)
    assigned_seq: int = 0  # the seq of that assignment: the tree's events after it are its work
    first_seq: int | None = None  # its first assignment in the run
    quarantined: str | None = None  # why it left the pool
    trees: list[str] = field(default_factory=list)


@dataclass
class RunState:
    """The fold of a run's stream."""

    run_id: str = ""
    version: int = 0
    started_seq: int = 0
    config: dict[str, Any] = field(default_factory=dict)  # the RunStarted record, for --resume
    tasks: list[dict[str, Any]] = field(default_factory=list)
    seed: int = 0
    engine: str = ""
    devices: dict[str, DeviceState] = field(default_factory=dict)
    owner: dict[str, str] = field(default_factory=dict)  # tree id -> device of its latest assignment
    # (seq, tree id, device) of every assignment, in order: what the status attributes work by
    assignments: list[tuple[int, str, str]] = field(default_factory=list)
    finished: bool = False  # a run_finished was recorded (a resume may have appended more since)
    finished_version: int = 0  # the version of the latest run_finished
    trees: list[str] = field(default_factory=list)  # the latest run_finished's trees, in task order
    totals: dict[str, float] = field(default_factory=dict)
    last_seq: int = 0
    last_touched: tuple = ()  # the catalogs' one fold step keeps it (a run's events touch no node)

    @property
    def stream_id(self) -> str:
        """This run's stream id: ``run:<run_id>``."""
        return stream_of(self.run_id)

    @property
    def live(self) -> list[DeviceState]:
        """The run's devices still in the pool (not quarantined)."""
        return [d for d in self.devices.values() if d.quarantined is None]

    @property
    def ended(self) -> bool:
        """Its latest event is a ``run_finished`` (nothing was resumed after it)."""
        return self.finished and self.finished_version == self.version

    @property
    def errored(self) -> int:
        """Trees of the finished run that ended errored (its latest totals)."""
        return int(self.totals.get("errored", 0))

    def record(self) -> dict[str, Any]:
        """The run as ``run_started`` recorded it (what a resumed run is rebuilt from)."""
        return {"run_id": self.run_id, "config": self.config, "tasks": self.tasks, "seed": self.seed}


@singledispatch
def _meaning(event: E.Event, s: RunState, rec: Any) -> None:
    raise InvalidStream(f"{event.TYPE}: not an event of a run's stream")


@_meaning.register
def _(event: E.RunStarted, s: RunState, rec: Any) -> None:
    s.run_id, s.config, s.tasks, s.seed, s.started_seq = event.run_id, event.config, event.tasks, event.seed, rec.seq


@_meaning.register
def _(event: E.PoolStarted, s: RunState, rec: Any) -> None:
    s.engine = event.engine
    s.devices = {d.name: DeviceState(d.name, d.kind) for d in event.devices}


@_meaning.register
def _(event: E.TreeAssigned, s: RunState, rec: Any) -> None:
    dev = s.devices.get(event.device)
    if dev is None:
        raise InvalidStream(f"tree_assigned: device {event.device!r} is not in the pool")
    for other in s.devices.values():
        if other.tree_id == event.tree_id:
            other.tree_id = None
    seq = rec.seq
    dev.tree_id, dev.assigned_seq = event.tree_id, seq
    dev.first_seq = seq if dev.first_seq is None else dev.first_seq
    if event.tree_id not in dev.trees:
        dev.trees.append(event.tree_id)
    s.owner[event.tree_id] = dev.name
    s.assignments.append((seq, event.tree_id, dev.name))


@_meaning.register
def _(event: E.DeviceQuarantined, s: RunState, rec: Any) -> None:
    dev = s.devices.get(event.device)
    if dev is not None:
        dev.quarantined = event.reason
        dev.tree_id = None


@_meaning.register
def _(event: E.RunFinished, s: RunState, rec: Any) -> None:
    s.finished, s.finished_version = True, rec.version
    s.trees, s.totals = list(event.trees), dict(event.totals)
    for dev in s.devices.values():
        dev.tree_id = None


RUN = register(Catalog("run", E.RUN_EVENTS, _meaning, doc="a mining run: its configuration, pool and end",
                       state=lambda stream_id: RunState()))

# the one fold (m2store.catalog.Catalog): apply(state, recorded), fold(events)
apply, fold = RUN.apply, RUN.fold


__all__ = ["DeviceState", "PREFIX", "RUN", "RunState", "apply", "fold", "stream_of"]
