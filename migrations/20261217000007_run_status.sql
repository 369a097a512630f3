-- A run's lifecycle (server/src/leasing.rs): `active` runs have their queries leased;
-- `paused` ones keep their queries but lease none (answers on leases already held are still
-- accepted); `finished` ones lease none and refuse answers and new queries. The trainer sets
-- it (`PATCH /api/v1/runs/{id}`) and ends its run with `finished`.
ALTER TABLE runs ADD COLUMN status TEXT NOT NULL DEFAULT 'active'
    CHECK (status IN ('active', 'paused', 'finished'));
