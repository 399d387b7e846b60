"""A search without a store: the same iterations as ``m2 mine``, folded with the one reducer,
with blobs and observations kept in memory.  For measurements and for learning from search
trees (``trainer.scorers``), where writing thousands of trees to the event log is not the point.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

from m2store import events as store_events
from m2store.events import RecordedEvent
from m2store.reducer import TreeState, apply
from m2core.environment import Environment, Task
from miner.search import Agents, SearchConfig, SearchContext, iteration


class MemoryBlobs:
    def __init__(self) -> None:
        self.data: dict[str, bytes] = {}

    def put(self, data: bytes) -> str:
        h = hashlib.sha256(data).hexdigest()
        self.data[h] = data
        return h

    def get(self, digest: str) -> bytes:
        return self.data[digest]


class KeptObservations:
    """A codec for a search that keeps every node's observation (it never decodes one)."""

    def encode_ui(self, obs) -> bytes:
        return obs.ui_hash().encode()

    def decode(self, ref, screenshot, ui):
        raise RuntimeError("a scratch search keeps its observations; nothing to decode")


@dataclass
class ScratchTree:
    tree: TreeState
    context: SearchContext
    rationale: dict[int, str] = field(default_factory=dict)  # the judge's outcome rationale per node
    agent_s: list[float] = field(default_factory=list)  # seconds the agents took, per iteration


def agent_seconds(ev: store_events.Event) -> float:
    """The latency the agents reported in one event (their answers carry their own cost)."""
    if isinstance(ev, store_events.CandidatesProposed):
        return sum(c.usage.latency_s for c in ev.candidates)
    if isinstance(ev, store_events.CandidatesMerged):
        return ev.usage.latency_s
    if isinstance(ev, store_events.CandidatesRanked):
        return sum(q.usage.latency_s for q in ev.queries)
    if isinstance(ev, store_events.NodeJudged):
        return (ev.outcome.usage.latency_s if ev.outcome else 0.0) + (ev.process.usage.latency_s if ev.process else 0.0)
    if isinstance(ev, store_events.RolloutFinished):
        return ev.usage.latency_s
    return 0.0


def mine(task: Task, env: Environment, agents: Agents, config: SearchConfig, seed: int = 0) -> ScratchTree:
    """Search one tree to its stop condition (success, budget, nothing left)."""
    ctx = SearchContext(task=task, env=env, agents=agents, config=config, blobs=MemoryBlobs(),
                        codec=KeptObservations(), seed=seed)
    obs = env.reset(task)
    out = ScratchTree(TreeState("t-scratch"), ctx)
    tree = out.tree

    def commit(batch) -> None:
        for ev in batch:
            if isinstance(ev, store_events.NodeJudged):
                out.rationale[ev.node_id] = ev.outcome.rationale if ev.outcome else ""
            apply(tree, RecordedEvent(tree.last_seq + 1, ev.event_id, tree.tree_id, tree.version + 1, ev.TYPE,
                                      ev.payload(), None, None))

    commit([store_events.TreeStarted(intent=task.intent, task=task.to_dict(), environment={"kind": "scratch"},
                          config=config.to_dict(), agents=agents.describe(), seed=seed, root=ctx.record(obs),
                          snapshot=ctx.save_snapshot(), run_id=None, run_index=None)])
    ctx.observations[0] = obs
    ctx.at_node = 0
    while tree.iterations < config.iterations and not (tree.successes and config.stop_on_success):
        batch = iteration(ctx, tree)
        if not batch:
            break
        out.agent_s.append(sum(agent_seconds(ev) for ev in batch))
        commit(batch)
    return out


__all__ = ["KeptObservations", "MemoryBlobs", "ScratchTree", "agent_seconds", "mine"]
