//! The HTTP surface: each module owns a slice of the API and exposes `fn router()`.
//!
//! - [`labellers`]: `POST`/`GET /api/v1/labellers`, `PATCH /api/v1/labellers/{id}` (disable),
//!   `POST /api/v1/labellers/{id}/token` (rotate) (admin).
//! - [`runs`]: `POST /api/v1/runs`, `GET /api/v1/runs`, `PATCH /api/v1/runs/{run_id}` (admin).
//! - [`queries`]: posting query pairs (admin); `next` and `answer` (labeller).
//! - [`preferences`]: the answered pairs with μ, by cursor (admin).
//! - [`export`]: a run's preference set as streamed JSON Lines, labels and all (admin).
//! - [`stats`]: a run's progress and each labeller's work (admin).
//! - [`metrics`]: the trainer pushes a run's metrics (admin); anyone reads them as series
//!   (the index page's live charts).
//! - [`pages`]: the HTML index at `/` and the labelling page at `/label` (sign-in by link).
//! - [`assets`]: `/static/…`, the pages' scripts and styles built into the binary
//!   (`--web-dir` serves a folder instead).
//! - `/healthz` (the process answers) and `/readyz` (the store takes writes) are here;
//!   `/api/v1/openapi.json` is [`crate::openapi`]'s.

pub mod assets;
pub mod export;
pub mod labellers;
pub mod metrics;
pub mod pages;
pub mod preferences;
pub mod queries;
pub mod runs;
pub mod stats;

use std::time::Duration;

use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};

use crate::error::ApiError;
use crate::state::AppState;

/// How long `/readyz` waits for its probe to be committed (behind the writer's queue, and
/// SQLite's 5-s busy timeout if another process holds the write lock).
pub const READY_PATIENCE: Duration = Duration::from_secs(10);

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(health))
        .route("/readyz", get(ready))
        .merge(labellers::router())
        .merge(runs::router())
        .merge(queries::router())
        .merge(preferences::router())
        .merge(stats::router())
        .merge(export::router())
        .merge(metrics::router())
        .merge(pages::router())
}

/// Liveness: 200 while the process serves requests.
#[utoipa::path(get, path = "/healthz", tag = "meta", responses((status = 200, description = "alive")))]
async fn health() -> Json<serde_json::Value> {
    Json(serde_json::json!({ "status": "ok" }))
}

/// Readiness: 200 once a probe write has been committed through the writer thread, down the
/// path an answer takes (the database file still the one opened, the write lock, the WAL, the
/// commit); 503 with the reason in `code` otherwise (`disk_full`, `database_read_only`,
/// `database_replaced`, `writer_stopped`).
#[utoipa::path(get, path = "/readyz", tag = "meta", responses(
    (status = 200, description = "ready: a probe write was committed"),
    (status = 503, description = "not ready: `code` says why", body = wire::ErrorBody),
))]
async fn ready(State(state): State<AppState>) -> Result<Json<serde_json::Value>, ApiError> {
    state.writer.probe(READY_PATIENCE).await?;
    Ok(Json(serde_json::json!({ "status": "ready" })))
}
