-- The append-only event log: the system of record.
-- seq: global order, assigned by the single writer.  (stream_id, version): a per-stream
-- version, UNIQUE, so a stale writer fails instead of interleaving.  event_id: UUID,
-- UNIQUE, makes a retried batch recognisable.
CREATE TABLE events (
    seq            BIGINT PRIMARY KEY,
    event_id       UUID NOT NULL UNIQUE,
    stream_id      VARCHAR NOT NULL,
    version        INTEGER NOT NULL,
    type           VARCHAR NOT NULL,
    schema_version SMALLINT NOT NULL,
    payload        JSON NOT NULL,
    recorded_at    TIMESTAMPTZ NOT NULL,
    run_id         VARCHAR,
    UNIQUE (stream_id, version)
);

-- Where each incrementally refreshed projection has got to.
CREATE TABLE projection_checkpoints (
    name       VARCHAR PRIMARY KEY,
    last_seq   BIGINT NOT NULL,
    updated_at TIMESTAMPTZ NOT NULL
);
