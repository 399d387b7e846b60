"""The store as a long-lived reader sees it: a private snapshot, retaken when the log grows.

``m2 serve`` never opens the live database file: DuckDB allows one process per file while
a writer holds it, and a reader that held the file would stop ``m2 mine`` from starting.
It reads a copy (``Store.open(path, snapshot=True)``: the file and its write-ahead log,
whole committed transactions only) and, when the file or its log changed, takes a new one
— at most every ``min_interval`` seconds.  Nothing is ever written to the store; the copy
lives in a temporary directory and is deleted when replaced.

A tree's state is the reducer's: the projection tables' copy of it when they are current
for that tree (``m2store.projections.load_state``, what ``m2 db verify`` checks against the
fold), else the fold of its events.  Per snapshot, a few trees' events and what is derived
from them are kept in memory.
"""

from __future__ import annotations

import os
import threading
import time
from collections import OrderedDict
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

import orjson

from m2store import Store
from m2store.projections import load_state, refresh
from m2store.store import DB_FILE, resolve_store_dir
from recycler import events as recycling
from recycler.events import RecyclingState
from viewer.tree import node_details, tree_payload

_TREES_KEPT = 8


def _stamp(root: Path) -> tuple:
    """What changes when a writer commits: the database file and its log, size and time."""
    out = []
    for name in (DB_FILE, DB_FILE + ".wal"):
        try:
            st = os.stat(root / name)
            out.append((st.st_size, st.st_mtime_ns))
        except FileNotFoundError:
            out.append(None)
    return tuple(out)


class TreeCache:
    """One tree of one snapshot: its events, its state, its node details, … — each read or
    computed once, by whichever request needs it first."""

    def __init__(self, live: "LiveStore", tree_id: str, version: int, earlier: "TreeCache | None" = None) -> None:
        self.live = live
        self.tree_id = tree_id
        self.version = version  # events of the tree in this snapshot
        # one lock per value: a value may need another (cost needs the fold, the fold the
        # events), never in a cycle; a request for the events need not wait for the details
        self._guard = threading.Lock()
        self._locks: dict[str, threading.Lock] = {}
        self._memo: dict[str, Any] = {}
        # the same tree in the previous snapshot: while m2 mine writes, only its new events
        # are read and folded (onto a copy: requests may still be reading the old state)
        self._earlier = earlier if earlier is not None and earlier.version <= version else None
        if earlier is not None:
            earlier._earlier = None  # no chain of snapshots kept alive

    def memo(self, key: str, make: Callable[[], Any]) -> Any:
        """The value kept under ``key``, made by ``make`` once (other requests for it wait)."""
        if key in self._memo:
            return self._memo[key]
        with self._guard:
            lock = self._locks.setdefault(key, threading.Lock())
        with lock:
            if key not in self._memo:
                self._memo[key] = make()
            return self._memo[key]

    def has(self, key: str) -> bool:
        """Whether ``key`` was computed already (asking for it would not wait)."""
        return key in self._memo

    @property
    def events(self) -> list[Any]:
        """The tree's events in this snapshot (the previous snapshot's reused, only the new ones read)."""
        def read() -> list[Any]:
            earlier = self._earlier
            before = earlier.events if earlier is not None and earlier.has("events") else []
            with self.live.read() as store:
                new = store.events(self.tree_id, after_version=len(before))
            return (before + new)[: self.version]

        return self.memo("events", read)

    @property
    def state(self) -> RecyclingState:
        """The tree's fold with its recycling: the previous snapshot's extended, the projection's, or a new fold."""
        def make() -> RecyclingState:
            earlier = self._earlier
            if earlier is not None and earlier.has("state"):
                base = earlier.state.copy()
                if self.has("events"):
                    new = self.events[base.version:]
                else:
                    with self.live.read() as store:
                        new = store.events(self.tree_id, after_version=base.version)[: self.version - base.version]
                return recycling.fold(new, self.tree_id, state=base)
            with self.live.read() as store:
                projected = _projected(store, self.tree_id, self.version)
            return projected if projected is not None else recycling.fold(self.events, self.tree_id)

        return self.memo("state", make)

    @property
    def payload(self) -> bytes:
        """The whole tree as the page asks for it (JSON, nodes as columns), made once."""
        return self.memo("payload", lambda: orjson.dumps(tree_payload(self.state, columnar=True),
                                                          option=orjson.OPT_NON_STR_KEYS))

    @property
    def details(self) -> dict[int, dict[str, Any]]:
        """Per node id, its details for the side panel (:func:`viewer.tree.node_details`), made once."""
        return self.memo("details", lambda: node_details(self.events))


