"""The event catalog: every fact the miner, the recycler and the trainer record.

Events are frozen pydantic models, validated when they are appended.  They hold facts —
what each agent said, what was executed and observed, what the judge decided, which path
was backpropagated with which reward — and never derived numbers: Q, N and UCT come from
the reducer (:mod:`m2store.reducer`).

Each class has a ``TYPE`` (the ``events.type`` column) and a ``VERSION`` (the payload
schema version).  When a payload's shape changes, bump ``VERSION`` and register an
upcaster with :func:`upcaster` that turns the old dict into the new one; stored events are
upcast on read, never rewritten.

A tree's stream, in the order the miner appends it (one transaction per iteration)::

    TreeStarted
    ( NodeSelected  CandidatesProposed  CandidatesMerged?  CandidatesRanked?
      ChildrenCreated  EnvironmentFailed*  NodeExpanded  NodeJudged  RolloutFinished?
      Backpropagated )*
    ( TreeFinished | TreeErrored )
"""

from __future__ import annotations

import uuid
from operator import itemgetter
from typing import Any, Callable, ClassVar, Literal, Sequence

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from m2store.errors import InvalidEvent

NodeStatus = Literal["intermediate", "success", "failure"]


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Usage(_Model):
    """Cost of the model calls behind one answer."""

    calls: int = 1
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0

    @classmethod
    def of(cls, usage: Any) -> "Usage":
        """The recorded usage of an agent's answer (any object with these four attributes)."""
        return cls(calls=usage.calls, prompt_tokens=usage.prompt_tokens, completion_tokens=usage.completion_tokens,
                   latency_s=usage.latency_s)


class ObservationRef(_Model):
    """An observation as stored: blob hashes plus what is needed without opening them."""

    screenshot: str = Field(description="sha256 of the screenshot blob")
    ui: str = Field(description="sha256 of the UI tree blob (uiautomator XML)")
    ui_hash: str = Field(description="identity of the screen (UI tree + app) for divergence checks")
    width: int
    height: int
    foreground_app: str = ""
    image_format: str = "png"


class Event(_Model):
    """Base of every event.  ``event_id`` travels in the envelope, not in the payload."""

    TYPE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1

    event_id: uuid.UUID = Field(default_factory=uuid.uuid4, exclude=True)

    def payload(self) -> dict[str, Any]:
        """The event's fields as a JSON-ready dict (``event_id`` left out)."""
        return self.model_dump(mode="json")

    def payload_json(self) -> str:
        """The event's fields as a JSON string (``event_id`` left out)."""
        return self.model_dump_json()


# -- tree stream --------------------------------------------------------------
class TreeStarted(Event):
    TYPE: ClassVar[str] = "tree_started"
    intent: str
    task: dict[str, Any] = Field(default_factory=dict, description="task id, template, params, app, length")
    environment: dict[str, Any] = Field(default_factory=dict, description="environment kind and settings")
    config: dict[str, Any] = Field(default_factory=dict, description="search parameters (variant, K, c, budgets)")
    agents: dict[str, Any] = Field(default_factory=dict, description="backend of each agent role")
    seed: int = 0
    root: ObservationRef | None = Field(description="the start screen; None when the environment failed before "
                                                    "showing it (the tree then ends with tree_errored)")
    snapshot: str | None = Field(None, description="blob of the environment's exact snapshot at the root")
    run_id: str | None = None
    run_index: int | None = Field(None, description="position of the task in its mining run")


class NodeSelected(Event):
    TYPE: ClassVar[str] = "node_selected"
    node_id: int
    path: list[int] = Field(description="node ids from the root to the selected node")
    uct: list[float] = Field(default_factory=list, description="UCT score of each path node when chosen")


class ProposedCandidate(_Model):
    index: int
    backend: str
    raw: str
    action: dict[str, Any] | None = Field(description="mobile_use arguments in device pixels; None if unparsable")
    error: str | None = None
    description: str = ""
    thought: str = ""
    usage: Usage = Field(default_factory=Usage)


class CandidatesProposed(Event):
    TYPE: ClassVar[str] = "candidates_proposed"
    node_id: int
    candidates: list[ProposedCandidate]


