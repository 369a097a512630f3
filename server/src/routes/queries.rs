//! Queries: the trainer posts pairs (admin); labellers take the next one and answer it.
//!
//! - `POST /api/v1/runs/{run_id}/queries` stores pairs, idempotent by `client_id`.
//! - `GET /api/v1/queries/next` leases the next query to the calling labeller (or 204).
//! - `POST /api/v1/queries/{id}/answer` records the labeller's choice.
//! - `GET /api/v1/progress`: the labeller's answers per run, "12 of 50", and the run's
//!   completion code once its quota is reached; whether it has been through the onboarding.
//! - `POST /api/v1/onboarding`: the labeller has (the page shows it once).
//!
//! The rules of leasing and answering live in [`crate::leasing`]; [`crate::writer`] runs them.

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use wire::{
    Answer, AnswerReceipt, ErrorBody, NewQueries, NextQuery, Progress, QueryIds, RunStatus,
};

use crate::auth::{Admin, Labeller};
use crate::clock::UnixMillis;
use crate::domain::{ClientId, Invalid, QueryDraft, QueryKind};
use crate::error::ApiError;
use crate::extract::{ApiJson, ApiPath};
use crate::leasing::AnswerOutcome;
use crate::state::AppState;
use crate::store;
use crate::store::queries::Stored;
use crate::writer::LeasedQuery;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/v1/runs/{run_id}/queries", post(create))
        .route("/api/v1/queries/next", get(next))
        .route("/api/v1/queries/{id}/answer", post(answer))
        .route("/api/v1/progress", get(progress))
        .route("/api/v1/onboarding", post(onboarded))
}

/// Post query pairs to a run. A `client_id` the run already has creates nothing and returns
/// the stored query's id, so a retried post is harmless. 201 if anything was created, else 200.
#[utoipa::path(post, path = "/api/v1/runs/{run_id}/queries", tag = "admin",
    params(("run_id" = i64, Path, description = "the run")),
    request_body = NewQueries,
    responses(
        (status = 201, body = QueryIds, description = "created (ids in request order)"),
        (status = 200, body = QueryIds, description = "every query already existed"),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody, description = "the run is finished (`run_finished`)"),
        (status = 413, body = ErrorBody), (status = 422, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip(_admin, state, body), fields(queries = body.queries.len()))]
async fn create(
    _admin: Admin,
    State(state): State<AppState>,
    ApiPath(run_id): ApiPath<i64>,
    ApiJson(body): ApiJson<NewQueries>,
) -> Result<(StatusCode, Json<QueryIds>), ApiError> {
    let (env, status) = store::runs::env_and_status(&state.db.reader, run_id)
        .await?
        .ok_or(ApiError::NotFound("run"))?;
    if status == RunStatus::Finished {
        return Err(run_finished());
    }
    if body.queries.is_empty() {
        return Err(Invalid {
            code: "invalid_field",
            field: "queries".into(),
            reason: "must hold at least one query".into(),
        }
        .into());
    }
    let drafts = body
        .queries
        .iter()
        .enumerate()
        .map(|(i, q)| QueryDraft::parse(i, &env, q))
        .collect::<Result<Vec<_>, _>>()?;

    let mut posts = Vec::with_capacity(drafts.len());
    for (i, draft) in drafts.into_iter().enumerate() {
        let kind = match &draft.kind {
            QueryKind::Preference => Stored::Preference,
            QueryKind::Gold(choice) => Stored::Gold(*choice),
            QueryKind::Repeat(of) => repeat(&state, run_id, i, of, &draft).await?,
        };
        posts.push((draft, kind));
    }

    let now = UnixMillis::now();
    let store::queries::Posted { ids, created } =
        store::queries::insert(&state.db.writer, run_id, &posts, now).await?;
    if created > 0 {
        state.writer.new_queries_posted();
    }
    tracing::info!(run_id, created, "queries posted");
    let status = if created > 0 {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok((status, Json(QueryIds { ids })))
}

/// `queries[i]`, a repeat of the run's query `of`: it must have been posted before, as a
/// preference, with the same two clips (in either order).
async fn repeat(
    state: &AppState,
    run_id: i64,
    i: usize,
    of: &ClientId,
    draft: &QueryDraft,
) -> Result<Stored, ApiError> {
    let invalid = |reason: String| Invalid {
        code: "invalid_field",
        field: format!("queries[{i}].repeat_of"),
        reason,
    };
    let Some((id, left, right)) =
        store::queries::repeatable(&state.db.reader, run_id, of.as_str()).await?
    else {
        return Err(invalid(format!(
            "the run has no preference query {:?} posted before this request",
            of.as_str()
        ))
        .into());
    };
    if (draft.left_json == left) && (draft.right_json == right) {
        Ok(Stored::Repeat {
            of: id,
            swapped: false,
        })
    } else if (draft.left_json == right) && (draft.right_json == left) {
        Ok(Stored::Repeat {
            of: id,
            swapped: true,
        })
    } else {
        Err(invalid(format!(
            "a repeat must have the two clips of {:?} (in either order)",
            of.as_str()
        ))
        .into())
    }
}

/// The body of [`wire::NextQuery`] with the stored clips spliced in as they are.
///
/// The clip JSON was serialised by this server when the query was posted (see
/// [`QueryDraft`]), so it is passed through without parsing it again: checking it with
/// `RawValue::from_string` was the most expensive part of serving a lease.
/// A swapped lease ([`crate::leasing::Lease::swapped`]) shows the query's right clip on the
/// left.
fn next_query_body(leased: &LeasedQuery) -> String {
    let LeasedQuery {
        lease,
        run_id,
        left,
        right,
    } = leased;
    let (left, right) = if lease.swapped {
        (right, left)
    } else {
        (left, right)
    };
    // The time is RFC 3339 (digits, '-', ':', 'T', '.', 'Z'): nothing to escape.
    format!(
        r#"{{"query_id":{},"run_id":{run_id},"left":{left},"right":{right},"lease_expires_at":"{}"}}"#,
        lease.query_id,
        lease.expires_at.rfc3339()
    )
}

/// Lease the next query to the calling labeller: highest priority first, then oldest; never
/// one it answered. Asking again while holding a live lease returns the same query.
#[utoipa::path(get, path = "/api/v1/queries/next", tag = "labeller",
    responses(
        (status = 200, body = NextQuery),
        (status = 204, description = "no query is waiting for this labeller now"),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 410, body = ErrorBody,
         description = "every run is finished (`run_finished`): no more queries will come"),
    ),
    security(("labeller_token" = []), ("labeller_cookie" = [])))]
