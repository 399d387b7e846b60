"""The tree stream's reducer: ``apply(state, event)`` is the single definition of what a
tree's events mean.

Its handlers are a ``functools.singledispatch`` over the event classes of the tree catalog
(:data:`TREE`, registered in :mod:`m2store.catalog`), folded by the catalogs' one
``apply`` / ``fold`` / ``commit``: a recorded event is parsed into its class once and
dispatched on it (read back from the log, the event object alone: its nested
parts are read with :func:`m2store.catalog.part`, as the payload holds them).  The live
miner folds each batch as it commits it (the typed events it just wrote, no round trip),
``m2 replay`` folds event by event, the projection tables are written from the fold's state
(and from :func:`rows`, what each event adds beside it) and the SQL views read them.  What
the events say to their other readers (replay's line, the viewer's node facts, the usage
they record, whether the marks move) is :mod:`m2store.readers`, beside this module; the
counters of calls, tokens and environment steps are sums of ``readers.spent``.  For
speed the state is mutated in place and returned (a fold owns its state);
:meth:`TreeState.copy` gives an independent snapshot where one is needed.

Q and N follow the paper (eq. 2): on each backpropagation through a node,
``Q_i = (Q_{i-1} N_{i-1} + R_i) / (N_{i-1} + 1)`` and ``N_i = N_{i-1} + 1``.  A node that
was never visited holds its initial value by rank (``prior``) as Q with N = 0.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from datetime import datetime
from functools import singledispatch
from typing import Any

import orjson

from m2core.actions import Action, ActionError, action_from_json
from m2store import events as E
from m2store import readers
from m2store.catalog import Catalog, part, register, shallow, without_gc

ROOT = 0


class InvalidStream(ValueError):
    """An event that cannot follow the state it is applied to (a bug or a damaged log)."""


@dataclass(slots=True)
class Node:
    node_id: int
    parent_id: int | None
    depth: int
    action: Action | None = None  # the action that led here (None at the root)
    description: str = ""
    rank: int | None = None
    prior: float = 0.0
    candidate: int | None = None
    children: list[int] = field(default_factory=list)
    expanded: bool = False  # the action was executed and the result observed
    ok: bool | None = None  # False: the device could not carry the action out
    observation: dict[str, Any] | None = None
    snapshot: str | None = None  # blob of the environment's exact state here, if it has one
    status: str | None = None  # None until judged; "intermediate" | "success" | "failure"
    reward: float | None = None
    q: float = 0.0
    n: int = 0
    proposed: int = 0  # candidates proposed at this node
    valid_proposed: int = 0
    rounds: int = 0  # rounds of proposals here (more than one: progressive widening)
    error: str | None = None  # why the device could not carry the action out
    created_seq: int = 0  # the seq of the event that created the node

    @property
    def terminal(self) -> bool:
        """Judged success or failure, or its action could not be carried out: the search goes no deeper."""
        return self.status in ("success", "failure") or self.ok is False


@dataclass(slots=True)
class TreeState:
    tree_id: str
    version: int = 0
    last_seq: int = 0
    intent: str = ""
    task: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    agents: dict[str, Any] = field(default_factory=dict)
    environment: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    run_id: str | None = None
    nodes: dict[int, Node] = field(default_factory=dict)
    finished: bool = False
    outcome: str | None = None
    final_best_path: list[int] | None = None
    iterations: int = 0
    model_calls: int = 0
    tokens: int = 0
    env_steps: int = 0
    env_failures: int = 0
    rollouts: int = 0
    successes: list[int] = field(default_factory=list)  # nodes judged success, in order
    # why the search ended early (tree_errored): kind, message, where, phase, node_id, traceback
    error: dict[str, Any] | None = None
    started_at: datetime | None = None  # when tree_started was recorded (None: folded as committed)
    finished_at: datetime | None = None  # when tree_finished / tree_errored was recorded
    last_touched: tuple[int, ...] = ()  # node ids the last event changed (for replay)

    @property
    def started(self) -> bool:
        """The root exists: the tree's ``tree_started`` was folded."""
        return ROOT in self.nodes

    @property
    def stream_id(self) -> str:
        """The tree's stream id (the tree id itself)."""
        return self.tree_id

    def copy(self) -> "TreeState":
        """A deep copy that shares nothing with this state."""
        return copy.deepcopy(self)

    def path_to(self, node_id: int) -> list[int]:
        """The node ids from the root to ``node_id``, both included; KeyError for an unknown node."""
        path = []
        cur: int | None = node_id
        while cur is not None:
            path.append(cur)
            cur = self.nodes[cur].parent_id
        return path[::-1]

    def success_nodes(self) -> list[int]:
        """The nodes judged success, in the order they were judged (a new list)."""
        return list(self.successes)

    def best_path(self) -> list[int]:
        """The recorded best path once finished; before, the shallowest success path, else
        the greedy max-Q descent through expanded nodes."""
        if self.final_best_path is not None:
            return list(self.final_best_path)
        if not self.started:
            return []
        wins = self.success_nodes()
        if wins:
            return self.path_to(min(wins, key=lambda i: (self.nodes[i].depth, i)))
        nodes = self.nodes
        path, cur = [ROOT], nodes[ROOT]
        while True:
            best = None
            for c in cur.children:  # first of the highest Q wins ties (lowest id)
                n = nodes[c]
                if n.expanded and (best is None or n.q > best.q):
                    best = n
            if best is None:
                return path
            cur = best
            path.append(cur.node_id)


