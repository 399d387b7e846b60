"""What each event says to its readers, beside the reducer (:mod:`m2store.reducer`): one
place per event.

Every reader of an event outside the reducer's meaning is one of these registrations,
``functools.singledispatch`` functions over the event classes, grouped below by event:

* :func:`summary` — replay's one line (``m2 replay``, the viewer's replay label);
* :func:`details` — what the event tells about nodes, as :class:`Fact` records that the
  viewer's node panel shows (``viewer.tree.node_details`` files them, the page's JavaScript
  reads the fields prepared here and no payload);
* :func:`spent` — the model usage and environment cost the event records, as :class:`Spent`
  records: the tree's counters (``model_calls``, ``tokens``, ``env_steps``), the viewer's
  cost accounting and the store-less search's agent seconds are sums of them;
* :func:`moves_marks` — whether the marks drawn on a tree (success paths, recycled paths, the
  best path) can differ after it (replay recomputes the best path, the viewer's frames the
  marks, only after such an event).

Another package's catalog registers its own events here the same way, beside its reducer
(intent recycling's in :mod:`recycler.events`); an event class nobody registered has no
summary but its type, no usage, and its payload's fields as facts of its node.
"""

from __future__ import annotations

from functools import singledispatch
from typing import Any, Mapping, NamedTuple

import orjson

from m2store import events as E
from m2store.catalog import catalog_of, part, shallow

ROOT = 0


class Fact(NamedTuple):
    """One thing an event tells about a node: ``section`` of the node's details (None: only
    that the node exists), kept as :data:`SECTIONS` says."""

    node_id: int
    section: str | None
    value: Any


# how the node panel keeps each section: "one" (the latest fact), "each" (a list, in log
# order), "count" (a number of facts)
SECTIONS: dict[str, str] = {
    "created": "one", "selected": "each", "proposed": "one", "merged": "one", "ranked": "one", "children": "each",
    "expanded": "one", "env_failures": "each", "judged": "each", "rollouts": "each", "backpropagated": "count",
    "other": "each",
}


class Spent(NamedTuple):
    """One model answer's usage or one environment cost an event records, at a node.

    ``role``: infer | orchestra | judge | rollout | device, or another package's event type;
    ``backend``: the backend named in the event (None: the tree's agent of that role,
    :func:`backend`)."""

    node_id: int
    role: str
    backend: str | None
    calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0
    device_s: float = 0.0
    env_steps: int = 0


def backend(sp: Spent, agents: Mapping[str, Any]) -> str:
    """The backend a :class:`Spent` belongs to: the one its event names, else the tree's
    agent of its role (``tree_started``'s ``agents``), else ``"?"``."""
    if sp.backend:
        return sp.backend
    if sp.role == "rollout":  # a vanilla rollout: the first InferAgent
        return (agents.get("infer") or [{}])[0].get("backend") or "?"
    if sp.role in ("orchestra", "judge"):
        return agents.get(sp.role) or "?"
    return "?"


def model_answer(node_id: int, role: str, backend_name: str | None, usage: Any) -> Spent:
    """The :class:`Spent` of one model answer's usage (a :class:`~m2store.events.Usage`, or as
    the payload holds it; None: nothing recorded)."""
    if usage is None:
        return Spent(node_id, role, backend_name)
    if usage.__class__ is dict:
        return Spent(node_id, role, backend_name, int(usage.get("calls", 0)), int(usage.get("prompt_tokens", 0)),
                     int(usage.get("completion_tokens", 0)), float(usage.get("latency_s", 0.0)))
    return Spent(node_id, role, backend_name, usage.calls, usage.prompt_tokens, usage.completion_tokens,
                 usage.latency_s)


def _device(node_id: int, cost: Any) -> Spent:
    c = cost if cost.__class__ is dict else cost.__dict__
    return Spent(node_id, "device", "device", device_s=float(c.get("device_s", 0.0)), env_steps=int(c.get("steps", 0)))


def _plain(value: Any) -> Any:
    """A nested part as JSON-ready values (read from the log it already is)."""
    if value is None or value.__class__ is dict:
        return value
    return value.model_dump(mode="json")


def _usage(value: Any) -> Any:
    return _plain(part(value, "usage"))


# -- the readers, their defaults ----------------------------------------------------------
@singledispatch
def summary(ev: E.Event) -> str:
    """One line saying what an event records; by default (an event another package defines
    and gives no summary), its node and its short facts."""
    fields = ev.__dict__  # read from the log, the payload's own dict; built, the model's fields
    facts = [f"{k} {v}" for k, v in fields.items()
             if k != "node_id" and isinstance(v, (bool, int, float, str)) and len(str(v)) <= 60][:4]
    node = fields.get("node_id")
    where = f"node {node}: " if isinstance(node, int) else ""
    return where + ev.TYPE.replace("_", " ") + (" — " + ", ".join(facts) if facts else "")


