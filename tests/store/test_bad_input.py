"""Bad stores and bad blobs: one clear line, a non-zero exit, nothing modified."""

import hashlib
import random

import pytest
from click.testing import CliRunner

from m2.cli import cli
from m2store import BlobCorrupt, BlobMissing, SchemaTooNew, Store, StoreCorrupt
from m2store import events as E


def _digest_tree(path):
    return {p.relative_to(path).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob("*")) if p.is_file()}


def _one_line_failure(args):
    result = CliRunner().invoke(cli, args)
    assert result.exit_code != 0, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.output
    return lines[0]


@pytest.mark.parametrize("command", [["db", "info"], ["trees"], ["sql", "select 1"], ["db", "verify"]])
def test_a_file_that_is_not_duckdb(tmp_path, command):
    d = tmp_path / "store"
    d.mkdir()
    (d / "m2.duckdb").write_bytes(b"hello, I am a text file, not a database\n" * 10)
    before = _digest_tree(d)
    line = _one_line_failure([*command, "--store", str(d)])
    assert "not a DuckDB database" in line
    assert _digest_tree(d) == before


def test_a_damaged_duckdb_file(populated):
    store_dir, _ = populated
    db = store_dir / "m2.duckdb"
    data = bytearray(db.read_bytes())
    rng = random.Random(0)
    for block in range(1, len(data) // 262144):  # scribble over the start of every data block
        start = block * 262144 + 8
        data[start:start + 4096] = bytes(rng.randrange(256) for _ in range(4096))
    db.write_bytes(bytes(data))
    before = _digest_tree(store_dir)
    line = _one_line_failure(["db", "verify", "--store", str(store_dir)])
    assert "damaged" in line
    assert _digest_tree(store_dir) == before


def test_a_store_from_a_newer_m2_is_refused(populated):
    store_dir, _ = populated
    with Store.open(store_dir) as store:
        store.con.execute("INSERT INTO m2_migrations VALUES (99, 'from_the_future', 'x', now())")
    before = _digest_tree(store_dir)
    with pytest.raises(SchemaTooNew, match="newer"):
        Store.open(store_dir)
    line = _one_line_failure(["trees", "--store", str(store_dir)])
    assert "schema version 99" in line and "upgrade m2" in line
    assert _digest_tree(store_dir) == before


def test_a_duckdb_file_that_is_not_an_m2_store(tmp_path):
    import duckdb

    d = tmp_path / "store"
    d.mkdir()
    con = duckdb.connect(str(d / "m2.duckdb"))
    con.execute("CREATE TABLE something_else (x INTEGER)")
    con.close()
    before = _digest_tree(d)
    with pytest.raises(StoreCorrupt, match="not an m2 store"):
        Store.open(d)
    assert _digest_tree(d) == before


def test_no_store_there(tmp_path):
    line = _one_line_failure(["trees", "--store", str(tmp_path / "nothing")])
    assert "no m2 store" in line and "m2 db migrate" in line
    assert not (tmp_path / "nothing").exists()


def _store_with_blob(store_dir):
    store = Store.open(store_dir, durable=False)
    shot = store.put_blob(b"\x89PNG fake screenshot bytes")
    ui = store.put_blob(b"<hierarchy/>")
    obs = E.ObservationRef(screenshot=shot, ui=ui, ui_hash="h", width=1, height=1)
    store.append("t-blob", 0, [E.TreeStarted(intent="x", root=obs)])
    store.close()
    return shot


def test_blobs_are_stored_once_and_verified(store_dir):
    store = Store.open(store_dir, durable=False)
    a = store.put_blob(b"same bytes")
    b = store.put_blob(b"same bytes")
    assert a == b and store.get_blob(a) == b"same bytes"
    assert len([p for p in (store_dir / "blobs").rglob("*") if p.is_file()]) == 1
    store.close()


def test_a_tampered_blob(store_dir):
    shot = _store_with_blob(store_dir)
    path = store_dir / "blobs" / shot[:2] / shot
    path.write_bytes(b"something else")
    with Store.open(store_dir) as store, pytest.raises(BlobCorrupt, match="does not match"):
        store.get_blob(shot)
    before = _digest_tree(store_dir / "blobs")
    line = _one_line_failure(["db", "verify", "--store", str(store_dir)])
    assert "does not match its sha256" in line
    assert _digest_tree(store_dir / "blobs") == before


def test_a_missing_blob(store_dir):
    shot = _store_with_blob(store_dir)
    (store_dir / "blobs" / shot[:2] / shot).unlink()
    with Store.open(store_dir) as store, pytest.raises(BlobMissing, match="missing"):
        store.get_blob(shot)
    line = _one_line_failure(["db", "verify", "--store", str(store_dir)])
    assert "is missing" in line