class CandidatesMerged(Event):
    TYPE: ClassVar[str] = "candidates_merged"
    node_id: int
    groups: list[list[int]] = Field(description="candidate indices that do the same thing; first one kept")
    raw: str = ""
    usage: Usage = Field(default_factory=Usage)


class RankQuery(_Model):
    options: list[int] = Field(description="candidate indices offered in this multiple-choice query")
    choice: int = Field(description="the candidate index chosen")
    raw: str = ""
    usage: Usage = Field(default_factory=Usage)


class CandidatesRanked(Event):
    TYPE: ClassVar[str] = "candidates_ranked"
    node_id: int
    order: list[int] = Field(description="candidate indices, best first")
    queries: list[RankQuery] = Field(default_factory=list)


class NewChild(_Model):
    node_id: int
    candidate: int = Field(description="index into the parent's proposed candidates")
    action: dict[str, Any]
    description: str = ""
    rank: int = Field(description="0 = ranked first")
    prior: float = Field(ge=0.0, le=1.0, description="initial value by rank")


class ChildrenCreated(Event):
    TYPE: ClassVar[str] = "children_created"
    parent_id: int
    children: list[NewChild]


class EnvironmentCost(_Model):
    steps: int = Field(0, description="actions executed on the device, replays included")
    restores: int = 0
    replayed_steps: int = 0
    device_s: float = 0.0


class EnvironmentFailed(Event):
    TYPE: ClassVar[str] = "environment_failed"
    node_id: int
    error: str
    attempt: int = 1
    will_retry: bool = False


class NodeExpanded(Event):
    TYPE: ClassVar[str] = "node_expanded"
    node_id: int
    action: dict[str, Any]
    ok: bool = Field(True, description="False when the device could not carry the action out")
    error: str | None = None
    observation: ObservationRef | None = None
    snapshot: str | None = Field(None, description="blob of the environment's exact snapshot after the action")
    cost: EnvironmentCost = Field(default_factory=EnvironmentCost)


class OutcomeJudgment(_Model):
    status: NodeStatus
    rationale: str = ""
    raw: str = ""
    backend: str = ""
    usage: Usage = Field(default_factory=Usage)


class ProcessJudgmentRecord(_Model):
    logit_valid: float
    logit_invalid: float
    reward: float = Field(ge=0.0, le=1.0)
    rationale: str = ""
    raw: str = ""
    backend: str = ""
    usage: Usage = Field(default_factory=Usage)


class NodeJudged(Event):
    TYPE: ClassVar[str] = "node_judged"
    node_id: int
    status: NodeStatus
    reward: float = Field(ge=0.0, le=1.0)
    outcome: OutcomeJudgment | None = None
    process: ProcessJudgmentRecord | None = None


class RolloutStep(_Model):
    action: dict[str, Any] | None
    description: str = ""
    raw: str = ""
    observation: ObservationRef | None = None


class RolloutFinished(Event):
    """Vanilla MCTS: the simulation ran the InferAgent from ``node_id`` to a terminal state."""

    TYPE: ClassVar[str] = "rollout_finished"
    node_id: int
    steps: list[RolloutStep] = Field(default_factory=list)
    status: NodeStatus
    reward: float = Field(ge=0.0, le=1.0)
    usage: Usage = Field(default_factory=lambda: Usage(calls=0))
    cost: EnvironmentCost = Field(default_factory=EnvironmentCost)


class Backpropagated(Event):
    TYPE: ClassVar[str] = "backpropagated"
    node_id: int = Field(description="the node the reward comes from")
    reward: float = Field(ge=0.0, le=1.0)
    path: list[int] = Field(description="node ids updated, from the root down to node_id")


class TreeFinished(Event):
    TYPE: ClassVar[str] = "tree_finished"
    outcome: Literal["success", "exhausted", "budget", "failed", "cancelled"]
    success_nodes: list[int] = Field(default_factory=list)
    best_path: list[int] = Field(default_factory=list)
    totals: dict[str, float] = Field(default_factory=dict,
                                     description="iterations, model calls, env steps, tokens, wall s")