# each class's reader of what it spent (m2store.readers.spent), looked up once; None: it spends nothing
_SPENDS: dict[type, Any] = {}
_SPENDS_NOTHING = readers.spent.dispatch(E.Event)


def _tally(event: E.Event, s: TreeState) -> None:
    """The tree's counters (model calls, tokens, environment steps): the sums of what its
    events spent, as :func:`m2store.readers.spent` reads them."""
    cls = event.__class__
    spends = _SPENDS.get(cls, _SPENDS)
    if spends is _SPENDS:
        spends = readers.spent.dispatch(cls)
        spends = _SPENDS[cls] = None if spends is _SPENDS_NOTHING else spends
    if spends is None:
        return
    for sp in spends(event):
        s.model_calls += sp.calls
        s.tokens += sp.prompt_tokens + sp.completion_tokens
        s.env_steps += sp.env_steps


def _node(state: TreeState, node_id: int, kind: str) -> Node:
    try:
        return state.nodes[node_id]
    except KeyError:
        raise InvalidStream(f"{kind}: node {node_id} does not exist") from None


def _check_chain(s: TreeState, path: list[int], kind: str) -> None:
    nodes = s.nodes  # looked up here, not through _node: two checks per iteration, a path each
    for parent, child in zip(path, path[1:]):
        node = nodes.get(child)
        if node is None:
            raise InvalidStream(f"{kind}: node {child} does not exist")
        if node.parent_id != parent:
            raise InvalidStream(f"{kind}: node {child} is not a child of {parent}")
    _node(s, path[0], kind)


def _ref(obs: E.ObservationRef | dict[str, Any] | None) -> dict[str, Any] | None:
    # an ObservationRef's fields are plain strings and ints: its __dict__ is its JSON dump,
    # copied without model_dump (read from the log, it is the payload's own dict)
    if obs is None:
        return None
    return dict(obs) if obs.__class__ is dict else dict(obs.__dict__)


def child_node(parent: Node, child: E.NewChild | dict[str, Any], seq: int = 0) -> Node:
    """The node a ``children_created`` entry makes under ``parent`` (a :class:`E.NewChild`,
    or as the payload holds it): unvisited, its initial value by rank as Q, its action the
    :class:`~m2core.actions.Action` the entry's JSON arguments hold (decoded here, once: the
    one place a stored action becomes typed)."""
    c = child if child.__class__ is dict else child.__dict__  # a model's fields are its __dict__
    try:
        action = action_from_json(c["action"])
    except ActionError as err:
        raise InvalidStream(f"children_created: node {c['node_id']}: {err}") from None
    prior = c["prior"]
    return Node(c["node_id"], parent.node_id, parent.depth + 1, action=action,
                description=c["description"], rank=c["rank"], prior=prior,
                candidate=c["candidate"], q=prior, created_seq=seq)


@singledispatch
def _meaning(event: E.Event, s: TreeState, rec: Any) -> tuple[int, ...]:
    raise InvalidStream(f"{event.TYPE}: not an event of a tree's stream")


@_meaning.register
def _(event: E.TreeStarted, s: TreeState, rec: Any) -> tuple[int, ...]:
    if s.started:
        raise InvalidStream("tree_started: the tree has already started")
    s.intent = event.intent
    s.task = event.task
    s.config = event.config
    s.agents = event.agents
    s.environment = event.environment
    s.seed = event.seed
    s.run_id = event.run_id
    s.started_at = rec.recorded_at
    s.nodes[ROOT] = Node(ROOT, None, 0, expanded=True, ok=True, observation=_ref(event.root),
                         snapshot=event.snapshot, status="intermediate", created_seq=rec.seq)
    return (ROOT,)


