//! The hot path on PostgreSQL: leases and answers decided by the database, not by an
//! in-process [`super::Book`], so any number of server replicas can share one store and no
//! two of them ever hand out the same slot.
//!
//! The rules are the book's (the module doc of [`super`]): a query needing k labels is leased
//! to at most k − (labels so far) labellers at once and never to one who answered it; highest
//! priority first, then oldest; a labeller asking again while it holds a live lease gets that
//! query back, renewed; only an `active` run's queries are leased; a check after every
//! `check_every` preference answers (a gold pair, or a repeat of a query the labeller
//! answered); a run's quota; duplicates never leased and settled when their original
//! completes; sides drawn per new lease row and kept for its life; answers idempotent.
//! Expiry is by timestamp: a lease is live while `expires_at` is in the future.
//!
//! How a slot is taken without two replicas taking the same one: every change to a query's
//! slots (a lease, an answer) holds the lock on its `queries` row. A lease picks its query
//! with `SELECT … ORDER BY priority DESC, id LIMIT 1 FOR NO KEY UPDATE OF q SKIP LOCKED` (a query
//! another transaction is leasing or answering is skipped, not waited for; only if that finds
//! nothing does a second try wait for the locks, so that a labeller hears 204 only when no
//! slot is free for it, not when every free one was locked for a moment), then writes the
//! lease with a second statement that counts the query's labels and live leases again and
//! writes nothing if it has no free slot. Why two statements and not one: under READ
//! COMMITTED a statement sees the rows committed before it started, so a single
//! `INSERT … SELECT … FOR UPDATE SKIP LOCKED` that reached a query just after another
//! transaction leased it and committed (the lock free again, the `queries` row unchanged, so
//! no re-check) would count that query's leases as they were before and lease it once too
//! often. The second statement starts after the lock is held, so it sees every lease of the
//! query committed before. An answer takes the same row lock (`FOR NO KEY UPDATE` of its
//! query — the lock an `UPDATE` of non-key columns takes, which leaves the `KEY SHARE` of a
//! foreign-key check free: with `FOR UPDATE`, posting a duplicate of the query being answered
//! waited on the answer while holding the run's counts row the answer's trigger needed, a
//! deadlock the e2e replicas test once hit — and `FOR SHARE` of its run, so a run's status change waits for the answers in flight and
//! every answer is either committed before a run finished or refused after). Completion
//! numbers come from `next_completion()` in the trigger `label_counted`
//! (`migrations/postgres/20261218000001_initial.sql`), in commit order.

use std::time::Duration;

use anyhow::Context;
use sqlx::{PgConnection, PgPool, Row};
use wire::{Choice, RunStatus};

use super::{AnswerOutcome, Lease, Rules};
use crate::clock::UnixMillis;

/// How many times a lease tries again, each in a transaction of its own: after its query's
/// last slot went to another labeller between the pick and the write, or after a pick that
/// skipped locked queries found nothing (the next one waits for the locks instead).
const ATTEMPTS: usize = 8;

/// What one attempt at a lease came to.
enum Attempt {
    /// (query id, swapped).
    Granted(i64, bool),
    /// Nothing for the labeller (among the queries the pick could see).
    Nothing,
    /// The picked query's last slot went meanwhile.
    Lost,
}

/// A labeller may take a query of its run while it has not given the run its quota of
/// answers (`$1` the labeller; `q`, `r` the query and its run).
const WITHIN_QUOTA: &str = "(r.quota IS NULL
       OR (SELECT COUNT(*) FROM labels a JOIN queries aq ON aq.id = a.query_id
           WHERE aq.run_id = r.id AND a.labeller_id = $1) < r.quota)";

/// The live lease `$1` holds on an open query of an active run, the one expiring first.
pub const HELD_SQL: &str = "SELECT s.query_id, s.swapped
     FROM leases s JOIN queries q ON q.id = s.query_id JOIN runs r ON r.id = q.run_id
     WHERE s.labeller_id = $1 AND s.expires_at > $2 AND q.completed_seq IS NULL
       AND r.status = 'active'
     ORDER BY s.expires_at, s.query_id LIMIT 1";

