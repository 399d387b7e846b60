"""The store: a directory holding the DuckDB event log (``m2.duckdb``) and the blobs.

One writer process per store (DuckDB's own file lock enforces it).  A second process that
opens a store in use gets :class:`StoreLocked` with the holder's PID — or, when it only
reads (``Store.open(..., snapshot_if_locked=True)``, what every read-only ``m2`` command
does), a **snapshot**: the database file and its write-ahead log are copied to a temporary
directory and opened there.  DuckDB replays only whole committed transactions from the
copied log, so a snapshot is a consistent prefix of the log — every iteration the miner has
committed up to that moment, and nothing half-written.  The snapshot is deleted on close.

Appends (:meth:`Store.append`) are one transaction per batch: all events of the batch or
none, global ``seq`` assigned here, the stream's expected version checked first, a retried
batch (same event ids at the same versions) acknowledged without writing anything.

A new store's database is a copy of an empty one that the process migrated once
(:func:`_empty_database`), its migrations stamped with the store's own creation time.
"""

from __future__ import annotations

import contextlib
import functools
import gc
import hashlib
import os
import re
import shutil
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import resources
from pathlib import Path
from typing import Any, Callable, ClassVar, Iterator, NamedTuple, Sequence

import duckdb
import orjson
import pyarrow as pa

from m2store import events as catalog
from m2store.blobs import BlobStore
from m2store.errors import (
    ConcurrencyConflict,
    InvalidEvent,
    SchemaOutdated,
    SchemaTooNew,
    StoreCorrupt,
    StoreError,
    StoreFull,
    StoreLocked,
    StoreNotFound,
    UnknownTree,
    is_disk_full,
)
from m2store.events import Event, RecordedEvent
from m2store.reducer import TreeState, fold

DB_FILE = "m2.duckdb"
BLOB_DIR = "blobs"
DEFAULT_STORE = "m2data"
_DUCKDB_MAGIC = b"DUCK"
_PID = re.compile(r"PID (\d+)")

# event ids and timestamps come out as text / epoch microseconds: DuckDB's own conversion to
# Python objects costs more than reading the rest of the row
_SELECT = (
    "SELECT seq, CAST(event_id AS VARCHAR), stream_id, version, type, schema_version, payload, "
    "epoch_us(recorded_at), run_id FROM events"
)


@dataclass(frozen=True)
class Migration:
    version: int
    name: str
    sql: str

    @property
    def checksum(self) -> str:
        """The sha256 hex digest of the migration's SQL, recorded when it is applied."""
        return hashlib.sha256(self.sql.encode()).hexdigest()


def known_migrations() -> list[Migration]:
    """The numbered SQL files shipped in the ``migrations`` package, in order."""
    found = []
    for entry in resources.files("migrations").iterdir():
        m = re.fullmatch(r"(\d+)_(\w+)\.sql", entry.name)
        if m:
            found.append(Migration(int(m.group(1)), m.group(2), entry.read_text(encoding="utf-8")))
    found.sort(key=lambda m: m.version)
    if [m.version for m in found] != list(range(1, len(found) + 1)):
        raise RuntimeError("migrations must be numbered 1, 2, 3, … without gaps")
    return found


@dataclass(frozen=True)
class AppendResult:
    stream_id: str
    first_seq: int
    last_seq: int
    version: int
    duplicate: bool = False  # True: the batch had been committed before; nothing was written


def resolve_store_dir(path: str | os.PathLike[str] | None) -> Path:
    """The store's directory: ``path``, else ``$M2_STORE``, else ``m2data``."""
    return Path(path or os.environ.get("M2_STORE") or DEFAULT_STORE)


class PreparedEvent(NamedTuple):
    """An event as the log stores it, but for its position and time (see :meth:`Store.prepare`)."""

    event_id: str
    type: str
    schema_version: int
    payload: str  # JSON


class PreparedBatch(list):
    """A batch of :class:`PreparedEvent` (a list, so that it pickles as one)."""