// The labellers' two calls come thousands of times a second: their spans are at debug
// level, off under the default filter (an info span per request, which the fmt subscriber
// formats and stores, cost ~10 µs of the server's CPU per answer in the load bench).
#[tracing::instrument(level = "debug", skip_all, fields(labeller_id = labeller.id))]
async fn next(labeller: Labeller, State(state): State<AppState>) -> Result<Response, ApiError> {
    let now = UnixMillis::now();
    let Some(leased) = state
        .writer
        .lease_next(labeller.id, now, state.lease)
        .await?
    else {
        // The rare path (nothing to lease): is it a lull, or is the labelling over?
        if store::runs::all_finished(&state.db.reader).await? {
            return Err(ApiError::Gone {
                code: "run_finished",
                message: "the run is finished: thank you, no more pairs will come".into(),
            });
        }
        return Ok(StatusCode::NO_CONTENT.into_response());
    };
    Ok((
        [(header::CONTENT_TYPE, "application/json")],
        next_query_body(&leased),
    )
        .into_response())
}

/// Answer a leased query. The same answer again is 200; a different one 409.
#[utoipa::path(post, path = "/api/v1/queries/{id}/answer", tag = "labeller",
    params(("id" = i64, Path, description = "the query")),
    request_body = Answer,
    responses(
        (status = 201, body = AnswerReceipt, description = "stored (committed)"),
        (status = 200, body = AnswerReceipt, description = "this answer was already stored"),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody,
         description = "a different answer is stored, the query is complete, it was never \
                        leased to this labeller, or its run is finished (`run_finished`)"),
        (status = 422, body = ErrorBody),
        (status = 429, body = ErrorBody,
         description = "over `--max-answers-per-minute` (`too_many_answers`): nothing was \
                        stored; send it again after the `Retry-After` seconds",
         headers(("Retry-After" = u64, description = "seconds until an answer is taken"))),
    ),
    security(("labeller_token" = []), ("labeller_cookie" = [])))]
#[tracing::instrument(level = "debug", skip_all,
    fields(labeller_id = labeller.id, query_id = id, choice = body.choice.as_str()))]
