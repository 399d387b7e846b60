"""Opening a store for a read-only command (apart from ``_common``: commands that never read a
store, such as ``m2 sim``, do not load the database)."""

from __future__ import annotations

import click

from m2store import Store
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
        refresh(store)
        store.make_read_only()
    except BaseException:
        store.close()
        raise
    return store


__all__ = ["open_for_reading"]
