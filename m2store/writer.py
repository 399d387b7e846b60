"""The pool's single writer: every append of every device goes through it, one transaction
per iteration, in the order handed over, with each tree's expected version checked.

Two of them, with one interface (``append``, ``append_run``, ``events``, ``fold``,
``stream_version``, ``sql``, ``close``, and the counters ``seconds``, ``appends``, ``waited``):

- :class:`Writer`: a thread of this process owns the store.
- :class:`WriterProcess`: a process of its own owns the store, which this process hands over
  for the run (:meth:`m2store.Store.handed_over`) and gets back, caught up, at ``close``.  A
  pool's device threads keep the interpreter busy (agents, phones, HTTP clients); a writer
  thread among them waits for the interpreter after each call into DuckDB, and its commits
  took three to four times as long with 16 devices as alone (bench_pool).  In a process of
  its own the writer waits for nobody's lock.  Requests are queued on one pipe and answered
  in order; a thread of this process hands each answer to the thread that waits for it.

The writer process ignores SIGINT and SIGTERM (Ctrl-C reaches the whole process group): it
stops when it is told to or when the coordinator is gone (its pipe closes) — after the
append in progress, so an iteration is committed whole or not at all, even when the
coordinator is SIGKILLed.
"""

from __future__ import annotations

import itertools
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, Callable, Sequence

from m2core.errors import StoreError
from m2store import Store, StoreLocked
from m2store import events as store_events
from m2store.reducer import TreeState, fold
from m2store.store import AppendResult


class _Counters:
    def __init__(self) -> None:
        self.seconds = 0.0  # the writer's time in appends (the store's share of a run)
        self.appends = 0
        # what the appends cost the devices: from hand-over to result, summed over the
        # threads that waited (the queue behind other commits included)
        self.waited = 0.0
        self._counted = threading.Lock()

    def _count(self, dt: float, waited: float) -> None:
        with self._counted:
            self.seconds += dt
            self.appends += 1
            self.waited += waited

    def fold(self, tree_id: str) -> TreeState:
        return fold(self.events(tree_id), tree_id)

    def events(self, stream_id: str) -> list[store_events.RecordedEvent]:  # pragma: no cover - abstract
        raise NotImplementedError