async fn answer(
    labeller: Labeller,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiJson(body): ApiJson<Answer>,
) -> Result<(StatusCode, Json<AnswerReceipt>), ApiError> {
    if let Some(cap) = &state.answer_cap
        && let Err(wait) = cap.take(labeller.id, std::time::Instant::now())
    {
        return Err(ApiError::TooManyAnswers {
            per_minute: cap.per_minute(),
            // Whole seconds, rounded up: the token is there by then.
            retry_after: wait.as_secs() + u64::from(wait.subsec_nanos() > 0),
        });
    }
    let outcome = state
        .writer
        .answer(labeller.id, id, body.choice, UnixMillis::now())
        .await?;
    let receipt = |complete| AnswerReceipt {
        query_id: id,
        choice: body.choice,
        complete,
    };
    match outcome {
        AnswerOutcome::Stored { complete } => Ok((StatusCode::CREATED, Json(receipt(complete)))),
        AnswerOutcome::AlreadyStored { complete } => Ok((StatusCode::OK, Json(receipt(complete)))),
        AnswerOutcome::DifferentAnswer { stored } => Err(ApiError::conflict(
            "different_answer",
            format!("you already answered {:?} to this query", stored.as_str()),
        )),
        AnswerOutcome::AlreadyComplete => Err(ApiError::conflict(
            "query_complete",
            "this query already has all the labels it needs",
        )),
        AnswerOutcome::NotLeased => Err(ApiError::conflict(
            "not_leased",
            "this query was not leased to you; fetch it from /api/v1/queries/next first",
        )),
        AnswerOutcome::UnknownQuery => Err(ApiError::NotFound("query")),
        AnswerOutcome::RunFinished => Err(run_finished()),
    }
}

/// The calling labeller's answers on each run that is not finished or that it answered in,
/// with the run's quota and, once the quota is reached, its completion code.
#[utoipa::path(get, path = "/api/v1/progress", tag = "labeller",
    responses(
        (status = 200, body = Progress),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
    ),
    security(("labeller_token" = []), ("labeller_cookie" = [])))]
#[tracing::instrument(level = "debug", skip_all, fields(labeller_id = labeller.id))]
async fn progress(
    labeller: Labeller,
    State(state): State<AppState>,
) -> Result<Json<Progress>, ApiError> {
    let runs = store::runs::progress(&state.db.reader, labeller.id).await?;
    let onboarded = store::runs::onboarded(&state.db.reader, labeller.id).await?;
    Ok(Json(Progress { runs, onboarded }))
}

/// The calling labeller has been through the labelling page's onboarding (the task's
/// instructions and worked examples) or skipped it: the page no longer shows it, on any
/// device. Again is harmless.
#[utoipa::path(post, path = "/api/v1/onboarding", tag = "labeller",
    responses(
        (status = 204, description = "recorded"),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
    ),
    security(("labeller_token" = []), ("labeller_cookie" = [])))]
#[tracing::instrument(skip_all, fields(labeller_id = labeller.id))]
async fn onboarded(
    labeller: Labeller,
    State(state): State<AppState>,
) -> Result<StatusCode, ApiError> {
    store::runs::mark_onboarded(&state.db.writer, labeller.id, UnixMillis::now()).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The 409 of an answer or a post to a finished run.
fn run_finished() -> ApiError {
    ApiError::conflict(
        "run_finished",
        "the run is finished: thank you, no more answers are needed",
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::leasing::Lease;

    #[test]
    fn a_leased_query_body_is_the_wire_type() {
        let left = r#"{"env":"Pendulum-v1","fps":30.0,"observations":[[1.0,0.0,0.5],[0.9,0.1,-0.25]],"actions":[[2.0]]}"#;
        let right = left.replace("2.0", "-1.5");
        let leased = LeasedQuery {
            lease: Lease {
                query_id: 7,
                expires_at: UnixMillis(1_765_000_000_123),
                swapped: false,
            },
            run_id: 3,
            left: left.to_owned(),
            right: right.clone(),
        };
        let body: NextQuery = serde_json::from_str(&next_query_body(&leased)).expect("JSON");
        assert_eq!(body.query_id, 7);
        assert_eq!(body.run_id, 3);
        assert_eq!(
            body.left,
            serde_json::from_str::<wire::Clip>(left).expect("clip")
        );
        assert_eq!(body.right.actions, vec![vec![-1.5]]);
        assert_eq!(
            body.lease_expires_at,
            UnixMillis(1_765_000_000_123).rfc3339()
        );

        // A swapped lease shows the right clip on the left.
        let swapped = LeasedQuery {
            lease: Lease {
                swapped: true,
                ..leased.lease
            },
            ..leased
        };
        let body: NextQuery = serde_json::from_str(&next_query_body(&swapped)).expect("JSON");
        assert_eq!(body.left.actions, vec![vec![-1.5]]);
        assert_eq!(body.right.actions, vec![vec![2.0]]);
    }
}
