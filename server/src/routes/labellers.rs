//! `POST /api/v1/labellers` (admin): create a labeller and hand out its token once.

use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::post;
use axum::{Json, Router};
use wire::{CreatedLabeller, ErrorBody, NewLabeller};

use crate::auth::Admin;
use crate::db::Db;
use crate::domain::LabellerName;
use crate::error::ApiError;
use crate::extract::ApiJson;
use crate::state::AppState;
use crate::store;
use crate::token::Token;

pub fn router() -> Router<AppState> {
    Router::new().route("/api/v1/labellers", post(create))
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