/// The first free preference query for `$1` at `$2`, in lease order, locked (`skip_locked`:
/// passing over the queries other transactions hold). The walk in lease order is the index
/// `queries_lease_order` (`migrations/postgres/20261225000002_lease_indexes.sql`).
pub fn pick_sql(skip_locked: bool) -> String {
    let lock = if skip_locked {
        "FOR NO KEY UPDATE OF q SKIP LOCKED"
    } else {
        "FOR NO KEY UPDATE OF q"
    };
    format!(
        "SELECT q.id FROM queries q JOIN runs r ON r.id = q.run_id
             WHERE q.completed_seq IS NULL AND r.status = 'active'
               AND q.gold IS NULL AND q.repeat_of IS NULL AND q.duplicate_of IS NULL
               AND NOT EXISTS (SELECT 1 FROM labels l
                               WHERE l.query_id = q.id AND l.labeller_id = $1)
               AND q.labels_required >
                     (SELECT COUNT(*) FROM labels l WHERE l.query_id = q.id)
                   + (SELECT COUNT(*) FROM leases s
                      WHERE s.query_id = q.id AND s.expires_at > $2)
               AND {WITHIN_QUOTA}
             ORDER BY q.priority DESC, q.id LIMIT 1
             {lock}"
    )
}

/// Preference answers of `$1` since its last check answer.
pub const SINCE_CHECK_SQL: &str =
    "SELECT COUNT(*) FROM labels l JOIN queries q ON q.id = l.query_id
     WHERE l.labeller_id = $1 AND q.gold IS NULL AND q.repeat_of IS NULL
       AND l.answered_at > COALESCE((
         SELECT MAX(c.answered_at) FROM labels c JOIN queries k ON k.id = c.query_id
         WHERE c.labeller_id = $1 AND (k.gold IS NOT NULL OR k.repeat_of IS NOT NULL)), -1)";

/// Write (or renew) `$2`'s lease row on `$1` if the query still has a slot for it: open, and
/// its labels and the other labellers' live leases fewer than it needs (`$6`: a check, which
/// has no slots to run out of). A renewal keeps the row's sides.
const LEASE_SQL: &str = "INSERT INTO leases (query_id, labeller_id, leased_at, expires_at, swapped)
     SELECT $1, $2, $3, $4, $5
     WHERE EXISTS (
       SELECT 1 FROM queries q WHERE q.id = $1 AND q.completed_seq IS NULL
         AND ($6 OR q.labels_required >
               (SELECT COUNT(*) FROM labels l WHERE l.query_id = q.id)
             + (SELECT COUNT(*) FROM leases s
                WHERE s.query_id = q.id AND s.expires_at > $3 AND s.labeller_id != $2)))
     ON CONFLICT (query_id, labeller_id) DO UPDATE SET
       leased_at = excluded.leased_at, expires_at = excluded.expires_at
     RETURNING swapped";

/// Whether `$2` already has a lease row on `$1` (live or not), and its sides.
const ROW_SIDES_SQL: &str = "SELECT swapped FROM leases WHERE query_id = $1 AND labeller_id = $2";

/// The run and clips of a leased query.
const CLIPS_SQL: &str = "SELECT q.run_id, c.left_clip, c.right_clip
     FROM queries q JOIN query_clips c ON c.query_id = q.id WHERE q.id = $1";

/// The open duplicates of `$1` (a query an answer just completed), with their sides: found by
/// `queries_by_duplicate`.
pub const DUPLICATES_SQL: &str = "SELECT id, swapped FROM queries
     WHERE duplicate_of = $1 AND completed_seq IS NULL ORDER BY id";

/// A duplicate completes with the counts of the query it duplicates (just completed), left
/// and right exchanged if its clips are: SQLite's `SETTLE_DUPLICATE_SQL` numbered by
/// `next_completion()`.
const SETTLE_DUPLICATE_SQL: &str =
    "UPDATE queries SET (n_left, n_right, n_equal, n_incomparable, completed_seq, completed_at) =
       (SELECT CASE WHEN $3 THEN o.n_right ELSE o.n_left END,
               CASE WHEN $3 THEN o.n_left ELSE o.n_right END,
               o.n_equal, o.n_incomparable, next_completion(), o.completed_at
        FROM queries o WHERE o.id = $2)
     WHERE id = $1";

/// `/readyz`'s probe write.
const PROBE_SQL: &str = "INSERT INTO readiness (id, probed_at) VALUES (1, $1)
     ON CONFLICT (id) DO UPDATE SET probed_at = excluded.probed_at";

