//! The `metrics` table (`migrations/20261213000003_metrics.sql`), keyed by (run, name, step):
//! reading one series after a step is one range of the key.

use std::sync::LazyLock;

use sqlx::SqlitePool;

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
static UPSERT_SQL: LazyLock<Vec<String>> = LazyLock::new(|| {
    (0..=UPSERT_CHUNK.ilog2())
        .map(|k| {
            let rows: Vec<String> = (0..1usize << k)
                .map(|r| format!("(?1, ?{}, ?{}, ?{})", 3 * r + 2, 3 * r + 3, 3 * r + 4))
                .collect();
            format!(
                "INSERT INTO metrics (run_id, name, step, value) VALUES {}
                 ON CONFLICT (run_id, name, step) DO UPDATE SET value = excluded.value",
                rows.join(", ")
            )
        })
        .collect()
});

/// Insert or overwrite `values` of run `run_id`, in one transaction.
pub async fn upsert(writer: &SqlitePool, run_id: i64, values: &[MetricValue<'_>]) -> Result<()> {
    let mut tx = writer.begin_with("BEGIN IMMEDIATE").await?;
    let mut rest = values;
    while !rest.is_empty() {
        let k = rest.len().min(UPSERT_CHUNK).ilog2();
        let (chunk, tail) = rest.split_at(1 << k);
        let mut statement = sqlx::query(UPSERT_SQL[k as usize].as_str()).bind(run_id);
        for v in chunk {
            statement = statement.bind(v.name).bind(v.step).bind(v.value);
        }
        statement.execute(&mut *tx).await?;
        rest = tail;
    }
    tx.commit().await?;
    Ok(())
}

/// Metric `name` of run `run_id` as (step, value), steps after `after`, in step order.
pub async fn series(
    reader: &SqlitePool,
    run_id: i64,
    name: &str,
    after: i64,
) -> Result<Vec<(i64, f64)>> {
    Ok(sqlx::query_as(
        "SELECT step, value FROM metrics
         WHERE run_id = ?1 AND name = ?2 AND step > ?3 ORDER BY step",
    )
    .bind(run_id)
    .bind(name)
    .bind(after)
    .fetch_all(reader)
    .await?)
}

/// Every metric of run `run_id` as (name, step, value), steps after `after`, by name and step.
pub async fn all_series(
    reader: &SqlitePool,
    run_id: i64,
    after: i64,
) -> Result<Vec<(String, i64, f64)>> {
    Ok(sqlx::query_as(
        "SELECT name, step, value FROM metrics
         WHERE run_id = ?1 AND step > ?2 ORDER BY name, step",
    )
    .bind(run_id)
    .bind(after)
    .fetch_all(reader)
    .await?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upsert_statements_cover_every_chunk_size() {
        assert_eq!(UPSERT_SQL.len(), 9);
        assert!(UPSERT_SQL[0].contains("VALUES (?1, ?2, ?3, ?4)\n"));
        assert!(UPSERT_SQL[8].contains("(?1, ?767, ?768, ?769)"));
    }
}
