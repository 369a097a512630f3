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
//! - `/healthz` (the process answers), `/readyz` (the store takes writes) and `/metrics`
//!   (the operator's, admin) are here;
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

use crate::auth::Admin;
use crate::error::ApiError;
use crate::prometheus::Scrape;
use crate::state::AppState;
use crate::store;

/// How long `/readyz` waits for its probe to be committed (behind the writer's queue, and
/// SQLite's 5-s busy timeout if another process holds the write lock).
pub const READY_PATIENCE: Duration = Duration::from_secs(10);

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(health))
        .route("/readyz", get(ready))
        .route("/metrics", get(metrics_text))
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

/// The operator's metrics in Prometheus' text format: requests by route and status, their
/// latency, the writer's queue and batches, the lease book, the WAL's size and the queries by
/// state (what each means: `crate::prometheus`). Admin only: a scrape config sends the token
/// as a bearer token.
#[utoipa::path(get, path = "/metrics", tag = "admin", security(("admin_token" = [])),
    responses(
        (status = 200, description = "Prometheus' text format (version 0.0.4)", content_type = "text/plain"),
        (status = 401, description = "no valid token", body = wire::ErrorBody),
        (status = 403, description = "not the admin token", body = wire::ErrorBody),
    ))]
async fn metrics_text(
    _admin: Admin,
    State(state): State<AppState>,
) -> Result<impl axum::response::IntoResponse, ApiError> {
    // SQLite's WAL; PostgreSQL's is not ours to report (0).
    let wal_bytes = state.db.sqlite.as_ref().map_or(0, |file| {
        let wal = std::path::PathBuf::from(format!("{}-wal", file.path.display()));
        std::fs::metadata(&wal).map_or(0, |m| m.len())
    });
    let scrape = Scrape {
        writer_queue_depth: state.writer.queue_depth(),
        wal_bytes,
        completed_queries: store::queries::completed(&state.db.reader).await?,
    };
    Ok((
        [(
            axum::http::header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        state.metrics.render(scrape),
    ))
}
