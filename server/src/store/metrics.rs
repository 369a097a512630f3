//! The `metrics` table (`migrations/20261213000003_metrics.sql`), keyed by (run, name, step):
//! reading one series after a step is one range of the key.

use std::sync::LazyLock;

use super::{BeginWrite, Sql};
use crate::db::Pool;

use super::error::Result;

/// One value to store.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricValue<'a> {
    pub name: &'a str,
    pub step: i64,
    pub value: f64,
}

/// The most rows one upsert statement writes; a post is written in chunks of 256, 128, ...,
/// 1 rows, so the statement cache holds at most nine of these statements.
const UPSERT_CHUNK: usize = 256;

/// `UPSERT_SQL[k]` writes 2^k rows: `?1` is the run, then (name, step, value) per row.
static UPSERT_SQL: LazyLock<Vec<String>> = LazyLock::new(|| upserts('?'));

/// [`UPSERT_SQL`] with PostgreSQL's placeholders (`$1`); the rest is the same in both.
static UPSERT_POSTGRES: LazyLock<Vec<String>> = LazyLock::new(|| upserts('$'));

fn upserts(mark: char) -> Vec<String> {
    (0..=UPSERT_CHUNK.ilog2())
        .map(|k| {
            let rows: Vec<String> = (0..1usize << k)
                .map(|r| {
                    format!(
                        "({mark}1, {mark}{}, {mark}{}, {mark}{})",
                        3 * r + 2,
                        3 * r + 3,
                        3 * r + 4
                    )
                })
                .collect();
            format!(
                "INSERT INTO metrics (run_id, name, step, value) VALUES {}
                 ON CONFLICT (run_id, name, step) DO UPDATE SET value = excluded.value",
                rows.join(", ")
            )
        })
        .collect()
}

/// Insert or overwrite `values` of run `run_id`, in one transaction.
pub async fn upsert(writer: &Pool, run_id: i64, values: &[MetricValue<'_>]) -> Result<()> {
    let statements: &'static [String] = match writer {
        Pool::Sqlite(_) => UPSERT_SQL.as_slice(),
        Pool::Postgres(_) => UPSERT_POSTGRES.as_slice(),
    };
    on_pool!(writer, p => {
        let mut tx = p.begin_write().await?;
        let mut rest = values;
        while !rest.is_empty() {
            let k = rest.len().min(UPSERT_CHUNK).ilog2();
            let (chunk, tail) = rest.split_at(1 << k);
            let mut statement = sqlx::query(statements[k as usize].as_str()).bind(run_id);
            for v in chunk {
                statement = statement.bind(v.name).bind(v.step).bind(v.value);
            }
            statement.execute(&mut *tx).await?;
            rest = tail;
        }
        tx.commit().await?;
    });
    Ok(())
}

// Thinning in SQL: the rows left out never leave SQLite. Within a series of n rows numbered
// i = 0, 1, … in step order, at most `max` (≥ 2) are kept: all of them when n ≤ max, else
// the rows ⌊j·(n−1)/(max−1)⌋ for j = 0 … max−1, evenly spaced with the first and the last
// (the picks of `routes::metrics::downsample`, which a test holds these to). Row i is one of
// them when the first j whose pick is at or after i, j = ⌈i·(max−1)/(n−1)⌉, picks i.

/// One series of a run after a step, thinned: `?1` run, `?2` name, `?3` after, `?4` max.
const SERIES: Sql = Sql {
    sqlite: SERIES_SQL,
    postgres: "SELECT step, value FROM (
       SELECT step, value, row_number() OVER (ORDER BY step) - 1 AS i, count(*) OVER () AS n
       FROM metrics WHERE run_id = $1 AND name = $2 AND step > $3) AS s
     WHERE n <= $4 OR ((i * ($4 - 1) + n - 2) / (n - 1)) * (n - 1) / ($4 - 1) = i
     ORDER BY step",
};

const ALL_SERIES: Sql = Sql {
    sqlite: ALL_SERIES_SQL,
    postgres: "SELECT name, step, value FROM (
       SELECT name, step, value,
              row_number() OVER (PARTITION BY name ORDER BY step) - 1 AS i,
              count(*) OVER (PARTITION BY name) AS n
       FROM metrics WHERE run_id = $1 AND step > $2) AS s
     WHERE n <= $3 OR ((i * ($3 - 1) + n - 2) / (n - 1)) * (n - 1) / ($3 - 1) = i
     ORDER BY name, step",
};

const SERIES_SQL: &str = "SELECT step, value FROM (
       SELECT step, value, row_number() OVER (ORDER BY step) - 1 AS i, count(*) OVER () AS n
       FROM metrics WHERE run_id = ?1 AND name = ?2 AND step > ?3)
     WHERE n <= ?4 OR ((i * (?4 - 1) + n - 2) / (n - 1)) * (n - 1) / (?4 - 1) = i
     ORDER BY step";

