//! Tokens and the two roles: [`Admin`] (trainers, set-up) and [`Labeller`].
//!
//! A token is 32 random bytes in hex behind a role prefix (`adm_…`, `lab_…`). The store keeps
//! only its SHA-256. The admin hash lives in [`AppState`] and is compared in constant time; a
//! labeller is found by the hash of the presented token (a unique index, so timing reveals at
//! most a prefix of a hash, never of a token) and the stored hash is compared again in
//! constant time.
//!
//! A handler asks for a role by taking the extractor as an argument. A request without a known
//! token is 401; a known token of the other role is 403. Tokens come from
//! `Authorization: Bearer <token>` ([`presented_token`]); the browser page of the next issue
//! adds a second source there, an HttpOnly SameSite=Strict cookie, together with a CSRF check
//! for the state-changing calls.

use std::collections::HashMap;
use std::fmt;
use std::sync::{Arc, PoisonError, RwLock};

use anyhow::Context;
use axum::extract::FromRequestParts;
use axum::http::header;
use axum::http::request::Parts;
use sha2::{Digest, Sha256};
use sqlx::SqlitePool;
use subtle::ConstantTimeEq;

use crate::clock::UnixMillis;
use crate::error::ApiError;
use crate::startup::AppState;

/// A secret token. Its `Debug` does not show it.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(String);

impl Token {
    /// A fresh random token behind `prefix` (`adm` or `lab`).
    pub fn generate(prefix: &str) -> anyhow::Result<Token> {
        let mut bytes = [0u8; 32];
        getrandom::fill(&mut bytes)
            .map_err(|err| anyhow::anyhow!("the OS random source failed: {err}"))?;
        let mut token = format!("{prefix}_");
        for b in bytes {
            token.push_str(&format!("{b:02x}"));
        }
        Ok(Token(token))
    }

    pub fn expose(&self) -> &str {
        &self.0
    }

    pub fn hash(&self) -> TokenHash {
        TokenHash::of(&self.0)
    }
}

impl fmt::Debug for Token {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Token(…)")
    }
}

/// SHA-256 of a token: what the store keeps.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct TokenHash([u8; 32]);

impl TokenHash {
    pub fn of(token: &str) -> TokenHash {
        TokenHash(Sha256::digest(token.as_bytes()).into())
    }

    pub fn from_slice(bytes: &[u8]) -> Option<TokenHash> {
        <[u8; 32]>::try_from(bytes).ok().map(TokenHash)
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.0
    }

    /// Constant-time equality.
    pub fn matches(&self, other: &TokenHash) -> bool {
        self.0.ct_eq(&other.0).into()
    }
}

impl fmt::Debug for TokenHash {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("TokenHash(…)")
    }
}

/// The token a request presents, if any: `Authorization: Bearer <token>`.
pub fn presented_token(parts: &Parts) -> Option<&str> {
    let value = parts.headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = value.split_once(' ')?;
    scheme
        .eq_ignore_ascii_case("bearer")
        .then(|| token.trim())
        .filter(|t| !t.is_empty())
}

/// Proof that the request carries the admin token.
#[derive(Debug, Clone, Copy)]
pub struct Admin;

impl FromRequestParts<AppState> for Admin {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        let token = presented_token(parts).ok_or(ApiError::Unauthorized)?;
        let hash = TokenHash::of(token);
        if hash.matches(&state.admin) {
            return Ok(Admin);
        }
        match find_labeller(&state.db.reader, &hash).await? {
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
        let token = presented_token(parts).ok_or(ApiError::Unauthorized)?;
        let hash = TokenHash::of(token);
        if let Some(id) = state.known_labellers.get(&hash) {
            return Ok(Labeller { id });
        }
        if let Some(id) = find_labeller(&state.db.reader, &hash).await? {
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

/// Labellers already authenticated, by token hash, so that the hot path (`next`, `answer`)
/// does not read the database to authenticate. Labellers are never deleted, so an entry
/// cannot go stale; an endpoint that revokes a labeller must remove its entry here.
#[derive(Debug, Clone, Default)]
pub struct KnownLabellers(Arc<RwLock<HashMap<TokenHash, i64>>>);

impl KnownLabellers {
    fn get(&self, hash: &TokenHash) -> Option<i64> {
        let map = self.0.read().unwrap_or_else(PoisonError::into_inner);
        map.get(hash).copied()
    }

    fn insert(&self, hash: TokenHash, id: i64) {
        let mut map = self.0.write().unwrap_or_else(PoisonError::into_inner);
        map.insert(hash, id);
    }
}

async fn find_labeller(pool: &SqlitePool, hash: &TokenHash) -> Result<Option<i64>, ApiError> {
    let row: Option<(i64, Vec<u8>)> =
        sqlx::query_as("SELECT id, token_hash FROM labellers WHERE token_hash = ?1")
            .bind(hash.as_bytes())
            .fetch_optional(pool)
            .await?;
    Ok(row.and_then(|(id, stored)| {
        TokenHash::from_slice(&stored)
            .filter(|stored| stored.matches(hash))
            .map(|_| id)
    }))
}

/// The admin token's hash for this start: the given token (stored, replacing any other), else
/// the stored one, else a new one — returned so that it can be printed once.
pub async fn admin_token(
    writer: &SqlitePool,
    given: Option<&str>,
) -> anyhow::Result<(TokenHash, Option<Token>)> {
    if let Some(given) = given {
        anyhow::ensure!(
            given.len() >= 16,
            "the admin token must be at least 16 characters"
        );
        let hash = TokenHash::of(given);
        store_admin_hash(writer, &hash).await?;
        return Ok((hash, None));
    }
    let stored: Option<Vec<u8>> =
        sqlx::query_scalar("SELECT token_hash FROM admin_token WHERE id = 1")
            .fetch_optional(writer)
            .await
            .context("reading the admin token")?;
    if let Some(hash) = stored.as_deref().and_then(TokenHash::from_slice) {
        return Ok((hash, None));
    }
    let token = Token::generate("adm")?;
    let hash = token.hash();
    store_admin_hash(writer, &hash).await?;
    Ok((hash, Some(token)))
}

async fn store_admin_hash(writer: &SqlitePool, hash: &TokenHash) -> anyhow::Result<()> {
    sqlx::query(
        "INSERT INTO admin_token (id, token_hash, created_at) VALUES (1, ?1, ?2)
         ON CONFLICT (id) DO UPDATE SET token_hash = excluded.token_hash,
                                        created_at = excluded.created_at
         WHERE token_hash != excluded.token_hash",
    )
    .bind(hash.as_bytes())
    .bind(UnixMillis::now().0)
    .execute(writer)
    .await
    .context("storing the admin token's hash")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::Request;

    fn parts(authorization: Option<&str>) -> Parts {
        let mut builder = Request::builder().uri("/");
        if let Some(value) = authorization {
            builder = builder.header(header::AUTHORIZATION, value);
        }
        builder.body(()).expect("request").into_parts().0
    }

    #[test]
    fn tokens_are_random_prefixed_and_hidden_from_debug() {
        let a = Token::generate("lab").expect("random");
        let b = Token::generate("lab").expect("random");
        assert_ne!(a, b);
        assert!(a.expose().starts_with("lab_"));
        assert_eq!(a.expose().len(), 4 + 64);
        assert_eq!(format!("{a:?}"), "Token(…)");
    }

    #[test]
    fn hashes_match_only_their_token() {
        let token = Token::generate("adm").expect("random");
        assert!(token.hash().matches(&TokenHash::of(token.expose())));
        assert!(!token.hash().matches(&TokenHash::of("something else")));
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
