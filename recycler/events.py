"""The recycling events, registered in the catalog, and their meaning for the tree state.

They follow ``tree_finished`` in a tree's stream.  Each candidate path (identified by its
last node) goes through at most three events, appended together in one transaction::

    RecycleFiltered(passed=False)                                  filtered out
    RecycleFiltered(passed=True)  RecycledIntentGenerated  TrajectoryRecycled   recycled
    RecycleFiltered(passed=True)  RecycledIntentGenerated  RecycleRejected      rejected

The folded :class:`m2store.reducer.TreeState` keeps ``recycle_stage`` (node -> the last
stage its candidate reached: ``filtered_out``, ``passed``, ``generated``, ``recycled``,
``rejected``) and ``recycled`` (node -> the verified intent).  A node that has a stage was
considered: a second ``RecycleFiltered`` for it is an invalid stream, which is what makes
recycling idempotent.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import Field

from m2store import events as E
from m2store.reducer import InvalidStream, TreeState, on

STAGES = ("filtered_out", "passed", "generated", "recycled", "rejected")
RejectReason = Literal["no_intent", "original_intent", "duplicate", "judge"]


class RecycleFiltered(E.Event):
    """The recycling filter's verdict on the path from the root to ``node_id``."""

    TYPE: ClassVar[str] = "recycle_filtered"
    node_id: int
    path: list[int] = Field(description="node ids from the root to node_id")
    score: float = Field(ge=0.0, le=1.0, description="quality and relevance, 0..1")
    threshold: float = Field(ge=0.0, le=1.0)
    passed: bool
    rationale: str = ""
    raw: str = ""
    backend: str = ""
    prompt: dict[str, str] | None = Field(None, description="name and sha256 of the prompt a model was asked")
    usage: E.Usage = Field(default_factory=E.Usage)


class RecycledIntentGenerated(E.Event):
    """The intent the describer wrote for a path that passed the filter ("" if none)."""

    TYPE: ClassVar[str] = "recycled_intent_generated"
    node_id: int
    intent: str
    raw: str = ""
    backend: str = ""
    prompt: dict[str, str] | None = None
    usage: E.Usage = Field(default_factory=E.Usage)


class TrajectoryRecycled(E.Event):
    """The JudgeAgent found the path's last node a success for the generated intent."""

    TYPE: ClassVar[str] = "trajectory_recycled"
    node_id: int
    intent: str
    judgment: E.OutcomeJudgment


class RecycleRejected(E.Event):
    """A generated intent that is not kept: empty, the original intent, a duplicate of an
    intent already recycled from this tree, or not verified by the judge."""

    TYPE: ClassVar[str] = "recycle_rejected"
    node_id: int
    reason: RejectReason
    detail: str = ""
    judgment: E.OutcomeJudgment | None = None


EVENTS: tuple[type[E.Event], ...] = (RecycleFiltered, RecycledIntentGenerated, TrajectoryRecycled, RecycleRejected)
for _cls in EVENTS:
    E.register(_cls)


# -- meaning for the tree state ------------------------------------------------------
def _candidate(s: TreeState, p: dict[str, Any], kind: str, want: tuple[str | None, ...]) -> int:
    if not s.finished:
        raise InvalidStream(f"{kind}: tree {s.tree_id} has not finished; only finished trees are recycled")
    nid = p["node_id"]
    node = s.nodes.get(nid)
    if node is None or nid == 0 or not node.expanded:
        raise InvalidStream(f"{kind}: node {nid} is not an executed node of the tree")
    stage = s.recycle_stage.get(nid)
    if stage not in want:
        raise InvalidStream(f"{kind}: node {nid} is at recycling stage {stage or 'none'}, "
                            f"expected {' or '.join(w or 'none' for w in want)}")
    return nid


@on(RecycleFiltered.TYPE)
def _filtered(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    nid = _candidate(s, p, RecycleFiltered.TYPE, (None,))
    if list(p["path"]) != s.path_to(nid):
        raise InvalidStream(f"recycle_filtered: path {p['path']} is not the path to node {nid}")
    s.recycle_stage[nid] = "passed" if p["passed"] else "filtered_out"
    return (nid,)


@on(RecycledIntentGenerated.TYPE)
def _generated(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    nid = _candidate(s, p, RecycledIntentGenerated.TYPE, ("passed",))
    s.recycle_stage[nid] = "generated"
    return (nid,)


@on(TrajectoryRecycled.TYPE)
def _recycled(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    nid = _candidate(s, p, TrajectoryRecycled.TYPE, ("generated",))
    if not p["intent"].strip():
        raise InvalidStream(f"trajectory_recycled: node {nid} has an empty intent")
    s.recycle_stage[nid] = "recycled"
    s.recycled[nid] = p["intent"]
    return (nid,)


@on(RecycleRejected.TYPE)
def _rejected(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    nid = _candidate(s, p, RecycleRejected.TYPE, ("generated",))
    s.recycle_stage[nid] = "rejected"
    return (nid,)


__all__ = ["EVENTS", "RecycleFiltered", "RecycleRejected", "RecycledIntentGenerated", "STAGES",
           "TrajectoryRecycled"]
