"""SIGKILL a writer at random moments: every acknowledged batch survives, no partial one does."""

import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from m2store import Store, StoreLocked
from m2store.projections import refresh, verify

WRITER = Path(__file__).with_name("_writer.py")
sys.path.insert(0, str(WRITER.parent))
from _writer import batches_for  # noqa: E402


def _run_and_kill(store_dir, seed, delay):
    proc = subprocess.Popen([sys.executable, str(WRITER), str(store_dir), str(seed)],
                            stdout=subprocess.PIPE, text=True)
    if delay is None:  # let it finish
        out, _ = proc.communicate(timeout=120)
    else:
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        out, _ = proc.communicate(timeout=30)
    acked = {}
    for line in out.splitlines():
        if line.startswith("ack "):
            _, sid, version = line.split()
            acked[sid] = int(version)
    return acked, "done" in out


def _boundaries(batches):
    out, total = {0}, 0
    for b in batches:
        total += len(b)
        out.add(total)
    return out


@pytest.mark.slow
def test_sigkill_loses_no_acknowledged_batch_and_leaves_no_partial_one(tmp_path):
    rng = random.Random(20261213)
    store_dir = tmp_path / "store"
    seed = 7
    expected = batches_for(seed)
    acked_max = {}
    finished = False
    interrupted = 0
    for trial in range(8):
        acked, finished = _run_and_kill(store_dir, seed, rng.uniform(0.4, 1.2))
        interrupted += not finished
        for sid, v in acked.items():
            acked_max[sid] = max(acked_max.get(sid, 0), v)
        with Store.open(store_dir) as store:
            for sid, batches in expected.items():
                v = store.stream_version(sid)
                assert v >= acked_max.get(sid, 0), f"trial {trial}: acknowledged events of {sid} lost"
                assert v in _boundaries(batches), f"trial {trial}: {sid} ends inside a batch (v{v})"
                evs = store.events(sid)
                assert [e.version for e in evs] == list(range(1, v + 1))
                got_ids = [e.event_id for e in evs]
                assert len(set(got_ids)) == len(got_ids)
            refresh(store)
            assert verify(store).ok
        if finished:
            break
    assert interrupted >= 3, "the kills must land while the writer is appending"
    # one more uninterrupted run completes every stream exactly once
    if not finished:
        _acked, finished = _run_and_kill(store_dir, seed, None)
        assert finished
    with Store.open(store_dir) as store:
        for sid, batches in expected.items():
            assert store.stream_version(sid) == sum(len(b) for b in batches)


def test_a_second_writer_gets_one_clear_line_with_the_holders_pid(tmp_path):
    from click.testing import CliRunner

    from m2.cli import cli

    store_dir = tmp_path / "store"
    holder = subprocess.Popen([sys.executable, str(WRITER), str(store_dir), "1", "hold"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        with pytest.raises(StoreLocked) as err:
            Store.open(store_dir)
        assert err.value.pid == holder.pid
        assert f"PID {holder.pid}" in str(err.value)
        result = CliRunner().invoke(cli, ["db", "migrate", "--store", str(store_dir)])
        assert result.exit_code == 1
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "in use" in lines[0] and str(holder.pid) in lines[0]
        # a reader meanwhile reads a snapshot
        result = CliRunner().invoke(cli, ["trees", "--store", str(store_dir)])
        assert result.exit_code == 0, result.output
        assert "snapshot" in result.stderr
    finally:
        holder.kill()
        holder.wait()


def test_reader_snapshot_sees_whole_batches_while_the_writer_runs(tmp_path):
    store_dir = tmp_path / "store"
    seed = 11
    Store.open(store_dir).close()
    proc = subprocess.Popen([sys.executable, str(WRITER), str(store_dir), str(seed)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().startswith("ack ")  # the writer holds the store now
        seen = 0
        for _ in range(3):
            with Store.open(store_dir, snapshot_if_locked=True) as snap:
                if snap.snapshot_dir is None:
                    break  # the writer already finished
                for sid, batches in batches_for(seed).items():
                    assert snap.stream_version(sid) in _boundaries(batches)
                seen += 1
            time.sleep(0.2)
    finally:
        proc.kill()
        proc.wait()
    assert seen >= 1


def test_a_writer_waits_for_a_reader_that_holds_the_store(tmp_path):
    """A read-only command that opened the store while it was free holds it while it runs; a
    miner starting then waits for it (``wait_s``) instead of stopping on "in use", and without
    ``wait_s`` the lock is said at once, in one line."""
    import subprocess
    import sys
    import time

    Store.open(tmp_path / "s").close()
    flag = tmp_path / "holding"
    reader = subprocess.Popen([sys.executable, "-c", (
        "import duckdb, pathlib, sys, time; c = duckdb.connect(sys.argv[1], read_only=True); "
        "pathlib.Path(sys.argv[2]).write_text('1'); time.sleep(2.0); c.close()"),
        str(tmp_path / "s" / "m2.duckdb"), str(flag)])
    try:
        deadline = time.monotonic() + 60
        while not flag.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        with pytest.raises(StoreLocked, match="in use by another m2 process"):
            Store.open(tmp_path / "s")
        with Store.open(tmp_path / "s", wait_s=60) as store:  # the reader lets go: the writer has it
            assert store.last_seq == 0
    finally:
        reader.wait(timeout=60)