@_meaning.register
def _(event: E.NodeSelected, s: TreeState, rec: Any) -> tuple[int, ...]:
    path = event.path
    if not path or path[0] != ROOT or path[-1] != event.node_id:
        raise InvalidStream("node_selected: the path must run from the root to the node")
    _check_chain(s, path, "node_selected")
    s.iterations += 1
    return (event.node_id,)


@_meaning.register
def _(event: E.CandidatesProposed, s: TreeState, rec: Any) -> tuple[int, ...]:
    node = _node(s, event.node_id, "candidates_proposed")
    node.rounds += 1
    for c in event.candidates:
        node.proposed += 1
        node.valid_proposed += part(c, "action") is not None
    return (node.node_id,)


@_meaning.register
def _(event: E.CandidatesMerged, s: TreeState, rec: Any) -> tuple[int, ...]:
    return (_node(s, event.node_id, "candidates_merged").node_id,)


@_meaning.register
def _(event: E.CandidatesRanked, s: TreeState, rec: Any) -> tuple[int, ...]:
    return (_node(s, event.node_id, "candidates_ranked").node_id,)


@_meaning.register
def _(event: E.ChildrenCreated, s: TreeState, rec: Any) -> tuple[int, ...]:
    parent = _node(s, event.parent_id, "children_created")
    made = []
    for c in event.children:
        node = child_node(parent, c, rec.seq)
        if node.node_id in s.nodes:
            raise InvalidStream(f"children_created: node {node.node_id} already exists")
        s.nodes[node.node_id] = node
        parent.children.append(node.node_id)
        made.append(node.node_id)
    return (parent.node_id, *made)


@_meaning.register
def _(event: E.EnvironmentFailed, s: TreeState, rec: Any) -> tuple[int, ...]:
    s.env_failures += 1
    return (_node(s, event.node_id, "environment_failed").node_id,)


@_meaning.register
def _(event: E.NodeExpanded, s: TreeState, rec: Any) -> tuple[int, ...]:
    node = _node(s, event.node_id, "node_expanded")
    if node.expanded:
        raise InvalidStream(f"node_expanded: node {node.node_id} was already expanded")
    node.expanded = True
    node.ok = event.ok
    node.error = event.error
    node.observation = _ref(event.observation)
    node.snapshot = event.snapshot
    if not node.ok:
        node.status = "failure"
    return (node.node_id,)


@_meaning.register
def _(event: E.NodeJudged, s: TreeState, rec: Any) -> tuple[int, ...]:
    node = _node(s, event.node_id, "node_judged")
    if node.status == "success" and event.status != "success":
        s.successes.remove(node.node_id)
    elif event.status == "success" and node.status != "success":
        s.successes.append(node.node_id)
    node.status = event.status
    node.reward = event.reward
    return (node.node_id,)


@_meaning.register
def _(event: E.RolloutFinished, s: TreeState, rec: Any) -> tuple[int, ...]:
    _node(s, event.node_id, "rollout_finished")
    s.rollouts += 1
    return (event.node_id,)


@_meaning.register
def _(event: E.Backpropagated, s: TreeState, rec: Any) -> tuple[int, ...]:
    """Eq. 2 of the paper along the path: ``Q = (Q N + R) / (N + 1)``, ``N += 1``."""
    path, r = event.path, event.reward
    if not path or path[0] != ROOT or path[-1] != event.node_id:
        raise InvalidStream("backpropagated: the path must run from the root to the node")
    if not 0.0 <= r <= 1.0:
        raise InvalidStream(f"backpropagated: reward {r} is outside [0, 1]")
    _check_chain(s, path, "backpropagated")
    for nid in path:
        node = s.nodes[nid]
        node.q = (node.q * node.n + r) / (node.n + 1)
        node.n += 1
    return tuple(path)


@_meaning.register
def _(event: E.TreeFinished, s: TreeState, rec: Any) -> tuple[int, ...]:
    if s.finished:
        raise InvalidStream("tree_finished: the tree has already finished")
    for nid in event.best_path:
        _node(s, nid, "tree_finished")
    s.finished = True
    s.outcome = event.outcome
    s.final_best_path = list(event.best_path)
    s.finished_at = rec.recorded_at
    return ()