class Store:
    """An open store.  Use :meth:`open`; close it (or use ``with``) when done."""

    def __init__(self, root: Path, con: duckdb.DuckDBPyConnection, *, read_only: bool,
                 snapshot_dir: Path | None = None, snapshot_holder: int | None = None,
                 durable: bool = True) -> None:
        self.root = root
        self.con = con
        self.read_only = read_only
        self.durable = durable
        self.snapshot_dir = snapshot_dir
        self.snapshot_holder = snapshot_holder
        self.blobs = BlobStore(root / BLOB_DIR, durable=durable)
        self._lock = threading.RLock()
        self._versions: dict[str, int] = {}
        self._next_seq = self._query_next_seq()
        self.store_seconds = 0.0  # time spent in append, for the miner's accounting
        self.projected_seq = -1  # the seq the projection tables were last brought up to here
        self.projection_cache: dict[str, Any] = {}  # tree -> its projected state, kept by the refresh
        # the connection may write the projection tables: a writable store, or a private snapshot
        self.projects = not read_only or snapshot_dir is not None

    # -- opening -------------------------------------------------------------
    @classmethod
    def open(
        cls,
        path: str | os.PathLike[str] | None = None,
        *,
        create: bool = True,
        read_only: bool = False,
        snapshot_if_locked: bool = False,
        snapshot: bool = False,
        migrate: bool = True,
        durable: bool = True,
        wait_s: float = 0.0,
    ) -> "Store":
        """Open (and, if ``create``, initialise) the store at ``path``.

        ``read_only``: never write (requires the schema to be current).
        ``snapshot_if_locked``: if another process is writing, read a consistent snapshot.
        ``snapshot``: always read a private snapshot, locked or not — for long-lived readers
        (``m2 serve``) that must never hold the file, so that a miner can start at any time.
        ``durable=False`` skips fsync of blobs (benchmarks, throw-away stores).
        ``wait_s``: a writer that finds the file held waits up to this long before it says so: a
        read-only command that found the store free holds it while it runs (``m2 mine`` waits).
        """
        root = resolve_store_dir(path)
        db = root / DB_FILE
        if root.exists() and not root.is_dir():
            raise StoreNotFound(f"{root} is a file, not a store directory; pass --store DIR")
        if not db.exists():
            if not create or read_only or snapshot:
                raise StoreNotFound(
                    f"no m2 store at {root} (no {DB_FILE}); create one with 'm2 db migrate --store {root}' or 'm2 mine'"
                )
            root.mkdir(parents=True, exist_ok=True)
            created = migrate and _create_database(db, durable=durable)
        else:
            _check_header(db)
            created = False
        if snapshot:
            return cls._open_snapshot(root, None, durable=durable)
        try:
            con = _connect(db, read_only, 0.0 if snapshot_if_locked else wait_s)
        except duckdb.IOException as err:
            msg = str(err)
            if "lock" in msg.lower():
                m = _PID.search(msg)
                pid = int(m.group(1)) if m else None
                if snapshot_if_locked:
                    return cls._open_snapshot(root, pid, durable=durable)
                holder = f" (PID {pid})" if pid else ""
                raise StoreLocked(
                    f"store {root} is in use by another m2 process{holder}; wait for it to finish, "
                    "or read it with a read-only command (m2 trees, m2 sql, m2 replay), which reads a snapshot",
                    pid,
                ) from None
            raise StoreCorrupt(
                f"cannot open {db}: {_first_line(msg)}; the file is damaged or not an m2 store") from None
        except duckdb.Error as err:
            raise StoreCorrupt(
                f"cannot open {db}: {_first_line(str(err))}; the file is damaged or not an m2 store") from None
        try:
            _prepare(con, root, read_only=read_only, migrate=migrate)
            if created:  # the copy's migrations are applied now, to this store
                con.execute("UPDATE m2_migrations SET applied_at = ?", [datetime.now(timezone.utc)])
            return cls(root, con, read_only=read_only, durable=durable)
        except BaseException:
            con.close()
            raise

    @classmethod
    def _open_snapshot(cls, root: Path, holder: int | None, *, durable: bool) -> "Store":
        db = root / DB_FILE
        wal = Path(str(db) + ".wal")
        for _attempt in range(5):
            tmp = Path(tempfile.mkdtemp(prefix="m2-snapshot-"))
            before = _file_id(db)
            try:
                shutil.copyfile(db, tmp / DB_FILE)
                if wal.exists():
                    try:
                        shutil.copyfile(wal, tmp / (DB_FILE + ".wal"))
                    except FileNotFoundError:  # checkpointed away meanwhile
                        pass
            except OSError as err:
                shutil.rmtree(tmp, ignore_errors=True)  # no half-copied snapshot left behind
                if is_disk_full(err):
                    raise StoreFull(tmp.parent, db.stat().st_size,
                                    "a snapshot of the store (set TMPDIR elsewhere)") from None
                raise
            if _file_id(db) != before:  # the writer checkpointed during the copy: again
                shutil.rmtree(tmp, ignore_errors=True)
                continue
            try:
                con = duckdb.connect(str(tmp / DB_FILE))
                _prepare(con, root, read_only=False, migrate=True)
            except SchemaTooNew:  # not a torn copy: no retry helps
                con.close()
                shutil.rmtree(tmp, ignore_errors=True)
                raise
            except (duckdb.Error, StoreError):
                shutil.rmtree(tmp, ignore_errors=True)
                continue
            store = cls(root, con, read_only=True, snapshot_dir=tmp, snapshot_holder=holder, durable=durable)
            return store
        by = f" by PID {holder}" if holder else ""
        raise StoreLocked(f"store {root} is being checkpointed{by}; try again in a moment", holder)

    def make_read_only(self) -> None:
        """Reconnect read-only, so that nothing run on this store can change the log."""
        with self._lock:
            db = (self.snapshot_dir or self.root) / DB_FILE
            self.con.close()
            self.con = duckdb.connect(str(db), read_only=True)
            self.read_only = True
            self.projects = False

    @contextlib.contextmanager
    def handed_over(self) -> Iterator[Path]:
        """Close the connection for the duration, so that another process (the pool's writer
        process, :class:`m2store.writer.WriterProcess`) can open the store and own it; reopen it
        afterwards, caught up with what that process appended.  Yields the store's root.
        DuckDB lets one process at a time hold a database for writing: while handed over,
        this object writes and reads nothing (its blobs directory stays usable)."""
        if self.read_only or self.snapshot_dir is not None:
            raise StoreError(f"store {self.root} is open read-only; it cannot be handed to a writer")
        # the lock is not held while handed over: the hand-over may start in one thread (a
        # device's, with the pool's first append) and end in another
        with self._lock:
            self.con.close()
            self.con = _HandedOver(self.root)  # type: ignore[assignment]
        try:
            yield self.root
        finally:
            with self._lock:
                self.con = _reconnect(self.root / DB_FILE)
                self._versions.clear()
                self._next_seq = self._query_next_seq()
                self.projection_cache.clear()
                self.projected_seq = -1

    def close(self) -> None:
        """Close the database and delete the snapshot's copy, if this is one; a second call does nothing."""
        with self._lock:
            if self.con is not None:
                self.con.close()
                self.con = None  # type: ignore[assignment]
            if self.snapshot_dir is not None:
                shutil.rmtree(self.snapshot_dir, ignore_errors=True)
                self.snapshot_dir = None

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- schema --------------------------------------------------------------
    def applied_migrations(self) -> list[tuple[int, str, str, datetime]]:
        """(version, name, checksum, applied_at) of every applied migration, by version."""
        return self.con.execute(
            "SELECT version, name, checksum, applied_at FROM m2_migrations ORDER BY version"
        ).fetchall()

    @property
    def schema_version(self) -> int:
        """The highest migration version applied (0: none)."""
        return self.con.execute("SELECT coalesce(max(version), 0) FROM m2_migrations").fetchall()[0][0]

    # -- appending -------------------------------------------------------------
    def stream_version(self, stream_id: str) -> int:
        """A stream's latest version (0: no events), cached per stream once read."""
        with self._lock:
            v = self._versions.get(stream_id)
            if v is None:
                v = self.con.execute(
                    "SELECT coalesce(max(version), 0) FROM events WHERE stream_id = ?", [stream_id]
                ).fetchall()[0][0]
                self._versions[stream_id] = v
            return v

    def append(
        self,
        stream_id: str,
        expected_version: int,
        events: "Sequence[Event | tuple[str, dict[str, Any]]] | PreparedBatch",
        *,
        run_id: str | None = None,
    ) -> AppendResult:
        """Append a batch to one stream atomically, after checking its expected version.
        ``events``: the events, or what :meth:`prepare` made of them (elsewhere: another
        thread or process than the writer's).

        Raises :class:`ConcurrencyConflict` (nothing written) if the stream is not at
        ``expected_version``, unless the batch is a retry of one already committed at exactly
        those versions (same event ids), which is acknowledged as a no-op.
        """
        if self.read_only:
            raise StoreError(f"store {self.root} is open read-only")
        if not stream_id:
            raise InvalidEvent("stream id must not be empty")
        rows = events if isinstance(events, PreparedBatch) else Store.prepare(events)
        started = _now_s()
        with self._lock:
            current = self.stream_version(stream_id)
            if not rows:
                return AppendResult(stream_id, self._next_seq, self._next_seq - 1, current)
            if current != expected_version:
                done = self._committed_batch(stream_id, expected_version, rows)
                if done is not None:
                    return done
                raise ConcurrencyConflict(stream_id, expected_version, current)
            first = self._next_seq
            con = self.con
            try:
                if len(rows) <= _VALUES_MAX:
                    # one statement, its own transaction: the whole append is a single call
                    # into DuckDB (a pool's writer thread competes for the interpreter with
                    # every device thread; each call back into Python is a wait for it)
                    con.execute(_values_insert(len(rows)),
                                _values_params(stream_id, expected_version, first, rows, run_id))
                else:  # a bulk batch: one Arrow scan in one transaction
                    table = _arrow_batch(stream_id, expected_version, first, rows, run_id)
                    con.execute("BEGIN TRANSACTION")
                    con.register("_m2_batch", table)
                    try:
                        con.execute(
                            "INSERT INTO events SELECT seq, CAST(event_id AS UUID), stream_id, version, type, "
                            "schema_version, CAST(payload AS JSON), recorded_at, run_id FROM _m2_batch"
                        )
                        con.execute("COMMIT")
                    except duckdb.Error:
                        _rollback(con)  # before the unregister, which an aborted transaction refuses
                        raise
                    finally:
                        con.unregister("_m2_batch")
            except duckdb.Error as err:
                _rollback(con)
                self._versions.pop(stream_id, None)
                if is_disk_full(err):
                    # the batch is in the log whole or not at all; a checkpoint that failed may
                    # have invalidated the connection: reopen the store once space is freed
                    try:
                        self._next_seq = self._query_next_seq()
                    except duckdb.Error:
                        pass
                    raise StoreFull(self.root, sum(len(r.payload) for r in rows), "this iteration's events") from None
                self._next_seq = self._query_next_seq()
                if isinstance(err, duckdb.ConstraintException):
                    raise InvalidEvent(
                        f"batch for {stream_id!r} clashes with the log ({_first_line(str(err))}); nothing was written"
                    ) from None
                raise
            n = len(rows)
            self._next_seq = first + n
            self._versions[stream_id] = expected_version + n
            self.store_seconds += _now_s() - started
            return AppendResult(stream_id, first, first + n - 1, expected_version + n)

    @staticmethod
    def prepare(events: Sequence[Event | tuple[str, dict[str, Any]]]) -> "PreparedBatch":
        """Validate and serialise a batch for :meth:`append`: its rows but for the positions
        (seq, version) and the time, which the writer assigns."""
        rows = PreparedBatch()
        for e in events:
            ev = catalog.validate(e)
            rows.append(PreparedEvent(str(ev.event_id), ev.TYPE, ev.VERSION, ev.payload_json()))
        return rows

    def _committed_batch(self, stream_id: str, expected: int, batch: "PreparedBatch") -> AppendResult | None:
        rows = self.con.execute(
            "SELECT seq, event_id, version FROM events WHERE stream_id = ? AND version > ? AND version <= ? "
            "ORDER BY version",
            [stream_id, expected, expected + len(batch)],
        ).fetchall()
        if len(rows) == len(batch) and all(str(r[1]) == e.event_id for r, e in zip(rows, batch)):
            return AppendResult(stream_id, rows[0][0], rows[-1][0], expected + len(batch), duplicate=True)
        return None

    def _query_next_seq(self) -> int:
        return self.con.execute("SELECT coalesce(max(seq), 0) + 1 FROM events").fetchall()[0][0]

    # -- reading -------------------------------------------------------------
    def events(self, stream_id: str, until_seq: int | None = None, after_version: int = 0) -> list[RecordedEvent]:
        """A stream's events in version order (up to and including ``until_seq``; only those
        past ``after_version``, for a reader that has the earlier ones)."""
        q, args = _SELECT + " WHERE stream_id = ?", [stream_id]
        if until_seq is not None:
            q += " AND seq <= ?"
            args.append(until_seq)
        if after_version:
            q += " AND version > ?"
            args.append(after_version)
        return _decode(self.con.execute(q + " ORDER BY version", args).fetchall())

    def events_since(self, seq: int, limit: int | None = None) -> list[RecordedEvent]:
        """Every event with a ``seq`` greater than ``seq``, in global order."""
        q = _SELECT + " WHERE seq > ? ORDER BY seq"
        args: list[Any] = [seq]
        if limit is not None:
            q += " LIMIT ?"
            args.append(limit)
        return _decode(self.con.execute(q, args).fetchall())

    @property
    def last_seq(self) -> int:
        """The seq of the store's latest event (0: none)."""
        return self._next_seq - 1

    def tree_ids(self) -> list[str]:
        """Every tree's id, in the order the trees started."""
        return [r[0] for r in self.con.execute(
            "SELECT stream_id FROM events WHERE type = 'tree_started' ORDER BY seq").fetchall()]

    def resolve_tree(self, prefix: str) -> str:
        """A tree id from a unique prefix of it."""
        rows = self.con.execute(
            "SELECT stream_id FROM events WHERE type = 'tree_started' AND starts_with(stream_id, ?) LIMIT 2",
            [prefix],
        ).fetchall()
        if not rows:
            raise UnknownTree(f"no tree {prefix!r} in {self.root}; 'm2 trees' lists them")
        if len(rows) > 1:
            raise UnknownTree(f"{prefix!r} matches several trees; give more of the id")
        return rows[0][0]

    def fold(self, tree_id: str, until_seq: int | None = None) -> TreeState:
        """A tree's state (id or unique prefix) after its events up to and including ``until_seq``."""
        tree_id = self.resolve_tree(tree_id)
        return fold(self.events(tree_id, until_seq), tree_id)

    # Brings the projection tables (what the views read) up to the end of the log:
    # m2store.projections.refresh, installed when m2store is imported.
    catch_up: ClassVar[Callable[["Store"], Any] | None] = None

    def sql(self, query: str, params: Sequence[Any] | None = None) -> tuple[list[str], list[tuple]]:
        """Run any DuckDB SQL; returns (column names, rows).  The views read the projection
        tables: on a writable store or a snapshot they are caught up with the log first (a
        no-op when no event was appended since; a read-only command refreshed them when it
        opened the store)."""
        if self.projects and Store.catch_up is not None and self.projected_seq != self.last_seq:
            Store.catch_up(self)
        try:
            cur = self.con.execute(query, params or [])
        except duckdb.Error as err:
            raise StoreError(f"SQL error: {_first_line(str(err))}") from None
        if cur.description is None:
            return [], []
        return [d[0] for d in cur.description], cur.fetchall()

    def put_blob(self, data: bytes) -> str:
        """Write bytes to the blob directory; returns their sha256 hex digest (the blob's name)."""
        return self.blobs.put(data)

    def get_blob(self, digest: str) -> bytes:
        """A blob's bytes; raises BlobMissing or BlobCorrupt."""
        return self.blobs.get(digest)


