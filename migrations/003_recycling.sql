-- Intent recycling (recycler/, docs/RECYCLING.md).
-- The reducer's recycling state per tree (node id -> stage, node id -> verified intent),
-- the plain views over the recycling events, and `trajectories` with the recycled rows.

ALTER TABLE proj_trees ADD COLUMN recycle_stage MAP(INTEGER, VARCHAR);
ALTER TABLE proj_trees ADD COLUMN recycled MAP(INTEGER, VARCHAR);

-- Every candidate path the recycler considered (one row per last node), from the events:
-- stage = filtered_out | passed | generated | recycled | rejected (the last one reached).
CREATE VIEW recycling AS
WITH filtered AS (
    SELECT stream_id AS tree_id, CAST(payload ->> '$.node_id' AS INTEGER) AS node_id,
           CAST(payload ->> '$.score' AS DOUBLE) AS score, CAST(payload ->> '$.threshold' AS DOUBLE) AS threshold,
           CAST(payload ->> '$.passed' AS BOOLEAN) AS passed, payload ->> '$.rationale' AS filter_rationale,
           payload ->> '$.backend' AS filter_backend, seq AS filtered_seq
    FROM events WHERE type = 'recycle_filtered'
), generated AS (
    SELECT stream_id AS tree_id, CAST(payload ->> '$.node_id' AS INTEGER) AS node_id,
           payload ->> '$.intent' AS generated_intent, payload ->> '$.backend' AS intent_backend
    FROM events WHERE type = 'recycled_intent_generated'
), verdict AS (
    SELECT stream_id AS tree_id, CAST(payload ->> '$.node_id' AS INTEGER) AS node_id, 'recycled' AS stage,
           NULL AS reason, payload ->> '$.detail' AS detail,
           payload -> '$.judgment' ->> '$.rationale' AS judge_rationale,
           payload -> '$.judgment' ->> '$.backend' AS judge_backend, seq AS verdict_seq
    FROM events WHERE type = 'trajectory_recycled'
    UNION ALL
    SELECT stream_id, CAST(payload ->> '$.node_id' AS INTEGER), 'rejected', payload ->> '$.reason',
           payload ->> '$.detail', payload -> '$.judgment' ->> '$.rationale',
           payload -> '$.judgment' ->> '$.backend', seq
    FROM events WHERE type = 'recycle_rejected'
)
SELECT f.tree_id, f.node_id,
       coalesce(v.stage, CASE WHEN g.node_id IS NOT NULL THEN 'generated'
                              WHEN f.passed THEN 'passed' ELSE 'filtered_out' END) AS stage,
       CASE WHEN v.stage = 'recycled' THEN g.generated_intent END AS intent,
       f.score, f.threshold, f.passed, g.generated_intent, v.reason, v.detail,
       f.filter_rationale, v.judge_rationale, f.filter_backend, g.intent_backend, v.judge_backend,
       f.filtered_seq AS seq
FROM filtered f LEFT JOIN generated g USING (tree_id, node_id) LEFT JOIN verdict v USING (tree_id, node_id);

-- The recycled trajectories' intents (verified by the judge).
CREATE VIEW recycled AS
SELECT tree_id, node_id, intent, score, filter_backend, intent_backend, judge_backend, judge_rationale, seq
FROM recycling WHERE stage = 'recycled';

-- Every root-to-node path of every tree (source = 'mined'), plus one row per recycled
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
    SELECT tree_id, CAST(e.key AS INTEGER), 'recycled', e.value, 'success'
    FROM (SELECT tree_id, unnest(map_entries(recycled)) AS e FROM proj_trees WHERE recycled IS NOT NULL)
)
SELECT w.tree_id, w.node_id, s.source, s.intent, len(w.path) - 1 AS length,
       s.status, n.q, n.n, w.path, w.actions, w.descriptions, w.observations
FROM walk w JOIN sources s USING (tree_id, node_id) JOIN proj_nodes n USING (tree_id, node_id)
WHERE w.node_id <> 0;
