-- Projections of tree streams.
-- Plain views compute from the log on every query (always current); proj_* tables are the
-- reducer's output, refreshed incrementally from projection_checkpoints (m2store.projections).

CREATE VIEW trees AS
WITH started AS (
    SELECT stream_id AS tree_id, recorded_at AS started_at, payload FROM events WHERE type = 'tree_started'
), finished AS (
    SELECT stream_id AS tree_id, recorded_at AS finished_at, payload FROM events WHERE type = 'tree_finished'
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
       f.finished_at,
       f.payload ->> '$.outcome'           AS outcome,
       coalesce(json_array_length(f.payload, '$.success_nodes') > 0, false) AS success,
       c.version, c.iterations, c.nodes
FROM started s JOIN counts c USING (tree_id) LEFT JOIN finished f USING (tree_id);

CREATE VIEW edges AS
SELECT e.stream_id AS tree_id,
       CAST(e.payload ->> '$.parent_id' AS INTEGER) AS parent_id,
       CAST(c ->> '$.node_id' AS INTEGER)          AS child_id,
       CAST(c ->> '$.rank' AS INTEGER)             AS rank,
       CAST(c ->> '$.prior' AS DOUBLE)             AS prior,
       CAST(c ->> '$.candidate' AS INTEGER)        AS candidate,
       c -> '$.action'                             AS action,
       c ->> '$.description'                       AS description,
       e.seq                                       AS created_seq
FROM events e, unnest(json_extract(e.payload, '$.children[*]')) AS u(c)
WHERE e.type = 'children_created';

CREATE VIEW nodes AS
WITH RECURSIVE created AS (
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
           CAST(payload ->> '$.ok' AS BOOLEAN) AS ok, payload -> '$.observation' AS observation,
           payload ->> '$.error' AS error
    FROM events WHERE type = 'node_expanded'
), judged AS (
    SELECT stream_id AS tree_id, CAST(payload ->> '$.node_id' AS INTEGER) AS node_id,
           arg_max(payload ->> '$.status', seq) AS status,
           arg_max(CAST(payload ->> '$.reward' AS DOUBLE), seq) AS reward
    FROM events WHERE type = 'node_judged' GROUP BY ALL
), visits AS (
    SELECT e.stream_id AS tree_id, CAST(p AS INTEGER) AS node_id, count(*) AS n,
           sum(CAST(e.payload ->> '$.reward' AS DOUBLE)) AS total_reward
    FROM events e, unnest(CAST(json_extract(e.payload, '$.path') AS INTEGER[])) AS u(p)
    WHERE e.type = 'backpropagated' GROUP BY ALL
)
SELECT c.tree_id, c.node_id, c.parent_id, d.depth, c.action, c.description, c.rank, c.prior,
       (c.node_id = 0 OR x.node_id IS NOT NULL) AS expanded,
       CASE WHEN c.node_id = 0 THEN true ELSE x.ok END AS ok,
       coalesce(c.root_observation, x.observation) AS observation,
       x.error,
       CASE WHEN x.ok = false THEN 'failure'
            WHEN j.status IS NOT NULL THEN j.status
            WHEN c.node_id = 0 THEN 'intermediate' END AS status,
       j.reward,
       CASE WHEN coalesce(v.n, 0) = 0 THEN c.prior ELSE v.total_reward / v.n END AS q,
       coalesce(v.n, 0) AS n,
       c.created_seq
FROM created c
JOIN depth d USING (tree_id, node_id)
LEFT JOIN expanded x USING (tree_id, node_id)
LEFT JOIN judged j USING (tree_id, node_id)
LEFT JOIN visits v USING (tree_id, node_id);

CREATE VIEW candidates AS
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
WHERE e.type = 'candidates_proposed';

CREATE VIEW judgments AS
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
FROM events WHERE type = 'node_judged';

-- The reducer's tree state, refreshed incrementally (m2store.projections.refresh).
CREATE TABLE proj_trees (
    tree_id      VARCHAR PRIMARY KEY,
    version      INTEGER NOT NULL,
    last_seq     BIGINT NOT NULL,
    intent       VARCHAR,
    task         JSON,
    config       JSON,
    agents       JSON,
    environment  JSON,
    seed         BIGINT,
    run_id       VARCHAR,
    finished     BOOLEAN,
    outcome      VARCHAR,
    final_best_path INTEGER[],
    iterations   INTEGER,
    model_calls  BIGINT,
    tokens       BIGINT,
    env_steps    BIGINT,
    env_failures INTEGER,
    rollouts     INTEGER
);

CREATE TABLE proj_nodes (
    tree_id     VARCHAR NOT NULL,
    node_id     INTEGER NOT NULL,
    parent_id   INTEGER,
    depth       INTEGER NOT NULL,
    action      JSON,
    description VARCHAR,
    rank        INTEGER,
    prior       DOUBLE,
    candidate   INTEGER,
    children    INTEGER[],
    expanded    BOOLEAN,
    ok          BOOLEAN,
    observation JSON,
    snapshot    VARCHAR,
    status      VARCHAR,
    reward      DOUBLE,
    q           DOUBLE,
    n           INTEGER,
    proposed    INTEGER,
    valid_proposed INTEGER,
    PRIMARY KEY (tree_id, node_id)
);

-- Every root-to-node path of every tree, with its actions and observations.
-- source = 'mined' for paths of the search itself.
CREATE VIEW trajectories AS
WITH RECURSIVE walk AS (
    SELECT tree_id, node_id, [node_id] AS path, [] :: JSON[] AS actions,
           [] :: VARCHAR[] AS descriptions, [observation] AS observations
    FROM proj_nodes WHERE node_id = 0
    UNION ALL
    SELECT n.tree_id, n.node_id, list_append(w.path, n.node_id), list_append(w.actions, n.action),
           list_append(w.descriptions, n.description), list_append(w.observations, n.observation)
    FROM proj_nodes n JOIN walk w ON n.tree_id = w.tree_id AND n.parent_id = w.node_id
    WHERE n.expanded
)
SELECT w.tree_id, w.node_id, 'mined' AS source, t.intent, len(w.path) - 1 AS length,
       n.status, n.q, n.n, w.path, w.actions, w.descriptions, w.observations
FROM walk w JOIN proj_nodes n USING (tree_id, node_id) JOIN proj_trees t USING (tree_id)
WHERE w.node_id <> 0;
