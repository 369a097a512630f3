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
//! - `/healthz` is here; `/api/v1/openapi.json` is [`crate::openapi`]'s.

pub mod assets;
pub mod export;
pub mod labellers;
pub mod metrics;
pub mod pages;
pub mod preferences;
pub mod queries;
pub mod runs;
pub mod stats;

use crate::state::AppState;
use axum::routing::get;
use axum::{Json, Router};

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(health))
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
