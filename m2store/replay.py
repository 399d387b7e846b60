"""Replay: a tree's timeline, event by event, with the state after each — from the log alone."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterator

from m2store.reducer import TreeState, apply
from m2store.store import Store


@dataclass(frozen=True)
class Frame:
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
    """One line saying what an event records."""
    p, t = ev.payload, ev.type
    if t == "tree_started":
        return f"intent: {p['intent']}"
    if t == "node_selected":
        return f"select node {p['node_id']} via {'→'.join(map(str, p['path']))}"
    if t == "candidates_proposed":
        parts = [
            (c.get("description") or (c["action"] or {}).get("action", "?")) if c.get("action")
            else f"invalid ({c.get('error')})"
            for c in p["candidates"]
        ]
        return f"node {p['node_id']}: {len(parts)} proposals: " + "; ".join(parts)
    if t == "candidates_merged":
        return f"node {p['node_id']}: merged into {len(p['groups'])} groups {p['groups']}"
    if t == "candidates_ranked":
        return f"node {p['node_id']}: ranked {p['order']} with {len(p.get('queries', []))} queries"
    if t == "children_created":
        kids = ", ".join(f"{c['node_id']} (prior {c['prior']:.2f})" for c in p["children"])
        return f"node {p['parent_id']}: children {kids}"
    if t == "environment_failed":
        return f"node {p['node_id']}: environment error (attempt {p['attempt']}): {p['error']}"
    if t == "node_expanded":
        what = (p.get("action") or {}).get("action", "?")
        return f"node {p['node_id']}: executed {what}" + ("" if p.get("ok", True) else f" — failed: {p.get('error')}")
    if t == "node_judged":
        return f"node {p['node_id']}: {p['status']}, reward {p['reward']:.3f}"
    if t == "rollout_finished":
        return f"node {p['node_id']}: rollout of {len(p['steps'])} steps → {p['status']} ({p['reward']:.3f})"
    if t == "backpropagated":
        return f"backpropagate {p['reward']:.3f} along {'→'.join(map(str, p['path']))}"
    if t == "tree_finished":
        return f"finished: {p['outcome']}, successes {p.get('success_nodes', [])}"
    return t


def _node_view(state: TreeState, nid: int) -> dict[str, Any]:
    n = state.nodes[nid]
    return {"node": nid, "status": n.status, "q": round(n.q, 6), "n": n.n}


# events after which the best path can differ (Q, statuses, successes or the final word)
_MOVES_BEST_PATH = frozenset({"tree_started", "node_expanded", "node_judged", "backpropagated", "tree_finished"})


def frames(store: Store, tree_id: str, until_seq: int | None = None) -> Iterator[Frame]:
    tree_id = store.resolve_tree(tree_id)
    state = TreeState(tree_id)
    best: tuple[int, ...] = ()
    for ev in store.events(tree_id, until_seq):
        apply(state, ev)
        if ev.type in _MOVES_BEST_PATH:
            best = tuple(state.best_path())
        yield Frame(
            ev.seq, ev.version, ev.type, summarize(ev),
            tuple(_node_view(state, i) for i in state.last_touched),
            len(state.nodes), best,
        )
