"""What only the DuckDB store does on append and read (the contract every log a session appends
through passes is tests/contracts/test_event_log.py)."""

import random
import uuid

import pytest

from m2store import ConcurrencyConflict, InvalidEvent, Store, StoreError
from m2store import events as E
from m2store import store as store_module
from m2store.synthetic import fake_observation, tree_batches


def _count(store):
    return store.con.execute("SELECT count(*) FROM events").fetchone()[0]


def test_a_retried_batch_is_recognised_after_a_restart(store_dir):
    """The writer has forgotten everything: the log itself tells a retry from a conflict."""
    batches = list(tree_batches(random.Random(4), 3))
    with Store.open(store_dir, durable=False) as store:
        first = store.append("t", 0, batches[0])
        store.append("t", first.version, batches[1])
    with Store.open(store_dir, durable=False) as store:
        assert store.append("t", first.version, batches[1]).duplicate
        other = [ev.model_copy(update={"event_id": uuid.uuid4()}) for ev in batches[1]]
        with pytest.raises(ConcurrencyConflict):
            store.append("t", first.version, other)
        assert _count(store) == len(batches[0]) + len(batches[1])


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
                "INSERT INTO events VALUES (1, uuid(), 's', 1, 'test_renamed', 1, '{\"old_name\": \"x\"}', "
                "now(), NULL)")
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


@pytest.mark.parametrize("size", [1, store_module._VALUES_MAX, store_module._VALUES_MAX + 1])
def test_small_and_bulk_batches_store_the_same_rows(store_dir, size):
    """A batch up to _VALUES_MAX events is one INSERT ... VALUES, a larger one an Arrow scan:
    both give the same columns and types, read back as the events appended; a clash in
    either rolls the whole batch back."""
    events = [ev for b in tree_batches(random.Random(8), 60) for ev in b][:size]
    assert len(events) == size
    with Store.open(store_dir, durable=False) as store:
        store.append("t", 0, events, run_id="r-1")
        rows = store.con.execute(
            "SELECT seq, version, typeof(event_id), typeof(payload), typeof(recorded_at), run_id FROM events "
            "ORDER BY seq").fetchall()
        assert [r[:2] for r in rows] == [(i + 1, i + 1) for i in range(size)]
        assert {r[2:] for r in rows} == {("UUID", "JSON", "TIMESTAMP WITH TIME ZONE", "r-1")}
        assert [ev.typed() for ev in store.events("t")] == events
        clash = [ev.model_copy(update={"event_id": uuid.uuid4()}) for ev in events]
        clash[-1] = clash[-1].model_copy(update={"event_id": events[0].event_id})
        with pytest.raises(InvalidEvent, match="nothing was written"):
            store.append("u", 0, clash)
        assert _count(store) == size and store.stream_version("u") == 0
