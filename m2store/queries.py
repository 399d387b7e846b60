"""The questions other packages ask of the log that read event payloads in SQL.

SQL over ``events.payload`` lives in the store alone (this module, the verify oracle
:mod:`m2store.oracle`, and the migrations); the miner, the recycler, the datasets and the
viewer call these functions, or read the projection tables and views.
"""

from __future__ import annotations

from typing import Any, Mapping, NamedTuple, Sequence

from m2store import events as E
from m2store.store import Store


def trees_of_run(store: Store, run_id: str) -> dict[int, str]:
    """run index -> tree id, for the trees a run has started (the newest tree of an index
    last: a retried errored tree replaces the first)."""
    _, rows = store.sql(
        "SELECT CAST(payload ->> '$.run_index' AS INTEGER), stream_id FROM events "
        f"WHERE type = '{E.TreeStarted.TYPE}' AND payload ->> '$.run_id' = ? ORDER BY seq", [run_id])
    return {i: tid for i, tid in rows if i is not None}


def latest_run(store: Store) -> str | None:
    """The id of the run started last (None: no run was started)."""
    rows = store.sql(f"SELECT payload ->> '$.run_id' FROM events WHERE type = '{E.RunStarted.TYPE}' "
                     "ORDER BY seq DESC LIMIT 1")[1]
    return rows[0][0] if rows else None


class Work(NamedTuple):
    """One event of a tree that a run's status counts: ``kind`` is ``iteration``,
    ``environment_error``, ``errored`` or ``finished``; ``error`` the text of an error."""

    tree_id: str
    seq: int
    kind: str
    error: str | None


_WORK = {E.NodeSelected.TYPE: "iteration", E.EnvironmentFailed.TYPE: "environment_error",
         E.TreeErrored.TYPE: "errored", E.TreeFinished.TYPE: "finished"}


def work(store: Store, tree_ids: Sequence[str]) -> list[Work]:
    """The iterations, environment errors and ends of the given trees, in log order."""
    if not tree_ids:
        return []
    kinds = " ".join(f"WHEN '{t}' THEN '{k}'" for t, k in _WORK.items())
    rows = store.sql(
        f"SELECT stream_id, seq, CASE type {kinds} END, "
        f"CASE type WHEN '{E.EnvironmentFailed.TYPE}' THEN payload ->> '$.error' "
        f"WHEN '{E.TreeErrored.TYPE}' THEN (payload ->> '$.kind') || ': ' || (payload ->> '$.message') END "
        f"FROM events WHERE stream_id IN ({','.join('?' * len(tree_ids))}) "
        f"AND type IN ({', '.join(repr(t) for t in _WORK)}) ORDER BY seq", list(tree_ids))[1]
    return [Work(*r) for r in rows]


def simulated_trees(store: Store) -> set[str]:
    """The trees mined with the simulated backend (``tree_started``'s ``agents.simulated``)."""
    return {r[0] for r in store.sql(
        f"SELECT stream_id FROM events WHERE type = '{E.TreeStarted.TYPE}' "
        "AND coalesce(TRY_CAST(payload -> '$.agents' ->> '$.simulated' AS BOOLEAN), false)")[1]}


def completions(others: Mapping[str, str] | None = None) -> str:
    """A SQL relation ``(tree_id, node_id, source, done_seq, done_at)``: when each mined
    trajectory was complete (its last node executed, ``source`` 'mined') and, for each event
    type of ``others`` (type -> source, e.g. intent recycling's verdict), when such an event
    about a node came last."""
    sources = {E.NodeExpanded.TYPE: "mined", **(others or {})}
    for t, s in sources.items():
        if not (t.isidentifier() and s.isidentifier()):
            raise ValueError(f"event types and sources must be names: {t!r} -> {s!r}")
    cases = " ".join(f"WHEN '{t}' THEN '{s}'" for t, s in sources.items())
    return ("SELECT stream_id AS tree_id, CAST(payload ->> '$.node_id' AS INTEGER) AS node_id, "
            f"CASE type {cases} END AS source, max(seq) AS done_seq, max(recorded_at) AS done_at FROM events "
            f"WHERE type IN ({', '.join(repr(t) for t in sources)}) GROUP BY ALL")


def runs(store: Store) -> list[dict[str, Any]]:
    """Each mining run: when it started and finished, its tasks, its trees, how many of them
    finished and succeeded (the ``trees`` view), in the order they started."""
    cols, rows = store.sql(f"""
        WITH started AS (
            SELECT payload ->> '$.run_id' AS run_id, recorded_at AS started_at,
                   json_array_length(payload, '$.tasks') AS tasks
            FROM events WHERE type = '{E.RunStarted.TYPE}'),
        finished AS (SELECT payload ->> '$.run_id' AS run_id, recorded_at AS finished_at
                     FROM events WHERE type = '{E.RunFinished.TYPE}'),
        trees_of AS (SELECT run_id, count(*) AS trees, count(finished_at) AS finished,
                            count(*) FILTER (WHERE success) AS successes
                     FROM trees WHERE run_id IS NOT NULL GROUP BY run_id)
        SELECT s.run_id, s.started_at, f.finished_at, s.tasks, coalesce(t.trees, 0) AS trees,
               coalesce(t.finished, 0) AS finished, coalesce(t.successes, 0) AS successes
        FROM started s LEFT JOIN finished f USING (run_id) LEFT JOIN trees_of t USING (run_id)
        ORDER BY s.started_at""")
    return [dict(zip(cols, r)) for r in rows]


__all__ = ["Work", "completions", "latest_run", "runs", "simulated_trees", "trees_of_run", "work"]
