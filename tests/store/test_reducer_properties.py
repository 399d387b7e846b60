"""Properties of the one reducer over random valid streams (hypothesis)."""

import math
import random
from collections import defaultdict

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from m2store import events as E
from m2store.reducer import InvalidStream, TreeState, apply, fold
from m2store.synthetic import recorded, tree_batches

streams = st.builds(
    lambda seed, iters, k, pi, pf, ps, fin: recorded(
        "t", list(tree_batches(random.Random(seed), iters, k=k, p_invalid=pi, p_fail=pf, p_success=ps, finish=fin))),
    st.integers(0, 2**32), st.integers(0, 60), st.integers(1, 5),
    st.floats(0, 0.5), st.floats(0, 0.3), st.floats(0, 0.3), st.booleans(),
)


@settings(max_examples=60, deadline=None)
@given(streams, st.data())
def test_fold_of_prefix_then_rest_equals_fold_of_all(events, data):
    cut = data.draw(st.integers(0, len(events)))
    whole = fold(events, "t")
    part = fold(events[:cut], "t") if cut else TreeState("t")
    resumed = fold(events[cut:], "t", state=part) if cut else fold(events, "t")
    assert resumed.version == whole.version == len(events)
    assert {i: (n.q, n.n, n.status, n.parent_id) for i, n in resumed.nodes.items()} == \
           {i: (n.q, n.n, n.status, n.parent_id) for i, n in whole.nodes.items()}


@settings(max_examples=60, deadline=None)
@given(streams)
def test_q_is_the_running_mean_of_backpropagated_rewards(events):
    rewards = defaultdict(list)
    for ev in events:
        if ev.type == "backpropagated":
            for nid in ev.payload["path"]:
                rewards[nid].append(ev.payload["reward"])
    state = fold(events, "t")
    for nid, node in state.nodes.items():
        got = rewards.get(nid, [])
        assert node.n == len(got)
        if got:
            assert math.isclose(node.q, sum(got) / len(got), rel_tol=1e-9, abs_tol=1e-12)
        else:
            assert node.q == node.prior
        assert 0.0 <= node.q <= 1.0


@settings(max_examples=60, deadline=None)
@given(streams)
def test_visit_counts_and_structure(events):
    state = TreeState("t")
    last_n = {}
    for ev in events:
        apply(state, ev)
        for nid in state.last_touched:
            n = state.nodes[nid].n
            assert n >= last_n.get(nid, 0), "N never decreases"
            last_n[nid] = n
    for node in state.nodes.values():
        kids = [state.nodes[c] for c in node.children]
        assert all(k.parent_id == node.node_id and k.depth == node.depth + 1 for k in kids)
        assert node.n >= sum(k.n for k in kids)
        assert state.path_to(node.node_id)[0] == 0
    best = state.best_path()
    assert best and best[0] == 0
    assert all(state.nodes[b].parent_id == a for a, b in zip(best, best[1:]))


@settings(max_examples=40, deadline=None)
@given(streams, st.data())
def test_damaged_streams_are_refused(events, data):
    if len(events) < 3:
        return
    i = data.draw(st.integers(1, len(events) - 2))  # not the last: that is a prefix
    skipped = events[:i] + events[i + 1:]
    with pytest.raises(InvalidStream):
        fold(skipped, "t")  # a version gap


def _ev(version, event):
    return E.RecordedEvent(version, event.event_id, "t", version, event.TYPE, event.payload())


def _start():
    from m2store.synthetic import fake_observation
    return _ev(1, E.TreeStarted(intent="x", root=fake_observation(random.Random(0))))


@pytest.mark.parametrize("bad", [
    E.NodeSelected(node_id=5, path=[0, 5]),
    E.NodeExpanded(node_id=3, action={"action": "wait", "time": 1.0}),
    E.NodeJudged(node_id=2, status="success", reward=1.0),
    E.Backpropagated(node_id=0, reward=0.5, path=[1, 0]),
    E.ChildrenCreated(parent_id=9, children=[]),
])
def test_events_about_missing_nodes_are_refused(bad):
    state = fold([_start()], "t")
    with pytest.raises(InvalidStream):
        apply(state, _ev(2, bad))


def test_events_before_the_start_or_after_the_finish_are_refused():
    with pytest.raises(InvalidStream):
        apply(TreeState("t"), _ev(1, E.NodeSelected(node_id=0, path=[0])))
    state = fold([_start(), _ev(2, E.TreeFinished(outcome="budget"))], "t")
    with pytest.raises(InvalidStream):
        apply(state, _ev(3, E.NodeSelected(node_id=0, path=[0])))


def test_paper_update_rule_by_hand():
    """Q_i = (Q_{i-1} N_{i-1} + R_i) / (N_{i-1} + 1), starting from the prior at N = 0."""
    evs = [_start(), _ev(2, E.ChildrenCreated(parent_id=0, children=[
        E.NewChild(node_id=1, candidate=0, action={"action": "wait", "time": 1.0}, rank=0, prior=0.9)]))]
    state = fold(evs, "t")
    assert (state.nodes[1].q, state.nodes[1].n) == (0.9, 0)
    for v, r in enumerate([0.5, 1.0, 0.0], start=3):
        apply(state, _ev(v, E.Backpropagated(node_id=1, reward=r, path=[0, 1])))
    assert state.nodes[1].n == 3 and math.isclose(state.nodes[1].q, 0.5)
    assert state.nodes[0].n == 3 and math.isclose(state.nodes[0].q, 0.5)