/// Every series of a run after a step, each thinned: `?1` run, `?2` after, `?3` max.
const ALL_SERIES_SQL: &str = "SELECT name, step, value FROM (
       SELECT name, step, value,
              row_number() OVER (PARTITION BY name ORDER BY step) - 1 AS i,
              count(*) OVER (PARTITION BY name) AS n
       FROM metrics WHERE run_id = ?1 AND step > ?2)
     WHERE n <= ?3 OR ((i * (?3 - 1) + n - 2) / (n - 1)) * (n - 1) / (?3 - 1) = i
     ORDER BY name, step";

/// Metric `name` of run `run_id` as (step, value), steps after `after`, in step order, at
/// most `max` (≥ 2) of them: more are thinned evenly, keeping the first and the last.
pub async fn series(
    reader: &Pool,
    run_id: i64,
    name: &str,
    after: i64,
    max: i64,
) -> Result<Vec<(i64, f64)>> {
    Ok(on_pool!(reader, SERIES, |p, sql| {
        sqlx::query_as(sql)
            .bind(run_id)
            .bind(name)
            .bind(after)
            .bind(max)
            .fetch_all(p)
            .await?
    }))
}

/// Every metric of run `run_id` as (name, step, value), steps after `after`, by name and step,
/// each series at most `max` (≥ 2) points as [`series`] thins them.
pub async fn all_series(
    reader: &Pool,
    run_id: i64,
    after: i64,
    max: i64,
) -> Result<Vec<(String, i64, f64)>> {
    Ok(on_pool!(reader, ALL_SERIES, |p, sql| {
        sqlx::query_as(sql)
            .bind(run_id)
            .bind(after)
            .bind(max)
            .fetch_all(p)
            .await?
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rows `sql` keeps of one series of `n` steps (0 … n−1, after −1) at most `max`.
    fn kept(sql: &str, n: i64, max: i64) -> Vec<i64> {
        let conn = rusqlite::Connection::open_in_memory().expect("in-memory database");
        conn.execute_batch(
            "CREATE TABLE metrics (run_id INTEGER NOT NULL, name TEXT NOT NULL,
               step INTEGER NOT NULL, value REAL NOT NULL, PRIMARY KEY (run_id, name, step))
               WITHOUT ROWID;",
        )
        .expect("table");
        let mut insert = conn
            .prepare("INSERT INTO metrics VALUES (1, ?1, ?2, 0.5)")
            .expect("insert");
        for name in ["a", "b"] {
            for step in 0..n {
                insert.execute(rusqlite::params![name, step]).expect("row");
            }
        }
        let mut statement = conn.prepare(sql).expect("the statement prepares");
        let steps: Vec<(String, i64)> = if sql == SERIES_SQL {
            statement
                .query_map(rusqlite::params![1, "b", -1, max], |r| {
                    Ok(("b".to_owned(), r.get(0)?))
                })
                .expect("query")
                .collect::<rusqlite::Result<_>>()
                .expect("rows")
        } else {
            statement
                .query_map(rusqlite::params![1, -1, max], |r| {
                    Ok((r.get(0)?, r.get(1)?))
                })
                .expect("query")
                .collect::<rusqlite::Result<_>>()
                .expect("rows")
        };
        // Every series is thinned alike: keep one.
        let b: Vec<i64> = steps
            .iter()
            .filter(|(name, _)| name == "b")
            .map(|(_, s)| *s)
            .collect();
        let a: Vec<i64> = steps
            .iter()
            .filter(|(name, _)| name == "a")
            .map(|(_, s)| *s)
            .collect();
        assert!(a.is_empty() || a == b, "series a and b thinned differently");
        b
    }

    #[test]
    fn series_are_thinned_in_sql_as_downsample_thins_them() {
        for (n, max) in [
            (1, 5_000),
            (2, 2),
            (3, 2),
            (10, 3),
            (4_999, 5_000),
            (5_000, 5_000),
            (5_001, 5_000),
            (7_919, 5_000),
            (10_001, 5_000),
            (12_345, 1_000),
        ] {
            #[allow(clippy::cast_precision_loss)]
            let mut points: Vec<[f64; 2]> = (0..n).map(|s| [s as f64, 0.5]).collect();
            crate::routes::metrics::downsample(&mut points, usize::try_from(max).expect("max"));
            #[allow(clippy::cast_possible_truncation)]
            let want: Vec<i64> = points.iter().map(|p| p[0] as i64).collect();
            assert_eq!(
                kept(SERIES_SQL, n, max),
                want,
                "one series, n = {n}, max = {max}"
            );
            assert_eq!(
                kept(ALL_SERIES_SQL, n, max),
                want,
                "all series, n = {n}, max = {max}"
            );
        }
    }

    #[test]
    fn upsert_statements_cover_every_chunk_size() {
        assert_eq!(UPSERT_SQL.len(), 9);
        assert!(UPSERT_SQL[0].contains("VALUES (?1, ?2, ?3, ?4)\n"));
        assert!(UPSERT_SQL[8].contains("(?1, ?767, ?768, ?769)"));
    }
}
