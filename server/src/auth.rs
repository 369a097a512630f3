//! Tokens and the two roles: [`Admin`] (trainers, set-up) and [`Labeller`].
//!
//! A token ([`crate::token`]) is 32 random bytes in hex behind a role prefix (`adm_…`, `lab_…`).
//! The store keeps only its SHA-256. The admin hash lives in [`AppState`] and is compared in
//! constant time; a
//! labeller is found by the hash of the presented token (a unique index, so timing reveals at
//! most a prefix of a hash, never of a token) and the stored hash is compared again in
//! constant time.
//!
//! A handler asks for a role by taking the extractor as an argument. A request without a known
//! token is 401; a known token of the other role is 403. Tokens come from
//! `Authorization: Bearer <token>` ([`presented_token`]). A labeller may instead present the
//! HttpOnly, SameSite=Strict cookie [`LABELLER_COOKIE`] that the sign-in form sets
//! (`/label?token=…` asks, its same-origin `POST /label` sets it: [`check_form_origin`])
//! ([`presented_labeller_token`]), and the admin the cookie [`ADMIN_COOKIE`] that
//! `/admin?token=…` sets (for the index page's operator figures); a request authenticated by
//! either cookie must also pass
//! [`check_same_origin`], the CSRF check: it carries [`CSRF_HEADER`] (which a cross-site form
//! cannot send, and a cross-site `fetch` cannot send without a CORS preflight we never grant)
//! and, where the browser says so, comes from our own origin. Bearer requests are unaffected.

use anyhow::Context;
use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use axum::http::{HeaderMap, header};

use crate::db::Db;
use crate::error::ApiError;
use crate::state::AppState;
use crate::store;
use crate::token::{Token, TokenHash};

/// The token a request presents, if any: `Authorization: Bearer <token>`.
pub fn presented_token(parts: &Parts) -> Option<&str> {
    let value = parts.headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = value.split_once(' ')?;
    scheme
        .eq_ignore_ascii_case("bearer")
        .then(|| token.trim())
        .filter(|t| !t.is_empty())
}

/// The cookie holding a labeller's token, set by `GET /label?token=…`.
pub const LABELLER_COOKIE: &str = "rlhf_labeller";

/// The cookie holding the admin token, set by `GET /admin?token=…` so that the index page
/// can show the operator's figures (labellers, labels over time).
pub const ADMIN_COOKIE: &str = "rlhf_admin";

/// The header (with value [`CSRF_HEADER_VALUE`]) the labelling page sends on every API call.
pub const CSRF_HEADER: &str = "x-requested-with";

/// The value of [`CSRF_HEADER`].
pub const CSRF_HEADER_VALUE: &str = "rlhf";

/// The value of cookie `name` in the request's `Cookie` headers, if any.
pub fn cookie<'a>(headers: &'a HeaderMap, name: &str) -> Option<&'a str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|value| value.to_str().ok())
        .flat_map(|value| value.split(';'))
        .filter_map(|pair| pair.trim().split_once('='))
        .find(|(key, _)| *key == name)
        .map(|(_, value)| value.trim())
        .filter(|value| !value.is_empty())
}

/// The labeller token a request presents: the bearer token, else the [`LABELLER_COOKIE`] —
/// which is accepted only from a request that passes [`check_same_origin`] (else 403, `cross_site_request`).
pub fn presented_labeller_token(parts: &Parts) -> Result<Option<&str>, ApiError> {
    if let Some(token) = presented_token(parts) {
        return Ok(Some(token));
    }
    match cookie(&parts.headers, LABELLER_COOKIE) {
        Some(token) => {
            check_same_origin(parts)?;
            Ok(Some(token))
        }
        None => Ok(None),
    }
}

/// The CSRF check for cookie-authenticated API calls: [`CSRF_HEADER`] must be present with
/// its value, `Sec-Fetch-Site` (if sent) must be `same-origin`, and `Origin` (if sent) must
/// name this host. Any failure is [`ApiError::CrossSite`] (403).
pub fn check_same_origin(parts: &Parts) -> Result<(), ApiError> {
    let csrf = parts.headers.get(CSRF_HEADER).and_then(|v| v.to_str().ok());
    if csrf != Some(CSRF_HEADER_VALUE) {
        return Err(ApiError::CrossSite);
    }
    browser_says_same_origin(&parts.headers).map(|_| ())
}

