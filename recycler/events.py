"""The recycling catalog: its events, registered in :mod:`m2store.catalog`, and their one
reducer (:class:`RecyclingState`).

They follow ``tree_finished`` in a tree's stream.  Each candidate path (identified by its
last node) goes through at most three events, appended together in one transaction::

    RecycleFiltered(passed=False)                                  filtered out
    RecycleFiltered(passed=True)  RecycledIntentGenerated  TrajectoryRecycled   recycled
    RecycleFiltered(passed=True)  RecycledIntentGenerated  RecycleRejected      rejected

The tree's own reducer ignores them (a tree's state never depends on recycling).  Their
meaning is :func:`apply` over a :class:`RecyclingState`, which folds the whole tree stream:
the tree's events into its :class:`~m2store.reducer.TreeState` (what the recycling events
are checked against), the recycling events into one :class:`Candidate` per considered path
— ``stage`` (node -> the last stage its candidate reached: ``filtered_out``, ``passed``,
``generated``, ``recycled``, ``rejected``) and ``recycled`` (node -> the verified intent).
A node that has a stage was considered: a second ``RecycleFiltered`` for it is an invalid
stream, which is what makes recycling idempotent.  The ``recycling``, ``recycled`` and
``trajectories`` views read the projection of this state (:func:`project`, table
``proj_recycling``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from datetime import datetime, timezone
from functools import singledispatch
from typing import Any, ClassVar, Literal

from pydantic import Field

from m2store import events as E
from m2store import readers
from m2store.catalog import Catalog, part, register, typed
from m2store.oracle import payload_rows
from m2store.reducer import TREE, InvalidStream, TreeState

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


@dataclass(slots=True)
class Candidate:
    """One candidate path (named by its last node) and what the recycler found about it."""

    node_id: int
    stage: str
    score: float
    threshold: float
    passed: bool
    filter_rationale: str
    filter_backend: str
    seq: int  # of its recycle_filtered event
    generated_intent: str | None = None
    intent_backend: str | None = None
    reason: str | None = None  # why it was rejected
    detail: str | None = None
    judge_rationale: str | None = None
    judge_backend: str | None = None

    @property
    def intent(self) -> str | None:
        """The recycled intent (the judge verified the path against it), else None."""
        return self.generated_intent if self.stage == "recycled" else None


@dataclass
class RecyclingState:
    """The fold of a tree's stream for intent recycling."""

    tree: TreeState
    candidates: dict[int, Candidate] = field(default_factory=dict)
    stage: dict[int, str] = field(default_factory=dict)  # node -> the last stage its candidate reached
    recycled: dict[int, str] = field(default_factory=dict)  # node -> the recycled intent
    last_touched: tuple[int, ...] = ()  # the nodes the last event changed (tree or recycling)

    @property
    def version(self) -> int:
        """The tree stream's version this state has folded up to."""
        return self.tree.version

    @property
    def last_seq(self) -> int:
        """The global seq of the last event folded in."""
        return self.tree.last_seq

    @property
    def stream_id(self) -> str:
        """The tree's stream id (its tree id)."""
        return self.tree.tree_id

    def copy(self) -> "RecyclingState":
        """A copy whose later folds leave this state as it is."""
        return copy.deepcopy(self)


def _candidate(s: RecyclingState, node_id: int, kind: str, want: tuple[str | None, ...]) -> int:
    tree = s.tree
    if not tree.finished:
        raise InvalidStream(f"{kind}: tree {tree.tree_id} has not finished; only finished trees are recycled")
    node = tree.nodes.get(node_id)
    if node is None or node_id == 0 or not node.expanded:
        raise InvalidStream(f"{kind}: node {node_id} is not an executed node of the tree")
    stage = s.stage.get(node_id)
    if stage not in want:
        raise InvalidStream(f"{kind}: node {node_id} is at recycling stage {stage or 'none'}, "
                            f"expected {' or '.join(w or 'none' for w in want)}")
    return node_id


@singledispatch
def _meaning(event: E.Event, s: RecyclingState, rec: Any) -> tuple[int, ...]:
    raise InvalidStream(f"{event.TYPE}: not a recycling event")


@_meaning.register
def _(event: RecycleFiltered, s: RecyclingState, rec: Any) -> tuple[int, ...]:
    nid = _candidate(s, event.node_id, event.TYPE, (None,))
    if list(event.path) != s.tree.path_to(nid):
        raise InvalidStream(f"recycle_filtered: path {event.path} is not the path to node {nid}")
    stage = "passed" if event.passed else "filtered_out"
    s.candidates[nid] = Candidate(nid, stage, event.score, event.threshold, event.passed, event.rationale,
                                  event.backend, rec.seq)
    s.stage[nid] = stage
    return (nid,)


