//! Handing queries to labellers and recording their answers: the store's two hot paths.
//!
//! Rules (each a test in `tests/api/queries.rs`):
//! - A query needing k labels is leased to at most k − (answers so far) labellers at once, and
//!   never to a labeller who answered it: k labels come from k different labellers.
//! - Highest priority first, then oldest.
//! - A labeller asking again while it holds a live lease gets that query back, lease renewed.
//! - A lease expires after the configured time; the slot is then free for someone else. A late
//!   answer on an expired lease is still accepted while the query needs labels.
//! - Answering is idempotent: the same answer again is `AlreadyStored`; a different one is a
//!   conflict. An answer to a complete query is refused.
//!
//! Each operation is one SQL statement, run by [`crate::writer`] inside a `BEGIN IMMEDIATE`
//! transaction with the other operations of its batch: operations are applied one after the
//! other, each seeing the ones before, so no two labellers can take the same free slot, and a
//! handler replies only after the batch has committed. The bookkeeping after a lease or a label (counts, completion number,
//! releasing leases, `available_at`) is done by the triggers of
//! `migrations/20261213000002_lease_and_label_triggers.sql` inside the same statement. One
//! statement instead of a five-statement transaction matters: every statement is a round trip
//! to the connection's thread, and the writer is the one thing all labellers share.

use std::time::Duration;

use sqlx::SqliteConnection;
use wire::Choice;

use crate::clock::UnixMillis;

/// A lease just granted or renewed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lease {
    pub query_id: i64,
    pub expires_at: UnixMillis,
}

/// Lease the next query to `labeller`, or `None` when nothing is waiting for it.
pub async fn lease_next(
    conn: &mut SqliteConnection,
    labeller: i64,
    now: UnixMillis,
    lease: Duration,
) -> Result<Option<Lease>, sqlx::Error> {
    let expires_at = now.plus(lease);
    // The query is, in this order of preference:
    // 1. one this labeller holds a live lease on and has not answered: handed back, renewed
    //    (if several, the one expiring first: the order the index gives, so no sort);
    // 2. the first open query, by priority then age, with a free slot (k minus answers minus
    //    live leases) that this labeller has not answered. The scan walks the partial index
    //    `queries_open` (named, because the planner would otherwise pick the index on
    //    `completed_seq` and sort every open query); `available_at`, kept in that index, skips
    //    queries whose slots are all leased without reading their rows.
    // An expired lease of this labeller on the chosen query is replaced (the ON CONFLICT).
    let leased: Option<i64> = sqlx::query_scalar(
        "INSERT INTO leases (query_id, labeller_id, leased_at, expires_at)
         SELECT chosen, ?1, ?2, ?3 FROM (SELECT COALESCE(
           (SELECT s.query_id
            FROM leases s INDEXED BY leases_by_labeller
            CROSS JOIN queries q ON q.id = s.query_id
            WHERE s.labeller_id = ?1 AND s.expires_at > ?2 AND q.completed_seq IS NULL
            ORDER BY s.expires_at LIMIT 1),
           (SELECT q.id FROM queries q INDEXED BY queries_open
            WHERE q.completed_seq IS NULL AND q.available_at <= ?2
              AND q.labels_required - (q.n_left + q.n_right + q.n_equal + q.n_incomparable)
                  - (SELECT COUNT(*) FROM leases s
                     WHERE s.query_id = q.id AND s.expires_at > ?2) > 0
              AND NOT EXISTS (SELECT 1 FROM labels l
                              WHERE l.query_id = q.id AND l.labeller_id = ?1)
            ORDER BY q.priority DESC, q.id LIMIT 1)
         ) AS chosen)
         WHERE chosen IS NOT NULL
         ON CONFLICT (query_id, labeller_id) DO UPDATE SET
           leased_at = CASE WHEN leases.expires_at > excluded.leased_at
                            THEN leases.leased_at ELSE excluded.leased_at END,
           expires_at = excluded.expires_at
         RETURNING query_id",
    )
    .bind(labeller)
    .bind(now.0)
    .bind(expires_at.0)
    .fetch_optional(&mut *conn)
    .await?;
    Ok(leased.map(|query_id| Lease {
        query_id,
        expires_at,
    }))
}

