//! The labelling service: a trainer posts pairs of clips, labellers (people in a browser, or
//! bots) say which clip of each pair is better, and the trainer polls the answers as
//! preferences (σ¹, σ², μ) for its reward model — the human-feedback half of Christiano et
//! al. (2017), over HTTP.
//!
//! One preference through this crate: `routes::queries::create` stores a pair →
//! `leasing::Book::lease_next` hands it to a labeller → `leasing::Book::answer` stores the
//! choice and, at the last label, numbers the completion → `routes::preferences` returns it with μ
//! (`wire::Counts::mu`).
//!
//! Modules:
//! - [`config`]: flags and environment → [`config::Settings`].
//! - [`startup`]: [`startup::Application`] (bind, migrate, serve, shut down), [`startup::app`].
//! - [`serve`]: the accept loop: connection cap, header and idle timeout, graceful shutdown.
//! - [`state`]: [`state::AppState`], what every handler can reach.
//! - [`routes`]: one module per slice of the API, each with `fn router()`.
//! - [`store`]: every SQL statement of the routes and of [`auth`], as functions over a pool
//!   of either backend, in each one's dialect.
//! - [`leasing`]: the lease book, the rules of who labels what, and its statements; on
//!   PostgreSQL, the same rules decided in the database (`leasing::postgres`).
//! - [`writer`]: the hot path's one handle: on SQLite the thread that runs leases and answers
//!   in batches (group commit), on PostgreSQL a transaction each.
//! - [`checkpoint`]: the WAL checkpointer beside the writer.
//! - [`auth`]: the [`auth::Admin`] and [`auth::Labeller`] extractors; [`token`]: tokens.
//! - [`ratecap`]: the per-labeller answer cap (429 with `Retry-After`).
//! - [`quality`]: labellers' gold accuracy, self-consistency, agreement; a run's α.
//! - [`domain`]: request fields parsed into types at the boundary.
//! - [`extract`]: JSON, path and query extractors that reject in our error shape.
//! - [`error`]: [`error::ApiError`], the one error type, and its responses.
//! - [`db`]: the store's backends: SQLite's pools and pragmas, PostgreSQL's pool, and the
//!   migrations of each (`migrations/`, `migrations/postgres/` at the repository root).
//! - [`openapi`]: the generated OpenAPI document and its route.
//! - [`prometheus`]: the operator's metrics (`GET /metrics`, Prometheus' text format).
//! - [`clock`], [`telemetry`]: time and logging.
//!
//! The wire format itself is the `wire` crate, shared with the trainer. The layers of this
//! crate, and one preference through the whole project file by file: `docs/ARCHITECTURE.md`.

pub mod auth;
pub mod checkpoint;
pub mod clock;
pub mod config;
pub mod db;
pub mod domain;
pub mod error;
pub mod extract;
pub mod leasing;
pub mod openapi;
pub mod prometheus;
pub mod quality;
pub mod ratecap;
pub mod routes;
pub mod series_cache;
pub mod serve;
pub mod startup;
pub mod state;
pub mod store;
pub mod telemetry;
pub mod token;
pub mod writer;
