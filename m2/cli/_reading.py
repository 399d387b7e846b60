"""Opening a store for a read-only command (apart from ``_common``: commands that never read a
store, such as ``m2 sim``, do not load the database)."""

from __future__ import annotations

import tempfile

import click

from m2store import Store
from m2store.errors import StoreFull, is_disk_full
from m2store.projections import refresh


def open_for_reading(store_dir: str):
    """Open a store for a read-only command: the live file when it is free, else a
    consistent snapshot of it (a note on stderr says so).  Projections are refreshed first,
    then the connection is made read-only: nothing a query does can change the log."""
    store = Store.open(store_dir, create=False, snapshot_if_locked=True)
    if store.snapshot_dir is not None:
        holder = f"PID {store.snapshot_holder}" if store.snapshot_holder else "another process"
        click.echo(f"m2: {store_dir} is being written by {holder}; reading a snapshot up to seq {store.last_seq}",
                   err=True)
    try:
        return _refreshed(store)
    except BaseException as err:
        if store.snapshot_dir is None and is_disk_full(err):
            return _read_a_snapshot(store_dir)
        raise


def _refreshed(store: Store) -> Store:
    """The store with its projections brought up to date, then read-only (closed if that fails)."""
    try:
        refresh(store)
        store.make_read_only()
    except BaseException:
        store.close()
        raise
    return store


def _read_a_snapshot(store_dir: str) -> Store:
    """The store's disk is full, so its projections cannot be brought up to date in place:
    read a private snapshot (copied to the temporary directory, TMPDIR) and refresh that."""
    try:
        store = Store.open(store_dir, create=False, snapshot=True)
        click.echo(f"m2: {store_dir} is on a full disk; reading a snapshot of it up to seq {store.last_seq}",
                   err=True)
        return _refreshed(store)
    except StoreFull:
        raise
    except Exception as err:
        if is_disk_full(err):
            raise StoreFull(tempfile.gettempdir(), None, "a snapshot to read the full store from") from None
        raise


__all__ = ["open_for_reading"]