class Writer(_Counters):
    """The store's single writer in a thread of this process."""

    def __init__(self, store: Store) -> None:
        super().__init__()
        self.store = store
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="m2-writer")

    def _call(self, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        return self._thread.submit(fn, *args, **kw).result()

    def append(self, stream: str, expected: int, batch: Sequence[store_events.Event],
               run_id: str | None) -> tuple[AppendResult, float]:
        """Append one batch in its own transaction; (result, seconds it took in the store)."""
        t0 = time.perf_counter()
        result, dt = self._call(_timed_append, self.store, stream, expected, batch, run_id)
        self._count(dt, time.perf_counter() - t0)
        return result, dt

    def append_run(self, stream: str, batch: Sequence[store_events.Event], run_id: str) -> AppendResult:
        """Append to a run stream at its current version (only this writer appends to it)."""
        return self._call(_append_at_current, self.store, stream, batch, run_id)

    def events(self, stream_id: str) -> list[store_events.RecordedEvent]:
        """A stream's events in version order, read in the writer's thread."""
        return self._call(self.store.events, stream_id)

    def stream_version(self, stream_id: str) -> int:
        """A stream's latest version (0: no events), read in the writer's thread."""
        return self._call(self.store.stream_version, stream_id)

    def sql(self, query: str, params: Sequence[Any] | None = None) -> tuple[list[str], list[tuple]]:
        """Run DuckDB SQL on the store in the writer's thread; (column names, rows)."""
        return self._call(self.store.sql, query, params)

    def close(self) -> None:
        """Stop the writer's thread once the calls already submitted are done."""
        self._thread.shutdown(wait=True)


class WriterProcess(_Counters):
    """The store's single writer in a process of its own (see the module's docstring).  The
    store is handed over when the first request comes (nothing is started before: a pool
    that fails to assemble leaves the store as it was); :meth:`close` takes it back."""

    START_TIMEOUT_S = 120.0

    def __init__(self, store: Store) -> None:
        super().__init__()
        self.store = store  # its blobs directory stays usable; its connection is handed over
        self._start_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._ids = itertools.count()
        self._pending: dict[int, Future] = {}
        self._gone: BaseException | None = None
        self._pipe_closed = False  # the process is gone (not: an answer that did not unpickle)
        self._closed = False
        self._proc: Any = None

    def _start(self) -> None:
        with self._start_lock:
            if self._proc is not None or self._closed:
                return
            # a fresh interpreter (not multiprocessing's spawn, which imports the caller's main
            # module again and refuses a script without a __main__ guard; no fork of a process
            # that runs threads), talking over a socket pair as a multiprocessing Connection
            ours, theirs = socket.socketpair()
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join(p for p in (_SOURCE_ROOT, env.get("PYTHONPATH")) if p)
            proc = handed = None
            conn = Connection(ours.detach())
            try:
                proc = subprocess.Popen(
                    [sys.executable, "-c",
                     "import sys; from m2store.writer import _child_main; _child_main(*sys.argv[1:])",
                     str(theirs.fileno()), str(self.store.root), "1" if self.store.durable else "0"],
                    pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=env)
                theirs.close()
                # the process imports first; the store is handed over only once it is ready to
                # open it, so that the file is unheld for the shortest time (a reader opening it
                # then would hold it, and the writer waits for that reader)
                self._expect(conn, "spawned")
                handed = self.store.handed_over()
                handed.__enter__()
                conn.send("open")
                self._expect(conn, "ready")
            except BaseException:
                theirs.close()
                _stop(proc, conn, wait_s=5.0)
                if handed is not None:
                    handed.__exit__(None, None, None)
                raise
            self._handed, self._conn, self._proc = handed, conn, proc
            self._receiver = threading.Thread(target=self._receive, name="m2-writer-answers", daemon=True)
            self._receiver.start()

    def _expect(self, conn: Any, what: str) -> None:
        if not conn.poll(self.START_TIMEOUT_S):
            raise StoreError(f"the store's writer process did not start within {self.START_TIMEOUT_S:.0f} s")
        try:
            got = conn.recv()
        except (OSError, EOFError):
            raise StoreError("the store's writer process exited as it started (see the lines above); "
                             "nothing was written") from None
        if isinstance(got, BaseException):
            raise got
        if got != what:
            raise StoreError(f"the store's writer process said {got!r}, not {what!r}")

    # -- requests --------------------------------------------------------------------
    def _request(self, op: str, *args: Any) -> Any:
        if self._proc is None:
            self._start()
        future: Future = Future()
        with self._send_lock:
            if self._closed:
                raise StoreError("the store's writer is closed")
            if self._gone is not None:  # said again: its exit status may be known by now
                raise self._lost() if self._pipe_closed else self._gone
            rid = next(self._ids)
            self._pending[rid] = future
            try:
                self._conn.send((rid, op, args))
            except (OSError, EOFError):
                self._pending.pop(rid, None)
                raise self._lost() from None
        return future.result()

    def _receive(self) -> None:
        while True:
            try:
                rid, ok, value = self._conn.recv()
            except BaseException as failed:  # noqa: BLE001 - the pipe closed, or an answer did not unpickle
                self._pipe_closed = isinstance(failed, (OSError, EOFError))
                err = self._lost() if self._pipe_closed else StoreError(
                    f"an answer of the store's writer process could not be read ({type(failed).__name__}: {failed})")
                with self._send_lock:
                    self._gone = err
                    pending, self._pending = self._pending, {}
                for f in pending.values():
                    f.set_exception(err)
                return
            future = self._pending.pop(rid)
            if rid == -1:
                return
            if ok:
                future.set_result(value)
            else:
                future.set_exception(value)

    def _lost(self) -> StoreError:
        if self._closed:
            return StoreError("the store's writer is closed")
        try:
            code = self._proc.wait(2.0)  # its pipe closes as it dies: wait for its exit status
        except subprocess.TimeoutExpired:
            code = None
        how = (f"exit status {code}" if code is not None and code >= 0
               else f"signal {-code}" if code else "its pipe closed")
        return StoreError(f"the store's writer process is gone ({how}); every committed iteration is kept: "
                          "m2 mine --resume continues")

    # -- the interface -----------------------------------------------------------------
    def append(self, stream: str, expected: int, batch: Sequence[store_events.Event],
               run_id: str | None) -> tuple[AppendResult, float]:
        """Append one batch in its own transaction in the writer process; (result, seconds it took in the store)."""
        # serialised here, in the device's thread: the writer process only inserts the rows
        t0 = time.perf_counter()
        result, dt = self._request("append", stream, expected, Store.prepare(batch), run_id)
        self._count(dt, time.perf_counter() - t0)
        return result, dt

    def append_run(self, stream: str, batch: Sequence[store_events.Event], run_id: str) -> AppendResult:
        """Append to a run stream at its current version, in the writer process."""
        return self._request("append_run", stream, Store.prepare(batch), run_id)

    def read(self, name: str, *args: Any, **kw: Any) -> Any:
        """One of the store's reading methods (:data:`READS`), run where the store is."""
        if name not in READS:
            raise ValueError(f"{name!r} is not one of the store's reading methods ({', '.join(sorted(READS))})")
        return self._request("read", name, args, kw)

    def events(self, stream_id: str) -> list[store_events.RecordedEvent]:
        """A stream's events in version order, read in the writer process."""
        return self.read("events", stream_id)

    def stream_version(self, stream_id: str) -> int:
        """A stream's latest version (0: no events), read in the writer process."""
        return self.read("stream_version", stream_id)

    def sql(self, query: str, params: Sequence[Any] | None = None) -> tuple[list[str], list[tuple]]:
        """Run DuckDB SQL on the store in the writer process; (column names, rows)."""
        return self.read("sql", query, list(params or []))

    def close(self) -> None:
        """Stop the process after every request already handed over, and take the store back."""
        with self._start_lock:
            if self._closed:
                return
            if self._proc is None:
                self._closed = True
                return
            try:
                with self._send_lock:
                    if not self._pipe_closed:
                        self._pending[-1] = Future()
                        try:
                            self._conn.send((-1, "stop", ()))
                        except (OSError, EOFError):
                            pass
                    self._closed = True
                self._receiver.join(60.0)
            finally:
                _stop(self._proc, self._conn)
                self._handed.__exit__(None, None, None)


def _stop(proc: subprocess.Popen | None, conn: Connection, wait_s: float = 60.0) -> None:
    if proc is not None:
        try:
            proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10.0)
    conn.close()


