//! `GET /api/v1/runs/{run_id}/preferences?after=<cursor>&limit=<n>` (admin): the run's
//! complete queries in completion order, each with μ — the trainer's preference set.
//!
//! The cursor is the position in the completion order of the last preference returned; pass
//! it back as `after` to get only newer ones. Completions are numbered as they commit, so a
//! poller that keeps its cursor sees every completion exactly once.

use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};
use serde::Deserialize;
use utoipa::IntoParams;
use wire::{Counts, ErrorBody, Preference, PreferencesPage};

use crate::auth::Admin;
use crate::domain::PageLimit;
use crate::error::ApiError;
use crate::extract::{ApiPath, ApiQuery};
use crate::routes::runs::run_env;
use crate::startup::AppState;

pub fn router() -> Router<AppState> {
    Router::new().route("/api/v1/runs/{run_id}/preferences", get(list))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct PageParams {
    /// Only completions after this cursor; default 0 (from the start).
    after: Option<i64>,
    /// At most this many, 1–1000; default 100.
    limit: Option<u32>,
}

/// A page of preferences completed after the cursor.
#[utoipa::path(get, path = "/api/v1/runs/{run_id}/preferences", tag = "admin",
    params(("run_id" = i64, Path, description = "the run"), PageParams),
    responses(
        (status = 200, body = PreferencesPage),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip(_admin, state))]
async fn list(
    _admin: Admin,
    State(state): State<AppState>,
    ApiPath(run_id): ApiPath<i64>,
    ApiQuery(params): ApiQuery<PageParams>,
) -> Result<Json<PreferencesPage>, ApiError> {
    let limit = PageLimit::parse(params.limit)?;
    let after = params.after.unwrap_or(0);
    run_env(&state.db.reader, run_id).await?;
    let rows: Vec<(i64, String, i64, i64, i64, i64, i64)> = sqlx::query_as(
        "SELECT id, client_id, n_left, n_right, n_equal, n_incomparable, completed_seq
         FROM queries
         WHERE run_id = ?1 AND completed_seq IS NOT NULL AND completed_seq > ?2
         ORDER BY completed_seq LIMIT ?3",
    )
    .bind(run_id)
    .bind(after)
    .bind(i64::from(limit.get()))
    .fetch_all(&state.db.reader)
    .await?;
    let next_cursor = rows.last().map_or(after, |row| row.6);
    let count = |n: i64| u32::try_from(n).unwrap_or(0);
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
    Ok(Json(PreferencesPage {
        preferences,
        next_cursor,
    }))
}