/// The hot path over a PostgreSQL pool; cheap to clone.
#[derive(Debug, Clone)]
pub struct Leasing {
    pool: PgPool,
    rules: Rules,
}

/// A lease with its query's run and clips (see `crate::writer::LeasedQuery`).
pub struct Leased {
    pub lease: Lease,
    pub run_id: i64,
    pub left: String,
    pub right: String,
}

impl Leasing {
    pub fn new(pool: PgPool, rules: Rules) -> Leasing {
        Leasing { pool, rules }
    }

    /// Lease the next query to `labeller` for `lease` from `now`, committed; `None` when
    /// nothing is waiting for it.
    pub async fn lease_next(
        &self,
        labeller: i64,
        now: UnixMillis,
        lease: Duration,
    ) -> anyhow::Result<Option<Leased>> {
        let expires_at = now.plus(lease);
        // First skip the queries other transactions hold (fast, never waits); if that finds
        // nothing, the slots left may all be under someone's lock for a moment: wait for them,
        // so a labeller hears 204 only when nothing is free for it, as from the book.
        let mut skip_locked = true;
        for _ in 0..ATTEMPTS {
            let mut tx = self.pool.begin().await.context("starting a lease")?;
            let (query_id, swapped) = match self
                .attempt(&mut tx, labeller, now, expires_at, skip_locked)
                .await?
            {
                Attempt::Granted(query_id, swapped) => (query_id, swapped),
                Attempt::Nothing if skip_locked => {
                    skip_locked = false;
                    continue;
                }
                Attempt::Nothing => return Ok(None),
                // Rolled back as `tx` drops: its row lock goes with it.
                Attempt::Lost => continue,
            };
            let clips = sqlx::query(CLIPS_SQL)
                .bind(query_id)
                .fetch_one(&mut *tx)
                .await
                .context("reading a leased query's clips")?;
            let leased = Leased {
                lease: Lease {
                    query_id,
                    expires_at,
                    swapped,
                },
                run_id: clips.try_get(0)?,
                left: clips.try_get(1)?,
                right: clips.try_get(2)?,
            };
            tx.commit().await.context("committing a lease")?;
            return Ok(Some(leased));
        }
        Ok(None)
    }

