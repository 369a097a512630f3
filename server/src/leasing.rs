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
//! Both operations run as one `BEGIN IMMEDIATE` transaction on the writer, so no two
//! labellers can see the same free slot, whatever the pool sizes or other processes do. The
//! answer's transaction commits before the handler replies.

use std::time::Duration;

use sqlx::SqlitePool;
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
    writer: &SqlitePool,
    labeller: i64,
    now: UnixMillis,
    lease: Duration,
) -> Result<Option<Lease>, sqlx::Error> {
    let expires_at = now.plus(lease);
    let mut tx = writer.begin_with("BEGIN IMMEDIATE").await?;

    // A live lease this labeller has not answered yet: hand it back, renewed.
    let held: Option<i64> = sqlx::query_scalar(
        "SELECT s.query_id FROM leases s JOIN queries q ON q.id = s.query_id
         WHERE s.labeller_id = ?1 AND s.expires_at > ?2 AND q.completed_seq IS NULL
         ORDER BY q.priority DESC, q.id LIMIT 1",
    )
    .bind(labeller)
    .bind(now.0)
    .fetch_optional(&mut *tx)
    .await?;
    if let Some(query_id) = held {
        sqlx::query("UPDATE leases SET expires_at = ?3 WHERE query_id = ?1 AND labeller_id = ?2")
            .bind(query_id)
            .bind(labeller)
            .bind(expires_at.0)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        return Ok(Some(Lease {
            query_id,
            expires_at,
        }));
    }

    // The first open query with a free slot that this labeller has not answered.
    // `available_at` lets the index skip queries whose slots are all leased.
    let candidate: Option<(i64, i64)> = sqlx::query_as(
        "SELECT q.id,
                q.labels_required - (q.n_left + q.n_right + q.n_equal + q.n_incomparable)
                  - (SELECT COUNT(*) FROM leases s WHERE s.query_id = q.id AND s.expires_at > ?2)
                  AS free
         FROM queries q
         WHERE q.completed_seq IS NULL AND q.available_at <= ?2
           AND free > 0
           AND NOT EXISTS (SELECT 1 FROM labels l WHERE l.query_id = q.id AND l.labeller_id = ?1)
         ORDER BY q.priority DESC, q.id
         LIMIT 1",
    )
    .bind(labeller)
    .bind(now.0)
    .fetch_optional(&mut *tx)
    .await?;
    let Some((query_id, free)) = candidate else {
        tx.rollback().await?;
        return Ok(None);
    };

    // An expired lease of this labeller on the same query is replaced.
    sqlx::query(
        "INSERT INTO leases (query_id, labeller_id, leased_at, expires_at) VALUES (?1, ?2, ?3, ?4)
         ON CONFLICT (query_id, labeller_id)
         DO UPDATE SET leased_at = excluded.leased_at, expires_at = excluded.expires_at",
    )
    .bind(query_id)
    .bind(labeller)
    .bind(now.0)
    .bind(expires_at.0)
    .execute(&mut *tx)
    .await?;
    if free == 1 {
        // That was the last slot: no lease frees before the earliest live one expires.
        sqlx::query(
            "UPDATE queries SET available_at =
               (SELECT MIN(expires_at) FROM leases WHERE query_id = ?1 AND expires_at > ?2)
             WHERE id = ?1",
        )
        .bind(query_id)
        .bind(now.0)
        .execute(&mut *tx)
        .await?;
    }
    tx.commit().await?;
    Ok(Some(Lease {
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

/// Record `choice` by `labeller` for `query_id`, committed before this returns.
pub async fn answer(
    writer: &SqlitePool,
    labeller: i64,
    query_id: i64,
    choice: Choice,
    now: UnixMillis,
) -> Result<AnswerOutcome, sqlx::Error> {
    let mut tx = writer.begin_with("BEGIN IMMEDIATE").await?;
    let row: Option<AnswerContext> = sqlx::query_as(
        "SELECT q.labels_required AS required,
                q.n_left + q.n_right + q.n_equal + q.n_incomparable AS answers,
                q.completed_seq IS NOT NULL AS complete,
                (SELECT choice FROM labels WHERE query_id = q.id AND labeller_id = ?2) AS stored,
                (SELECT leased_at FROM leases WHERE query_id = q.id AND labeller_id = ?2)
                  AS leased_at
         FROM queries q WHERE q.id = ?1",
    )
    .bind(query_id)
    .bind(labeller)
    .fetch_optional(&mut *tx)
    .await?;
    let outcome = match row {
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
        Some(AnswerContext {
            leased_at: None, ..
        }) => AnswerOutcome::NotLeased,
        Some(AnswerContext {
            required,
            answers,
            leased_at: Some(leased_at),
            ..
        }) => {
            let complete = answers + 1 >= required;
            let label = NewLabel {
                query_id,
                labeller,
                choice,
                leased_at,
                answered_at: now,
                completes: complete,
            };
            store_answer(&mut tx, &label).await?;
            tx.commit().await?;
            return Ok(AnswerOutcome::Stored { complete });
        }
    };
    tx.rollback().await?;
    Ok(outcome)
}

/// What an answer is checked against: the query and this labeller's label and lease on it.
#[derive(sqlx::FromRow)]
struct AnswerContext {
    required: i64,
    answers: i64,
    complete: bool,
    stored: Option<String>,
    leased_at: Option<i64>,
}

/// A label about to be stored.
struct NewLabel {
    query_id: i64,
    labeller: i64,
    choice: Choice,
    leased_at: i64,
    answered_at: UnixMillis,
    /// Whether this is the query's last missing label.
    completes: bool,
}

async fn store_answer(
    tx: &mut sqlx::SqliteConnection,
    label: &NewLabel,
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO labels (query_id, labeller_id, choice, leased_at, answered_at)
         VALUES (?1, ?2, ?3, ?4, ?5)",
    )
    .bind(label.query_id)
    .bind(label.labeller)
    .bind(label.choice.as_str())
    .bind(label.leased_at)
    .bind(label.answered_at.0)
    .execute(&mut *tx)
    .await?;
    // Count the label; the last one gives the query its place in the completion order.
    sqlx::query(
        "UPDATE queries SET
           n_left = n_left + (?2 = 'left'),
           n_right = n_right + (?2 = 'right'),
           n_equal = n_equal + (?2 = 'equal'),
           n_incomparable = n_incomparable + (?2 = 'incomparable'),
           completed_seq = CASE WHEN ?3
             THEN (SELECT COALESCE(MAX(completed_seq), 0) + 1 FROM queries) END,
           completed_at = CASE WHEN ?3 THEN ?4 END
         WHERE id = ?1",
    )
    .bind(label.query_id)
    .bind(label.choice.as_str())
    .bind(label.completes)
    .bind(label.answered_at.0)
    .execute(&mut *tx)
    .await?;
    if label.completes {
        sqlx::query("DELETE FROM leases WHERE query_id = ?1")
            .bind(label.query_id)
            .execute(&mut *tx)
            .await?;
    } else {
        sqlx::query("DELETE FROM leases WHERE query_id = ?1 AND labeller_id = ?2")
            .bind(label.query_id)
            .bind(label.labeller)
            .execute(&mut *tx)
            .await?;
    }
    Ok(())
}
