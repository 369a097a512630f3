//! `GET /api/v1/runs/{run_id}/stats` (admin): how far a run's labelling is and how each
//! labeller works — answers, median answer time, agreement with the majority.

use std::collections::BTreeMap;

use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};
use wire::{Choice, Counts, ErrorBody, LabellerStats, RunStats};

use crate::auth::Admin;
use crate::error::ApiError;
use crate::extract::ApiPath;
use crate::routes::runs::load_runs;
use crate::startup::AppState;

pub fn router() -> Router<AppState> {
    Router::new().route("/api/v1/runs/{run_id}/stats", get(show))
}

/// A run's query counts and per-labeller figures.
#[utoipa::path(get, path = "/api/v1/runs/{run_id}/stats", tag = "admin",
    params(("run_id" = i64, Path, description = "the run")),
    responses(
        (status = 200, body = RunStats),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip(_admin, state))]
async fn show(
    _admin: Admin,
    State(state): State<AppState>,
    ApiPath(run_id): ApiPath<i64>,
) -> Result<Json<RunStats>, ApiError> {
    let run = load_runs(&state.db.reader, Some(run_id))
        .await?
        .pop()
        .ok_or(ApiError::NotFound("run"))?;
    let rows: Vec<LabelRow> = sqlx::query_as(
        "SELECT l.labeller_id, b.name, l.choice, l.answered_at - l.leased_at AS answer_ms,
                q.labels_required, q.completed_seq IS NOT NULL AS complete,
                q.n_left, q.n_right, q.n_equal, q.n_incomparable
         FROM labels l
         JOIN queries q ON q.id = l.query_id
         JOIN labellers b ON b.id = l.labeller_id
         WHERE q.run_id = ?1",
    )
    .bind(run_id)
    .fetch_all(&state.db.reader)
    .await?;
    Ok(Json(RunStats {
        run_id,
        counts: run.counts,
        labellers: summarise(&rows),
    }))
}

/// One stored label with what the summary needs of its query.
#[derive(Debug, Clone, sqlx::FromRow)]
struct LabelRow {
    labeller_id: i64,
    name: String,
    choice: String,
    answer_ms: i64,
    labels_required: i64,
    complete: bool,
    n_left: i64,
    n_right: i64,
    n_equal: i64,
    n_incomparable: i64,
}

impl LabelRow {
    /// The choice more than half of the query's labels agree on, for complete multi-label
    /// queries only.
    fn majority(&self) -> Option<Choice> {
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

/// Per-labeller answers, median answer time and agreement with the majority, by labeller id.
fn summarise(rows: &[LabelRow]) -> Vec<LabellerStats> {
    #[derive(Default)]
    struct Acc {
        name: String,
        counts: Counts,
        answer_ms: Vec<i64>,
        agreed: u64,
        judged: u64,
    }
    let mut by_labeller: BTreeMap<i64, Acc> = BTreeMap::new();
    for row in rows {
        let acc = by_labeller.entry(row.labeller_id).or_default();
        acc.name.clone_from(&row.name);
        let choice = Choice::parse(&row.choice);
        if let Some(choice) = choice {
            acc.counts.add(choice);
        }
        acc.answer_ms.push(row.answer_ms);
        if let Some(majority) = row.majority() {
            acc.judged += 1;
            acc.agreed += u64::from(choice == Some(majority));
        }
    }
    by_labeller
        .into_iter()
        .map(|(labeller_id, mut acc)| LabellerStats {
            labeller_id,
            name: acc.name,
            answers: u64::from(acc.counts.total()),
            median_answer_seconds: median(&mut acc.answer_ms).map(|ms| ms / 1000.0),
            agreement: (acc.judged > 0).then(|| acc.agreed as f64 / acc.judged as f64),
            agreement_queries: acc.judged,
        })
        .collect()
}

fn median(xs: &mut [i64]) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    xs.sort_unstable();
    let mid = xs.len() / 2;
    Some(if xs.len() % 2 == 1 {
        xs[mid] as f64
    } else {
        (xs[mid - 1] + xs[mid]) as f64 / 2.0
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(labeller_id: i64, choice: &str, answer_ms: i64, counts: [i64; 4]) -> LabelRow {
        LabelRow {
            labeller_id,
            name: format!("l{labeller_id}"),
            choice: choice.into(),
            answer_ms,
            labels_required: counts.iter().sum(),
            complete: true,
            n_left: counts[0],
            n_right: counts[1],
            n_equal: counts[2],
            n_incomparable: counts[3],
        }
    }

    #[test]
    fn medians() {
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [3, 1, 2]), Some(2.0));
        assert_eq!(median(&mut [4, 1, 2, 3]), Some(2.5));
    }

    #[test]
    fn a_strict_majority_is_needed() {
        assert_eq!(
            row(1, "left", 0, [2, 1, 0, 0]).majority(),
            Some(Choice::Left)
        );
        assert_eq!(row(1, "left", 0, [1, 1, 0, 0]).majority(), None);
        assert_eq!(row(1, "left", 0, [1, 0, 0, 0]).majority(), None); // one label: no vote
        let mut open = row(1, "left", 0, [2, 0, 0, 0]);
        open.complete = false;
        assert_eq!(open.majority(), None);
    }

    #[test]
    fn agreement_and_answer_times_per_labeller() {
        // Query A: labellers 1, 2 say left, 3 says right. Query B: single label by 1.
        let rows = [
            row(1, "left", 1000, [2, 1, 0, 0]),
            row(2, "left", 3000, [2, 1, 0, 0]),
            row(3, "right", 5000, [2, 1, 0, 0]),
            row(1, "equal", 2000, [0, 0, 1, 0]),
        ];
        let stats = summarise(&rows);
        assert_eq!(stats.len(), 3);
        assert_eq!(stats[0].labeller_id, 1);
        assert_eq!(stats[0].answers, 2);
        assert_eq!(stats[0].median_answer_seconds, Some(1.5));
        assert_eq!(stats[0].agreement, Some(1.0));
        assert_eq!(stats[0].agreement_queries, 1);
        assert_eq!(stats[2].agreement, Some(0.0));
    }
}
