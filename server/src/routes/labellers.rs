//! Labellers (admin): `POST /api/v1/labellers` creates one and hands out its token once;
//! `GET /api/v1/labellers` lists them with their answers, median answer time, gold accuracy,
//! self-consistency on repeats and agreement with the others ([`crate::quality`]);
//! `PATCH /api/v1/labellers/{id}` disables (or enables) one — its token stops working at once —
//! or excludes its answers from μ;
//! `POST /api/v1/labellers/{id}/token` rotates its token (the old one stops working).

use std::collections::HashMap;

use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::routing::{patch, post};
use axum::{Json, Router};
use tower_http::set_header::SetResponseHeaderLayer;
use wire::{CreatedLabeller, ErrorBody, Labeller, LabellerList, LabellerUpdate, NewLabeller};

use crate::auth::Admin;
use crate::clock::UnixMillis;
use crate::db::Db;
use crate::domain::{Invalid, LabellerName};
use crate::error::ApiError;
use crate::extract::{ApiJson, ApiPath};
use crate::quality;
use crate::state::AppState;
use crate::store;
use crate::token::Token;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/v1/labellers", post(create).get(list))
        .route("/api/v1/labellers/{id}", patch(update))
        .route("/api/v1/labellers/{id}/token", post(rotate))
        // A new labeller's or a rotated token is in the body: no cache may keep it.
        .layer(SetResponseHeaderLayer::overriding(
            header::CACHE_CONTROL,
            HeaderValue::from_static("no-store"),
        ))
}

/// Create a labeller; the response holds its token, which is not shown again.
#[utoipa::path(post, path = "/api/v1/labellers", tag = "admin",
    request_body = NewLabeller,
    responses(
        (status = 201, body = CreatedLabeller),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 422, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip_all)]
async fn create(
    _admin: Admin,
    State(state): State<AppState>,
    ApiJson(body): ApiJson<NewLabeller>,
) -> Result<(StatusCode, Json<CreatedLabeller>), ApiError> {
    let name = LabellerName::parse(&body.name)?;
    let (id, token) = create_labeller(&state.db, &name).await?;
    state.known_labellers.insert(token.hash(), id);
    tracing::info!(labeller_id = id, "labeller created");
    Ok((
        StatusCode::CREATED,
        Json(CreatedLabeller {
            id,
            name: name.as_str().to_owned(),
            token: token.expose().to_owned(),
        }),
    ))
}

/// Store a new labeller with a fresh token; also used by `server labeller add`.
pub async fn create_labeller(db: &Db, name: &LabellerName) -> anyhow::Result<(i64, Token)> {
    let token = Token::generate("lab")?;
    let id = store::tokens::insert_labeller(&db.writer, name, &token.hash()).await?;
    Ok((id, token))
}

/// Every labeller, by id, with its answers over every run and its median answer time.
#[utoipa::path(get, path = "/api/v1/labellers", tag = "admin",
    responses(
        (status = 200, body = LabellerList),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip_all)]
async fn list(
    _admin: Admin,
    State(state): State<AppState>,
) -> Result<Json<LabellerList>, ApiError> {
    let rows = store::tokens::all_labellers(&state.db.reader).await?;
    let mut times: HashMap<i64, Vec<i64>> = HashMap::new();
    for (id, ms) in store::tokens::answer_times(&state.db.reader).await? {
        times.entry(id).or_default().push(ms);
    }
    let figures = quality::figures(&store::queries::quality_rows(&state.db.reader).await?);
    let labellers = rows
        .into_iter()
        .map(|row| {
            let mut ms = times.remove(&row.id).unwrap_or_default();
            let f = figures.get(&row.id).copied().unwrap_or_default();
            Labeller {
                id: row.id,
                name: row.name,
                created_at: UnixMillis(row.created_at).rfc3339(),
                disabled: row.disabled_at.is_some(),
                answers_excluded: row.answers_excluded,
                answers: ms.len() as u64,
                median_answer_seconds: super::stats::median(&mut ms).map(|m| m / 1000.0),
                gold_answers: f.gold.0,
                gold_accuracy: quality::share(f.gold),
                repeat_answers: f.repeats.0,
                self_consistency: quality::share(f.repeats),
                agreement_pairs: f.pairs.0,
                agreement: quality::share(f.pairs),
            }
        })
        .collect();
    Ok(Json(LabellerList { labellers }))
}

/// Disable a labeller (its token stops working at once; its answers stay) or enable it again;
/// exclude its answers from μ or count them again. At least one of the two.
#[utoipa::path(patch, path = "/api/v1/labellers/{id}", tag = "admin",
    params(("id" = i64, Path, description = "the labeller")),
    request_body = LabellerUpdate,
    responses(
        (status = 200, body = Labeller, description = "the labeller as it is now"),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip(_admin, state, body),
    fields(disabled = body.disabled, exclude_answers = body.exclude_answers))]
async fn update(
    _admin: Admin,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiJson(body): ApiJson<LabellerUpdate>,
) -> Result<Json<Labeller>, ApiError> {
    if body.disabled.is_none() && body.exclude_answers.is_none() {
        // An empty update is a body of the wrong shape, as a missing field would be.
        return Err(Invalid {
            code: "invalid_body",
            field: "body".into(),
            reason: "give `disabled`, `exclude_answers` or both".into(),
        }
        .into());
    }
    let now = UnixMillis::now();
    if !store::tokens::update_labeller(
        &state.db.writer,
        id,
        body.disabled,
        body.exclude_answers,
        now,
    )
    .await?
    {
        return Err(ApiError::NotFound("labeller"));
    }
    // After the store: a request that misses the cache from now on reads the new state.
    state.known_labellers.forget(id);
    tracing::info!(
        labeller_id = id,
        disabled = body.disabled,
        exclude_answers = body.exclude_answers,
        "labeller updated"
    );
    let Json(list) = list(_admin, State(state)).await?;
    list.labellers
        .into_iter()
        .find(|l| l.id == id)
        .map(Json)
        .ok_or(ApiError::NotFound("labeller"))
}

/// Give a labeller a new token (shown only here); the old one stops working at once.
#[utoipa::path(post, path = "/api/v1/labellers/{id}/token", tag = "admin",
    params(("id" = i64, Path, description = "the labeller")),
    responses(
        (status = 200, body = CreatedLabeller, description = "the new token"),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip(_admin, state))]
async fn rotate(
    _admin: Admin,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<CreatedLabeller>, ApiError> {
    let token = Token::generate("lab")?;
    if !store::tokens::set_labeller_hash(&state.db.writer, id, &token.hash()).await? {
        return Err(ApiError::NotFound("labeller"));
    }
    state.known_labellers.forget(id);
    tracing::info!(labeller_id = id, "labeller token rotated");
    let name = store::tokens::all_labellers(&state.db.reader)
        .await?
        .into_iter()
        .find(|l| l.id == id)
        .map(|l| l.name)
        .ok_or(ApiError::NotFound("labeller"))?;
    Ok(Json(CreatedLabeller {
        id,
        name,
        token: token.expose().to_owned(),
    }))
}