# -- helpers -------------------------------------------------------------------
def _now_s() -> float:
    import time

    return time.perf_counter()


def _first_line(msg: str) -> str:
    return msg.strip().splitlines()[0] if msg.strip() else msg


def _file_id(path: Path) -> tuple[int, int]:
    st = path.stat()
    return (st.st_size, st.st_mtime_ns)


def _check_header(db: Path) -> None:
    """Refuse a file that is not a DuckDB database before DuckDB touches it."""
    try:
        with open(db, "rb") as f:
            head = f.read(16)
    except OSError as err:
        raise StoreCorrupt(f"cannot read {db}: {err.strerror}") from None
    if len(head) < 12 or head[8:12] != _DUCKDB_MAGIC:
        raise StoreCorrupt(
            f"{db} is not a DuckDB database; move it away or point --store at an m2 store (nothing was changed)"
        )


RECONNECT_WAIT_S = 30.0


def _connect(db: Path, read_only: bool, wait_s: float) -> duckdb.DuckDBPyConnection:
    """A connection to the database; while another process holds its lock, retried for up to
    ``wait_s`` (then the lock's error, as at once)."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return duckdb.connect(str(db), read_only=read_only)
        except duckdb.IOException as err:
            if "lock" not in str(err).lower() or time.monotonic() >= deadline:
                raise
            time.sleep(0.05)


def _reconnect(db: Path) -> duckdb.DuckDBPyConnection:
    """Open the database again after a hand-over; a reader that opened it in the moment it was
    free holds it briefly (read-only commands copy a snapshot and let go)."""
    try:
        return _connect(db, False, RECONNECT_WAIT_S)
    except duckdb.IOException as err:
        if "lock" not in str(err).lower():
            raise StoreError(f"cannot open {db} again: {_first_line(str(err))}") from None
        m = _PID.search(str(err))
        raise StoreLocked(f"store {db.parent} was taken by another process (PID {m.group(1) if m else '?'}) "
                          "while the pool's writer had it; nothing was lost: m2 mine --resume continues",
                          int(m.group(1)) if m else None) from None


class _HandedOver:
    """The connection of a store handed to another process: any use is a bug, said plainly."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def __getattr__(self, name: str) -> Any:
        raise StoreError(f"store {self.root} is handed to the pool's writer process; use the writer while it runs")

    def close(self) -> None:
        pass


