"""Trees compared 'up to ids and timestamps': the events of each tree with everything a
re-run may legitimately change (tree, run and event ids, clock readings) removed."""

from __future__ import annotations

from m2store import Store

_VOLATILE = {"run_id", "latency_s", "wall_s"}


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in _VOLATILE}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def canonical_trees(store: Store) -> list[list[tuple[str, dict]]]:
    """Every tree's events (type, payload) in run order, volatile fields removed."""
    rows = store.sql("SELECT stream_id FROM events WHERE type = 'tree_started' "
                     "ORDER BY CAST(payload ->> '$.run_index' AS INTEGER), seq")[1]
    return [[(e.type, _strip(e.payload)) for e in store.events(tid)] for (tid,) in rows]
