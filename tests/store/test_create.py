"""A new store starts as a copy of an empty database migrated once per process: the same
schema as migrating it in place, its migrations stamped with its own creation."""

from __future__ import annotations

import random
from datetime import datetime, timezone

import duckdb

from m2store import Store
from m2store.store import DB_FILE, _prepare, known_migrations
from m2store.synthetic import tree_batches

_SCHEMA = ("SELECT 'table', table_name, sql FROM duckdb_tables() UNION ALL "
           "SELECT 'view', view_name, sql FROM duckdb_views() WHERE NOT internal UNION ALL "
           "SELECT 'index', index_name, sql FROM duckdb_indexes() ORDER BY 1, 2")


def test_a_new_store_has_the_schema_the_migrations_make(tmp_path):
    con = duckdb.connect(str(tmp_path / "in-place.duckdb"))
    _prepare(con, tmp_path, read_only=False, migrate=True)
    migrated = con.execute(_SCHEMA).fetchall()
    con.close()
    before = datetime.now(timezone.utc)
    with Store.open(tmp_path / "a", durable=False) as a, Store.open(tmp_path / "b") as b:
        assert a.con.execute(_SCHEMA).fetchall() == migrated == b.con.execute(_SCHEMA).fetchall()
        applied = a.applied_migrations()
    assert [(v, n, c) for v, n, c, _ in applied] == [(m.version, m.name, m.checksum) for m in known_migrations()]
    assert all(at >= before for *_, at in applied)
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [DB_FILE]  # nothing left beside it


def test_a_new_store_keeps_what_is_appended(tmp_path):
    v = 0
    with Store.open(tmp_path / "s") as store:
        for batch in tree_batches(random.Random(0), 3):
            v = store.append("t-new", v, batch).version
    with Store.open(tmp_path / "s", read_only=True) as again:
        assert again.stream_version("t-new") == v > 0
        assert again.schema_version == len(known_migrations())
