-- The last two views that read payload JSON (`candidates`, `judgments`, migration 002) read
-- projection tables instead: one row per proposed candidate and one per judgment, written
-- by the projection refresh from the typed events (m2store.reducer.rows: what a
-- candidates_proposed / node_judged row is), in the transaction and under the checkpoint
-- of proj_trees / proj_nodes.  The views keep their columns and types.  The projections
-- are rebuilt from the log on the next refresh, so that the new tables hold every event.
-- The rows are appended once each, with the checkpoint that passes their event (no key:
-- nothing replaces them).

CREATE TABLE proj_candidates (
    tree_id     VARCHAR NOT NULL,
    node_id     INTEGER NOT NULL,
    candidate   INTEGER NOT NULL,
    backend     VARCHAR,
    raw         VARCHAR,
    action      JSON,
    valid       BOOLEAN,
    error       VARCHAR,
    description VARCHAR,
    thought     VARCHAR,
    seq         BIGINT NOT NULL
);

CREATE TABLE proj_judgments (
    tree_id         VARCHAR NOT NULL,
    node_id         INTEGER NOT NULL,
    status          VARCHAR,
    reward          DOUBLE,
    rationale       VARCHAR,
    outcome_backend VARCHAR,
    logit_valid     DOUBLE,
    logit_invalid   DOUBLE,
    process_reward  DOUBLE,
    seq             BIGINT NOT NULL
);

DELETE FROM proj_nodes;
DELETE FROM proj_trees;
DELETE FROM projection_checkpoints WHERE name = 'trees';

CREATE OR REPLACE VIEW candidates AS
SELECT tree_id, node_id, candidate, backend, raw, action, valid, error, description, thought, seq
FROM proj_candidates;

CREATE OR REPLACE VIEW judgments AS
SELECT tree_id, node_id, status, reward, rationale, outcome_backend, logit_valid, logit_invalid,
       process_reward, seq
FROM proj_judgments;
