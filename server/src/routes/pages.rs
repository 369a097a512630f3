//! HTML pages rendered with askama from `web/templates/`: for now the index at `/`, which
//! says what this is and lists the runs with their progress. (The labelling page is next.)

use askama::Template;
use askama_web::WebTemplate;
use axum::Router;
use axum::extract::State;
use axum::routing::get;

use crate::error::ApiError;
use crate::routes::runs::load_runs;
use crate::startup::AppState;

pub fn router() -> Router<AppState> {
    Router::new().route("/", get(index))
}

/// One run as the index shows it.
struct RunView {
    id: i64,
    name: String,
    env: String,
    created_at: String,
    pending: u64,
    leased: u64,
    complete: u64,
    discarded: u64,
    /// Share of queries with all their labels, in percent.
    percent_done: u64,
}

#[derive(Template, WebTemplate)]
#[template(path = "index.html")]
struct IndexPage {
    runs: Vec<RunView>,
}

#[tracing::instrument(skip_all)]
async fn index(State(state): State<AppState>) -> Result<IndexPage, ApiError> {
    let runs = load_runs(&state.db.reader, None)
        .await?
        .into_iter()
        .map(|run| {
            let c = run.counts;
            let total = c.pending + c.leased + c.complete + c.discarded;
            let done = c.complete + c.discarded;
            RunView {
                id: run.id,
                name: run.name,
                env: run.env,
                created_at: run.created_at,
                pending: c.pending,
                leased: c.leased,
                complete: c.complete,
                discarded: c.discarded,
                percent_done: (100 * done).checked_div(total).unwrap_or(0),
            }
        })
        .collect();
    Ok(IndexPage { runs })
}
