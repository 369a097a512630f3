-- Who may take which query is now decided in memory (server/src/leasing.rs, the `Book`);
-- the store keeps the lease rows as the record. `queries.available_at` only guided the old
-- lease statement's index scan, so the triggers that kept it up to date go: each cost an
-- UPDATE of the query row and its index entry on every lease. The column stays (0 on new
-- rows, stale on old ones) and nothing reads it.
DROP TRIGGER lease_taken;
DROP TRIGGER lease_renewed;
