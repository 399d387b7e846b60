"""A full disk (issue 25): one line that names the directory and the space a write needs, every
committed iteration kept, read-only commands that work on the full disk, and ``m2 mine
--resume`` that continues once space is freed.

The disk fills for real on a small tmpfs the test mounts (root, and a kernel that lets it);
where it may not mount, those tests skip and the injected ones below still run: the same
errors raised at the write calls (a blob's file, DuckDB's commit)."""

from __future__ import annotations

import errno
import json
import os
import random
import subprocess
import sys
from pathlib import Path

import duckdb
import pytest

from m2store import Store
from m2store.errors import StoreFull, is_disk_full
from m2store.projections import verify
from m2store.synthetic import tree_batches

TREE = "t-" + "0" * 16


@pytest.fixture
def small_fs(tmp_path):
    """mount(size) -> a directory on a tmpfs of that size (unmounted at the end)."""
    mounted: list[Path] = []

    def mount(size: str) -> Path:
        if os.geteuid() != 0:
            pytest.skip("mounting a small file system needs root")
        where = tmp_path / f"fs{len(mounted)}"
        where.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
        mounted.append(where)
        return where

    yield mount
    for where in mounted:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def fill(path: Path) -> Path:
    """Write zeros to ``path`` until the file system is full, to the last byte."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    try:
        for chunk in (1 << 16, 4096, 512, 1):
            try:
                while True:
                    os.write(fd, b"\0" * chunk)
            except OSError as err:
                assert err.errno == errno.ENOSPC, err
    finally:
        os.close(fd)
    return path


def _batches(n: int = 30) -> list:
    return list(tree_batches(random.Random(1), n))


def _append_until(store: Store, batches: list, version: int = 0) -> tuple[int, int]:
    """Append batches in order until one raises StoreFull: (the version reached, the batches appended)."""
    for i, b in enumerate(batches):
        try:
            version = store.append(TREE, version, b).version
        except StoreFull:
            return version, i
    return version, len(batches)


def m2(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "m2", *args], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, env={**os.environ, "OMP_NUM_THREADS": "1"})


# -- the disk fills for real -------------------------------------------------------------------


def test_a_blob_write_on_a_full_disk_is_one_error_and_leaves_nothing(small_fs):
    root = small_fs("4m")
    with Store.open(root / "s") as store:
        fill(root / "filler")
        data = random.Random(2).randbytes(200_000)
        with pytest.raises(StoreFull, match=r"disk full: .*/s/blobs has .* free and a blob needs about 195\.3 KiB"):
            store.put_blob(data)
        assert not [p for p in (root / "s" / "blobs").rglob("*") if p.is_file()]  # no temporary file, no blob
        (root / "filler").unlink()
        digest = store.put_blob(data)
        assert store.get_blob(digest) == data


@pytest.mark.parametrize("where", ["wal", "checkpoint"])
def test_a_commit_on_a_full_disk_writes_nothing_and_the_store_goes_on(small_fs, where):
    """The disk fills while DuckDB writes the commit to its WAL, or while the commit's
    checkpoint writes the database file (a 1 KB threshold checkpoints every commit)."""
    root = small_fs("8m")
    batches = _batches()
    with Store.open(root / "s") as store:
        if where == "checkpoint":
            store.con.execute("SET checkpoint_threshold = '1KB'")
        version, _ = _append_until(store, batches[:10])
        committed = store.last_seq
        fill(root / "filler")
        with pytest.raises(StoreFull, match=r"disk full: .*/s has .* free and this iteration's events needs about"):
            _append_until_error(store, batches[10:], version)
    (root / "filler").unlink()
    with Store.open(root / "s") as store:  # reopened once space is freed: every committed batch, nothing more
        assert store.last_seq == committed and store.stream_version(TREE) == version
        version, appended = _append_until(store, batches[10:], version)
        assert appended == len(batches) - 10
        assert verify(store).ok


def _append_until_error(store: Store, batches: list, version: int) -> None:
    for b in batches:
        version = store.append(TREE, version, b).version


@pytest.mark.slow
@pytest.mark.parametrize("devices", [None, 2])
def test_mining_into_a_full_disk_ends_with_one_line_reads_work_and_resume_finishes(small_fs, devices):
    """Alone, and on a pool (whose writer process meets the full disk)."""
    root = small_fs("4m")
    store = root / "s"
    pool = ("--devices", str(devices)) if devices else ()
    done = m2("mine", "--store", str(store), "--tasks", "3", "--iterations", "40", *pool)
    assert done.returncode == 1, done.stdout + done.stderr
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith(f"m2: disk full: {store}") and "m2 mine --resume continues" in line, done.stderr
    assert "Traceback" not in done.stderr
    # every read-only command works on the full disk (a snapshot in TMPDIR, the projections refreshed there)
    counted = m2("sql", "SELECT count(*) AS n FROM events WHERE type = 'backpropagated'", "--json",
                 "--store", str(store))
    assert counted.returncode == 0, counted.stderr
    iterations = int(json.loads(counted.stdout)[0]["n"])
    assert iterations >= 1
    for args in (("trees",), ("db", "verify")):
        read = m2(*args, "--store", str(store))
        assert read.returncode == 0, (args, read.stderr)
        assert "full disk" in read.stderr
    # space freed: the run continues and finishes, keeping every iteration it had
    subprocess.run(["mount", "-o", "remount,size=256m", str(root)], check=True)
    resumed = m2("mine", "--resume", "--store", str(store))
    assert resumed.returncode == 0, resumed.stderr
    finished = m2("sql", "SELECT count(*) AS n FROM events WHERE type = 'tree_finished'", "--json",
                  "--store", str(store))
    assert int(json.loads(finished.stdout)[0]["n"]) == 3
    with Store.open(store, create=False) as s:
        assert verify(s).ok
        assert s.sql("SELECT count(*) FROM events WHERE type = 'backpropagated'")[1][0][0] >= iterations


# -- the same errors, injected at the write calls (runs anywhere) --------------------------------


def test_an_injected_enospc_at_a_blob_write_is_store_full(tmp_path, monkeypatch):
    import m2store.blobs as blobs

    real_open = open

    def full_open(path, mode="r", *a, **kw):
        if "w" in mode and ".tmp" in str(path):
            f = real_open(path, mode, *a, **kw)
            f.close()
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real_open(path, mode, *a, **kw)

    with Store.open(tmp_path / "s", durable=False) as store:
        monkeypatch.setattr(blobs, "open", full_open, raising=False)
        with pytest.raises(StoreFull, match="a blob needs about 1.0 KiB"):
            store.put_blob(b"x" * 1024)
        assert not [p for p in (tmp_path / "s" / "blobs").rglob("*") if p.is_file()]
        monkeypatch.undo()
        assert store.get_blob(store.put_blob(b"x" * 1024)) == b"x" * 1024


def test_an_injected_disk_full_at_the_commit_is_store_full_and_writes_nothing(tmp_path):
    batches = _batches(5)
    with Store.open(tmp_path / "s", durable=False) as store:
        version, _ = _append_until(store, batches[:3])
        before = store.last_seq
        real = store.con

        class FullDisk:
            def __getattr__(self, name):
                return getattr(real, name)

            def execute(self, query, *args):
                if query.lstrip().upper().startswith("INSERT"):
                    raise duckdb.IOException('Could not write file "m2.duckdb.wal": No space left on device')
                return real.execute(query, *args)

        store.con = FullDisk()
        with pytest.raises(StoreFull):
            store.append(TREE, version, batches[3])
        store.con = real
        assert store.last_seq == before and store.stream_version(TREE) == version
        assert store.append(TREE, version, batches[3]).version > version


def test_is_disk_full_reads_the_chain_of_errors():
    try:
        try:
            raise duckdb.TransactionException('Failed to commit: Could not write file "x": No space left on device')
        except duckdb.Error:
            raise duckdb.TransactionException("cannot rollback - no transaction is active")
    except duckdb.Error as err:
        assert is_disk_full(err)
    assert is_disk_full(OSError(errno.ENOSPC, "full"))
    assert not is_disk_full(OSError(errno.EACCES, "denied"))
    assert not is_disk_full(ValueError("something else"))
