//! The store behind the API: every SQL statement the routes and [`crate::auth`] run, as
//! functions over a [`crate::db::Pool`] of either backend. Handlers parse and answer; they
//! never write SQL.
//!
//! Two backends, one function each: every function takes a [`Pool`] and runs its statement in
//! the pool's dialect ([`Sql`], picked by [`on_pool!`]); the binding and the row mapping are
//! written once, and each arm of the `match` compiles them against its own driver. Why not a
//! storage trait with two implementations: the two would be the same Rust twice, differing
//! only in their SQL strings. Why not sqlx's `Any` driver or one SQL text for both: the
//! dialects differ where it matters — placeholders (`?1` against `$1`), booleans (`SUM(x = 'a')`
//! is SQLite's count, PostgreSQL's needs `FILTER`), JSON (`json_group_array` against
//! `json_agg`), SQLite's planner hints (`+col`, `CROSS JOIN`), and sqlx decodes PostgreSQL's
//! types strictly (no `u32`, `SUM` of `BIGINT` is `NUMERIC`). So where they differ each
//! statement is written in each dialect, side by side, and the SQLite text is exactly what it
//! was before PostgreSQL came (its plan tests hold it). The hot path (leases, answers) is not
//! here but in [`crate::leasing`]: SQLite's book, PostgreSQL's [`crate::leasing::postgres`].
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

pub use error::{Error, Result};

use crate::db::Pool;

/// One statement in each dialect: [`on_pool!`] picks the pool's.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sql {
    pub sqlite: &'static str,
    pub postgres: &'static str,
}

impl Sql {
    /// One text for both dialects: `$1`, `$2`, … are PostgreSQL's placeholders and also
    /// SQLite's (`$NNN`, which sqlx's SQLite driver binds by number), so a statement that
    /// differs in nothing else is written once and the two cannot drift apart.
    pub const fn same(text: &'static str) -> Self {
        Self {
            sqlite: text,
            postgres: text,
        }
    }

    /// The text in `pool`'s dialect.
    pub fn of(&self, pool: &Pool) -> &'static str {
        match pool {
            Pool::Sqlite(_) => self.sqlite,
            Pool::Postgres(_) => self.postgres,
        }
    }
}

/// A write transaction on either backend's pool: SQLite's takes the write lock at once
/// (`BEGIN IMMEDIATE`: no upgrade from a read lock to fail half-way), PostgreSQL's is a plain
/// `BEGIN` (rows lock as they are written).
pub(crate) trait BeginWrite {
    type Database: sqlx::Database;
    fn begin_write(
        &self,
    ) -> impl Future<Output = sqlx::Result<sqlx::Transaction<'static, Self::Database>>> + Send;
}

impl BeginWrite for sqlx::SqlitePool {
    type Database = sqlx::Sqlite;
    fn begin_write(
        &self,
    ) -> impl Future<Output = sqlx::Result<sqlx::Transaction<'static, sqlx::Sqlite>>> + Send {
        self.begin_with("BEGIN IMMEDIATE")
    }
}

impl BeginWrite for sqlx::PgPool {
    type Database = sqlx::Postgres;
    fn begin_write(
        &self,
    ) -> impl Future<Output = sqlx::Result<sqlx::Transaction<'static, sqlx::Postgres>>> + Send {
        self.begin()
    }
}

/// `match` on a [`Pool`]: `$body` with `$p` the pool of its backend (and, in the second form,
/// `$sql` that backend's text of the [`Sql`] `$dialects`). The body is compiled once per
/// backend, against each driver's types.
macro_rules! on_pool {
    ($pool:expr, $p:ident => $body:expr) => {
        match $pool {
            $crate::db::Pool::Sqlite($p) => $body,
            $crate::db::Pool::Postgres($p) => $body,
        }
    };
    ($pool:expr, $dialects:expr, |$p:ident, $sql:ident| $body:expr) => {
        match $pool {
            $crate::db::Pool::Sqlite($p) => {
                let $sql: &'static str = $dialects.sqlite;
                $body
            }
            $crate::db::Pool::Postgres($p) => {
                let $sql: &'static str = $dialects.postgres;
                $body
            }
        }
    };
}

// After the macro: `macro_rules!` is in scope only below its definition.
mod error;
pub mod export;
pub mod metrics;
pub mod queries;
pub mod runs;
pub mod tokens;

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
