-- Each run's query counts kept as they change (issue 18, item 6; server/src/store/runs.rs), so
-- that the public index page and `GET /api/v1/runs` read one row per run instead of
-- aggregating every query of every run (at 40,000 queries `GET /` took ~30 ms). Only
-- preference queries count (check queries, gold pairs and repeats, are no preferences):
-- `posted` of them in all, `complete` completed with at least one left, right or equal
-- answer, `discarded` completed with none (every answer "incomparable"). What is leased
-- depends on the time, so it is still counted when read, from the (small) `leases` table.
CREATE TABLE run_counts (
    run_id INTEGER PRIMARY KEY REFERENCES runs (id),
    posted INTEGER NOT NULL DEFAULT 0,
    complete INTEGER NOT NULL DEFAULT 0,
    discarded INTEGER NOT NULL DEFAULT 0
) STRICT;

INSERT INTO run_counts (run_id, posted, complete, discarded)
SELECT r.id,
       COUNT(q.id),
       COALESCE(SUM(q.completed_seq IS NOT NULL AND q.n_left + q.n_right + q.n_equal > 0), 0),
       COALESCE(SUM(q.completed_seq IS NOT NULL AND q.n_left + q.n_right + q.n_equal = 0), 0)
FROM runs r
LEFT JOIN queries q ON q.run_id = r.id AND q.gold IS NULL AND q.repeat_of IS NULL
GROUP BY r.id;

CREATE TRIGGER run_counted AFTER INSERT ON runs
BEGIN
    INSERT INTO run_counts (run_id) VALUES (NEW.id);
END;

-- A query is posted open; one posted complete (nothing does that today) counts as both.
CREATE TRIGGER query_posted AFTER INSERT ON queries
WHEN NEW.gold IS NULL AND NEW.repeat_of IS NULL
BEGIN
    UPDATE run_counts SET
        posted = posted + 1,
        complete = complete + (NEW.completed_seq IS NOT NULL
                               AND NEW.n_left + NEW.n_right + NEW.n_equal > 0),
        discarded = discarded + (NEW.completed_seq IS NOT NULL
                                 AND NEW.n_left + NEW.n_right + NEW.n_equal = 0)
    WHERE run_id = NEW.run_id;
END;

-- A query completes once (`label_counted` for its last label, or a duplicate settled with the
-- counts of the query it duplicates); nothing reopens one.
CREATE TRIGGER query_completed AFTER UPDATE OF completed_seq ON queries
WHEN OLD.completed_seq IS NULL AND NEW.completed_seq IS NOT NULL
     AND NEW.gold IS NULL AND NEW.repeat_of IS NULL
BEGIN
    UPDATE run_counts SET
        complete = complete + (NEW.n_left + NEW.n_right + NEW.n_equal > 0),
        discarded = discarded + (NEW.n_left + NEW.n_right + NEW.n_equal = 0)
    WHERE run_id = NEW.run_id;
END;
