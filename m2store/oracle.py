"""The oracle of ``m2 db verify``: the facts of the projections computed a second way, in SQL
straight from the events' payloads (the views of migration 002, kept as a test).

:func:`m2store.projections.verify` compares them with the fold of the log, the projection
tables and the views over them.  Only verify runs these; users query the views over the
projection tables.  Q is not computed here: it is the reducer's alone (eq. 2,
:mod:`m2store.reducer`); the oracle checks what Q is made of — each node's visits N (the
backpropagated paths through it) and the rewards the judge recorded.

Another catalog's part of verify (intent recycling's) reads its payloads through
:func:`payload_rows`, so that the only SQL over payloads is in the store.
"""

from __future__ import annotations

from typing import Any, Sequence

_ORACLE_EDGES = """
SELECT e.stream_id AS tree_id,
       CAST(e.payload ->> '$.parent_id' AS INTEGER) AS parent_id,
       CAST(c ->> '$.node_id' AS INTEGER)          AS child_id,
       CAST(c ->> '$.rank' AS INTEGER)             AS rank,
       CAST(c ->> '$.prior' AS DOUBLE)             AS prior,
       c -> '$.action'                             AS action,
       c ->> '$.description'                       AS description,
       e.seq                                       AS created_seq
FROM events e, unnest(json_extract(e.payload, '$.children[*]')) AS u(c)
WHERE e.type = 'children_created'"""

ORACLE_NODES = f"""
WITH RECURSIVE edges AS ({_ORACLE_EDGES}), created AS (
    SELECT stream_id AS tree_id, 0 AS node_id, CAST(NULL AS INTEGER) AS parent_id,
           CAST(NULL AS JSON) AS action, '' AS description, CAST(NULL AS INTEGER) AS rank,
           CAST(0.0 AS DOUBLE) AS prior, payload -> '$.root' AS root_observation, seq AS created_seq
    FROM events WHERE type = 'tree_started'
    UNION ALL
    SELECT tree_id, child_id, parent_id, action, description, rank, prior, NULL, created_seq FROM edges
), depth AS (
    SELECT tree_id, node_id, 0 AS depth FROM created WHERE node_id = 0
    UNION ALL
    SELECT c.tree_id, c.node_id, d.depth + 1
    FROM created c JOIN depth d ON c.tree_id = d.tree_id AND c.parent_id = d.node_id
), expanded AS (
    SELECT stream_id AS tree_id, CAST(payload ->> '$.node_id' AS INTEGER) AS node_id,
           CAST(payload ->> '$.ok' AS BOOLEAN) AS ok, payload -> '$.observation' AS observation
    FROM events WHERE type = 'node_expanded'
), judged AS (
    SELECT stream_id AS tree_id, CAST(payload ->> '$.node_id' AS INTEGER) AS node_id,
           arg_max(payload ->> '$.status', seq) AS status,
           arg_max(CAST(payload ->> '$.reward' AS DOUBLE), seq) AS reward
    FROM events WHERE type = 'node_judged' GROUP BY ALL
), visits AS (
    SELECT e.stream_id AS tree_id, CAST(p AS INTEGER) AS node_id, count(*) AS n
    FROM events e, unnest(CAST(json_extract(e.payload, '$.path') AS INTEGER[])) AS u(p)
    WHERE e.type = 'backpropagated' GROUP BY ALL
)
SELECT c.tree_id, c.node_id, c.parent_id, d.depth, c.action, c.rank, c.prior,
       (c.node_id = 0 OR x.node_id IS NOT NULL) AS expanded,
       coalesce(c.root_observation, x.observation) AS observation,
       CASE WHEN x.ok = false THEN 'failure'
            WHEN j.status IS NOT NULL THEN j.status
            WHEN c.node_id = 0 THEN 'intermediate' END AS status,
       j.reward,
       coalesce(v.n, 0) AS n
FROM created c
JOIN depth d USING (tree_id, node_id)
LEFT JOIN expanded x USING (tree_id, node_id)
LEFT JOIN judged j USING (tree_id, node_id)
LEFT JOIN visits v USING (tree_id, node_id)"""

ORACLE_TREES = """
SELECT stream_id AS tree_id,
       max(version) AS version,
       count(*) FILTER (WHERE type = 'node_selected') AS iterations,
       1 + coalesce(sum(json_array_length(payload, '$.children')) FILTER (WHERE type = 'children_created'), 0)
           AS nodes,
       CASE WHEN bool_or(type = 'tree_errored') THEN 'errored'
            ELSE max(payload ->> '$.outcome') FILTER (WHERE type = 'tree_finished') END AS outcome
FROM events GROUP BY stream_id"""


# what the ``candidates`` and ``judgments`` views said before they read proj_candidates /
# proj_judgments (migration 002)
ORACLE_CANDIDATES = """
SELECT e.stream_id AS tree_id,
       CAST(e.payload ->> '$.node_id' AS INTEGER) AS node_id,
       CAST(c ->> '$.index' AS INTEGER)           AS candidate,
       c ->> '$.backend'                          AS backend,
       c ->> '$.raw'                              AS raw,
       c -> '$.action'                            AS action,
       (c ->> '$.action') IS NOT NULL AND json_type(c, '$.action') <> 'NULL' AS valid,
       c ->> '$.error'                            AS error,
       c ->> '$.description'                      AS description,
       c ->> '$.thought'                          AS thought,
       e.seq
FROM events e, unnest(json_extract(e.payload, '$.candidates[*]')) AS u(c)
WHERE e.type = 'candidates_proposed'"""

ORACLE_JUDGMENTS = """
SELECT stream_id AS tree_id,
       CAST(payload ->> '$.node_id' AS INTEGER) AS node_id,
       payload ->> '$.status'                   AS status,
       CAST(payload ->> '$.reward' AS DOUBLE)   AS reward,
       payload -> '$.outcome' ->> '$.rationale' AS rationale,
       payload -> '$.outcome' ->> '$.backend'   AS outcome_backend,
       TRY_CAST(payload -> '$.process' ->> '$.logit_valid' AS DOUBLE)   AS logit_valid,
       TRY_CAST(payload -> '$.process' ->> '$.logit_invalid' AS DOUBLE) AS logit_invalid,
       TRY_CAST(payload -> '$.process' ->> '$.reward' AS DOUBLE)        AS process_reward,
       seq
FROM events WHERE type = 'node_judged'"""


# the facts of a node the oracle computes (ORACLE_NODES' columns, but its tree and node ids)
NODE_FACTS = ("parent_id", "depth", "action", "rank", "prior", "expanded", "observation", "status", "reward", "n")


def payload_rows(store: Any, stream_id: str, event_type: str, fields: Sequence[str]) -> list[tuple[Any, ...]]:
    """The given top-level payload fields (as text; an integer-valued ``node_id`` as an
    integer) of a stream's events of one type, in log order."""
    if not all(f.isidentifier() for f in fields):
        raise ValueError(f"payload fields must be names: {list(fields)}")
    cols = ", ".join(f"CAST(payload ->> '$.{f}' AS INTEGER)" if f == "node_id" else f"payload ->> '$.{f}'"
                     for f in fields)
    return store.con.execute(f"SELECT {cols} FROM events WHERE stream_id = ? AND type = ? ORDER BY seq",
                             [stream_id, event_type]).fetchall()


__all__ = ["NODE_FACTS", "ORACLE_CANDIDATES", "ORACLE_JUDGMENTS", "ORACLE_NODES", "ORACLE_TREES", "payload_rows"]
