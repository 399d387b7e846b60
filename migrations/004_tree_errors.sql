-- A tree whose search raised an unexpected exception ends with `tree_errored` (kind,
-- message, where, phase, node, traceback blob) instead of `tree_finished`.
-- The reducer keeps the error in its tree state; the `trees` view shows outcome 'errored'
-- and the error's facts.

ALTER TABLE proj_trees ADD COLUMN error JSON;

CREATE OR REPLACE VIEW trees AS
WITH started AS (
    SELECT stream_id AS tree_id, recorded_at AS started_at, payload FROM events WHERE type = 'tree_started'
), finished AS (
    SELECT stream_id AS tree_id, recorded_at AS finished_at, payload FROM events WHERE type = 'tree_finished'
), errored AS (
    SELECT stream_id AS tree_id, recorded_at AS errored_at, payload FROM events WHERE type = 'tree_errored'
), counts AS (
    SELECT stream_id AS tree_id,
           max(version) AS version,
           count(*) FILTER (WHERE type = 'node_selected') AS iterations,
           1 + coalesce(sum(json_array_length(payload, '$.children')) FILTER (WHERE type = 'children_created'), 0) AS nodes
    FROM events GROUP BY stream_id
)
SELECT s.tree_id,
       s.payload ->> '$.intent'            AS intent,
       s.payload -> '$.task' ->> '$.task_id'  AS task_id,
       s.payload -> '$.task' ->> '$.template' AS template,
       s.payload -> '$.task' ->> '$.app'      AS app,
       TRY_CAST(s.payload -> '$.task' ->> '$.length' AS INTEGER) AS task_length,
       s.payload -> '$.config' ->> '$.variant' AS variant,
       CAST(s.payload ->> '$.seed' AS BIGINT) AS seed,
       s.payload ->> '$.run_id'            AS run_id,
       s.started_at,
       coalesce(f.finished_at, e.errored_at) AS finished_at,
       CASE WHEN e.tree_id IS NOT NULL THEN 'errored' ELSE f.payload ->> '$.outcome' END AS outcome,
       coalesce(json_array_length(f.payload, '$.success_nodes') > 0, false) AS success,
       c.version, c.iterations, c.nodes,
       e.payload ->> '$.kind'              AS error_kind,
       e.payload ->> '$.message'           AS error_message,
       e.payload ->> '$.where'             AS error_where,
       e.payload ->> '$.phase'             AS error_phase
FROM started s JOIN counts c USING (tree_id) LEFT JOIN finished f USING (tree_id) LEFT JOIN errored e USING (tree_id);