/// What became of an answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AnswerOutcome {
    /// Stored now (201); `complete` if it was the query's last missing label.
    Stored { complete: bool },
    /// This labeller had already given this very answer (200).
    AlreadyStored { complete: bool },
    /// This labeller had already given another answer (409).
    DifferentAnswer { stored: Choice },
    /// The query has all its labels (409).
    AlreadyComplete,
    /// The query was never leased to this labeller (409).
    NotLeased,
    /// No such query (404).
    UnknownQuery,
}

/// Record `choice` by `labeller` for `query_id` (the caller commits).
pub async fn answer(
    conn: &mut SqliteConnection,
    labeller: i64,
    query_id: i64,
    choice: Choice,
    now: UnixMillis,
) -> Result<AnswerOutcome, sqlx::Error> {
    // The label is stored only if this labeller holds (or held) a lease on the query, the
    // query still needs labels, and the labeller has not answered it; the trigger
    // `label_counted` then counts it and, for the last label, completes the query.
    let stored: Option<bool> = sqlx::query_scalar(
        "INSERT INTO labels (query_id, labeller_id, choice, leased_at, answered_at, completes)
         SELECT q.id, ?2, ?3, s.leased_at, ?4,
                q.n_left + q.n_right + q.n_equal + q.n_incomparable + 1 >= q.labels_required
         FROM queries q JOIN leases s ON s.query_id = q.id AND s.labeller_id = ?2
         WHERE q.id = ?1 AND q.completed_seq IS NULL
         ON CONFLICT (query_id, labeller_id) DO NOTHING
         RETURNING completes",
    )
    .bind(query_id)
    .bind(labeller)
    .bind(choice.as_str())
    .bind(now.0)
    .fetch_optional(&mut *conn)
    .await?;
    if let Some(complete) = stored {
        return Ok(AnswerOutcome::Stored { complete });
    }
    refusal(conn, labeller, query_id, choice).await
}

/// Why an answer was not stored (the rare path: retries, conflicts, unknown ids).
async fn refusal(
    conn: &mut SqliteConnection,
    labeller: i64,
    query_id: i64,
    choice: Choice,
) -> Result<AnswerOutcome, sqlx::Error> {
    let row: Option<AnswerContext> = sqlx::query_as(
        "SELECT q.completed_seq IS NOT NULL AS complete,
                (SELECT choice FROM labels WHERE query_id = q.id AND labeller_id = ?2) AS stored,
                EXISTS (SELECT 1 FROM leases WHERE query_id = q.id AND labeller_id = ?2)
                  AS leased
         FROM queries q WHERE q.id = ?1",
    )
    .bind(query_id)
    .bind(labeller)
    .fetch_optional(&mut *conn)
    .await?;
    Ok(match row {
        None => AnswerOutcome::UnknownQuery,
        Some(AnswerContext {
            complete,
            stored: Some(stored),
            ..
        }) => match Choice::parse(&stored) {
            Some(stored) if stored == choice => AnswerOutcome::AlreadyStored { complete },
            Some(stored) => AnswerOutcome::DifferentAnswer { stored },
            None => {
                return Err(sqlx::Error::Decode(
                    format!("unknown choice {stored:?} in labels").into(),
                ));
            }
        },
        Some(AnswerContext { complete: true, .. }) => AnswerOutcome::AlreadyComplete,
        Some(AnswerContext { leased: false, .. }) => AnswerOutcome::NotLeased,
        // Leased after the insert looked (a concurrent `next` of the same labeller): when the
        // answer arrived, the query was not leased to it.
        Some(AnswerContext { leased: true, .. }) => AnswerOutcome::NotLeased,
    })
}

/// What a refused answer is checked against: the query and this labeller's label and lease.
#[derive(sqlx::FromRow)]
struct AnswerContext {
    complete: bool,
    stored: Option<String>,
    leased: bool,
}
