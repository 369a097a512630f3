//! A run's preference set read for `GET /api/v1/runs/{run_id}/export`: its complete queries in
//! completion order, each with its clips and its labels, one row per query, as a stream —
//! the export never holds more than a row in memory.

use std::pin::Pin;

use tokio_stream::{Stream, StreamExt};
use wire::{Choice, Clip, Counts, ExportedLabel, ExportedPreference};

use super::Sql;
use super::error::{Error, Result};
use crate::clock::UnixMillis;
use crate::db::Pool;

/// Run `run_id`'s complete queries in completion order, each as one [`ExportedPreference`].
///
/// The labels come with their query as one JSON array (SQLite's `json_group_array`), so a row
/// is one line of the export. A duplicate's labels are those of the query it duplicates.
pub fn preferences(
    reader: &Pool,
    run_id: i64,
) -> Pin<Box<dyn Stream<Item = Result<ExportedPreference>> + Send + '_>> {
    let into = |row: std::result::Result<ExportRow, sqlx::Error>| {
        row.map_err(Error::from)
            .and_then(ExportRow::into_preference)
    };
    match reader {
        Pool::Sqlite(p) => Box::pin(
            sqlx::query_as::<_, ExportRow>(EXPORT_SQL.sqlite)
                .bind(run_id)
                .fetch(p)
                .map(into),
        ),
        Pool::Postgres(p) => Box::pin(
            sqlx::query_as::<_, ExportRow>(EXPORT_SQL.postgres)
                .bind(run_id)
                .fetch(p)
                .map(into),
        ),
    }
}

/// A run's complete queries with their labels as one JSON array per row: SQLite's
/// `json_group_array`, PostgreSQL's `json_agg` (NULL over no rows, hence the COALESCE; its
/// booleans cast to the 0 and 1 SQLite stores).
const EXPORT_SQL: Sql = Sql {
    sqlite: "SELECT q.id, q.client_id, q.completed_seq, q.created_at, q.completed_at,
                q.labels_required, q.duplicate_of IS NOT NULL AND q.swapped AS swapped,
                c.left_clip, c.right_clip,
                (SELECT json_group_array(json_array(l.labeller_id, l.choice, l.leased_at,
                                                    l.answered_at, b.answers_excluded,
                                                    l.swapped))
                 FROM (SELECT * FROM labels WHERE query_id = COALESCE(q.duplicate_of, q.id)
                       ORDER BY answered_at, labeller_id) l
                 JOIN labellers b ON b.id = l.labeller_id) AS labels
         FROM queries q JOIN query_clips c ON c.query_id = q.id
         WHERE q.run_id = ?1 AND q.completed_seq IS NOT NULL
         ORDER BY q.completed_seq",
    postgres: "SELECT q.id, q.client_id, q.completed_seq, q.created_at, q.completed_at,
                q.labels_required, q.duplicate_of IS NOT NULL AND q.swapped AS swapped,
                c.left_clip, c.right_clip,
                (SELECT COALESCE(json_agg(json_build_array(l.labeller_id, l.choice, l.leased_at,
                                                           l.answered_at,
                                                           b.answers_excluded::INT,
                                                           l.swapped::INT)
                                          ORDER BY l.answered_at, l.labeller_id), '[]')::TEXT
                 FROM labels l JOIN labellers b ON b.id = l.labeller_id
                 WHERE l.query_id = COALESCE(q.duplicate_of, q.id)) AS labels
         FROM queries q JOIN query_clips c ON c.query_id = q.id
         WHERE q.run_id = $1 AND q.completed_seq IS NOT NULL
         ORDER BY q.completed_seq",
};

#[derive(sqlx::FromRow)]
struct ExportRow {
    id: i64,
    client_id: String,
    completed_seq: i64,
    created_at: i64,
    completed_at: i64,
    labels_required: i64,
    swapped: bool,
    left_clip: String,
    right_clip: String,
    labels: String,
}

/// A label as the row's JSON array holds it: labeller, choice, leased, answered, excluded,
/// shown swapped.
type LabelSql = (i64, String, i64, i64, i64, i64);

impl ExportRow {
    fn into_preference(self) -> Result<ExportedPreference> {
        let corrupt = |what: &str, err: serde_json::Error| {
            Error::Corrupt(format!("query {}: {what}: {err}", self.id))
        };
        let left: Clip = serde_json::from_str(&self.left_clip).map_err(|e| corrupt("left", e))?;
        let right: Clip =
            serde_json::from_str(&self.right_clip).map_err(|e| corrupt("right", e))?;
        let rows: Vec<LabelSql> =
            serde_json::from_str(&self.labels).map_err(|e| corrupt("labels", e))?;
        let mut labels = Vec::with_capacity(rows.len());
        for (labeller_id, choice, leased_at, answered_at, excluded, shown_swapped) in rows {
            let choice = Choice::parse(&choice).ok_or_else(|| {
                Error::Corrupt(format!("query {}: a label says {choice:?}", self.id))
            })?;
            labels.push(ExportedLabel {
                labeller_id,
                choice: if self.swapped {
                    turned_round(choice)
                } else {
                    choice
                },
                leased_at: UnixMillis(leased_at).rfc3339(),
                answered_at: UnixMillis(answered_at).rfc3339(),
                answer_seconds: (answered_at - leased_at) as f64 / 1000.0,
                excluded: excluded != 0,
                // Shown swapped against this line's left and right (a duplicate's own are
                // the other way round from the query that was shown).
                shown_swapped: (shown_swapped != 0) != self.swapped,
            });
        }
        let counts = Counts::from_choices(labels.iter().filter(|l| !l.excluded).map(|l| l.choice));
        Ok(ExportedPreference {
            query_id: self.id,
            client_id: self.client_id,
            completed_seq: self.completed_seq,
            created_at: UnixMillis(self.created_at).rfc3339(),
            completed_at: UnixMillis(self.completed_at).rfc3339(),
            labels_required: u8::try_from(self.labels_required).map_err(|_| {
                Error::Corrupt(format!("query {}: labels_required out of range", self.id))
            })?,
            left,
            right,
            mu: counts.mu(),
            counts,
            labels,
        })
    }
}

/// The same answer about the pair shown the other way round.
fn turned_round(choice: Choice) -> Choice {
    match choice {
        Choice::Left => Choice::Right,
        Choice::Right => Choice::Left,
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turning_round_swaps_only_left_and_right() {
        assert_eq!(turned_round(Choice::Left), Choice::Right);
        assert_eq!(turned_round(Choice::Right), Choice::Left);
        assert_eq!(turned_round(Choice::Equal), Choice::Equal);
        assert_eq!(turned_round(Choice::Incomparable), Choice::Incomparable);
    }
}
