-- The labelling service's store. Applied by `sqlx::migrate!` at start-up; never edit a
-- migration once it has been applied anywhere: add a new file instead.
-- Times are unix milliseconds (UTC). Tables are STRICT so a wrong type is an error.

-- The admin token's SHA-256 (one row). The token itself is never stored.
CREATE TABLE admin_token (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    token_hash BLOB NOT NULL,
    created_at INTEGER NOT NULL
) STRICT;

CREATE TABLE labellers (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    token_hash BLOB NOT NULL UNIQUE,
    created_at INTEGER NOT NULL
) STRICT;

CREATE TABLE runs (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    env TEXT NOT NULL,
    config TEXT, -- JSON, as the trainer sent it
    created_at INTEGER NOT NULL
) STRICT;

-- One query: a pair of clips waiting for `labels_required` labels from different labellers.
-- The label counts are kept here so that μ and the preference page need no join;
-- `completed_seq` orders completions for the preferences cursor. The clips come last in the
-- row so that scanning the small columns never touches their overflow pages.
CREATE TABLE queries (
    id INTEGER PRIMARY KEY,
    run_id INTEGER NOT NULL REFERENCES runs (id),
    client_id TEXT NOT NULL,
    labels_required INTEGER NOT NULL CHECK (labels_required BETWEEN 1 AND 9),
    priority REAL NOT NULL DEFAULT 0,
    created_at INTEGER NOT NULL,
    n_left INTEGER NOT NULL DEFAULT 0,
    n_right INTEGER NOT NULL DEFAULT 0,
    n_equal INTEGER NOT NULL DEFAULT 0,
    n_incomparable INTEGER NOT NULL DEFAULT 0,
    -- A lower bound on when a lease slot may next be free: 0 while one is, else the earliest
    -- expiry among the live leases. Lets the lease scan skip full queries in the index.
    available_at INTEGER NOT NULL DEFAULT 0,
    completed_seq INTEGER UNIQUE,
    completed_at INTEGER,
    left_clip TEXT NOT NULL,
    right_clip TEXT NOT NULL,
    UNIQUE (run_id, client_id)
) STRICT;

-- The lease scan: open queries, highest priority first, then oldest.
CREATE INDEX queries_open ON queries (priority DESC, id, available_at)
    WHERE completed_seq IS NULL;
-- The preferences page: a run's completions in order.
CREATE INDEX queries_completed ON queries (run_id, completed_seq)
    WHERE completed_seq IS NOT NULL;

-- Outstanding leases, one per (query, labeller). A lease row is deleted when that labeller
-- answers or the query completes; an expired one stays until then (a late answer is still
-- accepted while the query needs labels).
CREATE TABLE leases (
    query_id INTEGER NOT NULL REFERENCES queries (id),
    labeller_id INTEGER NOT NULL REFERENCES labellers (id),
    leased_at INTEGER NOT NULL,
    expires_at INTEGER NOT NULL,
    PRIMARY KEY (query_id, labeller_id)
) STRICT, WITHOUT ROWID;

CREATE INDEX leases_by_labeller ON leases (labeller_id, expires_at);

-- Accepted answers, at most one per (query, labeller).
CREATE TABLE labels (
    query_id INTEGER NOT NULL REFERENCES queries (id),
    labeller_id INTEGER NOT NULL REFERENCES labellers (id),
    choice TEXT NOT NULL CHECK (choice IN ('left', 'right', 'equal', 'incomparable')),
    leased_at INTEGER NOT NULL,
    answered_at INTEGER NOT NULL,
    PRIMARY KEY (query_id, labeller_id)
) STRICT, WITHOUT ROWID;

CREATE INDEX labels_by_labeller ON labels (labeller_id);