@_meaning.register
def _(event: RecycledIntentGenerated, s: RecyclingState, rec: Any) -> tuple[int, ...]:
    nid = _candidate(s, event.node_id, event.TYPE, ("passed",))
    c = s.candidates[nid]
    c.stage = s.stage[nid] = "generated"
    c.generated_intent, c.intent_backend = event.intent, event.backend
    return (nid,)


def _verdict(c: Candidate, judgment: E.OutcomeJudgment | None, detail: str | None) -> None:
    c.detail = detail
    if judgment is not None:
        c.judge_rationale, c.judge_backend = judgment.rationale, judgment.backend


@_meaning.register
def _(event: TrajectoryRecycled, s: RecyclingState, rec: Any) -> tuple[int, ...]:
    nid = _candidate(s, event.node_id, event.TYPE, ("generated",))
    if not event.intent.strip():
        raise InvalidStream(f"trajectory_recycled: node {nid} has an empty intent")
    c = s.candidates[nid]
    c.stage = s.stage[nid] = "recycled"
    _verdict(c, event.judgment, None)
    s.recycled[nid] = event.intent
    return (nid,)


@_meaning.register
def _(event: RecycleRejected, s: RecyclingState, rec: Any) -> tuple[int, ...]:
    nid = _candidate(s, event.node_id, event.TYPE, ("generated",))
    c = s.candidates[nid]
    c.stage = s.stage[nid] = "rejected"
    c.reason = event.reason
    _verdict(c, event.judgment, event.detail)
    return (nid,)


# -- the projection: proj_recycling, what the recycling, recycled and trajectories views read --
_CHECKPOINT = "recycling"
_COLS = ("tree_id", "node_id", "stage", "intent", "score", "threshold", "passed", "generated_intent", "reason",
         "detail", "filter_rationale", "judge_rationale", "filter_backend", "intent_backend", "judge_backend", "seq")


def _rows(state: "RecyclingState") -> list[tuple]:
    tid = state.tree.tree_id
    return [(tid, c.node_id, c.stage, state.recycled.get(c.node_id), c.score, c.threshold, c.passed,
             c.generated_intent, c.reason, c.detail, c.filter_rationale, c.judge_rationale, c.filter_backend,
             c.intent_backend, c.judge_backend, c.seq) for c in state.candidates.values()]


def project(store: Any) -> int:
    """Catch ``proj_recycling`` up with the log: every tree with recycling events past the
    checkpoint is folded again (a tree is recycled once or a few times, after its end) and
    its rows replaced, in one transaction.  Returns the trees rewritten."""
    con = store.con
    row = con.execute("SELECT last_seq FROM projection_checkpoints WHERE name = ?", [_CHECKPOINT]).fetchall()
    since = row[0][0] if row else 0
    last = store.last_seq
    if last <= since:
        return 0
    kinds = sorted(RECYCLING.types)
    tids = [r[0] for r in con.execute(
        f"SELECT DISTINCT stream_id FROM events WHERE seq > ? AND seq <= ? AND type IN ({', '.join('?' * len(kinds))})",
        [since, last, *kinds]).fetchall()]
    rows = [r for tid in tids for r in _rows(fold(store.events(tid, until_seq=last), tid))]
    con.execute("BEGIN TRANSACTION")
    try:
        for tid in tids:
            con.execute("DELETE FROM proj_recycling WHERE tree_id = ?", [tid])
        if rows:
            con.executemany(f"INSERT INTO proj_recycling ({', '.join(_COLS)}) VALUES ({', '.join('?' * len(_COLS))})",
                            rows)
        con.execute("INSERT OR REPLACE INTO projection_checkpoints VALUES (?, ?, ?)",
                    [_CHECKPOINT, last, datetime.now(timezone.utc)])
        con.execute("COMMIT")
    except BaseException:
        con.execute("ROLLBACK")
        raise
    return len(tids)


