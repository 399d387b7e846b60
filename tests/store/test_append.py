"""The append contract on a real DuckDB file."""

import random
import uuid

import pytest

from m2store import ConcurrencyConflict, InvalidEvent, Store, StoreError
from m2store import events as E
from m2store.reducer import fold
from m2store.synthetic import fake_observation, recorded, tree_batches


def _count(store):
    return store.con.execute("SELECT count(*) FROM events").fetchone()[0]


def test_events_come_back_in_order_with_global_seq(store_dir):
    with Store.open(store_dir, durable=False) as store:
        a = list(tree_batches(random.Random(1), 5))
        b = list(tree_batches(random.Random(2), 5))
        va = vb = 0
        for x, y in zip(a, b):  # interleave two streams
            va = store.append("a", va, x).version
            vb = store.append("b", vb, y).version
        ev_a = store.events("a")
        assert [e.version for e in ev_a] == list(range(1, len(ev_a) + 1))
        assert [e.event_id for e in ev_a] == [ev.event_id for batch in a for ev in batch]
        everything = store.events_since(0)
        assert [e.seq for e in everything] == list(range(1, len(everything) + 1))
        middle = everything[len(everything) // 2].seq
        assert [e.seq for e in store.events_since(middle)] == list(range(middle + 1, len(everything) + 1))
        until = store.events("a", until_seq=middle)
        assert until and all(e.seq <= middle for e in until)
        # the store's fold equals the fold of the batches as written
        mem = fold(recorded("a", a), "a")
        got = store.fold("a")
        assert {i: (n.q, n.n) for i, n in got.nodes.items()} == {i: (n.q, n.n) for i, n in mem.nodes.items()}


def test_stale_expected_version_raises_and_writes_nothing(store_dir):
    with Store.open(store_dir, durable=False) as store:
        batches = list(tree_batches(random.Random(3), 3))
        store.append("t", 0, batches[0])
        before = _count(store)
        with pytest.raises(ConcurrencyConflict) as err:
            store.append("t", 0, batches[1])
        assert err.value.expected == 0 and err.value.actual == 1
        assert _count(store) == before
        with pytest.raises(ConcurrencyConflict):
            store.append("t", 5, batches[1])  # ahead of the stream is stale too
        assert _count(store) == before


def test_retrying_a_committed_batch_is_a_no_op(store_dir):
    with Store.open(store_dir, durable=False) as store:
        batches = list(tree_batches(random.Random(4), 3))
        first = store.append("t", 0, batches[0])
        second = store.append("t", first.version, batches[1])
        again = store.append("t", first.version, batches[1])  # the same events, same ids
        assert again.duplicate and (again.first_seq, again.last_seq) == (second.first_seq, second.last_seq)
        assert _count(store) == len(batches[0]) + len(batches[1])
    # and after a restart, when the writer has forgotten everything
    with Store.open(store_dir, durable=False) as store:
        assert store.append("t", first.version, batches[1]).duplicate
        # the same position with different events is a conflict, not a retry
        other = [ev.model_copy(update={"event_id": uuid.uuid4()}) for ev in batches[1]]
        with pytest.raises(ConcurrencyConflict):
            store.append("t", first.version, other)


def test_a_batch_with_an_invalid_event_writes_nothing(store_dir):
    with Store.open(store_dir, durable=False) as store:
        start = tree_batches(random.Random(5), 1)
        store.append("t", 0, next(start))
        with pytest.raises(InvalidEvent, match="reward"):
            store.append("t", 1, [E.NodeSelected(node_id=0, path=[0]),
                                  ("node_judged", {"node_id": 0, "status": "success", "reward": 7})])
        with pytest.raises(InvalidEvent, match="unknown event type"):
            store.append("t", 1, [("no_such_event", {})])
        assert _count(store) == 1
        assert store.stream_version("t") == 1


def test_an_event_id_reused_at_another_position_rolls_the_batch_back(store_dir):
    with Store.open(store_dir, durable=False) as store:
        obs = fake_observation(random.Random(0))
        start = E.TreeStarted(intent="x", root=obs)
        store.append("t", 0, [start])
        sel = E.NodeSelected(node_id=0, path=[0])
        dup = E.NodeSelected(node_id=0, path=[0], event_id=start.event_id)
        with pytest.raises(InvalidEvent, match="nothing was written"):
            store.append("u", 0, [E.TreeStarted(intent="y", root=obs), sel, dup])
        assert _count(store) == 1 and store.stream_version("u") == 0
        # the writer is still usable afterwards
        assert store.append("u", 0, [E.TreeStarted(intent="y", root=obs)]).version == 1


def test_typed_events_round_trip_through_the_log(store_dir):
    with Store.open(store_dir, durable=False) as store:
        batch = next(tree_batches(random.Random(6), 0))
        store.append("t", 0, batch)
        (ev,) = store.events("t")
        assert ev.typed() == batch[0]


def test_upcasting_hook_turns_old_payloads_into_current_ones(store_dir, monkeypatch):
    """A v1 payload stored before a schema change is read back in the v2 shape."""

    @E.register
    class Renamed(E.Event):
        TYPE = "test_renamed"
        VERSION = 2
        new_name: str

    @E.upcaster("test_renamed", 1)
    def _v1_to_v2(p):
        return {"new_name": p["old_name"]}

    try:
        with Store.open(store_dir, durable=False) as store:
            store.con.execute(
                "INSERT INTO events VALUES (1, uuid(), 's', 1, 'test_renamed', 1, '{\"old_name\": \"x\"}', now(), NULL)")
            (ev,) = store.events("s")
            assert ev.payload == {"new_name": "x"}
            assert ev.typed() == Renamed(new_name="x", event_id=ev.typed().event_id)
    finally:
        E.CATALOG.pop("test_renamed")


def test_read_only_store_refuses_appends(populated):
    store_dir, _ = populated
    with Store.open(store_dir, read_only=True) as store:
        with pytest.raises(StoreError, match="read-only"):
            store.append("x", 0, [])