@_meaning.register
def _(event: E.TreeErrored, s: TreeState, rec: Any) -> tuple[int, ...]:
    """The tree ends as ``errored``: finished (nothing more is searched), its best path what
    the search had found, and the error kept for ``m2 show`` and the ``trees`` view."""
    if s.finished:
        raise InvalidStream("tree_errored: the tree has already finished")
    s.finished = True
    s.outcome = "errored"
    s.final_best_path = s.best_path()
    s.finished_at = rec.recorded_at
    s.error = {k: getattr(event, k) for k in ("kind", "message", "where", "phase", "node_id", "traceback")}
    node = event.node_id  # may be a node of the iteration in flight, which was never recorded
    return (node,) if node in s.nodes else ()


# -- what a tree's events add to the projection tables beside the state ----------------
# One row per proposed candidate and one per judgment (the ``candidates`` and ``judgments``
# views, migration 006): facts of one event that no later event changes, so the refresh
# appends them (m2store.projections.refresh) instead of folding them into the state.
ROW_TABLES: dict[str, tuple[str, ...]] = {
    "proj_candidates": ("tree_id", "node_id", "candidate", "backend", "raw", "action", "valid", "error",
                        "description", "thought", "seq"),
    "proj_judgments": ("tree_id", "node_id", "status", "reward", "rationale", "outcome_backend", "logit_valid",
                       "logit_invalid", "process_reward", "seq"),
}


@singledispatch
def rows(event: E.Event, tree_id: str, seq: int) -> list[tuple[str, dict[str, Any]]]:
    """The ``(table, row)`` pairs an event adds to the projection tables beside the state."""
    return []


@rows.register
def _(event: E.CandidatesProposed, tree_id: str, seq: int) -> list[tuple[str, dict[str, Any]]]:
    # compact JSON text, as the payload holds it; an unparsable proposal's action is JSON null
    # (not SQL NULL), as the payload view showed it
    out = []
    for c in event.candidates:
        c = c if c.__class__ is dict else c.__dict__  # a model's fields are its __dict__
        out.append(("proj_candidates", {
            "tree_id": tree_id, "node_id": event.node_id, "candidate": c["index"], "backend": c["backend"],
            "raw": c["raw"], "action": orjson.dumps(c["action"]).decode(), "valid": c["action"] is not None,
            "error": c["error"], "description": c["description"], "thought": c["thought"], "seq": seq,
        }))
    return out


@rows.register
def _(event: E.NodeJudged, tree_id: str, seq: int) -> list[tuple[str, dict[str, Any]]]:
    outcome, process = event.outcome, event.process
    return [("proj_judgments", {
        "tree_id": tree_id, "node_id": event.node_id, "status": event.status, "reward": event.reward,
        "rationale": None if outcome is None else part(outcome, "rationale"),
        "outcome_backend": None if outcome is None else part(outcome, "backend"),
        "logit_valid": None if process is None else part(process, "logit_valid"),
        "logit_invalid": None if process is None else part(process, "logit_invalid"),
        "process_reward": None if process is None else part(process, "reward"),
        "seq": seq,
    })]


ROW_TYPES = frozenset(cls.TYPE for cls in rows.registry if cls is not object)


def _envelope(state: TreeState, event: Any, own: bool) -> tuple[int, ...]:
    """What every event of a tree's stream must follow.  Events of other catalogs (intent
    recycling's, after the tree's end) advance its version and mean nothing for the tree:
    its state is the same whether or not the process that folds it knows them."""
    if event.version != state.version + 1:
        raise InvalidStream(
            f"event version {event.version} does not follow {state.version} in tree {state.tree_id}"
        )
    kind = event.type
    if kind != "tree_started":
        if not state.started:
            raise InvalidStream(f"{kind}: the tree has not started")
        if own and state.finished:
            raise InvalidStream(f"{kind}: the tree has already finished")
    return ()


TREE = register(Catalog("tree", E.TREE_EVENTS, _meaning, doc="a tree's search, one iteration per transaction",
                        state=TreeState, read=shallow, envelope=_envelope, after=_tally))

# the one fold of a tree's stream (m2store.catalog.Catalog): apply(state, recorded, event=None),
# fold(events, tree_id=None, state=None), commit(state, first_seq, batch, run_id=None)
apply, fold, commit = TREE.apply, TREE.fold, TREE.commit


__all__ = ["InvalidStream", "Node", "ROOT", "ROW_TABLES", "ROW_TYPES", "TREE", "TreeState", "apply", "child_node",
           "commit", "fold", "rows", "without_gc"]
