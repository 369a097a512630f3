//! The OpenAPI document of `/api/v1`, generated from the handlers' `#[utoipa::path]`
//! attributes and the `wire` types, served at `/api/v1/openapi.json` ([`router`]).
//!
//! It lists every route, so it sits above [`crate::routes`] and is merged beside it in
//! [`crate::startup::app`].

use axum::routing::get;
use axum::{Json, Router};
use utoipa::openapi::security::{ApiKey, ApiKeyValue, HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

use crate::routes;
use crate::state::AppState;

pub fn router() -> Router<AppState> {
    Router::new().route("/api/v1/openapi.json", get(openapi))
}

/// This API's OpenAPI document, generated from the handlers and the `wire` types.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "meta",
    responses((status = 200, description = "the OpenAPI document")))]
async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "RLHF labelling service",
        description = "Trainers post pairs of clips; labellers answer which is better; \
                       trainers poll the answers as preferences with μ."
    ),
    paths(
        routes::health,
        openapi,
        routes::labellers::create,
        routes::labellers::list,
        routes::labellers::update,
        routes::labellers::rotate,
        routes::runs::create,
        routes::runs::list,
        routes::runs::update,
        routes::queries::create,
        routes::queries::next,
        routes::queries::answer,
        routes::queries::progress,
        routes::queries::onboarded,
        routes::preferences::list,
        routes::stats::show,
        routes::export::export,
        routes::metrics::create,
        routes::metrics::series,
    ),
    components(schemas(wire::ErrorBody, wire::Clip, wire::Choice)),
    modifiers(&BearerTokens),
    tags(
        (name = "admin", description = "needs the admin token"),
        (name = "labeller", description = "needs a labeller's token"),
        (name = "meta", description = "no token needed"),
    )
)]
pub struct ApiDoc;

/// Declares the two bearer-token schemes the paths refer to, and the labelling page's cookie.
struct BearerTokens;

impl Modify for BearerTokens {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        for name in ["admin_token", "labeller_token"] {
            components.add_security_scheme(
                name,
                SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
            );
        }
        components.add_security_scheme(
            "labeller_cookie",
            SecurityScheme::ApiKey(ApiKey::Cookie(ApiKeyValue::with_description(
                crate::auth::LABELLER_COOKIE,
                "set by the sign-in form (GET /label?token=… asks, POST /label sets it); the \
                 request must also send X-Requested-With: rlhf \
                 from the same origin, else 403 cross_site_request",
            ))),
        );
    }
}
