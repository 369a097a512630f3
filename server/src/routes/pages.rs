//! HTML pages rendered with askama from `web/templates/`.
//!
//! - `GET /`: what this is, the runs with their progress, and each run's live training
//!   curves (`web/static/runs.js` draws them from `GET /api/v1/runs/{id}/metrics`).
//! - `GET /label?token=…`: the sign-in link. It checks the token and asks "Sign in as NAME?"
//!   with a form; only that form's `POST /label` (from this origin: [`check_form_origin`])
//!   sets the HttpOnly, SameSite=Strict cookie [`LABELLER_COOKIE`] and redirects (303) to
//!   `/label`. So a link from someone else cannot sign a visitor in as their labeller
//!   unawares (login CSRF), and no other site can post the form.
//! - `GET /admin?token=…`: signs the operator in with the admin token — sets the HttpOnly,
//!   SameSite=Strict cookie [`ADMIN_COOKIE`] and redirects (303) to `/`, whose script then
//!   shows the labellers and each run's labels over time.
//! - `GET /label`: the labelling page (`label.html` + `web/static/label.js`, which draws the
//!   clips and calls the labeller API with the cookie), or, without a valid cookie, a page
//!   saying to use the link an admin hands out (401).

use askama::Template;
use askama_web::WebTemplate;
use axum::Router;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde::Deserialize;

use crate::auth::{ADMIN_COOKIE, LABELLER_COOKIE, check_form_origin, cookie, labeller_by_token};
use crate::error::ApiError;
use crate::extract::{ApiForm, ApiQuery};
use crate::state::AppState;
use crate::store;
use crate::token::TokenHash;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/", get(index))
        .route("/label", get(label).post(label_sign_in))
        .route("/admin", get(admin_sign_in))
}

/// How long the sign-in cookie lasts: 30 days.
const COOKIE_MAX_AGE_SECS: u64 = 30 * 24 * 60 * 60;

/// What the pages' scripts may load: only this origin's files, no inline script; and no
/// other site may frame a page. Every HTML response without a policy of its own gets it
/// (`startup::app`).
pub const PAGE_CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; \
     img-src 'self'; connect-src 'self'; base-uri 'none'; form-action 'none'; \
     frame-ancestors 'none'";

/// The sign-in confirmation page's: only its own form may be sent from it.
const CONFIRM_CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; \
     img-src 'self'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

#[derive(Debug, Deserialize)]
struct SignIn {
    token: Option<String>,
}

/// The sign-in form's body.
#[derive(Debug, Deserialize)]
struct SignInForm {
    token: String,
}

/// "Sign in as NAME?": what a valid sign-in link shows, a form that posts the token back.
#[derive(Template, WebTemplate)]
#[template(path = "label_confirm.html")]
struct ConfirmPage {
    name: String,
    token: String,
}

/// The labelling page for a signed-in labeller. What it shows of each environment comes from
/// the registry ([`wire::envs::ENVS`]): the renderers' script tags and, for `label.js`, the
/// instructions as JSON in a data attribute (the page runs no inline script).
#[derive(Template, WebTemplate)]
#[template(path = "label.html")]
struct LabelPage {
    /// The scripts of `web/static/renderers/` to load (without `.js`).
    renderers: Vec<&'static str>,
    /// `{"instructions": {id: text, …}, "generic": text}`.
    instructions: String,
    /// `{"watch_first": bool, "undo_ms": n, "onboarding": bool}`: how the page takes answers.
    answer_rules: String,
}

impl LabelPage {
    fn new(rules: &crate::config::AnswerRules) -> Self {
        let by_id: serde_json::Map<String, serde_json::Value> = wire::envs::ENVS
            .iter()
            .map(|e| (e.id.to_string(), e.instruction.into()))
            .collect();
        Self {
            renderers: wire::envs::renderers(),
            instructions: serde_json::json!({
                "instructions": by_id,
                "generic": wire::envs::GENERIC_INSTRUCTION,
            })
            .to_string(),
            answer_rules: serde_json::json!({
                "watch_first": rules.watch_first,
                "undo_ms": rules.undo.as_millis() as u64,
                "onboarding": rules.onboarding,
            })
            .to_string(),
        }
    }
}

/// The page for a visitor without a valid sign-in.
#[derive(Template, WebTemplate)]
#[template(path = "label_signin.html")]
struct SignInPage {
    /// Whether a `?token=` was given but is not a labeller's.
    bad_link: bool,
}