def load(store: Any, tree: TreeState) -> "RecyclingState":
    """The recycling state of ``tree`` (a state the projection tables hold) from
    ``proj_recycling``; call it when both are current for the tree."""
    state = RecyclingState(tree)
    for r in store.con.execute(f"SELECT {', '.join(_COLS)} FROM proj_recycling WHERE tree_id = ? ORDER BY seq",
                               [tree.tree_id]).fetchall():
        v = dict(zip(_COLS, r))
        c = Candidate(v["node_id"], v["stage"], v["score"], v["threshold"], v["passed"], v["filter_rationale"],
                      v["filter_backend"], v["seq"], v["generated_intent"], v["intent_backend"], v["reason"],
                      v["detail"], v["judge_rationale"], v["judge_backend"])
        state.candidates[c.node_id] = c
        state.stage[c.node_id] = c.stage
        if v["intent"] is not None:
            state.recycled[c.node_id] = v["intent"]
    return state


def verify(store: Any, tree_id: str, events: list, problems: list[str]) -> None:
    """``m2 db verify``'s recycling part: the fold against ``proj_recycling`` (and the views
    over it), and against an oracle computed from the payloads."""
    state = fold(events, tree_id)
    want = sorted(_rows(state), key=lambda r: r[1])
    got = sorted(store.con.execute(f"SELECT {', '.join(_COLS)} FROM recycling WHERE tree_id = ?",
                                   [tree_id]).fetchall(), key=lambda r: r[1])
    if [r[:4] for r in got] != [r[:4] for r in want]:
        problems.append(f"{tree_id}: the recycling view has {[r[1:4] for r in got]}, the fold {[r[1:4] for r in want]}")
    oracle = dict(payload_rows(store, tree_id, TrajectoryRecycled.TYPE, ("node_id", "intent")))
    if oracle != state.recycled:
        problems.append(f"{tree_id}: the payloads recycle {oracle}, the fold {state.recycled}")
    traj = store.con.execute("SELECT node_id, intent, path FROM trajectories WHERE tree_id = ? AND source = 'recycled'",
                             [tree_id]).fetchall()
    if {nid: intent for nid, intent, _ in traj} != state.recycled or len(traj) != len(state.recycled):
        problems.append(f"{tree_id}: the trajectories view has recycled rows {[t[:2] for t in traj]}, "
                        f"the fold {state.recycled}")
    for nid, _, path in traj:
        if list(path) != state.tree.path_to(nid):
            problems.append(f"{tree_id}: recycled trajectory to node {nid} is {path}, the fold says "
                            f"{state.tree.path_to(nid)}")
            break


def _envelope(state: RecyclingState, event: Any, own: bool) -> tuple[int, ...]:
    """Every event of the tree's stream is folded into the tree first (which checks that it
    can follow; recycling's mean nothing to the tree); a tree event changes the tree's nodes."""
    TREE.apply(state.tree, event)
    return state.tree.last_touched


RECYCLING = register(Catalog("recycling", EVENTS, _meaning, doc="intent recycling of a finished tree's paths",
                             projection=project, verify=verify, read=typed, envelope=_envelope, positions=False,
                             state=lambda tree_id: RecyclingState(TreeState(tree_id))))

# the one fold of a tree's stream with its recycling (m2store.catalog.Catalog): apply(state, recorded),
# fold(events, tree_id=None, state=None), commit(state, first_seq, batch, run_id=None)
apply, fold, commit = RECYCLING.apply, RECYCLING.fold, RECYCLING.commit


# -- what recycling's events say to the readers beside the reducer (m2store.readers) --------
@readers.spent.register
def _(ev: RecycleFiltered) -> tuple[readers.Spent, ...]:
    return (readers.model_answer(ev.node_id, ev.TYPE, ev.backend or None, ev.usage),)


@readers.spent.register
def _(ev: RecycledIntentGenerated) -> tuple[readers.Spent, ...]:
    return (readers.model_answer(ev.node_id, ev.TYPE, ev.backend or None, ev.usage),)


@readers.spent.register
def _(ev: TrajectoryRecycled) -> tuple[readers.Spent, ...]:
    return (readers.model_answer(ev.node_id, ev.TYPE, part(ev.judgment, "backend") or None,
                                 part(ev.judgment, "usage")),)


@readers.spent.register
def _(ev: RecycleRejected) -> tuple[readers.Spent, ...]:
    j = ev.judgment
    return () if j is None else (readers.model_answer(ev.node_id, ev.TYPE, part(j, "backend") or None,
                                                      part(j, "usage")),)


readers.marks_move(TrajectoryRecycled)  # a recycled path is marked


__all__ = ["Candidate", "EVENTS", "RECYCLING", "RecycleFiltered", "RecycleRejected", "RecycledIntentGenerated",
           "RecyclingState", "STAGES", "TrajectoryRecycled", "apply", "commit", "fold", "load", "project", "verify"]