/// The CSRF check for the sign-in form (`POST /label`), which cannot add a header: the
/// browser must say where the form was sent from (`Origin` or `Sec-Fetch-Site`, which every
/// current browser sends on a form's POST), and that is this origin. Else
/// [`ApiError::CrossSite`] (403), so no other site can sign a visitor in as its labeller.
pub fn check_form_origin(headers: &HeaderMap) -> Result<(), ApiError> {
    if browser_says_same_origin(headers)? {
        Ok(())
    } else {
        Err(ApiError::CrossSite)
    }
}

/// `Sec-Fetch-Site` (if sent) must be `same-origin` and `Origin` (if sent) must name this
/// host (else [`ApiError::CrossSite`]); whether either was sent.
fn browser_says_same_origin(headers: &HeaderMap) -> Result<bool, ApiError> {
    let header_value = |name: &str| headers.get(name).and_then(|v| v.to_str().ok());
    let site = header_value("sec-fetch-site");
    if site.is_some_and(|site| site != "same-origin") {
        return Err(ApiError::CrossSite);
    }
    let origin = header_value(header::ORIGIN.as_str());
    if let Some(origin) = origin {
        let host = header_value(header::HOST.as_str()).ok_or(ApiError::CrossSite)?;
        let origin_host = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"));
        if origin_host != Some(host) {
            return Err(ApiError::CrossSite);
        }
    }
    Ok(site.is_some() || origin.is_some())
}

/// Proof that the request carries the admin token.
#[derive(Debug, Clone, Copy)]
pub struct Admin;

impl FromRequestParts<AppState> for Admin {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        let token = match presented_token(parts) {
            Some(token) => token,
            None => {
                let token = cookie(&parts.headers, ADMIN_COOKIE).ok_or(ApiError::Unauthorized)?;
                check_same_origin(parts)?;
                token
            }
        };
        let hash = TokenHash::of(token);
        if hash.matches(&state.admin) {
            return Ok(Admin);
        }
        match find_labeller(&state.db, &hash).await? {
            Some(_) => Err(ApiError::Forbidden),
            None => Err(ApiError::Unauthorized),
        }
    }
}

/// The labeller whose token the request carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Labeller {
    pub id: i64,
}

impl FromRequestParts<AppState> for Labeller {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        let token = presented_labeller_token(parts)?.ok_or(ApiError::Unauthorized)?;
        let hash = TokenHash::of(token);
        if let Some(id) = state.known_labellers.get(&hash) {
            return Ok(Labeller { id });
        }
        if let Some(id) = find_labeller(&state.db, &hash).await? {
            state.known_labellers.insert(hash, id);
            return Ok(Labeller { id });
        }
        if hash.matches(&state.admin) {
            Err(ApiError::Forbidden)
        } else {
            Err(ApiError::Unauthorized)
        }
    }
}

/// The labeller id of `token`, if it is a labeller's token (for the sign-in page).
pub async fn labeller_by_token(state: &AppState, token: &str) -> Result<Option<i64>, ApiError> {
    let hash = TokenHash::of(token);
    if let Some(id) = state.known_labellers.get(&hash) {
        return Ok(Some(id));
    }
    let found = find_labeller(&state.db, &hash).await?;
    if let Some(id) = found {
        state.known_labellers.insert(hash, id);
    }
    Ok(found)
}

async fn find_labeller(db: &Db, hash: &TokenHash) -> Result<Option<i64>, ApiError> {
    let row = store::tokens::labeller_by_hash(&db.reader, hash).await?;
    Ok(row.and_then(|(id, stored)| {
        TokenHash::from_slice(&stored)
            .filter(|stored| stored.matches(hash))
            .map(|_| id)
    }))
}