def _rollback(con: duckdb.DuckDBPyConnection) -> None:
    try:
        con.execute("ROLLBACK")
    except duckdb.Error:
        pass


_EMPTY_DB: bytes | None = None
_EMPTY_DB_LOCK = threading.Lock()


def _empty_database() -> bytes:
    """A new store's database with every migration applied, built once per process: DuckDB
    takes tens of milliseconds to plan the migrations' DDL, a copy of the result well under one,
    and a process may create many stores (a test suite, a benchmark, a pool's workers)."""
    global _EMPTY_DB
    with _EMPTY_DB_LOCK:
        if _EMPTY_DB is None:
            tmp = Path(tempfile.mkdtemp(prefix="m2-empty-"))
            try:
                con = duckdb.connect(str(tmp / DB_FILE))
                try:
                    _prepare(con, tmp, read_only=False, migrate=True)
                finally:
                    con.close()  # checkpointed: the file alone is the database
                _EMPTY_DB = (tmp / DB_FILE).read_bytes()
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
        return _EMPTY_DB


def _create_database(db: Path, *, durable: bool) -> bool:
    """Put a copy of the empty database at ``db``, whole or not at all (written aside, then
    linked: a second process creating the same store at once opens the first one's file).
    False when it was not put there (another process was first, or the file system has no
    hard links: then DuckDB creates the file and the migrations run on it)."""
    tmp = db.with_name(f".{db.name}.{uuid.uuid4().hex}.new")
    try:
        with open(tmp, "wb") as f:
            f.write(_empty_database())
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.link(tmp, db)
        return True
    except OSError:
        return False
    finally:
        tmp.unlink(missing_ok=True)