    /// One try at a lease in `tx`: the live lease `labeller` holds, renewed; else a check if
    /// one is due and waiting; else the first free preference query.
    async fn attempt(
        &self,
        tx: &mut PgConnection,
        labeller: i64,
        now: UnixMillis,
        expires_at: UnixMillis,
        skip_locked: bool,
    ) -> anyhow::Result<Attempt> {
        let held = sqlx::query(HELD_SQL)
            .bind(labeller)
            .bind(now.0)
            .fetch_optional(&mut *tx)
            .await
            .context("looking for a held lease")?;
        if let Some(row) = held {
            // A renewal: the same row, the same sides, the same start.
            let query_id: i64 = row.try_get(0)?;
            let swapped: bool = row.try_get(1)?;
            sqlx::query(
                "UPDATE leases SET expires_at = $3 WHERE query_id = $1 AND labeller_id = $2",
            )
            .bind(query_id)
            .bind(labeller)
            .bind(expires_at.0)
            .execute(&mut *tx)
            .await
            .context("renewing a lease")?;
            return Ok(Attempt::Granted(query_id, swapped));
        }
        if self.rules.check_every > 0 {
            let since: i64 = sqlx::query_scalar(SINCE_CHECK_SQL)
                .bind(labeller)
                .fetch_one(&mut *tx)
                .await
                .context("counting answers since the last check")?;
            if u64::try_from(since).unwrap_or(0) >= self.rules.check_every {
                let check: Option<i64> = sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
                    "SELECT q.id FROM queries q JOIN runs r ON r.id = q.run_id
                     WHERE q.completed_seq IS NULL AND r.status = 'active'
                       AND (q.gold IS NOT NULL
                            OR (q.repeat_of IS NOT NULL AND EXISTS (
                                  SELECT 1 FROM labels o
                                  WHERE o.query_id = q.repeat_of AND o.labeller_id = $1)))
                       AND NOT EXISTS (SELECT 1 FROM labels l
                                       WHERE l.query_id = q.id AND l.labeller_id = $1)
                       AND {WITHIN_QUOTA}
                     ORDER BY q.priority DESC, q.id LIMIT 1"
                )))
                .bind(labeller)
                .fetch_optional(&mut *tx)
                .await
                .context("looking for a check")?;
                if let Some(query_id) = check
                    && let Some(swapped) = self
                        .write_lease(tx, query_id, labeller, now, expires_at, true)
                        .await?
                {
                    return Ok(Attempt::Granted(query_id, swapped));
                }
            }
        }
        let pick: Option<i64> = sqlx::query_scalar(sqlx::AssertSqlSafe(pick_sql(skip_locked)))
            .bind(labeller)
            .bind(now.0)
            .fetch_optional(&mut *tx)
            .await
            .context("picking a query to lease")?;
        let Some(query_id) = pick else {
            return Ok(Attempt::Nothing);
        };
        Ok(
            match self
                .write_lease(tx, query_id, labeller, now, expires_at, false)
                .await?
            {
                Some(swapped) => Attempt::Granted(query_id, swapped),
                None => Attempt::Lost,
            },
        )
    }

    /// [`LEASE_SQL`]: the row's sides, or `None` if the query had no slot left for it.
    async fn write_lease(
        &self,
        tx: &mut PgConnection,
        query_id: i64,
        labeller: i64,
        now: UnixMillis,
        expires_at: UnixMillis,
        check: bool,
    ) -> anyhow::Result<Option<bool>> {
        let existing: Option<bool> = sqlx::query_scalar(ROW_SIDES_SQL)
            .bind(query_id)
            .bind(labeller)
            .fetch_optional(&mut *tx)
            .await
            .context("reading a lease row's sides")?;
        let swapped = match existing {
            Some(swapped) => swapped,
            None => self.rules.swap_sides && coin()?,
        };
        sqlx::query_scalar(LEASE_SQL)
            .bind(query_id)
            .bind(labeller)
            .bind(now.0)
            .bind(expires_at.0)
            .bind(swapped)
            .bind(check)
            .fetch_optional(&mut *tx)
            .await
            .context("writing a lease")
    }

    /// Record `choice` by `labeller` for `query_id`, committed: a choice about the pair as
    /// its lease showed it, stored about the pair as posted.
    pub async fn answer(
        &self,
        labeller: i64,
        query_id: i64,
        choice: Choice,
        now: UnixMillis,
    ) -> anyhow::Result<AnswerOutcome> {
        let mut tx = self.pool.begin().await.context("starting an answer")?;
        // The lock first, the counts after: a statement sees what was committed before it
        // began, so counts read by the locking statement itself could miss an answer that
        // held the lock and committed while this one waited for it.
        let exists: Option<i64> = sqlx::query_scalar(
            "SELECT q.id FROM queries q JOIN runs r ON r.id = q.run_id
                 WHERE q.id = $1 FOR NO KEY UPDATE OF q FOR SHARE OF r",
        )
        .bind(query_id)
        .fetch_optional(&mut *tx)
        .await
        .context("locking the answered query")?;
        let query = match exists {
            None => None,
            Some(_) => Some(
                sqlx::query(
                    "SELECT q.completed_seq IS NOT NULL, q.labels_required, r.status,
                            q.gold IS NOT NULL OR q.repeat_of IS NOT NULL,
                            (SELECT COUNT(*) FROM labels l WHERE l.query_id = q.id),
                            EXISTS (SELECT 1 FROM labels l
                                    WHERE l.query_id = q.id AND l.labeller_id = $2)
                     FROM queries q JOIN runs r ON r.id = q.run_id WHERE q.id = $1",
                )
                .bind(query_id)
                .bind(labeller)
                .fetch_one(&mut *tx)
                .await
                .context("reading the answered query")?,
            ),
        };
        let Some(query) = query else {
            return Ok(AnswerOutcome::UnknownQuery);
        };
        let complete: bool = query.try_get(0)?;
        let labels_required: i64 = query.try_get(1)?;
        let status: String = query.try_get(2)?;
        let check: bool = query.try_get(3)?;
        let labels: i64 = query.try_get(4)?;
        let answered: bool = query.try_get(5)?;
        if complete || answered {
            let outcome = refusal(&mut tx, labeller, query_id, choice).await?;
            tx.commit().await.context("committing a refusal")?;
            return Ok(outcome);
        }
        if RunStatus::parse(&status) == Some(RunStatus::Finished) {
            return Ok(AnswerOutcome::RunFinished);
        }
        let lease = sqlx::query(
            "SELECT leased_at, swapped FROM leases WHERE query_id = $1 AND labeller_id = $2",
        )
        .bind(query_id)
        .bind(labeller)
        .fetch_optional(&mut *tx)
        .await
        .context("reading the answer's lease")?;
        let Some(lease) = lease else {
            return Ok(AnswerOutcome::NotLeased);
        };
        let leased_at: i64 = lease.try_get(0)?;
        let swapped: bool = lease.try_get(1)?;
        let completes = !check && labels + 1 >= labels_required;
        let stored = if swapped { choice.mirrored() } else { choice };
        // The trigger `label_counted` counts it, numbers the completion of the last label
        // and deletes the lease rows it releases.
        sqlx::query(
            "INSERT INTO labels (query_id, labeller_id, choice, leased_at, answered_at,
                                 completes, swapped)
             VALUES ($1, $2, $3, $4, $5, $6, $7)",
        )
        .bind(query_id)
        .bind(labeller)
        .bind(stored.as_str())
        .bind(leased_at)
        .bind(now.0)
        .bind(completes)
        .bind(swapped)
        .execute(&mut *tx)
        .await
        .context("storing a label")?;
        if completes {
            let duplicates: Vec<(i64, bool)> = sqlx::query_as(DUPLICATES_SQL)
                .bind(query_id)
                .fetch_all(&mut *tx)
                .await
                .context("reading the answered query's duplicates")?;
            for (duplicate, swapped) in duplicates {
                sqlx::query(SETTLE_DUPLICATE_SQL)
                    .bind(duplicate)
                    .bind(query_id)
                    .bind(swapped)
                    .execute(&mut *tx)
                    .await
                    .context("settling a duplicate")?;
            }
        }
        tx.commit().await.context("committing an answer")?;
        Ok(AnswerOutcome::Stored {
            complete: completes,
        })
    }

    /// Set run `run`'s status; `false` if there is no such run. It waits for the answers in
    /// flight on the run's queries (they hold the run's row `FOR SHARE`).
    pub async fn set_run_status(&self, run: i64, status: RunStatus) -> anyhow::Result<bool> {
        let done = sqlx::query("UPDATE runs SET status = $2 WHERE id = $1")
            .bind(run)
            .bind(status.as_str())
            .execute(&self.pool)
            .await
            .context("setting a run's status")?;
        Ok(done.rows_affected() == 1)
    }

    /// `/readyz`'s probe: one row rewritten and committed.
    pub async fn probe(&self, now: UnixMillis) -> anyhow::Result<()> {
        sqlx::query(PROBE_SQL)
            .bind(now.0)
            .execute(&self.pool)
            .await
            .context("the readiness probe")?;
        Ok(())
    }
}