# -- the writer process ---------------------------------------------------------------
def _timed_append(store: Store, stream: str, expected: int, batch: Any,
                  run_id: str | None) -> tuple[AppendResult, float]:
    t0 = time.perf_counter()
    result = store.append(stream, expected, batch, run_id=run_id)
    return result, time.perf_counter() - t0


def _append_at_current(store: Store, stream: str, batch: Any, run_id: str) -> AppendResult:
    return store.append(stream, store.stream_version(stream), batch, run_id=run_id)


READS = frozenset({"events", "events_since", "last_seq", "stream_version", "sql", "tree_ids"})


def _read(store: Store, name: str, args: tuple, kw: dict[str, Any]) -> Any:
    member = getattr(store, name)  # a name of READS: WriterProcess.read sends no other
    return member(*args, **kw) if callable(member) else member


_OPS: dict[str, Callable[..., Any]] = {"append": _timed_append, "append_run": _append_at_current, "read": _read}


_SOURCE_ROOT = str(Path(__file__).resolve().parent.parent)  # where miner and m2store are imported from


def _child_main(fd: str, root: str, durable: str) -> None:
    """The writer process's entry point (see :meth:`WriterProcess._start`)."""
    _serve(Connection(int(fd)), root, durable == "1")


def _serve(conn: Any, root: str, durable: bool) -> None:
    """The writer process: open the store when told to, then answer requests in order until
    told to stop or the coordinator is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    conn.send("spawned")
    try:
        if conn.recv() != "open":
            return
        store = _open(Path(root), durable)
    except (OSError, EOFError):
        return
    except BaseException as err:  # noqa: BLE001 - told to the coordinator, which raises it
        conn.send(_portable(err))
        return
    with store:
        conn.send("ready")
        while True:
            try:
                rid, op, args = conn.recv()
            except (OSError, EOFError):  # the coordinator is gone: what was committed stays
                return
            if op == "stop":
                _answer(conn, rid, True, None)
                return
            try:
                value, ok = _OPS[op](store, *args), True
            except Exception as err:  # noqa: BLE001 - the caller's error (a conflict, a bad batch)
                value, ok = _portable(err), False
            if not _answer(conn, rid, ok, value):
                return


OPEN_WAIT_S = 30.0  # for a reader that opened the store in the moment it was handed over


def _open(root: Path, durable: bool) -> Store:
    deadline = time.monotonic() + OPEN_WAIT_S
    while True:
        try:
            return Store.open(root, create=False, durable=durable)
        except StoreLocked:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def _answer(conn: Any, rid: int, ok: bool, value: Any) -> bool:
    try:
        conn.send((rid, ok, value))
        return True
    except (OSError, EOFError):
        return False


def _portable(err: BaseException) -> BaseException:
    """The error as the coordinator can unpickle it: the store's errors keep their class and
    attributes (their constructors take other arguments than their message)."""
    if isinstance(err, StoreError):
        return _Rebuilt(type(err), str(err), dict(vars(err)))
    return StoreError(f"the store's writer failed: {type(err).__name__}: {err}")


class _Rebuilt(Exception):
    """Carries a StoreError across the pipe; unpickles as the original class."""

    def __init__(self, cls: type, message: str, attrs: dict[str, Any]) -> None:
        super().__init__(message)
        self.cls, self.message, self.attrs = cls, message, attrs

    def __reduce__(self) -> Any:
        return _rebuild, (self.cls, self.message, self.attrs)


def _rebuild(cls: type, message: str, attrs: dict[str, Any]) -> BaseException:
    err = cls.__new__(cls)
    Exception.__init__(err, message)
    err.__dict__.update(attrs)
    return err


class WriterView:
    """What a device's session sees of the store: appends go to the writer, blobs straight
    to the content-addressed directory (written before the events that name them)."""

    def __init__(self, writer: Writer | WriterProcess) -> None:
        self.writer = writer
        self.blobs = writer.store.blobs
        self.store_seconds = 0.0

    def append(self, stream_id: str, expected_version: int, events: Sequence[store_events.Event], *,
               run_id: str | None = None) -> AppendResult:
        """Append a batch through the writer, adding its seconds in the store to ``store_seconds``."""
        result, dt = self.writer.append(stream_id, expected_version, events, run_id)
        self.store_seconds += dt
        return result
