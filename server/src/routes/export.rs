//! `GET /api/v1/runs/{run_id}/export` (admin): a run's preference set as JSON Lines, one
//! [`wire::ExportedPreference`] per line — both clips, μ, and each label with its labeller and
//! times — in completion order, for keeping or analysing a run's labels outside the service.
//!
//! The body is streamed: a task reads the rows one at a time from a reader connection
//! ([`crate::store::export`]) and sends each line through a small channel, so a run of any
//! size costs a few lines of memory, and a slow client slows the read instead of filling
//! memory. A database error half-way is logged and ends the body early (the client sees an
//! incomplete chunked response, not a truncated file that looks whole).

use axum::Router;
use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use tokio::sync::mpsc;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use wire::ErrorBody;

use crate::auth::Admin;
use crate::error::ApiError;
use crate::extract::ApiPath;
use crate::state::AppState;
use crate::store;

/// Lines read ahead of what the client has taken.
const LINES_AHEAD: usize = 16;

pub fn router() -> Router<AppState> {
    Router::new().route("/api/v1/runs/{run_id}/export", get(export))
}

/// The run's complete queries as JSON Lines (`application/x-ndjson`), streamed.
#[utoipa::path(get, path = "/api/v1/runs/{run_id}/export", tag = "admin",
    params(("run_id" = i64, Path, description = "the run")),
    responses(
        (status = 200, content_type = "application/x-ndjson",
         body = wire::ExportedPreference,
         description = "one ExportedPreference per line, in completion order"),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody), (status = 422, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip(_admin, state))]
async fn export(
    _admin: Admin,
    State(state): State<AppState>,
    ApiPath(run_id): ApiPath<i64>,
) -> Result<Response, ApiError> {
    store::runs::env(&state.db.reader, run_id)
        .await?
        .ok_or(ApiError::NotFound("run"))?;
    let (tx, rx) = mpsc::channel::<Result<Bytes, std::io::Error>>(LINES_AHEAD);
    let reader = state.db.reader.clone();
    tokio::spawn(async move {
        let mut rows = std::pin::pin!(store::export::preferences(&reader, run_id));
        let mut lines = 0u64;
        while let Some(row) = rows.next().await {
            let line = row
                .map_err(anyhow::Error::from)
                .and_then(|preference| {
                    let mut line = serde_json::to_vec(&preference)?;
                    line.push(b'\n');
                    Ok(Bytes::from(line))
                })
                .map_err(|err| {
                    tracing::error!(run_id, lines, error = ?err, "export failed");
                    std::io::Error::other("export failed")
                });
            let failed = line.is_err();
            if tx.send(line).await.is_err() {
                tracing::info!(run_id, lines, "export abandoned by the client");
                return;
            }
            if failed {
                return;
            }
            lines += 1;
        }
        tracing::info!(run_id, lines, "run exported");
    });
    Ok((
        [
            (header::CONTENT_TYPE, "application/x-ndjson".to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"run-{run_id}.jsonl\""),
            ),
        ],
        Body::from_stream(ReceiverStream::new(rx)),
    )
        .into_response())
}
