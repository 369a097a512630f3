-- The dashboard's progress against the budget (issue 17, item 7): the number of queries the
-- trainer means to ask over the whole run (`--max-queries`), sent with `POST /api/v1/runs`.
-- NULL: not said (the index then measures progress against the queries posted so far).
ALTER TABLE runs ADD COLUMN budget INTEGER CHECK (budget BETWEEN 1 AND 10000000);
