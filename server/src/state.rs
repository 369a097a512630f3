//! What every handler can reach: the store, the writer, the admin token's hash, the lease
//! time and the labellers already known. Routes and extractors depend on this, not on
//! [`crate::startup`], which builds it.

use std::collections::HashMap;
use std::ops::Deref;
use std::sync::{Arc, PoisonError, RwLock};
use std::time::Duration;

use anyhow::Context;

use crate::config::AnswerRules;
use crate::db::Db;
use crate::prometheus::Metrics;
use crate::ratecap::AnswerCap;
use crate::series_cache::SeriesCache;
use crate::store;
use crate::token::TokenHash;
use crate::writer::Writer;

/// What every handler can reach. axum clones the state for every request, so it is one
/// `Arc` around [`Shared`] (cloning the fields themselves cost an allocation per request).
#[derive(Debug, Clone)]
pub struct AppState(Arc<Shared>);

impl AppState {
    pub fn new(shared: Shared) -> AppState {
        AppState(Arc::new(shared))
    }
}

impl Deref for AppState {
    type Target = Shared;

    fn deref(&self) -> &Shared {
        &self.0
    }
}

/// The state's contents.
#[derive(Debug)]
pub struct Shared {
    pub db: Db,
    /// The batching writer for leases and answers.
    pub writer: Writer,
    /// SHA-256 of the admin token.
    pub admin: TokenHash,
    /// How long a lease lasts.
    pub lease: Duration,
    /// Labeller tokens already checked against the store.
    pub known_labellers: KnownLabellers,
    /// How the labelling page takes answers (it reads them from the page).
    pub answers: AnswerRules,
    /// The per-labeller answer cap, if any.
    pub answer_cap: Option<AnswerCap>,
    /// The operator's metrics (`GET /metrics`).
    pub metrics: Metrics,
    /// The run-metric answers kept for anonymous readers.
    pub series: SeriesCache,
}

/// Labellers by token hash, so that the hot path (`next`, `answer`) does not read the
/// database to authenticate: every labeller stored at start-up, those created through the API
/// since, and those added by `server labeller add` while the server runs once they first sign
/// in (a miss reads the database). Disabling a labeller or rotating its token removes its
/// entries ([`KnownLabellers::forget`]), so a revoked token is not found here again.
#[derive(Debug, Clone, Default)]
pub struct KnownLabellers(Arc<RwLock<HashMap<TokenHash, i64>>>);

impl KnownLabellers {
    /// Every labeller in the store.
    pub async fn load(db: &Db) -> anyhow::Result<KnownLabellers> {
        let rows = store::tokens::labellers(&db.reader)
            .await
            .context("reading the labellers")?;
        let mut map = HashMap::with_capacity(rows.len());
        for (id, stored) in rows {
            let hash = TokenHash::from_slice(&stored)
                .with_context(|| format!("labeller {id} has a malformed token hash"))?;
            map.insert(hash, id);
        }
        Ok(KnownLabellers(Arc::new(RwLock::new(map))))
    }

    pub fn get(&self, hash: &TokenHash) -> Option<i64> {
        let map = self.0.read().unwrap_or_else(PoisonError::into_inner);
        map.get(hash).copied()
    }

    pub fn insert(&self, hash: TokenHash, id: i64) {
        let mut map = self.0.write().unwrap_or_else(PoisonError::into_inner);
        map.insert(hash, id);
    }

    /// Forget every token of labeller `id`.
    pub fn forget(&self, id: i64) {
        let mut map = self.0.write().unwrap_or_else(PoisonError::into_inner);
        map.retain(|_, known| *known != id);
    }
}
