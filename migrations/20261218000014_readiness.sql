-- The write-path probe of /readyz and of start-up (server/src/writer.rs, PROBE_SQL): one row,
-- rewritten by each probe, so that a probe takes the write lock, appends to the WAL and
-- commits as an answer does, and leaves nothing behind.
CREATE TABLE readiness (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    probed_at INTEGER NOT NULL
);
