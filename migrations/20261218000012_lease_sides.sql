-- Left/right order per lease (issue 17, item 3; server/src/leasing/mod.rs): a labeller is
-- shown a pair in the order drawn when its lease row was made, `swapped` = 1 when the
-- query's right clip is shown on the left. The answer, given about what was shown, is
-- stored about the query as posted (left and right exchanged back); `labels.swapped`
-- records the order it was given in, so position bias can be measured. Old rows: as posted.
ALTER TABLE leases ADD COLUMN swapped INTEGER NOT NULL DEFAULT 0 CHECK (swapped IN (0, 1));
ALTER TABLE labels ADD COLUMN swapped INTEGER NOT NULL DEFAULT 0 CHECK (swapped IN (0, 1));
