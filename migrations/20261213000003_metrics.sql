-- The trainer's metrics, pushed with `POST /api/v1/runs/{run_id}/metrics` so that the index
-- page can draw each run's live curves (server/src/routes/metrics.rs). One row per
-- (run, metric name, step); re-posting a step overwrites its value. The key's order serves
-- the only read: one series of one run, in step order, after a step.
CREATE TABLE metrics (
    run_id INTEGER NOT NULL REFERENCES runs (id),
    name TEXT NOT NULL,
    step INTEGER NOT NULL CHECK (step >= 0),
    value REAL NOT NULL,
    PRIMARY KEY (run_id, name, step)
) STRICT, WITHOUT ROWID;
