"""A folded tree holds typed actions: each node's action is the :class:`m2core.actions.Action`
its ``children_created`` entry's JSON holds, decoded once by the reducer, while the log,
the projection tables and the views keep the JSON."""

from __future__ import annotations

import json
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from m2core.actions import Action, action_from_json
from m2store import Store
from m2store import events as E
from m2store.projections import load_state, refresh, verify
from m2store.reducer import InvalidStream, TreeState, commit, fold
from m2store.synthetic import fake_observation, recorded, tree_batches
from tests.test_actions import actions


def _batches(acts: list[Action], seed: int) -> list[list[E.Event]]:
    """A tree whose root gets one child per action, the first executed and judged, then a
    synthetic search's iterations below them."""
    rng = random.Random(seed)
    start = [E.TreeStarted(intent="typed actions", task={"task_id": "t"}, root=fake_observation(rng))]
    kids = [E.NewChild(node_id=i, candidate=i - 1, action=a.to_args(), description=f"step {i}", rank=i - 1,
                       prior=1.0 / i) for i, a in enumerate(acts, 1)]
    first = [E.NodeSelected(node_id=0, path=[0]), E.ChildrenCreated(parent_id=0, children=kids),
             E.NodeExpanded(node_id=1, action=acts[0].to_args(), observation=fake_observation(rng)),
             E.NodeJudged(node_id=1, status="intermediate", reward=0.5),
             E.Backpropagated(node_id=1, reward=0.5, path=[0, 1])]
    return [start, first, [E.TreeFinished(outcome="budget", best_path=[0, 1])]]


def _entries(events) -> dict[int, dict]:
    """Each created node's ``children_created`` entry, as the log holds it."""
    return {c["node_id"]: c for ev in events if ev.type == "children_created" for c in ev.payload["children"]}


def _assert_typed(state: TreeState, entries: dict[int, dict]) -> None:
    assert set(entries) == set(state.nodes) - {0}
    assert state.nodes[0].action is None
    for nid, c in entries.items():
        got = state.nodes[nid].action
        assert type(got) is Action
        assert got == action_from_json(c["action"])
        assert got.to_args() == c["action"]  # the JSON form is the log's, unchanged


@settings(max_examples=60, deadline=None)
@given(st.lists(actions, min_size=1, max_size=9), st.integers(0, 2**32), st.integers(0, 30))
def test_a_fold_holds_the_action_of_each_entry_typed(acts, seed, iterations):
    events = recorded("t", _batches(acts, seed))
    _assert_typed(fold(events, "t"), _entries(events))
    synthetic = recorded("s", list(tree_batches(random.Random(seed), iterations, k=4)))
    _assert_typed(fold(synthetic, "s"), _entries(synthetic))


@settings(max_examples=20, deadline=None)
@given(st.lists(actions, min_size=1, max_size=9), st.integers(0, 2**32))
def test_the_live_fold_the_logs_and_the_projections_agree(tmp_path_factory, acts, seed):
    store = Store.open(tmp_path_factory.mktemp("s") / "store", durable=False)
    try:
        live, version, seq = TreeState("t"), 0, 1
        for batch in _batches(acts, seed):
            version = store.append("t", version, batch).version
            commit(live, seq, batch)  # folded as committed: the typed events, no round trip
            seq += len(batch)
        events = store.events("t")
        entries = _entries(events)
        logged = fold(events, "t")
        _assert_typed(live, entries)
        _assert_typed(logged, entries)
        refresh(store)
        _assert_typed(load_state(store, "t"), entries)
        rows = dict(store.con.execute("SELECT node_id, action FROM proj_nodes WHERE tree_id = 't'").fetchall())
        assert rows.pop(0) is None
        assert {nid: json.loads(a) for nid, a in rows.items()} == {nid: c["action"] for nid, c in entries.items()}
        assert verify(store).ok
    finally:
        store.close()


def test_an_entry_whose_action_is_not_an_action_is_refused():
    start = E.TreeStarted(intent="x", root=fake_observation(random.Random(0)))
    bad = E.ChildrenCreated(parent_id=0, children=[
        E.NewChild(node_id=1, candidate=0, action={"action": "fly", "to": [1, 2]}, rank=0, prior=0.5)])
    with pytest.raises(InvalidStream, match="node 1: unknown action type 'fly'"):
        fold(recorded("t", [[start], [bad]]), "t")