@singledispatch
def details(ev: E.Event, rec: Any) -> tuple[Fact, ...]:
    """What an event tells about nodes (``rec``: the recorded event).  By default: an event
    with a ``node_id`` is one more fact of that node, its other fields as rows of text."""
    payload = rec.payload
    node = payload.get("node_id")
    if not isinstance(node, int):
        return ()
    rows = [[k, v if isinstance(v, str) else orjson.dumps(v).decode()]
            for k, v in payload.items() if k not in ("node_id", "path")]
    return (Fact(node, "other", {"type": ev.TYPE, "title": ev.TYPE.replace("_", " "), "seq": rec.seq,
                                 "rows": rows}),)


@singledispatch
def spent(ev: E.Event) -> tuple[Spent, ...]:
    """The usage and environment cost an event records (none, by default)."""
    return ()


_MOVERS: set[type] = set()
_MOVING_TYPES: frozenset[str] = frozenset()


def marks_move(*classes: type[E.Event]) -> None:
    """Register event classes after which a tree's marks can differ (:func:`moves_marks`)."""
    global _MOVING_TYPES
    _MOVERS.update(classes)
    _MOVING_TYPES = frozenset(cls.TYPE for cls in _MOVERS)


def moves_marks(event_type: str) -> bool:
    """Whether the success paths, recycled paths or the best path can differ after an event
    of this type (statuses, Q, successes, recycled intents, the final word)."""
    return event_type in _MOVING_TYPES


def line(rec: Any) -> str:
    """Replay's line for a recorded event (its type, for an event of no registered catalog)."""
    if catalog_of(rec.type) is None:
        return rec.type
    return summary(shallow(rec))


def facts(rec: Any) -> tuple[Fact, ...]:
    """The :class:`Fact` records of a recorded event (none for an event of no registered catalog)."""
    if catalog_of(rec.type) is None:
        return ()
    return details(shallow(rec), rec)


# -- tree_started --------------------------------------------------------------------------
@summary.register
def _(ev: E.TreeStarted) -> str:
    return f"intent: {ev.intent}"


@details.register
def _(ev: E.TreeStarted, rec: Any) -> tuple[Fact, ...]:
    return (Fact(ROOT, None, None),)


marks_move(E.TreeStarted)


# -- node_selected -------------------------------------------------------------------------
@summary.register
def _(ev: E.NodeSelected) -> str:
    return f"select node {ev.node_id} via {'→'.join(map(str, ev.path))}"


@details.register
def _(ev: E.NodeSelected, rec: Any) -> tuple[Fact, ...]:
    return (Fact(ev.node_id, "selected", {"seq": rec.seq, "path": list(ev.path), "uct": list(ev.uct)}),)


# -- candidates_proposed -------------------------------------------------------------------
@summary.register
def _(ev: E.CandidatesProposed) -> str:
    parts = [(part(c, "description") or action.get("action", "?")) if (action := part(c, "action"))
             else f"invalid ({part(c, 'error')})" for c in ev.candidates]
    return f"node {ev.node_id}: {len(parts)} proposals: " + "; ".join(parts)


@details.register
def _(ev: E.CandidatesProposed, rec: Any) -> tuple[Fact, ...]:
    return (Fact(ev.node_id, "proposed", [
        {"index": part(c, "index"), "backend": part(c, "backend"), "action": part(c, "action"),
         "description": part(c, "description"), "error": part(c, "error"), "thought": part(c, "thought"),
         "usage": _usage(c), "raw": part(c, "raw")} for c in ev.candidates]),)


@spent.register
def _(ev: E.CandidatesProposed) -> tuple[Spent, ...]:
    return tuple(model_answer(ev.node_id, "infer", part(c, "backend") or None, part(c, "usage"))
                 for c in ev.candidates)


# -- candidates_merged ---------------------------------------------------------------------
@summary.register
def _(ev: E.CandidatesMerged) -> str:
    return f"node {ev.node_id}: merged into {len(ev.groups)} groups {ev.groups}"


@details.register
def _(ev: E.CandidatesMerged, rec: Any) -> tuple[Fact, ...]:
    return (Fact(ev.node_id, "merged", {"groups": ev.groups, "raw": ev.raw, "usage": _plain(ev.usage)}),)


@spent.register
def _(ev: E.CandidatesMerged) -> tuple[Spent, ...]:
    return (model_answer(ev.node_id, "orchestra", None, ev.usage),)


# -- candidates_ranked ---------------------------------------------------------------------
@summary.register
def _(ev: E.CandidatesRanked) -> str:
    return f"node {ev.node_id}: ranked {ev.order} with {len(ev.queries)} queries"


@details.register
def _(ev: E.CandidatesRanked, rec: Any) -> tuple[Fact, ...]:
    return (Fact(ev.node_id, "ranked", {"order": list(ev.order), "queries": [
        {"options": part(q, "options"), "choice": part(q, "choice"), "raw": part(q, "raw"), "usage": _usage(q)}
        for q in ev.queries]}),)


@spent.register
def _(ev: E.CandidatesRanked) -> tuple[Spent, ...]:
    return tuple(model_answer(ev.node_id, "orchestra", None, part(q, "usage")) for q in ev.queries)