/// The admin token's hash for this start: the given token (stored, replacing any other), else
/// the stored one, else a new one — returned so that it can be printed once.
pub async fn admin_token(
    db: &Db,
    given: Option<&str>,
) -> anyhow::Result<(TokenHash, Option<Token>)> {
    if let Some(given) = given {
        anyhow::ensure!(
            given.chars().count() >= crate::config::MIN_ADMIN_TOKEN_CHARS,
            "the admin token must be at least {} characters",
            crate::config::MIN_ADMIN_TOKEN_CHARS
        );
        let hash = TokenHash::of(given);
        store::tokens::set_admin_hash(&db.writer, &hash)
            .await
            .context("storing the admin token's hash")?;
        return Ok((hash, None));
    }
    let stored = store::tokens::admin_hash(&db.writer)
        .await
        .context("reading the admin token")?;
    if let Some(hash) = stored.as_deref().and_then(TokenHash::from_slice) {
        return Ok((hash, None));
    }
    let token = Token::generate("adm")?;
    let hash = token.hash();
    store::tokens::set_admin_hash(&db.writer, &hash)
        .await
        .context("storing the admin token's hash")?;
    Ok((hash, Some(token)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::Request;

    fn parts_with(headers: &[(&str, &str)]) -> Parts {
        let mut builder = Request::builder().uri("/");
        for (name, value) in headers {
            builder = builder.header(*name, *value);
        }
        builder.body(()).expect("request").into_parts().0
    }

    #[test]
    fn the_cookie_is_read_among_others() {
        let p = parts_with(&[("cookie", "a=1; rlhf_labeller=lab_x ; b=2")]);
        assert_eq!(cookie(&p.headers, LABELLER_COOKIE), Some("lab_x"));
        assert_eq!(cookie(&p.headers, "c"), None);
        let p = parts_with(&[("cookie", "rlhf_labeller=")]);
        assert_eq!(cookie(&p.headers, LABELLER_COOKIE), None);
    }

    #[test]
    fn cookie_requests_need_the_header_and_our_origin() {
        let ok = [
            ("host", "example.org:8080"),
            ("x-requested-with", "rlhf"),
            ("origin", "http://example.org:8080"),
            ("sec-fetch-site", "same-origin"),
        ];
        assert!(check_same_origin(&parts_with(&ok)).is_ok());
        assert!(check_same_origin(&parts_with(&ok[..2])).is_ok());
        assert!(check_same_origin(&parts_with(&ok[..1])).is_err());
        let cross_origin = [ok[0], ok[1], ("origin", "http://evil.example")];
        assert!(check_same_origin(&parts_with(&cross_origin)).is_err());
        let cross_site = [ok[0], ok[1], ("sec-fetch-site", "cross-site")];
        assert!(check_same_origin(&parts_with(&cross_site)).is_err());
        let wrong_value = [ok[0], ("x-requested-with", "XMLHttpRequest")];
        assert!(check_same_origin(&parts_with(&wrong_value)).is_err());
    }

    #[test]
    fn a_bearer_token_wins_over_the_cookie_and_skips_the_csrf_check() {
        let p = parts_with(&[
            ("authorization", "Bearer lab_b"),
            ("cookie", "rlhf_labeller=lab_c"),
        ]);
        assert_eq!(presented_labeller_token(&p).ok().flatten(), Some("lab_b"));
        let p = parts_with(&[("cookie", "rlhf_labeller=lab_c")]);
        assert!(presented_labeller_token(&p).is_err());
    }

    fn parts(authorization: Option<&str>) -> Parts {
        let mut builder = Request::builder().uri("/");
        if let Some(value) = authorization {
            builder = builder.header(header::AUTHORIZATION, value);
        }
        builder.body(()).expect("request").into_parts().0
    }

    #[test]
    fn bearer_tokens_are_read_from_the_header() {
        assert_eq!(presented_token(&parts(Some("Bearer abc"))), Some("abc"));
        assert_eq!(presented_token(&parts(Some("bearer  abc "))), Some("abc"));
        assert_eq!(presented_token(&parts(Some("Basic abc"))), None);
        assert_eq!(presented_token(&parts(Some("Bearer "))), None);
        assert_eq!(presented_token(&parts(None)), None);
    }
}
