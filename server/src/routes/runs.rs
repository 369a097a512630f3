//! Runs (admin): `POST /api/v1/runs` creates one, `GET /api/v1/runs` lists them with counts.
//!
//! A run is one training run of the trainer; its queries must all be clips of its env.

use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::post;
use axum::{Json, Router};
use sqlx::SqlitePool;
use wire::{ErrorBody, NewRun, QueryCounts, Run, RunList};

use crate::auth::Admin;
use crate::clock::UnixMillis;
use crate::domain::{EnvId, RunName};
use crate::error::ApiError;
use crate::extract::ApiJson;
use crate::startup::AppState;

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
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO runs (name, env, config, created_at) VALUES (?1, ?2, ?3, ?4) RETURNING id",
    )
    .bind(name.as_str())
    .bind(env.as_str())
    .bind(config)
    .bind(now.0)
    .fetch_one(&state.db.writer)
    .await?;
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
    let runs = load_runs(&state.db.reader, None).await?;
    Ok(Json(RunList { runs }))
}

#[derive(sqlx::FromRow)]
struct RunRow {
    id: i64,
    name: String,
    env: String,
    config: Option<String>,
    created_at: i64,
    total: i64,
    complete: i64,
    discarded: i64,
    leased: i64,
}

/// All runs, or only `only`, with their query counts as of now.
pub async fn load_runs(pool: &SqlitePool, only: Option<i64>) -> Result<Vec<Run>, ApiError> {
    let rows: Vec<RunRow> = sqlx::query_as(
        "SELECT r.id, r.name, r.env, r.config, r.created_at,
           COUNT(q.id) AS total,
           COALESCE(SUM(q.completed_seq IS NOT NULL
                        AND q.n_left + q.n_right + q.n_equal > 0), 0) AS complete,
           COALESCE(SUM(q.completed_seq IS NOT NULL
                        AND q.n_left + q.n_right + q.n_equal = 0), 0) AS discarded,
           COALESCE(SUM(q.completed_seq IS NULL AND EXISTS (
             SELECT 1 FROM leases s WHERE s.query_id = q.id AND s.expires_at > ?1)), 0) AS leased
         FROM runs r LEFT JOIN queries q ON q.run_id = r.id
         WHERE ?2 IS NULL OR r.id = ?2
         GROUP BY r.id ORDER BY r.id",
    )
    .bind(UnixMillis::now().0)
    .bind(only)
    .fetch_all(pool)
    .await?;
    rows.into_iter().map(run_from_row).collect()
}

fn run_from_row(row: RunRow) -> Result<Run, ApiError> {
    let config = row
        .config
        .as_deref()
        .map(serde_json::from_str)
        .transpose()
        .map_err(|err| anyhow::anyhow!("run {} has unreadable config: {err}", row.id))?;
    let count = |n: i64| u64::try_from(n).unwrap_or(0);
    Ok(Run {
        id: row.id,
        name: row.name,
        env: row.env,
        config,
        created_at: UnixMillis(row.created_at).rfc3339(),
        counts: QueryCounts {
            pending: count(row.total - row.complete - row.discarded - row.leased),
            leased: count(row.leased),
            complete: count(row.complete),
            discarded: count(row.discarded),
        },
    })
}

/// The env of run `run_id`, or 404.
pub async fn run_env(pool: &SqlitePool, run_id: i64) -> Result<String, ApiError> {
    sqlx::query_scalar("SELECT env FROM runs WHERE id = ?1")
        .bind(run_id)
        .fetch_optional(pool)
        .await?
        .ok_or(ApiError::NotFound("run"))
}