# -- children_created ----------------------------------------------------------------------
@summary.register
def _(ev: E.ChildrenCreated) -> str:
    kids = ", ".join(f"{part(c, 'node_id')} (prior {part(c, 'prior'):.2f})" for c in ev.children)
    return f"node {ev.parent_id}: children {kids}"


@details.register
def _(ev: E.ChildrenCreated, rec: Any) -> tuple[Fact, ...]:
    out = []
    for c in ev.children:
        child = {"node_id": part(c, "node_id"), "candidate": part(c, "candidate"), "rank": part(c, "rank"),
                 "prior": part(c, "prior"), "description": part(c, "description")}
        out.append(Fact(ev.parent_id, "children", child))
        out.append(Fact(child["node_id"], "created", {**child, "parent": ev.parent_id, "seq": rec.seq}))
    return tuple(out)


# -- environment_failed --------------------------------------------------------------------
@summary.register
def _(ev: E.EnvironmentFailed) -> str:
    return f"node {ev.node_id}: environment error (attempt {ev.attempt}): {ev.error}"


@details.register
def _(ev: E.EnvironmentFailed, rec: Any) -> tuple[Fact, ...]:
    return (Fact(ev.node_id, "env_failures", {"error": ev.error, "attempt": ev.attempt,
                                              "will_retry": ev.will_retry}),)


# -- node_expanded -------------------------------------------------------------------------
@summary.register
def _(ev: E.NodeExpanded) -> str:
    what = ev.action.get("action", "?")
    return f"node {ev.node_id}: executed {what}" + ("" if ev.ok else f" — failed: {ev.error}")


@details.register
def _(ev: E.NodeExpanded, rec: Any) -> tuple[Fact, ...]:
    return (Fact(ev.node_id, "expanded", {"action": ev.action, "ok": ev.ok, "error": ev.error,
                                          "cost": _plain(ev.cost), "observation": _plain(ev.observation)}),)


@spent.register
def _(ev: E.NodeExpanded) -> tuple[Spent, ...]:
    return (_device(ev.node_id, ev.cost),)


marks_move(E.NodeExpanded)  # a failed action ends its node


# -- node_judged ---------------------------------------------------------------------------
@summary.register
def _(ev: E.NodeJudged) -> str:
    return f"node {ev.node_id}: {ev.status}, reward {ev.reward:.3f}"


_OUTCOME_FIELDS = ("status", "rationale", "backend", "raw")
_PROCESS_FIELDS = ("logit_valid", "logit_invalid", "reward", "rationale", "backend", "raw")


@details.register
def _(ev: E.NodeJudged, rec: Any) -> tuple[Fact, ...]:
    o, p = ev.outcome, ev.process
    return (Fact(ev.node_id, "judged", {
        "status": ev.status, "reward": ev.reward,
        "outcome": None if o is None else {**{k: part(o, k) for k in _OUTCOME_FIELDS}, "usage": _usage(o)},
        "process": None if p is None else {**{k: part(p, k) for k in _PROCESS_FIELDS}, "usage": _usage(p)},
    }),)


@spent.register
def _(ev: E.NodeJudged) -> tuple[Spent, ...]:
    return tuple(model_answer(ev.node_id, "judge", part(j, "backend") or None, part(j, "usage"))
                 for j in (ev.outcome, ev.process) if j is not None)


marks_move(E.NodeJudged)  # a success, and the statuses


# -- rollout_finished ----------------------------------------------------------------------
@summary.register
def _(ev: E.RolloutFinished) -> str:
    return f"node {ev.node_id}: rollout of {len(ev.steps)} steps → {ev.status} ({ev.reward:.3f})"


@details.register
def _(ev: E.RolloutFinished, rec: Any) -> tuple[Fact, ...]:
    return (Fact(ev.node_id, "rollouts", {"status": ev.status, "reward": ev.reward, "steps": [
        {"action": part(s, "action"), "description": part(s, "description")} for s in ev.steps]}),)


@spent.register
def _(ev: E.RolloutFinished) -> tuple[Spent, ...]:
    return (model_answer(ev.node_id, "rollout", None, ev.usage), _device(ev.node_id, ev.cost))


# -- backpropagated ------------------------------------------------------------------------
@summary.register
def _(ev: E.Backpropagated) -> str:
    return f"backpropagate {ev.reward:.3f} along {'→'.join(map(str, ev.path))}"


@details.register
def _(ev: E.Backpropagated, rec: Any) -> tuple[Fact, ...]:
    return (Fact(ev.node_id, "backpropagated", 1),)


marks_move(E.Backpropagated)  # Q, along the path: the best path before the end


# -- tree_finished (tree_errored: the default, a fact of the node it names) ---------------
@summary.register
def _(ev: E.TreeFinished) -> str:
    return f"finished: {ev.outcome}, successes {ev.success_nodes}"


marks_move(E.TreeFinished)  # the recorded best path


__all__ = ["Fact", "SECTIONS", "Spent", "backend", "details", "facts", "line", "marks_move", "model_answer",
           "moves_marks", "spent", "summary"]
