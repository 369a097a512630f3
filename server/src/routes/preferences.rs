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
use wire::{ErrorBody, PreferencesPage};

use crate::auth::Admin;
use crate::domain::PageLimit;
use crate::error::ApiError;
use crate::extract::{ApiPath, ApiQuery};
use crate::state::AppState;
use crate::store;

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
    store::runs::env(&state.db.reader, run_id)
        .await?
        .ok_or(ApiError::NotFound("run"))?;
    let page = store::queries::preferences(&state.db.reader, run_id, after, limit.get()).await?;
    Ok(Json(page))
}
