"""Replay: a tree's timeline, event by event, with the state after each — from the log alone.

The state is the tree reducer's (:func:`m2store.reducer.apply`, event by event); the one
line per event is a ``singledispatch`` over the typed events, saying what each records."""

from __future__ import annotations

from functools import singledispatch
from typing import Any, Iterator, NamedTuple

from m2store import events as E
from m2store.catalog import catalog_of, part, shallow
from m2store.reducer import TreeState, apply, without_gc
from m2store.store import Store


class Frame(NamedTuple):
    """The tree after one event (a named tuple: a replay makes one per event, and a frozen
    dataclass spent a microsecond on each)."""

    seq: int
    version: int
    type: str
    summary: str
    touched: tuple[dict[str, Any], ...]  # the nodes this event changed, after it
    nodes: int
    best_path: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "seq": self.seq, "version": self.version, "type": self.type, "summary": self.summary,
            "touched": list(self.touched), "nodes": self.nodes, "best_path": list(self.best_path),
        }


def summarize(ev: Any) -> str:
    """One line saying what an event records (its type, for an event no summary knows)."""
    if catalog_of(ev.type) is None:
        return ev.type
    return _summary(shallow(ev))


@singledispatch
def _summary(ev: E.Event) -> str:
    return ev.TYPE


@_summary.register
def _(ev: E.TreeStarted) -> str:
    return f"intent: {ev.intent}"


@_summary.register
def _(ev: E.NodeSelected) -> str:
    return f"select node {ev.node_id} via {'→'.join(map(str, ev.path))}"


@_summary.register
def _(ev: E.CandidatesProposed) -> str:
    parts = [(part(c, "description") or action.get("action", "?")) if (action := part(c, "action"))
             else f"invalid ({part(c, 'error')})" for c in ev.candidates]
    return f"node {ev.node_id}: {len(parts)} proposals: " + "; ".join(parts)


@_summary.register
def _(ev: E.CandidatesMerged) -> str:
    return f"node {ev.node_id}: merged into {len(ev.groups)} groups {ev.groups}"


@_summary.register
def _(ev: E.CandidatesRanked) -> str:
    return f"node {ev.node_id}: ranked {ev.order} with {len(ev.queries)} queries"


@_summary.register
def _(ev: E.ChildrenCreated) -> str:
    kids = ", ".join(f"{part(c, 'node_id')} (prior {part(c, 'prior'):.2f})" for c in ev.children)
    return f"node {ev.parent_id}: children {kids}"


@_summary.register
def _(ev: E.EnvironmentFailed) -> str:
    return f"node {ev.node_id}: environment error (attempt {ev.attempt}): {ev.error}"


@_summary.register
def _(ev: E.NodeExpanded) -> str:
    what = ev.action.get("action", "?")
    return f"node {ev.node_id}: executed {what}" + ("" if ev.ok else f" — failed: {ev.error}")


@_summary.register
def _(ev: E.NodeJudged) -> str:
    return f"node {ev.node_id}: {ev.status}, reward {ev.reward:.3f}"


@_summary.register
def _(ev: E.RolloutFinished) -> str:
    return f"node {ev.node_id}: rollout of {len(ev.steps)} steps → {ev.status} ({ev.reward:.3f})"


@_summary.register
def _(ev: E.Backpropagated) -> str:
    return f"backpropagate {ev.reward:.3f} along {'→'.join(map(str, ev.path))}"


@_summary.register
def _(ev: E.TreeFinished) -> str:
    return f"finished: {ev.outcome}, successes {ev.success_nodes}"


# events after which the best path can differ (Q, statuses, successes or the final word)
_MOVES_BEST_PATH = frozenset({"tree_started", "node_expanded", "node_judged", "backpropagated", "tree_finished"})


_BLOCK = 50_000  # frames made at a time, the garbage collector paused


def frames(store: Store, tree_id: str, until_seq: int | None = None) -> Iterator[Frame]:
    tree_id = store.resolve_tree(tree_id)
    state = TreeState(tree_id)
    best: tuple[int, ...] = ()
    events = store.events(tree_id, until_seq)
    for start in range(0, len(events), _BLOCK):
        block = []
        with without_gc():  # frames hold no reference cycles (see reducer.without_gc)
            for ev in events[start:start + _BLOCK]:
                kind = ev.type
                if catalog_of(kind) is not None:  # parsed once: for the reducer and the summary
                    event = shallow(ev)
                    apply(state, ev, event)
                    summary = _summary(event)
                else:
                    apply(state, ev)
                    summary = kind
                if kind in _MOVES_BEST_PATH:
                    best = tuple(state.best_path())
                nodes = state.nodes
                block.append(Frame(
                    ev.seq, ev.version, kind, summary,
                    # each node it changed: its status, Q and N after it
                    tuple({"node": i, "status": (n := nodes[i]).status, "q": round(n.q, 6), "n": n.n}
                          for i in state.last_touched),
                    len(nodes), best,
                ))
        yield from block
