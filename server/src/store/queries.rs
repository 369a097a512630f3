//! The `queries` and `query_clips` tables as the API sees them: posting pairs, reading the
//! completed ones as preferences, and a run's labels for its stats. Leases and labels are
//! written by [`crate::writer`].

use sqlx::SqlitePool;
use wire::{Choice, Counts, Preference, PreferencesPage};

use super::error::{Result, count};
use crate::clock::UnixMillis;
use crate::domain::QueryDraft;

/// What posting a batch of pairs did.
#[derive(Debug)]
pub struct Posted {
    /// The id of each draft's query, in order: new, or the one its `client_id` already had.
    pub ids: Vec<i64>,
    /// How many were new.
    pub created: usize,
}

/// Store the drafts of run `run_id` in one transaction; a `client_id` the run already has
/// creates nothing and gives the stored query's id.
pub async fn insert(
    writer: &SqlitePool,
    run_id: i64,
    drafts: &[QueryDraft],
    now: UnixMillis,
) -> Result<Posted> {
    let mut created = 0usize;
    let mut ids = Vec::with_capacity(drafts.len());
    let mut tx = writer.begin_with("BEGIN IMMEDIATE").await?;
    for draft in drafts {
        let inserted: Option<i64> = sqlx::query_scalar(
            "INSERT INTO queries (run_id, client_id, labels_required, priority, created_at)
             VALUES (?1, ?2, ?3, ?4, ?5)
             ON CONFLICT (run_id, client_id) DO NOTHING
             RETURNING id",
        )
        .bind(run_id)
        .bind(draft.client_id.as_str())
        .bind(i64::from(draft.labels_required.get()))
        .bind(draft.priority.get())
        .bind(now.0)
        .fetch_optional(&mut *tx)
        .await?;
        let id = match inserted {
            Some(id) => {
                sqlx::query(
                    "INSERT INTO query_clips (query_id, left_clip, right_clip) VALUES (?1, ?2, ?3)",
                )
                .bind(id)
                .bind(&draft.left_json)
                .bind(&draft.right_json)
                .execute(&mut *tx)
                .await?;
                created += 1;
                id
            }
            None => {
                sqlx::query_scalar("SELECT id FROM queries WHERE run_id = ?1 AND client_id = ?2")
                    .bind(run_id)
                    .bind(draft.client_id.as_str())
                    .fetch_one(&mut *tx)
                    .await?
            }
        };
        ids.push(id);
    }
    tx.commit().await?;
    Ok(Posted { ids, created })
}

/// Run `run_id`'s queries completed after cursor `after`, at most `limit`, in completion
/// order, each with μ from its counts; the cursor to pass next.
pub async fn preferences(
    reader: &SqlitePool,
    run_id: i64,
    after: i64,
    limit: u32,
) -> Result<PreferencesPage> {
    let rows: Vec<(i64, String, i64, i64, i64, i64, i64)> = sqlx::query_as(
        "SELECT id, client_id, n_left, n_right, n_equal, n_incomparable, completed_seq
         FROM queries
         WHERE run_id = ?1 AND completed_seq IS NOT NULL AND completed_seq > ?2
         ORDER BY completed_seq LIMIT ?3",
    )
    .bind(run_id)
    .bind(after)
    .bind(i64::from(limit))
    .fetch_all(reader)
    .await?;
    let next_cursor = rows.last().map_or(after, |row| row.6);
    let preferences = rows
        .into_iter()
        .map(
            |(query_id, client_id, left, right, equal, incomparable, _)| {
                let counts = Counts {
                    left: count(left),
                    right: count(right),
                    equal: count(equal),
                    incomparable: count(incomparable),
                };
                Preference {
                    query_id,
                    client_id,
                    mu: counts.mu(),
                    counts,
                }
            },
        )
        .collect();
    Ok(PreferencesPage {
        preferences,
        next_cursor,
    })
}

/// One stored label with what a run's stats need of its query.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct LabelRow {
    pub labeller_id: i64,
    pub name: String,
    pub choice: String,
    pub answer_ms: i64,
    pub labels_required: i64,
    pub complete: bool,
    pub n_left: i64,
    pub n_right: i64,
    pub n_equal: i64,
    pub n_incomparable: i64,
}

impl LabelRow {
    /// The choice more than half of the query's labels agree on, for complete multi-label
    /// queries only.
    pub fn majority(&self) -> Option<Choice> {
        if !self.complete || self.labels_required < 2 {
            return None;
        }
        let total = self.n_left + self.n_right + self.n_equal + self.n_incomparable;
        [
            (Choice::Left, self.n_left),
            (Choice::Right, self.n_right),
            (Choice::Equal, self.n_equal),
            (Choice::Incomparable, self.n_incomparable),
        ]
        .into_iter()
        .find(|&(_, n)| 2 * n > total)
        .map(|(choice, _)| choice)
    }
}

/// Every label of run `run_id`'s queries.
pub async fn labels(reader: &SqlitePool, run_id: i64) -> Result<Vec<LabelRow>> {
    Ok(sqlx::query_as(
        "SELECT l.labeller_id, b.name, l.choice, l.answered_at - l.leased_at AS answer_ms,
                q.labels_required, q.completed_seq IS NOT NULL AS complete,
                q.n_left, q.n_right, q.n_equal, q.n_incomparable
         FROM labels l
         JOIN queries q ON q.id = l.query_id
         JOIN labellers b ON b.id = l.labeller_id
         WHERE q.run_id = ?1",
    )
    .bind(run_id)
    .fetch_all(reader)
    .await?)
}
