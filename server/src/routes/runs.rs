//! Runs (admin): `POST /api/v1/runs` creates one, `GET /api/v1/runs` lists them with counts.
//!
//! A run is one training run of the trainer; its queries must all be clips of its env.

use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::post;
use axum::{Json, Router};
use wire::{ErrorBody, NewRun, QueryCounts, Run, RunList};

use crate::auth::Admin;
use crate::clock::UnixMillis;
use crate::domain::{EnvId, RunName};
use crate::error::ApiError;
use crate::extract::ApiJson;
use crate::state::AppState;
use crate::store;

pub fn router() -> Router<AppState> {
    Router::new().route("/api/v1/runs", post(create).get(list))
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
    let config = body
        .config
        .as_ref()
        .map(serde_json::to_string)
        .transpose()
        .map_err(anyhow::Error::from)?;
    let now = UnixMillis::now();
    let id = store::runs::insert(&state.db.writer, &name, &env, config.as_deref(), now).await?;
    tracing::info!(run_id = id, env = env.as_str(), "run created");
    let run = Run {
        id,
        name: name.as_str().to_owned(),
        env: env.as_str().to_owned(),
        config: body.config,
        created_at: now.rfc3339(),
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