#[tracing::instrument(skip_all)]
async fn label(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<SignIn>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    if let Some(token) = params.token.as_deref().map(str::trim) {
        let id = match token {
            "" => None,
            token => labeller_by_token(&state, token).await?,
        };
        let name = match id {
            Some(id) => store::tokens::labeller_name(&state.db.reader, id).await?,
            None => None,
        };
        let Some(name) = name else {
            return Ok(signed_out(true));
        };
        let page = ConfirmPage {
            name,
            token: token.to_owned(),
        };
        return Ok((
            [
                (
                    header::CONTENT_SECURITY_POLICY,
                    HeaderValue::from_static(CONFIRM_CSP),
                ),
                (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
                // Not `no-referrer`: Chromium then sends the form with `Origin: null`.
                (
                    header::REFERRER_POLICY,
                    HeaderValue::from_static("same-origin"),
                ),
            ],
            page,
        )
            .into_response());
    }
    let signed_in = match cookie(&headers, LABELLER_COOKIE) {
        Some(token) => labeller_by_token(&state, token).await?.is_some(),
        None => false,
    };
    if !signed_in {
        return Ok(signed_out(false));
    }
    Ok((
        [
            (
                header::CONTENT_SECURITY_POLICY,
                HeaderValue::from_static(PAGE_CSP),
            ),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
        ],
        LabelPage::new(&state.answers),
    )
        .into_response())
}

/// `POST /label` (the confirmation page's form): the labeller's token in the cookie, then
/// the labelling page.
#[tracing::instrument(skip_all)]
async fn label_sign_in(
    State(state): State<AppState>,
    headers: HeaderMap,
    ApiForm(form): ApiForm<SignInForm>,
) -> Result<Response, ApiError> {
    check_form_origin(&headers)?;
    let token = form.token.trim();
    if token.is_empty() || labeller_by_token(&state, token).await?.is_none() {
        return Ok(signed_out(true));
    }
    let set_cookie = session_cookie(LABELLER_COOKIE, token, &headers)?;
    tracing::info!("a labeller signed in");
    Ok(signed_in_redirect("/label", set_cookie))
}

/// `GET /admin?token=…`: the admin token in an HttpOnly cookie for the index page's script.
#[tracing::instrument(skip_all)]
async fn admin_sign_in(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<SignIn>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let token = params.token.as_deref().map(str::trim).unwrap_or_default();
    if token.is_empty() || !TokenHash::of(token).matches(&state.admin) {
        return Err(ApiError::Unauthorized);
    }
    let set_cookie = session_cookie(ADMIN_COOKIE, token, &headers)?;
    tracing::info!("the operator signed in");
    Ok(signed_in_redirect("/", set_cookie))
}

/// `Set-Cookie` for a sign-in cookie: HttpOnly, SameSite=Strict, and `Secure` behind a
/// TLS-terminating proxy.
fn session_cookie(name: &str, token: &str, headers: &HeaderMap) -> Result<HeaderValue, ApiError> {
    let secure = headers
        .get("x-forwarded-proto")
        .is_some_and(|proto| proto.as_bytes().eq_ignore_ascii_case(b"https"));
    let set_cookie = format!(
        "{name}={token}; HttpOnly; SameSite=Strict; Path=/; Max-Age={COOKIE_MAX_AGE_SECS}{}",
        if secure { "; Secure" } else { "" }
    );
    HeaderValue::from_str(&set_cookie)
        .map_err(|_| ApiError::BadRequest("the token holds invalid characters".into()))
}

/// 303 to `location` with the sign-in cookie, neither cached nor sent on as a referrer.
fn signed_in_redirect(location: &'static str, set_cookie: HeaderValue) -> Response {
    (
        StatusCode::SEE_OTHER,
        [
            (header::LOCATION, HeaderValue::from_static(location)),
            (header::SET_COOKIE, set_cookie),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
            (
                header::REFERRER_POLICY,
                HeaderValue::from_static("no-referrer"),
            ),
        ],
    )
        .into_response()
}

fn signed_out(bad_link: bool) -> Response {
    (
        StatusCode::UNAUTHORIZED,
        [(header::CACHE_CONTROL, HeaderValue::from_static("no-store"))],
        SignInPage { bad_link },
    )
        .into_response()
}

/// One run as the index shows it.
struct RunView {
    id: i64,
    name: String,
    env: String,
    created_at: String,
    /// `active`, `paused` or `finished`.
    status: &'static str,
    pending: u64,
    leased: u64,
    complete: u64,
    discarded: u64,
    /// Queries posted so far (check queries not counted).
    posted: u64,
    /// Queries with all their labels (complete or discarded).
    labelled: u64,
    /// What the progress bar measures against: the budget if the trainer gave one, else the
    /// queries posted so far.
    goal: u64,
    /// "12 of 50 queries labelled (24%), the run's budget" and the like.
    progress: String,
}

impl RunView {
    fn new(run: wire::Run) -> RunView {
        let c = run.counts;
        let posted = c.pending + c.leased + c.complete + c.discarded;
        let labelled = c.complete + c.discarded;
        let (goal, of_what) = match run.budget {
            Some(budget) => (u64::from(budget), "the run's budget"),
            None => (posted, "the queries posted so far (no budget given)"),
        };
        let percent = (100 * labelled).checked_div(goal).unwrap_or(0);
        RunView {
            id: run.id,
            name: run.name,
            env: run.env,
            created_at: run.created_at,
            status: run.status.as_str(),
            pending: c.pending,
            leased: c.leased,
            complete: c.complete,
            discarded: c.discarded,
            posted,
            labelled,
            goal,
            progress: format!("{labelled} of {goal} queries labelled ({percent}%), {of_what}"),
        }
    }
}

#[derive(Template, WebTemplate)]
#[template(path = "index.html")]
struct IndexPage {
    runs: Vec<RunView>,
}

#[tracing::instrument(skip_all)]
async fn index(State(state): State<AppState>) -> Result<Response, ApiError> {
    let runs = store::runs::list(&state.db.reader, None)
        .await?
        .into_iter()
        .map(RunView::new)
        .collect();
    Ok((
        [
            (
                header::CONTENT_SECURITY_POLICY,
                HeaderValue::from_static(PAGE_CSP),
            ),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
        ],
        IndexPage { runs },
    )
        .into_response())
}
