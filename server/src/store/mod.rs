//! The store behind the API: every SQL statement the routes and [`crate::auth`] run, as
//! functions over the pools of [`crate::db::Db`] — the seam a second database backend
//! replaces. Handlers parse and answer; they never write SQL.
//!
//! - [`runs`]: creating runs, listing them with their query counts, a run's env.
//! - [`queries`]: posting query pairs, the preferences page, a run's labels for its stats.
//! - [`export`]: a run's complete queries with clips and labels, streamed for the export.
//! - [`metrics`]: a run's metric points, stored and read as series.
//! - [`tokens`]: the admin token's hash and the labellers' token hashes.
//! - [`Error`]: what a call can fail with, whichever the table.
//!
//! The hot path (leasing a query, storing an answer) is not here: [`crate::leasing`] holds its
//! statements and [`crate::writer`] runs them in batches on a connection of its own. The
//! choice → count tally is SQL's alone: the trigger `label_counted`
//! (`migrations/20261213000002_lease_and_label_triggers.sql`) adds each stored label to its
//! query's `n_left`, `n_right`, `n_equal`, `n_incomparable`, which [`queries`] reads.

mod error;
pub mod export;
pub mod metrics;
pub mod queries;
pub mod runs;
pub mod tokens;

pub use error::{Error, Result};
