//! `GET /api/v1/runs/{run_id}/stats` (admin): how far a run's labelling is and how each
//! labeller works — answers, median answer time, agreement with the majority — and how much
//! the labellers agree beyond chance (Krippendorff's α, [`crate::quality`]), and the labels
//! given over time (the index page's chart).

use std::collections::BTreeMap;

use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};
use wire::{ErrorBody, LabellerStats, MAX_SERIES_POINTS, RunStats};

use crate::auth::Admin;
use crate::error::ApiError;
use crate::extract::ApiPath;
use crate::quality;
use crate::routes::metrics::downsample;
use crate::state::AppState;
use crate::store;
use crate::store::queries::LabelRow;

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
    let run = store::runs::list(&state.db.reader, Some(run_id))
        .await?
        .pop()
        .ok_or(ApiError::NotFound("run"))?;
    let rows = store::queries::labels(&state.db.reader, run_id).await?;
    let units = store::queries::agreement_units(&state.db.reader, run_id).await?;
    let times = store::queries::label_times(&state.db.reader, run_id).await?;
    Ok(Json(RunStats {
        run_id,
        counts: run.counts,
        labellers: summarise(&rows),
        agreement: quality::krippendorff_alpha(units),
        labels_over_time: cumulative(&times),
    }))
}

/// `[unix seconds, labels given by then]` for each label time (ms, sorted), thinned to
/// [`MAX_SERIES_POINTS`].
fn cumulative(times: &[i64]) -> Vec<[f64; 2]> {
    let mut points: Vec<[f64; 2]> = times
        .iter()
        .enumerate()
        .map(|(i, &ms)| [ms as f64 / 1000.0, (i + 1) as f64])
        .collect();
    downsample(&mut points, MAX_SERIES_POINTS);
    points
}

/// Per-labeller answers, median answer time and agreement with the majority, by labeller id.
fn summarise(rows: &[LabelRow]) -> Vec<LabellerStats> {
    #[derive(Default)]
    struct Acc {
        name: String,
        answer_ms: Vec<i64>,
        agreed: u64,
        judged: u64,
    }
    let mut by_labeller: BTreeMap<i64, Acc> = BTreeMap::new();
    for row in rows {
        let acc = by_labeller.entry(row.labeller_id).or_default();
        acc.name.clone_from(&row.name);
        acc.answer_ms.push(row.answer_ms);
        if let Some(majority) = row.majority() {
            acc.judged += 1;
            acc.agreed += u64::from(row.choice == majority.as_str());
        }
    }
    by_labeller
        .into_iter()
        .map(|(labeller_id, mut acc)| LabellerStats {
            labeller_id,
            name: acc.name,
            // One label per row (the tally of choices is the store's, see `crate::store`).
            answers: acc.answer_ms.len() as u64,
            median_answer_seconds: median(&mut acc.answer_ms).map(|ms| ms / 1000.0),
            agreement: (acc.judged > 0).then(|| acc.agreed as f64 / acc.judged as f64),
            agreement_queries: acc.judged,
        })
        .collect()
}

pub(crate) fn median(xs: &mut [i64]) -> Option<f64> {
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
    use wire::Choice;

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
    fn labels_over_time_count_up_from_one() {
        assert_eq!(cumulative(&[]), Vec::<[f64; 2]>::new());
        assert_eq!(cumulative(&[1000, 2500]), [[1.0, 1.0], [2.5, 2.0]]);
        let many: Vec<i64> = (0..3 * MAX_SERIES_POINTS as i64).collect();
        let thinned = cumulative(&many);
        assert_eq!(thinned.len(), MAX_SERIES_POINTS);
        assert_eq!(
            thinned.last(),
            Some(&[many[many.len() - 1] as f64 / 1000.0, many.len() as f64])
        );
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
