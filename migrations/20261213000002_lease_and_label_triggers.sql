-- The bookkeeping that follows a lease or a label, done inside SQLite so that leasing and
-- answering are one statement each (see server/src/leasing.rs). One statement is one atomic,
-- serialisable transaction; the triggers run inside it.

-- Whether this label was its query's last missing one (set by the answering statement).
ALTER TABLE labels ADD COLUMN completes INTEGER NOT NULL DEFAULT 0;

-- A label counts towards its query; the last one numbers the completion (the preferences
-- cursor) and releases every lease on the query; any other releases the labeller's own lease.
CREATE TRIGGER label_counted AFTER INSERT ON labels
BEGIN
    UPDATE queries SET
        n_left = n_left + (NEW.choice = 'left'),
        n_right = n_right + (NEW.choice = 'right'),
        n_equal = n_equal + (NEW.choice = 'equal'),
        n_incomparable = n_incomparable + (NEW.choice = 'incomparable'),
        completed_seq = CASE WHEN NEW.completes
            THEN (SELECT COALESCE(MAX(completed_seq), 0) + 1 FROM queries) END,
        completed_at = CASE WHEN NEW.completes THEN NEW.answered_at END
    WHERE id = NEW.query_id;
    DELETE FROM leases
    WHERE query_id = NEW.query_id AND (NEW.completes OR labeller_id = NEW.labeller_id);
END;

-- When a lease takes a query's last free slot, no slot frees before the earliest live lease
-- expires: record that as `available_at` so the lease scan skips the query until then.
-- `leased_at` stands in for "now"; an older value only makes `available_at` earlier, which
-- costs the scan one exact check and is never wrong.
CREATE TRIGGER lease_taken AFTER INSERT ON leases
BEGIN
    UPDATE queries SET available_at =
        (SELECT MIN(expires_at) FROM leases
         WHERE query_id = NEW.query_id AND expires_at > NEW.leased_at)
    WHERE id = NEW.query_id
      AND labels_required <= n_left + n_right + n_equal + n_incomparable
          + (SELECT COUNT(*) FROM leases
             WHERE query_id = NEW.query_id AND expires_at > NEW.leased_at);
END;

CREATE TRIGGER lease_renewed AFTER UPDATE ON leases
BEGIN
    UPDATE queries SET available_at =
        (SELECT MIN(expires_at) FROM leases
         WHERE query_id = NEW.query_id AND expires_at > NEW.leased_at)
    WHERE id = NEW.query_id
      AND labels_required <= n_left + n_right + n_equal + n_incomparable
          + (SELECT COUNT(*) FROM leases
             WHERE query_id = NEW.query_id AND expires_at > NEW.leased_at);
END;

-- The preferences page's index, no longer partial: SQLite re-prepares a statement whenever a
-- bound value changes if the planner had to compare that parameter against a partial index's
-- `IS NOT NULL` condition, which every hot statement on `queries` did. A full index on
-- (run_id, completed_seq) serves `completed_seq > ?` just as well (NULLs sort first).
DROP INDEX queries_completed;
CREATE INDEX queries_by_completion ON queries (run_id, completed_seq);
