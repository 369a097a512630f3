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

/// The steps of SQLite's plan for `sql` (`EXPLAIN QUERY PLAN`, its `detail` column) on an
/// in-memory store migrated with `migrations/` (SQLite's own, not `postgres/`): what the
/// plan tests of [`queries`] and [`runs`] hold statements to.
#[cfg(test)]
fn query_plan(sql: &str, params: impl rusqlite::Params) -> Vec<String> {
    let conn = rusqlite::Connection::open_in_memory().expect("in-memory database");
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../migrations");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("the migrations")
        .map(|entry| entry.expect("an entry").path())
        .filter(|path| path.extension().is_some_and(|ext| ext == "sql"))
        .collect();
    files.sort();
    for file in files {
        let sql = std::fs::read_to_string(&file).expect("a migration");
        conn.execute_batch(&sql).expect("the migration applies");
    }
    let mut plan = conn
        .prepare(&format!("EXPLAIN QUERY PLAN {sql}"))
        .expect("the statement prepares");
    plan.query_map(params, |row| row.get(3))
        .expect("the plan")
        .collect::<rusqlite::Result<_>>()
        .expect("its steps")
}
