-- Labeller quality and accidental duplicates (issue 17, item 4; server/src/leasing.rs).
--
-- A check query is never a preference: it never completes, is never counted in a run's
-- queries, and each labeller answers it at most once.
-- - `gold`: the known answer of a gold pair (posted with `"gold": "left"`, ...).
-- - `repeat_of`: the query whose pair this one asks again, deliberately (`"repeat_of":
--   "<client_id>"`); offered only to labellers who answered that one.
-- A preference query posted with the same pair (either order) as an open preference query of
-- its run is a duplicate: `duplicate_of` names that query, it is never leased, and it
-- completes with that query's counts when that query completes.
-- `swapped`: for a repeat or a duplicate, its left clip is the other query's right one.
-- `pair_key`: SHA-256 of the pair's two clips in a fixed order (preference queries only), to
-- find duplicates. A full index, not a partial one: see 20261213000002.
ALTER TABLE queries ADD COLUMN gold TEXT
    CHECK (gold IN ('left', 'right', 'equal', 'incomparable'));
ALTER TABLE queries ADD COLUMN repeat_of INTEGER REFERENCES queries (id);
ALTER TABLE queries ADD COLUMN duplicate_of INTEGER REFERENCES queries (id);
ALTER TABLE queries ADD COLUMN swapped INTEGER NOT NULL DEFAULT 0 CHECK (swapped IN (0, 1));
ALTER TABLE queries ADD COLUMN pair_key BLOB;
CREATE INDEX queries_by_pair ON queries (run_id, pair_key);

-- An admin can exclude a labeller's answers from μ (`PATCH /api/v1/labellers/{id}` with
-- `"exclude_answers": true`): the preferences read after that leave them out.
ALTER TABLE labellers ADD COLUMN answers_excluded INTEGER NOT NULL DEFAULT 0
    CHECK (answers_excluded IN (0, 1));
