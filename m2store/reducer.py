"""The one reducer: ``apply(state, event)`` is the single definition of what an event means.

The live miner folds each batch as it commits it, ``m2 replay`` folds event by event, and
the SQL projections are checked against :func:`fold`.  For speed the state is mutated in
place and returned (a fold owns its state); :meth:`TreeState.copy` gives an independent
snapshot where one is needed.

Q and N follow the paper (eq. 2): on each backpropagation through a node,
``Q_i = (Q_{i-1} N_{i-1} + R_i) / (N_{i-1} + 1)`` and ``N_i = N_{i-1} + 1``.  A node that
was never visited holds its initial value by rank (``prior``) as Q with N = 0.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

ROOT = 0


class InvalidStream(ValueError):
    """An event that cannot follow the state it is applied to (a bug or a damaged log)."""


@dataclass(slots=True)
class Node:
    node_id: int
    parent_id: int | None
    depth: int
    action: dict[str, Any] | None = None  # the action that led here (None at the root)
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

    @property
    def terminal(self) -> bool:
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
    # intent recycling (recycler.events gives those events their meaning): node -> the stage
    # its candidate path reached, and node -> the recycled intent the judge verified
    recycle_stage: dict[int, str] = field(default_factory=dict)
    recycled: dict[int, str] = field(default_factory=dict)
    last_touched: tuple[int, ...] = ()  # node ids the last event changed (for replay)

    @property
    def started(self) -> bool:
        return ROOT in self.nodes

    def copy(self) -> "TreeState":
        return copy.deepcopy(self)

    def path_to(self, node_id: int) -> list[int]:
        path = []
        cur: int | None = node_id
        while cur is not None:
            path.append(cur)
            cur = self.nodes[cur].parent_id
        return path[::-1]

    def success_nodes(self) -> list[int]:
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


def _usage(state: TreeState, usage: dict[str, Any] | None) -> None:
    if usage:
        state.model_calls += usage.get("calls", 0)
        state.tokens += usage.get("prompt_tokens", 0) + usage.get("completion_tokens", 0)


def _node(state: TreeState, node_id: int, kind: str) -> Node:
    try:
        return state.nodes[node_id]
    except KeyError:
        raise InvalidStream(f"{kind}: node {node_id} does not exist") from None


def _tree_started(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    if s.started:
        raise InvalidStream("tree_started: the tree has already started")
    s.intent = p["intent"]
    s.task = p.get("task") or {}
    s.config = p.get("config") or {}
    s.agents = p.get("agents") or {}
    s.environment = p.get("environment") or {}
    s.seed = p.get("seed", 0)
    s.run_id = p.get("run_id")
    s.nodes[ROOT] = Node(ROOT, None, 0, expanded=True, ok=True, observation=p.get("root"),
                         snapshot=p.get("snapshot"), status="intermediate")
    return (ROOT,)


def _node_selected(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    path = p["path"]
    if not path or path[0] != ROOT or path[-1] != p["node_id"]:
        raise InvalidStream("node_selected: the path must run from the root to the node")
    _check_chain(s, path, "node_selected")
    s.iterations += 1
    return (p["node_id"],)


def _check_chain(s: TreeState, path: list[int], kind: str) -> None:
    for parent, child in zip(path, path[1:]):
        if _node(s, child, kind).parent_id != parent:
            raise InvalidStream(f"{kind}: node {child} is not a child of {parent}")
    _node(s, path[0], kind)


def _candidates_proposed(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    node = _node(s, p["node_id"], "candidates_proposed")
    node.rounds += 1
    for c in p["candidates"]:
        _usage(s, c.get("usage"))
        node.proposed += 1
        node.valid_proposed += c.get("action") is not None
    return (node.node_id,)


def _candidates_merged(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    _usage(s, p.get("usage"))
    return (_node(s, p["node_id"], "candidates_merged").node_id,)


def _candidates_ranked(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    for q in p.get("queries", ()):
        _usage(s, q.get("usage"))
    return (_node(s, p["node_id"], "candidates_ranked").node_id,)


def _children_created(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    parent = _node(s, p["parent_id"], "children_created")
    made = []
    for c in p["children"]:
        cid = c["node_id"]
        if cid in s.nodes:
            raise InvalidStream(f"children_created: node {cid} already exists")
        s.nodes[cid] = Node(
            cid, parent.node_id, parent.depth + 1, action=c["action"],
            description=c.get("description", ""), rank=c["rank"], prior=c["prior"],
            candidate=c.get("candidate"), q=c["prior"],
        )
        parent.children.append(cid)
        made.append(cid)
    return (parent.node_id, *made)


def _environment_failed(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    s.env_failures += 1
    return (_node(s, p["node_id"], "environment_failed").node_id,)


def _node_expanded(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    node = _node(s, p["node_id"], "node_expanded")
    if node.expanded:
        raise InvalidStream(f"node_expanded: node {node.node_id} was already expanded")
    node.expanded = True
    node.ok = p.get("ok", True)
    node.observation = p.get("observation")
    node.snapshot = p.get("snapshot")
    if not node.ok:
        node.status = "failure"
    s.env_steps += (p.get("cost") or {}).get("steps", 0)
    return (node.node_id,)


def _node_judged(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    node = _node(s, p["node_id"], "node_judged")
    if node.status == "success" and p["status"] != "success":
        s.successes.remove(node.node_id)
    elif p["status"] == "success" and node.status != "success":
        s.successes.append(node.node_id)
    node.status = p["status"]
    node.reward = p["reward"]
    for part in ("outcome", "process"):
        if p.get(part):
            _usage(s, p[part].get("usage"))
    return (node.node_id,)


def _rollout_finished(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    _node(s, p["node_id"], "rollout_finished")
    s.rollouts += 1
    _usage(s, p.get("usage"))
    s.env_steps += (p.get("cost") or {}).get("steps", 0)
    return (p["node_id"],)


def _backpropagated(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    path, r = p["path"], p["reward"]
    if not path or path[0] != ROOT or path[-1] != p["node_id"]:
        raise InvalidStream("backpropagated: the path must run from the root to the node")
    if not 0.0 <= r <= 1.0:
        raise InvalidStream(f"backpropagated: reward {r} is outside [0, 1]")
    _check_chain(s, path, "backpropagated")
    for nid in path:
        node = s.nodes[nid]
        node.q = (node.q * node.n + r) / (node.n + 1)
        node.n += 1
    return tuple(path)


def _tree_finished(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    if s.finished:
        raise InvalidStream("tree_finished: the tree has already finished")
    for nid in p.get("best_path", ()):
        _node(s, nid, "tree_finished")
    s.finished = True
    s.outcome = p["outcome"]
    s.final_best_path = list(p.get("best_path") or [])
    return ()


def _tree_errored(s: TreeState, p: dict[str, Any]) -> tuple[int, ...]:
    """The tree ends as ``errored``: finished (nothing more is searched), its best path what
    the search had found, and the error kept for ``m2 show`` and the ``trees`` view."""
    if s.finished:
        raise InvalidStream("tree_errored: the tree has already finished")
    s.finished = True
    s.outcome = "errored"
    s.final_best_path = s.best_path()
    s.error = {k: p.get(k) for k in ("kind", "message", "where", "phase", "node_id", "traceback")}
    node = p.get("node_id")  # may be a node of the iteration in flight, which was never recorded
    return (node,) if node in s.nodes else ()


_HANDLERS: dict[str, Callable[[TreeState, dict[str, Any]], tuple[int, ...]]] = {
    "tree_started": _tree_started,
    "node_selected": _node_selected,
    "candidates_proposed": _candidates_proposed,
    "candidates_merged": _candidates_merged,
    "candidates_ranked": _candidates_ranked,
    "children_created": _children_created,
    "environment_failed": _environment_failed,
    "node_expanded": _node_expanded,
    "node_judged": _node_judged,
    "rollout_finished": _rollout_finished,
    "backpropagated": _backpropagated,
    "tree_finished": _tree_finished,
    "tree_errored": _tree_errored,
}


def on(event_type: str):
    """Give an event type defined outside m2store (recycler, trainer) its meaning for trees.

    The handler receives ``(state, payload)`` and returns the node ids it touched."""

    def deco(fn: Callable[[TreeState, dict[str, Any]], tuple[int, ...]]):
        if event_type in _HANDLERS and _HANDLERS[event_type] is not fn:
            raise ValueError(f"event type {event_type!r} already has a handler")
        _HANDLERS[event_type] = fn
        return fn

    return deco


def apply(state: TreeState, event: Any) -> TreeState:
    """Fold one recorded event (anything with ``type``, ``payload``, ``version``, ``seq``)."""
    if event.version != state.version + 1:
        raise InvalidStream(
            f"event version {event.version} does not follow {state.version} in tree {state.tree_id}"
        )
    kind = event.type
    if kind != "tree_started" and not state.started:
        raise InvalidStream(f"{kind}: the tree has not started")
    if state.finished and kind in _TREE_SEARCH_TYPES:
        raise InvalidStream(f"{kind}: the tree has already finished")
    handler = _HANDLERS.get(kind)
    if handler is None and kind not in _TREE_SEARCH_TYPES and _load_plugins():
        handler = _HANDLERS.get(kind)
    state.last_touched = handler(state, event.payload) if handler else ()
    state.version = event.version
    state.last_seq = event.seq
    return state


_TREE_SEARCH_TYPES = frozenset(_HANDLERS) - {"tree_started"}

# Packages whose event types carry meaning for trees (handlers registered with :func:`on`).
# They are imported by name the first time an event type without a handler is folded, so
# that every process folds a stream the same way whether or not it imported them itself
# (m2store does not depend on them: a package that is not installed is skipped).
PLUGINS: tuple[str, ...] = ("recycler.events",)
_plugins_loaded = False


def _load_plugins() -> bool:
    """Import :data:`PLUGINS` once; True the first time (the caller looks its handler up again)."""
    global _plugins_loaded
    if _plugins_loaded:
        return False
    _plugins_loaded = True
    import importlib

    for name in PLUGINS:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as err:
            if not (err.name and name.startswith(err.name)):
                raise
    return True


def fold(events: Iterable[Any], tree_id: str | None = None, state: TreeState | None = None) -> TreeState:
    """Fold a stream (in version order) into a tree state, continuing ``state`` if given."""
    it = iter(events)
    if state is None:
        first = next(it, None)
        if first is None:
            return TreeState(tree_id or "")
        state = apply(TreeState(tree_id or first.stream_id), first)
    for ev in it:
        apply(state, ev)
    return state


# -- a run's stream: the pool's devices and who works on which tree ----------------------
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
class PoolState:
    """The fold of a run stream's pool events (``pool_started``, ``tree_assigned``,
    ``device_quarantined``).  A tree belongs to the device of its latest assignment; a
    ``pool_started`` (a resumed run) begins a new pool: devices it lists are back, others
    are gone."""

    run_id: str = ""
    engine: str = ""
    devices: dict[str, DeviceState] = field(default_factory=dict)
    owner: dict[str, str] = field(default_factory=dict)  # tree id -> device of its latest assignment
    # (seq, tree id, device) of every assignment, in order: what the status attributes work by
    assignments: list[tuple[int, str, str]] = field(default_factory=list)
    finished: bool = False

    @property
    def live(self) -> list[DeviceState]:
        return [d for d in self.devices.values() if d.quarantined is None]


def apply_run(state: PoolState, event: Any) -> PoolState:
    """Fold one event of a run stream (``run:<id>``) into its pool state."""
    p = event.payload
    if event.type == "run_started":
        state.run_id = p["run_id"]
    elif event.type == "pool_started":
        state.engine = p.get("engine", "threads")
        state.devices = {d["name"]: DeviceState(d["name"], d["kind"]) for d in p.get("devices", [])}
    elif event.type == "tree_assigned":
        dev = state.devices.get(p["device"])
        if dev is None:
            raise InvalidStream(f"tree_assigned: device {p['device']!r} is not in the pool")
        for other in state.devices.values():
            if other.tree_id == p["tree_id"]:
                other.tree_id = None
        dev.tree_id, dev.assigned_seq = p["tree_id"], event.seq
        dev.first_seq = event.seq if dev.first_seq is None else dev.first_seq
        if p["tree_id"] not in dev.trees:
            dev.trees.append(p["tree_id"])
        state.owner[p["tree_id"]] = dev.name
        state.assignments.append((event.seq, p["tree_id"], dev.name))
    elif event.type == "device_quarantined":
        dev = state.devices.get(p["device"])
        if dev is not None:
            dev.quarantined = p["reason"]
            dev.tree_id = None
    elif event.type == "run_finished":
        state.finished = True
        for dev in state.devices.values():
            dev.tree_id = None
    return state


def fold_run(events: Iterable[Any]) -> PoolState:
    state = PoolState()
    for ev in events:
        apply_run(state, ev)
    return state


__all__ = ["DeviceState", "InvalidStream", "Node", "PoolState", "ROOT", "TreeState", "apply", "apply_run", "fold",
           "fold_run", "on"]
