-- Indexes that nothing reads any more. Since leases are decided in memory
-- (20261213000004_leases_in_memory.sql) no statement looks up open queries by priority, nor
-- labels or leases by labeller, yet every lease and answer kept these indexes up to date.
-- `labels_by_labeller` cost the most: with many labellers each answer lands in another leaf
-- page of it, and each dirty page is a 4 KiB frame in the WAL at the next commit.
-- (Nothing deletes labellers, so the foreign keys on `labeller_id` need no child index.)
DROP INDEX queries_open;
DROP INDEX labels_by_labeller;
DROP INDEX leases_by_labeller;
