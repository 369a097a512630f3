-- The lookups of the hot path on PostgreSQL (server/src/leasing/postgres.rs), which decides
-- leases and answers with statements where SQLite decides them in its in-memory lease book,
-- and so reads what SQLite's 20261213000006_drop_unread_indexes.sql dropped as unread there,
-- and one more. Without them (docs/SERVER.md, "Load benchmark", PostgreSQL):
-- - `queries_lease_order`: the pick walks the open queries in lease order (priority, then
--   oldest) and stops at the first with a free slot, instead of reading and sorting every
--   open query on every `GET next`; completed queries are not in it.
-- - `queries_by_duplicate`: an answer that completes its query settles the query's open
--   duplicates, found here instead of by reading every query of the store; only open
--   duplicates are in it.
-- - `labels_by_labeller`: the answers a labeller gave since its last check (every lease, with
--   `--check-every`), and a run's quota.
-- - `leases_by_labeller`: the live lease a labeller holds, looked up first by every lease.
-- PostgreSQL only: server/tests/api/postgres.rs lists them as the indexes SQLite's schema has
-- not, and holds the hot statements' plans to them.
CREATE INDEX queries_lease_order ON queries (priority DESC, id) WHERE completed_seq IS NULL;
CREATE INDEX queries_by_duplicate ON queries (duplicate_of)
    WHERE duplicate_of IS NOT NULL AND completed_seq IS NULL;
CREATE INDEX labels_by_labeller ON labels (labeller_id);
CREATE INDEX leases_by_labeller ON leases (labeller_id);
