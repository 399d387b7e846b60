"""The loop stream's catalog: the model-in-the-loop's stages, every training run, and the
reducer that says what they mean (:class:`LoopState`).

They live in the stream ``loop:<loop id>`` (one loop, its stages in order) or ``loop`` (a
training run started by ``m2 train`` on its own); importing this module registers the
catalog (:mod:`m2store.catalog`), so that the store validates them like any other event.

A loop's stream, in order::

    LoopStarted
    ( StageStarted  TrainingRun*  StageFinished )*

A stage with a ``StageStarted`` and no ``StageFinished`` was interrupted: ``m2 loop
--resume`` continues it (its mining run resumes from the log) and never redoes a finished
one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import singledispatch
from typing import Any, ClassVar

from pydantic import Field

from m2store.catalog import Catalog, register
from m2store.events import Event
from m2store.reducer import InvalidStream


class LoopStarted(Event):
    TYPE: ClassVar[str] = "loop_started"
    loop_id: str
    stages: list[str] = Field(description="stage names, in order (warmup, basic, complex, recycled)")
    config: dict[str, Any] = Field(default_factory=dict,
                                   description="the loop's settings (tasks per stage, budgets, seeds)")
    heldout: list[dict[str, Any]] = Field(default_factory=list, description="the held-out template tasks")


class StageStarted(Event):
    TYPE: ClassVar[str] = "stage_started"
    loop_id: str
    stage: str
    index: int
    intents: list[dict[str, Any]] = Field(default_factory=list, description="the tasks generated for this stage")
    run_id: str | None = Field(None, description="the mining run of the stage's intents")
    notes: list[str] = Field(default_factory=list)


class TrainingRun(Event):
    TYPE: ClassVar[str] = "training_run"
    kind: str = Field(description="sft | dpo | judge (LoRA), or infer-scorer | judge-scorer (CPU)")
    base: str | None = Field(None, description="base model directory, or the scorer it started from")
    data: dict[str, Any] = Field(default_factory=dict, description="data fingerprint (sha256) and sizes")
    hyper: dict[str, Any] = Field(default_factory=dict, description="hyper-parameters")
    metrics: dict[str, Any] = Field(default_factory=dict)
    output: str = Field(description="the adapter directory or scorer file")
    loop_id: str | None = None
    stage: str | None = None


class StageFinished(Event):
    TYPE: ClassVar[str] = "stage_finished"
    loop_id: str
    stage: str
    index: int
    mined: dict[str, Any] = Field(default_factory=dict, description="the stage's mining totals")
    models: dict[str, str] = Field(default_factory=dict,
                                   description="the agents after the stage (scorer files / adapters)")
    evaluation: dict[str, Any] = Field(default_factory=dict, description="held-out figures (MSR, DQA, judge accuracy)")
    failed_intents: list[dict[str, Any]] = Field(default_factory=list, description="mined intents that did not succeed")
    notes: list[str] = Field(default_factory=list)


LOOP_EVENTS = (LoopStarted, StageStarted, TrainingRun, StageFinished)


def stream_of(loop_id: str | None) -> str:
    """The stream of a loop's events: ``loop:<id>`` (``loop`` for training outside a loop)."""
    return f"loop:{loop_id}" if loop_id else "loop"


@dataclass
class LoopState:
    """The fold of a loop's stream: what was started, finished and trained, per stage."""

    loop_id: str = ""
    version: int = 0
    start: LoopStarted | None = None  # the loop's settings and held-out tasks (None: never started)
    started: dict[str, StageStarted] = field(default_factory=dict)  # stage -> its StageStarted
    finished: dict[str, StageFinished] = field(default_factory=dict)  # stage -> its StageFinished
    # (kind, stage) -> the latest training run of that kind in that stage
    training: dict[tuple[str, str | None], TrainingRun] = field(default_factory=dict)
    last_seq: int = 0
    last_touched: tuple = ()  # the catalogs' one fold step keeps it (a loop's events touch no node)

    @property
    def stream_id(self) -> str:
        """The loop's stream id."""
        return stream_of(self.loop_id)


@singledispatch
def _meaning(event: Event, s: LoopState, rec: Any) -> None:
    raise InvalidStream(f"{event.TYPE}: not an event of a loop's stream")


@_meaning.register
def _(event: LoopStarted, s: LoopState, rec: Any) -> None:
    if s.start is not None:
        raise InvalidStream(f"loop_started: loop {s.loop_id!r} has already started")
    s.loop_id, s.start = event.loop_id, event


@_meaning.register
def _(event: StageStarted, s: LoopState, rec: Any) -> None:
    # a rerun never starts a stage twice; the first record is the stage's
    s.started.setdefault(event.stage, event)


@_meaning.register
def _(event: StageFinished, s: LoopState, rec: Any) -> None:
    s.finished.setdefault(event.stage, event)


@_meaning.register
def _(event: TrainingRun, s: LoopState, rec: Any) -> None:
    s.training[(event.kind, event.stage)] = event


LOOP = register(Catalog("loop", LOOP_EVENTS, _meaning, doc="the model-in-the-loop's stages and training runs",
                        state=lambda stream_id: LoopState()))

# the one fold (m2store.catalog.Catalog): apply(state, recorded), fold(events)
apply, fold = LOOP.apply, LOOP.fold


__all__ = ["LOOP", "LOOP_EVENTS", "LoopStarted", "LoopState", "StageFinished", "StageStarted", "TrainingRun",
           "apply", "fold", "stream_of"]
