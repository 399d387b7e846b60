"""The event log's contract, passed by everything a mining session appends through: the store
itself (a real DuckDB file), the pool's writer (one thread owns the store, or a process of its
own, to which the store is handed over), and a Ray actor's outbox (each batch a message,
committed by the driver as ``RayDevicePool`` commits it).

A session needs of its log exactly ``append(stream, expected_version, events, *, run_id)``
and ``blobs.put`` / ``blobs.get``; what was appended is read back from the store."""

from __future__ import annotations

import random
import uuid
from dataclasses import dataclass
from typing import Any, Callable

import pytest

from m2store import ConcurrencyConflict, InvalidEvent, Store
from m2store import events as E
from m2store.blobs import sha256
from m2store.reducer import fold
from m2store.synthetic import recorded, tree_batches
from m2store.writer import Writer, WriterProcess, WriterView
from miner.ray_engine import _ActorBlobs, _Outbox, commit_batch


class DeliveredOutbox:
    """An actor's outbox with the driver at the other end: each append leaves as one message
    and is committed at once, as the driver's loop commits it."""

    def __init__(self, store: Store) -> None:
        self.writer = Writer(store)
        self.outbox = _Outbox(_ActorBlobs(str(store.blobs.root)))
        self.blobs = self.outbox.blobs

    def append(self, stream_id, expected_version, events, *, run_id=None):
        result = self.outbox.append(stream_id, expected_version, events, run_id=run_id)
        commit_batch(self.writer, self.outbox.out.get_nowait(), run_id)
        return result

    def close(self) -> None:
        self.writer.close()


@dataclass
class Log:
    log: Any  # what the session appends through
    store: Store  # where it lands
    close: Callable[[], None] = lambda: None


def _duckdb(store):
    return Log(store, store)


def _pool_writer(store):
    writer = Writer(store)
    return Log(WriterView(writer), store, writer.close)


class _ReadsThroughWriter:
    """The store as the parent process reads it while a writer process holds it."""

    def __init__(self, writer: WriterProcess) -> None:
        self.writer = writer

    def __getattr__(self, name):
        return lambda *a, **kw: self.writer.read(name, *a, **kw)

    def fold(self, tree_id):
        return fold(self.writer.events(tree_id), tree_id)

    def get_blob(self, digest):
        return self.writer.store.blobs.get(digest)


def _pool_writer_process(store):
    writer = WriterProcess(store)
    return Log(WriterView(writer), _ReadsThroughWriter(writer), writer.close)


def _ray_outbox(store):
    box = DeliveredOutbox(store)
    return Log(box, store, box.close)


@pytest.fixture(params=[_duckdb, _pool_writer, _pool_writer_process, _ray_outbox],
                ids=["duckdb", "pool-writer", "pool-writer-process", "ray-outbox"])
def log(request, store_dir):
    with Store.open(store_dir, durable=False) as store:
        made = request.param(store)
        try:
            yield made
        finally:
            made.close()


def _count(store: Store) -> int:
    return store.sql("SELECT count(*) FROM events")[1][0][0]


def test_events_come_back_in_order_with_global_seq(log):
    a = list(tree_batches(random.Random(1), 5))
    b = list(tree_batches(random.Random(2), 5))
    va = vb = 0
    for x, y in zip(a, b):  # interleave two streams
        got = log.log.append("a", va, x)
        assert got.version == va + len(x)
        va = got.version
        vb = log.log.append("b", vb, y).version
    ev_a = log.store.events("a")
    assert [e.version for e in ev_a] == list(range(1, len(ev_a) + 1))
    assert [e.event_id for e in ev_a] == [ev.event_id for batch in a for ev in batch]
    everything = log.store.events_since(0)
    assert [e.seq for e in everything] == list(range(1, len(everything) + 1))
    middle = everything[len(everything) // 2].seq
    assert [e.seq for e in log.store.events_since(middle)] == list(range(middle + 1, len(everything) + 1))
    until = log.store.events("a", until_seq=middle)
    assert until and all(e.seq <= middle for e in until)
    # the store's fold equals the fold of the batches as written
    mem = fold(recorded("a", a), "a")
    got = log.store.fold("a")
    assert {i: (n.q, n.n) for i, n in got.nodes.items()} == {i: (n.q, n.n) for i, n in mem.nodes.items()}


def test_stale_expected_version_raises_and_writes_nothing(log):
    batches = list(tree_batches(random.Random(3), 3))
    log.log.append("t", 0, batches[0])
    before = _count(log.store)
    with pytest.raises(ConcurrencyConflict) as err:
        log.log.append("t", 0, batches[1])
    assert err.value.expected == 0 and err.value.actual == 1
    assert _count(log.store) == before
    with pytest.raises(ConcurrencyConflict):
        log.log.append("t", 5, batches[1])  # ahead of the stream is stale too
    assert _count(log.store) == before
    assert log.log.append("t", 1, batches[1]).version == 1 + len(batches[1])  # the right version still appends


def test_retrying_a_committed_batch_is_a_no_op(log):
    batches = list(tree_batches(random.Random(4), 3))
    first = log.log.append("t", 0, batches[0])
    log.log.append("t", first.version, batches[1])
    log.log.append("t", first.version, batches[1])  # the same events, same ids
    assert _count(log.store) == len(batches[0]) + len(batches[1])
    # the same position with different events is a conflict, not a retry
    other = [ev.model_copy(update={"event_id": uuid.uuid4()}) for ev in batches[1]]
    with pytest.raises(ConcurrencyConflict):
        log.log.append("t", first.version, other)
    assert _count(log.store) == len(batches[0]) + len(batches[1])


def test_a_batch_with_an_invalid_event_writes_nothing(log):
    start = tree_batches(random.Random(5), 1)
    log.log.append("t", 0, next(start))
    with pytest.raises(InvalidEvent, match="reward"):
        log.log.append("t", 1, [E.NodeSelected(node_id=0, path=[0]),
                                ("node_judged", {"node_id": 0, "status": "success", "reward": 7})])
    with pytest.raises(InvalidEvent, match="unknown event type"):
        log.log.append("t", 1, [("no_such_event", {})])
    assert _count(log.store) == 1
    assert log.store.stream_version("t") == 1


def test_blobs_are_content_addressed_and_in_the_store_once_an_event_names_them(log):
    data = random.Random(6).randbytes(5000)
    digest = log.log.blobs.put(data)
    assert digest == sha256(data) and log.log.blobs.get(digest) == data
    assert log.log.blobs.put(data) == digest  # the same bytes, the same name
    batch = next(tree_batches(random.Random(7), 0))
    start = batch[0]
    root = start.root.model_copy(update={"screenshot": digest})
    log.log.append("t", 0, [start.model_copy(update={"root": root})])
    (ev,) = log.store.events("t")
    assert log.store.get_blob(ev.payload["root"]["screenshot"]) == data
