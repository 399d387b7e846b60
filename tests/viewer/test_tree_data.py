"""What the tree page shows comes from the one reducer: the replay frames rebuild exactly the
fold at every event, and the node details are the events' own facts."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from m2store.reducer import fold
from m2store.synthetic import recorded, tree_batches
from viewer.tree import frames, node_details, records, replay_frames, state_at, tree_payload


def _events(seed: int, iterations: int):
    return recorded("t-prop", list(tree_batches(random.Random(seed), iterations, p_success=0.1)))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), iterations=st.integers(1, 40), data=st.data())
def test_replaying_frames_gives_the_fold_at_every_version(seed, iterations, data):
    events = _events(seed, iterations)
    fs = frames("t-prop", events)
    assert len(fs) == len(events)
    versions = data.draw(st.lists(st.integers(1, len(events)), min_size=1, max_size=6)) + [len(events)]
    for v in versions:
        want = tree_payload(fold(events[:v], "t-prop"))
        got = replay_frames(fs, v)
        assert got["nodes"] == want["nodes"], f"nodes differ after {v} events"
        assert got["marks"] == want["marks"]
        assert {k: got["tree"][k] for k in got["tree"]} == {k: want["tree"][k] for k in got["tree"]}


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), iterations=st.integers(1, 30), data=st.data())
def test_the_state_endpoint_folds_up_to_the_version(seed, iterations, data):
    events = _events(seed, iterations)
    v = data.draw(st.integers(1, len(events)))
    out = state_at("t-prop", events, v)
    want = tree_payload(fold(events[:v], "t-prop"))
    assert out["nodes"] == want["nodes"]
    assert records(state_at("t-prop", events, v, columnar=True)["nodes"]) == want["nodes"]
    assert out["event"]["version"] == v and out["event"]["seq"] == events[v - 1].seq


def test_node_details_hold_each_nodes_facts():
    events = _events(5, 30)
    details = node_details(events)
    state = fold(events, "t-prop")
    assert set(details) == set(state.nodes)
    for ev in events:
        p = ev.payload
        if ev.type == "candidates_proposed":
            assert details[p["node_id"]]["proposed"] == p["candidates"]
        if ev.type == "children_created":
            for c in p["children"]:
                assert details[c["node_id"]]["created"]["parent"] == p["parent_id"]
                assert details[c["node_id"]]["created"]["candidate"] == c["candidate"]
        if ev.type == "node_judged":  # every fact of the judgment, prepared beside the reducer
            assert {k: v for k, v in p.items() if k != "node_id"} in details[p["node_id"]]["judged"]
        if ev.type == "node_expanded":
            assert details[p["node_id"]]["expanded"]["cost"] == p["cost"]
    backprops = {}
    for ev in events:
        if ev.type == "backpropagated":
            backprops[ev.payload["node_id"]] = backprops.get(ev.payload["node_id"], 0) + 1
    assert {nid: d["backpropagated"] for nid, d in details.items() if d["backpropagated"]} == backprops
    for nid, node in state.nodes.items():
        assert len(details[nid]["children"]) == len(node.children)
        assert node_details(events, only=nid) == {nid: details[nid]}  # one node's facts alone


def test_an_errored_tree_shows_why_it_ended():
    from m2store import events as E

    batches = list(tree_batches(random.Random(3), 4, finish=False))
    batches.append([E.TreeErrored(kind="AssertionError", message="frame is None <b>", where="phone.py:200 in _build",
                                  phase="execute", node_id=1, iterations=4, traceback="ab" * 32)])
    tree = tree_payload(fold(recorded("t-err", batches), "t-err"))["tree"]
    assert tree["outcome"] == "errored" and tree["finished"]
    assert tree["error"] == {"kind": "AssertionError", "message": "frame is None <b>",
                             "where": "phone.py:200 in _build", "phase": "execute", "node_id": 1}


def test_a_recycled_path_is_marked_and_replayed():
    """The marks the page draws for recycling come from the recycler's reducer, in the
    served payload and in m2 view's frames alike."""
    from m2store import events as E
    from recycler import events as R

    batches = list(tree_batches(random.Random(11), 30, p_success=0.0))
    tree = fold(recorded("t-rec", batches), "t-rec")
    deep = max((n for n in tree.nodes.values() if n.expanded and n.node_id != 0), key=lambda n: (n.depth, n.node_id))
    path = tree.path_to(deep.node_id)
    batches.append([R.RecycleFiltered(node_id=deep.node_id, path=path, score=0.9, threshold=0.5, passed=True),
                    R.RecycledIntentGenerated(node_id=deep.node_id, intent="Pin <b>the</b> note"),
                    R.TrajectoryRecycled(node_id=deep.node_id, intent="Pin <b>the</b> note",
                                         judgment=E.OutcomeJudgment(status="success"))])
    events = recorded("t-rec", batches)
    payload = tree_payload(R.fold(events))
    assert deep.depth >= 2 and payload["marks"]["recycled_path"] == sorted(path)
    assert payload["marks"]["success_path"] == []
    end = next(r for r in payload["nodes"] if r["id"] == deep.node_id)
    assert (end["recycle_stage"], end["recycled_intent"]) == ("recycled", "Pin <b>the</b> note")
    assert replay_frames(frames("t-rec", events), len(events))["marks"] == payload["marks"]
    assert replay_frames(frames("t-rec", events), len(events) - 1)["marks"]["recycled_path"] == []
