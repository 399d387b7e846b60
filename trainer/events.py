"""The trainer's events: the model-in-the-loop's stages and every training run.

They live in the stream ``loop:<loop id>`` (one loop, its stages in order) or ``loop`` (a
training run started by ``m2 train`` on its own), registered in the catalog of
:mod:`m2store.events` so that the store validates them like any other event.

A loop's stream, in order::

    LoopStarted
    ( StageStarted  TrainingRun*  StageFinished )*

A stage with a ``StageStarted`` and no ``StageFinished`` was interrupted: ``m2 loop
--resume`` continues it (its mining run resumes from the log) and never redoes a finished
one.
"""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import Field

from m2store.events import Event, register


@register
class LoopStarted(Event):
    TYPE: ClassVar[str] = "loop_started"
    loop_id: str
    stages: list[str] = Field(description="stage names, in order (warmup, basic, complex, recycled)")
    config: dict[str, Any] = Field(default_factory=dict, description="the loop's settings (tasks per stage, budgets, seeds)")
    heldout: list[dict[str, Any]] = Field(default_factory=list, description="the held-out template tasks")


@register
class StageStarted(Event):
    TYPE: ClassVar[str] = "stage_started"
    loop_id: str
    stage: str
    index: int
    intents: list[dict[str, Any]] = Field(default_factory=list, description="the tasks generated for this stage")
    run_id: str | None = Field(None, description="the mining run of the stage's intents")
    notes: list[str] = Field(default_factory=list)


@register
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


@register
class StageFinished(Event):
    TYPE: ClassVar[str] = "stage_finished"
    loop_id: str
    stage: str
    index: int
    mined: dict[str, Any] = Field(default_factory=dict, description="the stage's mining totals")
    models: dict[str, str] = Field(default_factory=dict, description="the agents after the stage (scorer files / adapters)")
    evaluation: dict[str, Any] = Field(default_factory=dict, description="held-out figures (MSR, DQA, judge accuracy)")
    failed_intents: list[dict[str, Any]] = Field(default_factory=list, description="mined intents that did not succeed")
    notes: list[str] = Field(default_factory=list)


LOOP_EVENTS = (LoopStarted, StageStarted, TrainingRun, StageFinished)

__all__ = ["LOOP_EVENTS", "LoopStarted", "StageFinished", "StageStarted", "TrainingRun"]