/// A fair coin from the operating system's generator (a new lease row's sides).
fn coin() -> anyhow::Result<bool> {
    getrandom::u32()
        .map(|bits| bits & 1 == 1)
        .map_err(|err| anyhow::anyhow!("drawing a lease's sides: {err}"))
}

/// Why an answer was not stored: the book's `refusal`, in PostgreSQL.
async fn refusal(
    tx: &mut PgConnection,
    labeller: i64,
    query_id: i64,
    choice: Choice,
) -> anyhow::Result<AnswerOutcome> {
    let row: Option<(bool, Option<String>, bool)> = sqlx::query_as(
        "SELECT q.completed_seq IS NOT NULL,
                (SELECT choice FROM labels WHERE query_id = q.id AND labeller_id = $2),
                EXISTS (SELECT 1 FROM labels
                        WHERE query_id = q.id AND labeller_id = $2 AND swapped)
         FROM queries q WHERE q.id = $1",
    )
    .bind(query_id)
    .bind(labeller)
    .fetch_optional(&mut *tx)
    .await
    .context("reading why an answer was refused")?;
    Ok(match row {
        None => AnswerOutcome::UnknownQuery,
        Some((complete, Some(stored), swapped)) => {
            let stored = Choice::parse(&stored)
                .with_context(|| format!("unknown choice {stored:?} in labels"))?;
            let seen = if swapped { stored.mirrored() } else { stored };
            if seen == choice {
                AnswerOutcome::AlreadyStored { complete }
            } else {
                AnswerOutcome::DifferentAnswer { stored: seen }
            }
        }
        Some((true, None, _)) => AnswerOutcome::AlreadyComplete,
        Some((false, None, _)) => AnswerOutcome::NotLeased,
    })
}
