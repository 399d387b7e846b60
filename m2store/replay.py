"""Replay: a tree's timeline, event by event, with the state after each — from the log alone.

The state is the tree reducer's (:func:`m2store.reducer.apply`, event by event); the one
line per event is the event's summary beside the reducer (:func:`m2store.readers.summary`),
and the best path is recomputed after the events that can move it
(:func:`m2store.readers.moves_marks`)."""

from __future__ import annotations

from typing import Any, Iterator, NamedTuple

from m2store import readers
from m2store.catalog import catalog_of, shallow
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
        """The frame as a JSON-ready dict (its tuples as lists)."""
        return {
            "seq": self.seq, "version": self.version, "type": self.type, "summary": self.summary,
            "touched": list(self.touched), "nodes": self.nodes, "best_path": list(self.best_path),
        }


def summarize(ev: Any) -> str:
    """One line saying what a recorded event records (:func:`m2store.readers.summary`)."""
    return readers.line(ev)


_BLOCK = 50_000  # frames made at a time, the garbage collector paused


def frames(store: Store, tree_id: str, until_seq: int | None = None) -> Iterator[Frame]:
    """One Frame per event of a tree (id or unique prefix), in order, up to and including ``until_seq``."""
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
                    summary = readers.summary(event)
                else:
                    apply(state, ev)
                    summary = kind
                if readers.moves_marks(kind):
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