class TreeErrored(Event):
    """An unexpected exception ended the tree's search (from the environment, an agent
    backend, the parser or m2's own code).  The iteration in flight was not recorded: the
    tree holds every iteration committed before it, and ends here as ``errored``."""

    TYPE: ClassVar[str] = "tree_errored"
    kind: str = Field(description="the exception's class, with its module unless builtin (e.g. 'AssertionError')")
    message: str = Field(description="its message, first line")
    where: str = Field(description="innermost frame: 'path/to/module.py:LINE in function'")
    phase: str = Field(description="the step of the search it happened in: start, select, propose, "
                                   "order_candidates, execute, judge, rollout, or session")
    node_id: int | None = Field(None, description="the node being worked on, when known")
    iterations: int = Field(0, description="iterations committed before the failure")
    traceback: str | None = Field(None, description="sha256 of the blob holding the full traceback (text)")


# -- run stream ("run:<run_id>"): what a mining run was asked to do, for --resume ---------
class RunStarted(Event):
    TYPE: ClassVar[str] = "run_started"
    run_id: str
    config: dict[str, Any] = Field(description="the whole mining configuration (search, environment, agents)")
    tasks: list[dict[str, Any]] = Field(description="the tasks, in mining order")
    seed: int = 0


class RunFinished(Event):
    TYPE: ClassVar[str] = "run_finished"
    run_id: str
    trees: list[str] = Field(default_factory=list)
    totals: dict[str, float] = Field(default_factory=dict)


# -- a run mined on a pool of devices (miner.pool): which device works on which tree ------
class DeviceInfo(_Model):
    name: str = Field(description="the device's name in the pool (an ADB serial, or phone-N)")
    kind: str = Field(description="its environment kind: virtual-phone or adb")


class PoolStarted(Event):
    """A pool (re)started mining the run: its devices and engine (threads or ray).  A resumed
    run records it again, with the devices it has now."""

    TYPE: ClassVar[str] = "pool_started"
    engine: str = "threads"
    devices: list[DeviceInfo] = Field(default_factory=list)


class TreeAssigned(Event):
    """``device`` works on the tree from here on (first, or after its last device was lost,
    or on resume): it continues the tree from the log."""

    TYPE: ClassVar[str] = "tree_assigned"
    tree_id: str
    run_index: int
    device: str


class DeviceQuarantined(Event):
    """``device`` kept failing its health check and left the pool; its tree (if any) goes on
    on another device from the last committed iteration (the iteration in flight was dropped)."""

    TYPE: ClassVar[str] = "device_quarantined"
    device: str
    reason: str = Field(description="the last failed health check, one line")
    checks: int = Field(description="health checks tried before giving up")
    tree_id: str | None = Field(None, description="the tree it was working on, if any")


TREE_EVENTS: tuple[type[Event], ...] = (
    TreeStarted,
    NodeSelected,
    CandidatesProposed,
    CandidatesMerged,
    CandidatesRanked,
    ChildrenCreated,
    EnvironmentFailed,
    NodeExpanded,
    NodeJudged,
    RolloutFinished,
    Backpropagated,
    TreeFinished,
    TreeErrored,
)

RUN_EVENTS: tuple[type[Event], ...] = (RunStarted, RunFinished, PoolStarted, TreeAssigned, DeviceQuarantined)

CATALOG: dict[str, type[Event]] = {cls.TYPE: cls for cls in TREE_EVENTS + RUN_EVENTS}


def register(cls: type[Event]) -> type[Event]:
    """Add an event class to the catalog (recycler and trainer define their own)."""
    if not cls.TYPE:
        raise ValueError(f"{cls.__name__} has no TYPE")
    if CATALOG.get(cls.TYPE, cls) is not cls:
        raise ValueError(f"event type {cls.TYPE!r} is already registered")
    CATALOG[cls.TYPE] = cls
    return cls


# -- upcasting ----------------------------------------------------------------
_UPCASTERS: dict[tuple[str, int], Callable[[dict[str, Any]], dict[str, Any]]] = {}