def _projected(store: Store, tree_id: str, version: int) -> RecyclingState | None:
    """The projection tables' state of the tree if they hold exactly this version of it."""
    row = store.con.execute("SELECT version FROM proj_trees WHERE tree_id = ?", [tree_id]).fetchall()
    if not row or row[0][0] != version:
        return None
    return recycling.load(store, load_state(store, tree_id))


class LiveStore:
    """Thread-safe access to the latest snapshot of a store directory."""

    def __init__(self, path: str | os.PathLike[str] | None, *, min_interval: float = 1.0) -> None:
        self.root = resolve_store_dir(path)
        self.min_interval = min_interval
        self._lock = threading.RLock()
        self._store = self._open()
        self._stamp = _stamp(self.root)
        self._checked = time.monotonic()
        self.generation = 1
        self._trees: OrderedDict[str, TreeCache] = OrderedDict()
        self._earlier: OrderedDict[str, TreeCache] = OrderedDict()  # the previous snapshot's

    def _open(self) -> Store:
        store = Store.open(self.root, create=False, snapshot=True)
        try:
            refresh(store)  # the views (trees, trajectories, ...) read the projection tables
            store.make_read_only()
        except BaseException:
            store.close()
            raise
        return store

    def _maybe_refresh(self) -> None:
        now = time.monotonic()
        if now - self._checked < self.min_interval:
            return
        self._checked = now
        stamp = _stamp(self.root)
        if stamp == self._stamp:
            return
        fresh = self._open()
        old, self._store = self._store, fresh
        self._stamp = stamp
        self.generation += 1
        self._earlier, self._trees = self._trees, OrderedDict()
        old.close()

    @contextmanager
    def read(self) -> Iterator[Store]:
        """The current snapshot, held for the duration of the block (one reader at a time:
        a DuckDB connection is not for concurrent use)."""
        with self._lock:
            self._maybe_refresh()
            yield self._store

    def resolve(self, prefix: str) -> str:
        """The tree id of a unique prefix in the current snapshot; raises UnknownTree."""
        with self.read() as store:
            return store.resolve_tree(prefix)

    def tree(self, prefix: str) -> TreeCache:
        """A tree of the current snapshot (raises UnknownTree for an id that is not in it)."""
        with self.read() as store:
            tree_id = store.resolve_tree(prefix)
            cached = self._trees.get(tree_id)
            if cached is None:
                version = store.stream_version(tree_id)
                cached = self._trees[tree_id] = TreeCache(self, tree_id, version, self._earlier.pop(tree_id, None))
                while len(self._trees) > _TREES_KEPT:
                    self._trees.popitem(last=False)
            else:
                self._trees.move_to_end(tree_id)
            return cached

    def prefetch(self, tree_id: str, *parts: str) -> None:
        """Compute a tree's ``parts`` (``state``, ``payload``, ``events``, ``details``) in the background."""
        def work() -> None:
            tc = self.tree(tree_id)
            for p in parts:
                getattr(tc, p)

        threading.Thread(target=work, name=f"prefetch-{tree_id}", daemon=True).start()

    def close(self) -> None:
        """Close the current snapshot, deleting its copy of the store."""
        with self._lock:
            self._store.close()


__all__ = ["LiveStore", "TreeCache"]
