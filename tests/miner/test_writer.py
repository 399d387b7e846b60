"""The pool's writer in a process of its own (m2store.writer.WriterProcess): the store is handed
over and taken back caught up; the store's errors cross the pipe as themselves; a writer
process that dies is one clear error and leaves whole batches only.  (The event log's
contract over it: tests/contracts/test_event_log.py; pooled runs: tests/miner/test_pool.py.)"""

from __future__ import annotations

import os
import random
import signal
import threading

import pytest

from m2core.errors import StoreError
from m2store import ConcurrencyConflict, InvalidEvent, Store
from m2store.projections import verify
from m2store.synthetic import tree_batches
from m2store.writer import WriterProcess


def test_the_store_is_handed_over_for_the_run_and_taken_back_caught_up(store_dir):
    batches = list(tree_batches(random.Random(3), 6, finish=True))
    with Store.open(store_dir, durable=False) as store:
        v = store.append("t-a", 0, batches[0]).version
        writer = WriterProcess(store)
        assert store.stream_version("t-a") == v  # nothing is handed over before the first request
        for b in batches[1:4]:
            v = writer.append("t-a", v, b, "r-1")[0].version
        with pytest.raises(StoreError, match="handed to the pool's writer process"):
            store.events("t-a")
        assert writer.stream_version("t-a") == v and writer.appends == 3 and writer.seconds > 0
        assert [e.version for e in writer.events("t-a")] == list(range(1, v + 1))
        writer.close()
        writer.close()  # twice is once
        assert store.stream_version("t-a") == v  # caught up with what the process appended
        for b in batches[4:]:
            v = store.append("t-a", v, b).version
        assert [e.version for e in store.events("t-a")] == list(range(1, v + 1))
        assert store.fold("t-a").finished and verify(store).ok
        with pytest.raises(StoreError, match="closed"):
            writer.append("t-a", v, batches[0], None)


def test_a_writer_never_used_starts_nothing_and_closes(store_dir):
    with Store.open(store_dir, durable=False) as store:
        writer = WriterProcess(store)
        writer.close()
        assert store.stream_version("t") == 0


def test_the_stores_errors_cross_the_pipe_as_themselves(store_dir):
    batches = list(tree_batches(random.Random(4), 2))
    with Store.open(store_dir, durable=False) as store:
        writer = WriterProcess(store)
        try:
            writer.append("t-b", 0, batches[0], None)
            with pytest.raises(ConcurrencyConflict) as conflict:
                writer.append("t-b", 0, batches[1], None)
            assert (conflict.value.stream_id, conflict.value.expected) == ("t-b", 0)
            dup = [batches[1][0], batches[1][0]]  # one event id twice
            with pytest.raises(InvalidEvent, match="nothing was written"):
                writer.append("t-b", len(batches[0]), dup, None)
            with pytest.raises(ValueError, match="not one of the store's reading methods"):
                writer.read("append", "t-b")
            assert writer.stream_version("t-b") == len(batches[0])  # still serving after the errors
        finally:
            writer.close()


def test_many_threads_append_through_one_process_each_tree_in_order(store_dir):
    trees = {f"t-{i}": list(tree_batches(random.Random(10 + i), 4, finish=True)) for i in range(6)}
    with Store.open(store_dir, durable=False) as store:
        writer = WriterProcess(store)

        def mine(tid):
            v = 0
            for b in trees[tid]:
                v = writer.append(tid, v, b, None)[0].version

        threads = [threading.Thread(target=mine, args=(tid,)) for tid in trees]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        writer.close()
        for tid, batches in trees.items():
            assert [e.event_id for e in store.events(tid)] == [ev.event_id for b in batches for ev in b]
        assert store.last_seq == sum(len(b) for bs in trees.values() for b in bs)


def test_a_writer_process_that_dies_is_one_clear_error_and_leaves_whole_batches(store_dir):
    batches = list(tree_batches(random.Random(5), 4))
    with Store.open(store_dir, durable=False) as store:
        writer = WriterProcess(store)
        v = writer.append("t-c", 0, batches[0], None)[0].version
        os.kill(writer._proc.pid, signal.SIGKILL)
        writer._proc.wait(10)
        with pytest.raises(StoreError, match=r"writer process is gone \(signal 9\).*--resume continues"):
            writer.append("t-c", v, batches[1], None)
        writer.close()
        assert store.stream_version("t-c") == v and verify(store).ok