def _prepare(con: duckdb.DuckDBPyConnection, root: Path, *, read_only: bool, migrate: bool) -> None:
    """Check the schema and apply pending migrations (each in its own transaction)."""
    known = known_migrations()
    try:
        has_table = con.execute(
            "SELECT count(*) FROM information_schema.tables WHERE table_name = 'm2_migrations'"
        ).fetchall()[0][0]
        if not has_table:
            other = con.execute("SELECT count(*) FROM information_schema.tables").fetchall()[0][0]
            if other:
                raise StoreCorrupt(
                    f"{root / DB_FILE} is a DuckDB database but not an m2 store (no m2_migrations table)")
            if read_only or not migrate:
                raise SchemaOutdated(f"store {root} is not initialised; run 'm2 db migrate --store {root}'")
            con.execute(
                "CREATE TABLE m2_migrations (version INTEGER PRIMARY KEY, name VARCHAR NOT NULL, "
                "checksum VARCHAR NOT NULL, applied_at TIMESTAMPTZ NOT NULL)"
            )
        applied = dict(con.execute("SELECT version, checksum FROM m2_migrations").fetchall())
    except duckdb.Error as err:
        raise StoreCorrupt(f"cannot read {root / DB_FILE}: {_first_line(str(err))}; the file is damaged") from None
    newest = max(applied, default=0)
    if newest > len(known):
        raise SchemaTooNew(
            f"store {root} has schema version {newest}, newer than this m2 understands ({len(known)}); "
            "upgrade m2 (pip install -U m2) to open it"
        )
    pending = [m for m in known if m.version not in applied]
    if not pending:
        return
    if read_only or not migrate:
        raise SchemaOutdated(
            f"store {root} needs {len(pending)} migration(s); run 'm2 db migrate --store {root}'"
        )
    for m in pending:
        try:
            con.execute("BEGIN TRANSACTION")
            con.execute(m.sql)
            con.execute(
                "INSERT INTO m2_migrations VALUES (?, ?, ?, ?)",
                [m.version, m.name, m.checksum, datetime.now(timezone.utc)],
            )
            con.execute("COMMIT")
        except duckdb.Error as err:
            _rollback(con)
            raise StoreError(f"migration {m.version:03d}_{m.name} failed: {_first_line(str(err))}") from None


