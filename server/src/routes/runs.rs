//! Runs (admin): `POST /api/v1/runs` creates one, `GET /api/v1/runs` lists them with counts,
//! `PATCH /api/v1/runs/{run_id}` sets its status.
//!
//! A run is one training run of the trainer; its queries must all be clips of its env. Its
//! status (`active`, `paused`, `finished`; [`wire::RunStatus`]) says whether its queries are
//! leased; the change goes through the writer, in order with the answers
//! ([`crate::leasing::Book::set_run_status`]).

use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::{patch, post};
use axum::{Json, Router};
use wire::{ErrorBody, NewRun, QueryCounts, Run, RunList, RunStatus, RunUpdate};

use crate::auth::Admin;
use crate::clock::UnixMillis;
use crate::domain::{Budget, EnvId, Quota, RunName};
use crate::error::ApiError;
use crate::extract::{ApiJson, ApiPath};
use crate::state::AppState;
use crate::store;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/v1/runs", post(create).get(list))
        .route("/api/v1/runs/{run_id}", patch(update))
}

/// Create a run.
#[utoipa::path(post, path = "/api/v1/runs", tag = "admin",
    request_body = NewRun,
    responses(
        (status = 201, body = Run),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 422, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip_all)]
async fn create(
    _admin: Admin,
    State(state): State<AppState>,
    ApiJson(body): ApiJson<NewRun>,
) -> Result<(StatusCode, Json<Run>), ApiError> {
    let name = RunName::parse(&body.name)?;
    let env = EnvId::parse(&body.env)?;
    let quota = Quota::parse(body.quota, body.completion_code.as_deref())?;
    let config = body
        .config
        .as_ref()
        .map(serde_json::to_string)
        .transpose()
        .map_err(anyhow::Error::from)?;
    let budget = Budget::parse(body.budget)?;
    let now = UnixMillis::now();
    let draft = store::runs::RunDraft {
        name: &name,
        env: &env,
        config: config.as_deref(),
        quota: &quota,
        budget: budget.get(),
        created_at: now,
    };
    let id = store::runs::insert(&state.db.writer, &draft).await?;
    tracing::info!(run_id = id, env = env.as_str(), "run created");
    let run = Run {
        id,
        name: name.as_str().to_owned(),
        env: env.as_str().to_owned(),
        config: body.config,
        created_at: now.rfc3339(),
        status: RunStatus::Active,
        quota: quota.quota,
        completion_code: quota.completion_code,
        budget: budget.get(),
        counts: QueryCounts::default(),
    };
    Ok((StatusCode::CREATED, Json(run)))
}

/// Every run, oldest first, with where its queries stand.
#[utoipa::path(get, path = "/api/v1/runs", tag = "admin",
    responses(
        (status = 200, body = RunList),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip_all)]
async fn list(_admin: Admin, State(state): State<AppState>) -> Result<Json<RunList>, ApiError> {
    let runs = store::runs::list(&state.db.reader, None).await?;
    Ok(Json(RunList { runs }))
}

/// Set a run's status: `paused` stops leasing its queries (answers on leases already held are
/// accepted), `finished` also refuses answers and new queries, `active` leases them again.
/// Any change is allowed, and setting the status it has is harmless.
#[utoipa::path(patch, path = "/api/v1/runs/{run_id}", tag = "admin",
    params(("run_id" = i64, Path, description = "the run")),
    request_body = RunUpdate,
    responses(
        (status = 200, body = Run, description = "the run as it is now"),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 415, body = ErrorBody), (status = 422, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip(_admin, state, body), fields(status = body.status.as_str()))]
async fn update(
    _admin: Admin,
    State(state): State<AppState>,
    ApiPath(run_id): ApiPath<i64>,
    ApiJson(body): ApiJson<RunUpdate>,
) -> Result<Json<Run>, ApiError> {
    if !state.writer.set_run_status(run_id, body.status).await? {
        return Err(ApiError::NotFound("run"));
    }
    tracing::info!(run_id, status = body.status.as_str(), "run status set");
    let run = store::runs::list(&state.db.reader, Some(run_id))
        .await?
        .pop()
        .ok_or(ApiError::NotFound("run"))?;
    Ok(Json(run))
}
