"""A search without a store: the same iterations as ``m2 mine``, folded with the one reducer,
with blobs and observations kept in memory.  For measurements and for learning from search
trees (``trainer.scorers``), where writing thousands of trees to the event log is not the point.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

from m2core.environment import Environment, Task
from m2store import events as store_events
from m2store import readers
from m2store.reducer import TreeState, commit, rows
from miner.search import Agents, SearchConfig, SearchContext, iteration, stop_reason


class MemoryBlobs:
    def __init__(self) -> None:
        self.data: dict[str, bytes] = {}

    def put(self, data: bytes) -> str:
        """Keep bytes in memory; returns their sha256 hex digest."""
        h = hashlib.sha256(data).hexdigest()
        self.data[h] = data
        return h

    def get(self, digest: str) -> bytes:
        """The bytes kept under a digest; KeyError if none are."""
        return self.data[digest]


class KeptObservations:
    """A codec for a search that keeps every node's observation (it never decodes one)."""

    def encode_ui(self, obs) -> bytes:
        """The UI tree's hash as bytes: distinct screens get distinct blobs, and nothing reads them back."""
        return obs.ui_hash().encode()

    def decode(self, ref, screenshot, ui):
        """Never needed; raises RuntimeError."""
        raise RuntimeError("a scratch search keeps its observations; nothing to decode")


@dataclass
class ScratchTree:
    tree: TreeState
    context: SearchContext
    rationale: dict[int, str] = field(default_factory=dict)  # the judge's outcome rationale per node
    agent_s: list[float] = field(default_factory=list)  # seconds the agents took, per iteration


def agent_seconds(ev: store_events.Event) -> float:
    """The latency the agents reported in one event (their answers carry their own cost:
    :func:`m2store.readers.spent`)."""
    return sum(sp.latency_s for sp in readers.spent(ev))


def mine(task: Task, env: Environment, agents: Agents, config: SearchConfig, seed: int = 0) -> ScratchTree:
    """Search one tree to its stop condition (success, budget, nothing left)."""
    ctx = SearchContext(task=task, env=env, agents=agents, config=config, blobs=MemoryBlobs(),
                        codec=KeptObservations(), seed=seed)
    obs = env.reset(task)
    out = ScratchTree(TreeState("t-scratch"), ctx)
    tree = out.tree

    def fold(batch) -> None:
        first = tree.last_seq + 1
        for i, ev in enumerate(batch):  # the judge's rationale: the column of its judgment's row
            for table, row in rows(ev, tree.tree_id, first + i):
                if table == "proj_judgments":
                    out.rationale[row["node_id"]] = row["rationale"] or ""
        commit(tree, first, batch)

    fold([store_events.TreeStarted(intent=task.intent, task=task.to_dict(), environment={"kind": "scratch"},
                          config=config.to_dict(), agents=agents.describe(), seed=seed, root=ctx.record(obs),
                          snapshot=ctx.save_snapshot(), run_id=None, run_index=None)])
    ctx.observations[0] = obs
    ctx.at_node = 0
    while stop_reason(tree, config) is None:  # the one stop rule: success, iterations, max_calls
        batch = iteration(ctx, tree)
        if not batch:
            break
        out.agent_s.append(sum(agent_seconds(ev) for ev in batch))
        fold(batch)
    return out


__all__ = ["KeptObservations", "MemoryBlobs", "ScratchTree", "agent_seconds", "mine"]