_BATCH_SCHEMA = pa.schema(
    [
        ("seq", pa.int64()),
        ("event_id", pa.string()),
        ("stream_id", pa.string()),
        ("version", pa.int32()),
        ("type", pa.string()),
        ("schema_version", pa.int16()),
        ("payload", pa.string()),
        ("recorded_at", pa.timestamp("us", tz="UTC")),
        ("run_id", pa.string()),
    ]
)


# Batches up to this many events are one parameterised INSERT ... VALUES (9 parameters an
# event); larger ones (bulk imports, synthetic stores) are one Arrow scan.
_VALUES_MAX = 128
_VALUES_ROW = "(?, CAST(? AS UUID), ?, ?, ?, ?, CAST(? AS JSON), ?, ?)"


@functools.lru_cache(maxsize=_VALUES_MAX)
def _values_insert(n: int) -> str:
    return ("INSERT INTO events (seq, event_id, stream_id, version, type, schema_version, payload, recorded_at, "
            "run_id) VALUES " + ", ".join([_VALUES_ROW] * n))


def _values_params(stream_id: str, expected: int, first_seq: int, rows: PreparedBatch, run_id: str | None) -> list[Any]:
    now = datetime.now(timezone.utc)
    params: list[Any] = []
    for i, (event_id, kind, schema_version, payload) in enumerate(rows):
        params += (first_seq + i, event_id, stream_id, expected + 1 + i, kind, schema_version, payload, now, run_id)
    return params


