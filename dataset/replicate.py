"""Large stores for benchmarks and tests, made of real mined trees (nothing here is used
when mining or exporting).

Both functions append copies of existing tree streams under new tree ids: the same events
(new event ids), hence the same real screenshot and UI blobs, so exporting a replicated
store does all the work exporting a mined one does.

* :func:`replicate_trees` goes through :meth:`m2store.Store.append` (one transaction per copy);
* :func:`replicate_store` copies thousands of trees in one SQL statement (benchmarks), on a
  store directory no other process has open.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from m2store import Store


def replicate_trees(store: Store, tree_ids: Sequence[str], copies: int, prefix: str = "t-copy") -> list[str]:
    """Append ``copies`` copies of each tree in ``tree_ids``; returns the new ids."""
    sources = [(tid, [(e.type, e.payload) for e in store.events(tid)]) for tid in tree_ids]
    out = []
    for c in range(copies):
        for i, (tid, events) in enumerate(sources):
            new = f"{prefix}{c:06d}{i:03d}"
            store.append(new, 0, events)
            out.append(new)
    return out


def replicate_store(store_dir: str | Path, copies: int, prefix: str = "t-bulk") -> int:
    """Append ``copies`` copies of every tree stream of the store in one transaction;
    returns the number of trees added."""
    with Store.open(store_dir, create=False) as store:
        con = store.con
        con.execute("BEGIN TRANSACTION")
        con.execute("""
            CREATE TEMP TABLE src AS
            SELECT e.*, dense_rank() OVER (ORDER BY stream_id) AS tree_no
            FROM events e WHERE stream_id IN (SELECT stream_id FROM events WHERE type = 'tree_started')""")
        (n_trees, n_events, top), = con.execute(
            "SELECT count(DISTINCT stream_id), count(*), (SELECT max(seq) FROM events) FROM src").fetchall()
        con.execute(f"""
            INSERT INTO events
            SELECT {top} + row_number() OVER (ORDER BY c.k, s.seq), uuid(),
                   '{prefix}' || lpad(CAST(c.k AS VARCHAR), 7, '0') || '-' || CAST(s.tree_no AS VARCHAR),
                   s.version, s.type, s.schema_version, s.payload, s.recorded_at, s.run_id
            FROM src s, range(?) c(k)""", [copies])
        con.execute("DROP TABLE src")
        con.execute("COMMIT")
    return n_trees * copies


__all__ = ["replicate_store", "replicate_trees"]
