-- Every view reads the reducers' state (projection tables), none re-interprets payloads.
-- The tree reducer's state gains what the views show: each node's environment error and
-- the seq of the event that created it, each tree's start and end times (and each node's
-- rounds of proposals, so that the tables hold the whole state).  The recycling
-- state moves out of proj_trees into its own table (the recycling catalog's reducer,
-- recycler.events); the projections are rebuilt from the log on the next refresh.
-- `trajectories` is defined here once (002 and 003 each had a copy).

ALTER TABLE proj_nodes ADD COLUMN error VARCHAR;
ALTER TABLE proj_nodes ADD COLUMN created_seq BIGINT;
ALTER TABLE proj_nodes ADD COLUMN rounds INTEGER;
ALTER TABLE proj_trees ADD COLUMN started_at TIMESTAMPTZ;
ALTER TABLE proj_trees ADD COLUMN finished_at TIMESTAMPTZ;

-- One row per candidate path the recycler considered (named by its last node).
CREATE TABLE proj_recycling (
    tree_id          VARCHAR NOT NULL,
    node_id          INTEGER NOT NULL,
    stage            VARCHAR NOT NULL,
    intent           VARCHAR,
    score            DOUBLE,
    threshold        DOUBLE,
    passed           BOOLEAN,
    generated_intent VARCHAR,
    reason           VARCHAR,
    detail           VARCHAR,
    filter_rationale VARCHAR,
    judge_rationale  VARCHAR,
    filter_backend   VARCHAR,
    intent_backend   VARCHAR,
    judge_backend    VARCHAR,
    seq              BIGINT,
    PRIMARY KEY (tree_id, node_id)
);

DELETE FROM proj_nodes;
DELETE FROM proj_trees;
DELETE FROM projection_checkpoints WHERE name = 'trees';

CREATE OR REPLACE VIEW trees AS
SELECT t.tree_id,
       t.intent,
       t.task ->> '$.task_id'                          AS task_id,
       t.task ->> '$.template'                         AS template,
       t.task ->> '$.app'                              AS app,
       TRY_CAST(t.task ->> '$.length' AS INTEGER)      AS task_length,
       t.config ->> '$.variant'                        AS variant,
       t.seed,
       t.run_id,
       t.started_at,
       t.finished_at,
       t.outcome,
       coalesce(t.outcome <> 'errored' AND c.successes > 0, false) AS success,
       t.version, t.iterations, c.nodes,
       t.error ->> '$.kind'                            AS error_kind,
       t.error ->> '$.message'                         AS error_message,
       t.error ->> '$.where'                           AS error_where,
       t.error ->> '$.phase'                           AS error_phase
FROM proj_trees t
JOIN (SELECT tree_id, count(*) AS nodes, count(*) FILTER (WHERE status = 'success') AS successes
      FROM proj_nodes GROUP BY tree_id) c USING (tree_id);

CREATE OR REPLACE VIEW nodes AS
SELECT tree_id, node_id, parent_id, depth, action, description, rank, prior, expanded, ok, observation,
       error, status, reward, q, n, created_seq
FROM proj_nodes;

CREATE OR REPLACE VIEW edges AS
SELECT tree_id, parent_id, node_id AS child_id, rank, prior, candidate, action, description, created_seq
FROM proj_nodes WHERE parent_id IS NOT NULL;

-- Every candidate path the recycler considered: stage = filtered_out | passed | generated |
-- recycled | rejected (the last one reached).
CREATE OR REPLACE VIEW recycling AS
SELECT tree_id, node_id, stage, intent, score, threshold, passed, generated_intent, reason, detail,
       filter_rationale, judge_rationale, filter_backend, intent_backend, judge_backend, seq
FROM proj_recycling;

-- The recycled trajectories' intents (verified by the judge).
CREATE OR REPLACE VIEW recycled AS
SELECT tree_id, node_id, intent, score, filter_backend, intent_backend, judge_backend, judge_rationale, seq
FROM proj_recycling WHERE stage = 'recycled';

-- Every root-to-node path of executed nodes (source = 'mined'), plus one row per recycled
-- trajectory (source = 'recycled', intent = the generated intent, status = 'success': the
-- judge verified the path against that intent; q and n are the node's search statistics).
CREATE OR REPLACE VIEW trajectories AS
WITH RECURSIVE walk AS (
    SELECT tree_id, node_id, [node_id] AS path, [] :: JSON[] AS actions,
           [] :: VARCHAR[] AS descriptions, [observation] AS observations
    FROM proj_nodes WHERE node_id = 0
    UNION ALL
    SELECT n.tree_id, n.node_id, list_append(w.path, n.node_id), list_append(w.actions, n.action),
           list_append(w.descriptions, n.description), list_append(w.observations, n.observation)
    FROM proj_nodes n JOIN walk w ON n.tree_id = w.tree_id AND n.parent_id = w.node_id
    WHERE n.expanded
), sources AS (
    SELECT tree_id, node_id, 'mined' AS source, t.intent, n.status
    FROM proj_nodes n JOIN proj_trees t USING (tree_id)
    UNION ALL
    SELECT tree_id, node_id, 'recycled', intent, 'success'
    FROM proj_recycling WHERE stage = 'recycled'
)
SELECT w.tree_id, w.node_id, s.source, s.intent, len(w.path) - 1 AS length,
       s.status, n.q, n.n, w.path, w.actions, w.descriptions, w.observations
FROM walk w JOIN sources s USING (tree_id, node_id) JOIN proj_nodes n USING (tree_id, node_id)
WHERE w.node_id <> 0;

ALTER TABLE proj_trees DROP COLUMN recycle_stage;
ALTER TABLE proj_trees DROP COLUMN recycled;