def _arrow_batch(stream_id: str, expected: int, first_seq: int, rows: PreparedBatch, run_id: str | None) -> pa.Table:
    n = len(rows)
    now = datetime.now(timezone.utc)
    return pa.Table.from_arrays(
        [
            pa.array(range(first_seq, first_seq + n), pa.int64()),
            pa.array([r.event_id for r in rows], pa.string()),
            pa.array([stream_id] * n, pa.string()),
            pa.array(range(expected + 1, expected + n + 1), pa.int32()),
            pa.array([r.type for r in rows], pa.string()),
            pa.array([r.schema_version for r in rows], pa.int16()),
            pa.array([r.payload for r in rows], pa.string()),
            pa.array([now] * n, pa.timestamp("us", tz="UTC")),
            pa.array([run_id] * n, pa.string()),
        ],
        schema=_BATCH_SCHEMA,
    )


def _decode(rows: list[tuple]) -> list[RecordedEvent]:
    # Decoding builds many small dicts and creates no reference cycles; the cyclic garbage
    # collector would only rescan them again and again (it doubled the cost of a replay).
    enabled = gc.isenabled()
    gc.disable()
    try:
        return [_recorded(r) for r in rows]
    finally:
        if enabled:
            gc.enable()


def _recorded(row: tuple) -> RecordedEvent:
    seq, event_id, stream_id, version, kind, schema_version, payload, recorded_us, run_id = row
    data = orjson.loads(payload)
    cls = catalog.CATALOG.get(kind)
    if cls is not None and schema_version < cls.VERSION:
        data = catalog.upcast(kind, schema_version, data)
    recorded_at = datetime.fromtimestamp(recorded_us / 1e6, timezone.utc)
    # the tuple built directly: RecordedEvent.__new__ is a Python frame per event read
    return _tuple_new(RecordedEvent, (seq, event_id, stream_id, version, kind, data, recorded_at, run_id, None))


_tuple_new = tuple.__new__


def new_tree_id() -> str:
    """A new random tree id: ``t-`` and 16 hex digits."""
    return "t-" + uuid.uuid4().hex[:16]


__all__ = ["AppendResult", "Migration", "Store", "known_migrations", "new_tree_id", "resolve_store_dir"]
