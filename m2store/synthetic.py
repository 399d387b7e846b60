"""Random but valid tree streams, shaped like the miner's (one batch per iteration).

The property tests fold them, the crash tests append them, the benchmarks time them.
Nothing here is used when mining.
"""

from __future__ import annotations

import random
from typing import Iterator

from m2store import events as E


def fake_observation(rng: random.Random) -> E.ObservationRef:
    """An observation naming random 64-hex blobs (none stored): 1080×2400, app ``com.example``."""
    h = "%064x" % rng.getrandbits(256)
    return E.ObservationRef(screenshot=h, ui=h[::-1], ui_hash=h[:16], width=1080, height=2400,
                            foreground_app="com.example")


def tree_batches(
    rng: random.Random,
    iterations: int,
    k: int = 3,
    p_invalid: float = 0.1,
    p_fail: float = 0.05,
    p_success: float = 0.05,
    finish: bool = True,
) -> Iterator[list[E.Event]]:
    """Yield the batches of one tree: a start batch, ``iterations`` iteration batches, and a
    finish batch (if ``finish``)."""
    yield [E.TreeStarted(intent=f"intent {rng.randrange(1000)}", task={"task_id": "synthetic"},
                         config={"variant": "m2", "k": k}, seed=rng.randrange(1 << 30),
                         root=fake_observation(rng))]
    parent = {0: None}
    frontier = [0]  # expanded, non-terminal nodes
    unexpanded: dict[int, list[int]] = {}
    next_id = 1
    successes: list[int] = []
    for _ in range(iterations):
        pending = [c for cs in unexpanded.values() for c in cs]
        if pending and (not frontier or rng.random() < 0.3):
            # selection reached a child created earlier but not executed yet: execute it
            child = rng.choice(pending)
            unexpanded[parent[child]].remove(child)
            path = _path(parent, child)
            batch = [E.NodeSelected(node_id=child, path=path),
                     E.NodeExpanded(node_id=child, action={"action": "wait", "time": 1.0},
                                    observation=fake_observation(rng))]
            reward = rng.random()
            batch.append(E.NodeJudged(node_id=child, status="intermediate", reward=reward))
            batch.append(E.Backpropagated(node_id=child, reward=reward, path=path))
            frontier.append(child)
            yield batch
            continue
        if not frontier:
            break
        node = rng.choice(frontier)
        frontier.remove(node)  # it gets children now; later it is reached through them
        path = _path(parent, node)
        batch: list[E.Event] = [E.NodeSelected(node_id=node, path=path, uct=[rng.random() for _ in path])]
        cands = []
        for i in range(k):
            valid = rng.random() >= p_invalid
            cands.append(E.ProposedCandidate(
                index=i, backend="synthetic", raw=f"<tool_call>{i}</tool_call>",
                action={"action": "click", "coordinate": [rng.randrange(1080), rng.randrange(2400)]} if valid else None,
                error=None if valid else "not valid JSON", description=f"click {i}"))
        batch.append(E.CandidatesProposed(node_id=node, candidates=cands))
        valid_idx = [c.index for c in cands if c.action is not None]
        if not valid_idx:
            yield batch
            continue
        batch.append(E.CandidatesMerged(node_id=node, groups=[[i] for i in valid_idx]))
        order = valid_idx[:]
        rng.shuffle(order)
        batch.append(E.CandidatesRanked(node_id=node, order=order, queries=[
            E.RankQuery(options=order[j:], choice=order[j]) for j in range(len(order) - 1)]))
        children = []
        for rank, ci in enumerate(order):
            children.append(E.NewChild(node_id=next_id, candidate=ci, action=cands[ci].action,
                                       description=cands[ci].description, rank=rank,
                                       prior=round(1.0 - rank / (len(order) + 1), 6)))
            parent[next_id] = node
            next_id += 1
        batch.append(E.ChildrenCreated(parent_id=node, children=children))
        chosen = children[0].node_id
        ok = rng.random() >= p_fail
        batch.append(E.NodeExpanded(node_id=chosen, action=children[0].action, ok=ok,
                                    error=None if ok else "device error",
                                    observation=fake_observation(rng) if ok else None,
                                    cost=E.EnvironmentCost(steps=1 + rng.randrange(3), restores=1)))
        if ok:
            u = rng.random()
            status = "success" if u < p_success else "failure" if u < p_success + 0.1 else "intermediate"
            reward = 1.0 if status == "success" else 0.0 if status == "failure" else rng.random()
            batch.append(E.NodeJudged(
                node_id=chosen, status=status, reward=reward,
                outcome=E.OutcomeJudgment(status=status, backend="synthetic"),
                process=E.ProcessJudgmentRecord(logit_valid=reward, logit_invalid=0.0, reward=reward)
                if status == "intermediate" else None))
            if status == "intermediate":
                frontier.append(chosen)
            elif status == "success":
                successes.append(chosen)
        else:
            reward = 0.0
        batch.append(E.Backpropagated(node_id=chosen, reward=reward, path=path + [chosen]))
        rest = [c.node_id for c in children[1:]]
        if rest:
            unexpanded.setdefault(node, []).extend(rest)
        yield batch
    if finish:
        best = _path(parent, successes[0]) if successes else [0]
        yield [E.TreeFinished(outcome="success" if successes else "budget", success_nodes=successes,
                              best_path=best, totals={"iterations": float(iterations)})]


def _path(parent: dict[int, int | None], node: int) -> list[int]:
    out = []
    cur: int | None = node
    while cur is not None:
        out.append(cur)
        cur = parent[cur]
    return out[::-1]


def recorded(stream_id: str, batches: list[list[E.Event]], first_seq: int = 1) -> list[E.RecordedEvent]:
    """The batches as the store would return them (for folding without a database)."""
    out, seq, version = [], first_seq, 1
    for b in batches:
        for ev in b:
            out.append(E.RecordedEvent(seq, ev.event_id, stream_id, version, ev.TYPE, ev.payload()))
            seq += 1
            version += 1
    return out