def upcaster(event_type: str, from_version: int):
    """Register ``fn(payload) -> payload`` turning version ``from_version`` into the next."""

    def deco(fn: Callable[[dict[str, Any]], dict[str, Any]]):
        _UPCASTERS[(event_type, from_version)] = fn
        return fn

    return deco


def upcast(event_type: str, version: int, payload: dict[str, Any]) -> dict[str, Any]:
    """Bring a stored payload up to its class's current ``VERSION``."""
    cls = CATALOG.get(event_type)
    target = cls.VERSION if cls else version
    while version < target:
        step = _UPCASTERS.get((event_type, version))
        if step is None:
            raise InvalidEvent(f"no upcaster for {event_type} v{version} -> v{version + 1}")
        payload = step(payload)
        version += 1
    return payload


def validate(event: Event | tuple[str, dict[str, Any]]) -> Event:
    """An :class:`Event` instance as is, or a ``(type, payload)`` pair parsed and checked."""
    if isinstance(event, Event):
        if CATALOG.get(event.TYPE) is not type(event):
            raise InvalidEvent(f"event class {type(event).__name__} is not in the catalog")
        return event
    kind, payload = event
    cls = CATALOG.get(kind)
    if cls is None:
        raise InvalidEvent(f"unknown event type {kind!r}")
    try:
        return cls.model_validate(payload)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "payload"
        raise InvalidEvent(f"invalid {kind} event: {where}: {first['msg']}") from None


def parse(kind: str, payload: dict[str, Any]) -> Event:
    """A stored payload as its typed event (after upcasting)."""
    return validate((kind, payload))


class RecordedEvent(tuple):
    """An event as read back from the log: the envelope plus the (upcast) payload dict.

    A plain tuple subclass so that reading a stream costs no validation (payloads were
    validated when they were appended); a reducer parses it into its class once
    (:func:`m2store.catalog.typed`).  An event folded as it is committed carries its typed
    object (``event``) and no payload dict: the payload is dumped only if someone asks.
    """

    __slots__ = ()
    _fields = ("seq", "event_id", "stream_id", "version", "type", "payload", "recorded_at", "run_id", "event")

    def __new__(cls, seq, event_id, stream_id, version, type, payload, recorded_at=None, run_id=None, event=None):
        return tuple.__new__(cls, (seq, event_id, stream_id, version, type, payload, recorded_at, run_id, event))

    def __getnewargs__(self) -> tuple:  # pickled (to and from another process) as its fields
        return tuple(self)

    @classmethod
    def committed(cls, seq: int, stream_id: str, version: int, event: Event, run_id: str | None = None
                  ) -> "RecordedEvent":
        """An event just appended at ``seq`` / ``version``, folded without a round trip."""
        return tuple.__new__(cls, (seq, event.event_id, stream_id, version, event.TYPE, None, None, run_id, event))

    # itemgetters: read in C, no Python frame per access (a fold reads several per event)
    seq = property(itemgetter(0))
    # stored as text, turned into a UUID only when asked (folding never asks)
    event_id = property(lambda self: self[1] if isinstance(self[1], uuid.UUID) else uuid.UUID(self[1]))
    stream_id = property(itemgetter(2))
    version = property(itemgetter(3))
    type = property(itemgetter(4))
    payload = property(lambda self: self[5] if self[5] is not None else self[8].payload())
    recorded_at = property(itemgetter(6))
    run_id = property(itemgetter(7))
    event = property(itemgetter(8))

    @classmethod
    def batch(cls, stream_id: str, first_seq: int, first_version: int, events: Sequence[Event],
              run_id: str | None = None) -> list["RecordedEvent"]:
        """A batch just appended (``Store.append`` gave ``first_seq``), as the store returns it:
        for folding it into the live state without reading it back."""
        return [cls(first_seq + i, ev.event_id, stream_id, first_version + i, ev.TYPE, ev.payload(), None, run_id)
                for i, ev in enumerate(events)]

    def typed(self) -> Event:
        """The payload as its typed event, carrying the recorded event id."""
        if self[8] is not None:
            return self[8]
        return parse(self.type, {**self.payload, "event_id": self.event_id})
