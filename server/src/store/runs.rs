//! The `runs` table: a run, its env, and where its queries stand.

use sqlx::SqlitePool;
use wire::{QueryCounts, Run, RunProgress, RunStatus};

use super::error::{Error, Result, count};
use crate::clock::UnixMillis;
use crate::domain::{EnvId, Quota, RunName};

/// A run to store, as `POST /api/v1/runs` parsed it.
#[derive(Debug)]
pub struct RunDraft<'a> {
    pub name: &'a RunName,
    pub env: &'a EnvId,
    /// The trainer's configuration as JSON text.
    pub config: Option<&'a str>,
    pub quota: &'a Quota,
    pub budget: Option<u32>,
    pub created_at: UnixMillis,
}

/// Store a new run; its id.
pub async fn insert(writer: &SqlitePool, run: &RunDraft<'_>) -> Result<i64> {
    Ok(sqlx::query_scalar(
        "INSERT INTO runs (name, env, config, created_at, quota, completion_code, budget)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7) RETURNING id",
    )
    .bind(run.name.as_str())
    .bind(run.env.as_str())
    .bind(run.config)
    .bind(run.created_at.0)
    .bind(run.quota.quota)
    .bind(run.quota.completion_code.as_deref())
    .bind(run.budget)
    .fetch_one(writer)
    .await?)
}

#[derive(sqlx::FromRow)]
struct RunRow {
    id: i64,
    name: String,
    env: String,
    config: Option<String>,
    created_at: i64,
    status: String,
    quota: Option<u32>,
    completion_code: Option<String>,
    budget: Option<u32>,
    total: i64,
    complete: i64,
    discarded: i64,
    leased: i64,
}

/// Each run with its counts ([`list`]): `?1` now, `?2` one run's id or NULL for all. The
/// counts the triggers of `migrations/20261218000015_run_counts.sql` keep in `run_counts`,
/// and the queries with a live lease counted from `leases`, which holds a row per lease not
/// yet answered (an expired one until its query completes): the work in hand, not the
/// backlog. So `queries` is read only by key, for the leased rows (a test holds the plan to
/// that), and `GET /` costs the same at 40 or 40,000 queries.
const LIST_SQL: &str = "SELECT r.id, r.name, r.env, r.config, r.created_at, r.status, r.quota,
       r.completion_code, r.budget, c.posted AS total, c.complete, c.discarded,
       COALESCE(l.leased, 0) AS leased
     FROM runs r
     JOIN run_counts c ON c.run_id = r.id
     LEFT JOIN (
       -- Check queries (gold pairs, repeats) are no preferences: not counted here. CROSS
       -- JOIN keeps this order: else SQLite may walk every open query by the index on
       -- completed_seq (IS NULL) and look its leases up.
       SELECT q.run_id, COUNT(DISTINCT s.query_id) AS leased
       FROM leases s CROSS JOIN queries q ON q.id = s.query_id
       WHERE s.expires_at > ?1 AND q.completed_seq IS NULL
         AND q.gold IS NULL AND q.repeat_of IS NULL
       GROUP BY q.run_id) l ON l.run_id = r.id
     WHERE ?2 IS NULL OR r.id = ?2
     ORDER BY r.id";

/// All runs, or only `only`, with their query counts as of now ([`LIST_SQL`]).
pub async fn list(pool: &SqlitePool, only: Option<i64>) -> Result<Vec<Run>> {
    let rows: Vec<RunRow> = sqlx::query_as(LIST_SQL)
        .bind(UnixMillis::now().0)
        .bind(only)
        .fetch_all(pool)
        .await?;
    rows.into_iter().map(run_from_row).collect()
}

fn run_from_row(row: RunRow) -> Result<Run> {
    let config = row
        .config
        .as_deref()
        .map(serde_json::from_str)
        .transpose()
        .map_err(|err| Error::Corrupt(format!("run {} has unreadable config: {err}", row.id)))?;
    let status = RunStatus::parse(&row.status)
        .ok_or_else(|| Error::Corrupt(format!("run {} has status {:?}", row.id, row.status)))?;
    Ok(Run {
        id: row.id,
        name: row.name,
        env: row.env,
        config,
        created_at: UnixMillis(row.created_at).rfc3339(),
        status,
        quota: row.quota,
        completion_code: row.completion_code,
        budget: row.budget,
        counts: QueryCounts {
            pending: count(row.total - row.complete - row.discarded - row.leased),
            leased: count(row.leased),
            complete: count(row.complete),
            discarded: count(row.discarded),
        },
    })
}

/// The env and status of run `run_id`, if there is such a run.
pub async fn env_and_status(pool: &SqlitePool, run_id: i64) -> Result<Option<(String, RunStatus)>> {
    let row: Option<(String, String)> =
        sqlx::query_as("SELECT env, status FROM runs WHERE id = ?1")
            .bind(run_id)
            .fetch_optional(pool)
            .await?;
    row.map(|(env, status)| match RunStatus::parse(&status) {
        Some(status) => Ok((env, status)),
        None => Err(Error::Corrupt(format!(
            "run {run_id} has status {status:?}"
        ))),
    })
    .transpose()
}

/// Whether there is at least one run and every run is finished: a labeller asking for work
/// then hears that the labelling is over, not that nothing is waiting yet.
pub async fn all_finished(pool: &SqlitePool) -> Result<bool> {
    Ok(sqlx::query_scalar(
        "SELECT EXISTS (SELECT 1 FROM runs)
            AND NOT EXISTS (SELECT 1 FROM runs WHERE status != 'finished')",
    )
    .fetch_one(pool)
    .await?)
}

/// The env of run `run_id`, if there is such a run.
pub async fn env(pool: &SqlitePool, run_id: i64) -> Result<Option<String>> {
    Ok(sqlx::query_scalar("SELECT env FROM runs WHERE id = ?1")
        .bind(run_id)
        .fetch_optional(pool)
        .await?)
}

/// Whether labeller `labeller` has been through the labelling page's onboarding.
pub async fn onboarded(pool: &SqlitePool, labeller: i64) -> Result<bool> {
    Ok(
        sqlx::query_scalar("SELECT onboarded_at IS NOT NULL FROM labellers WHERE id = ?1")
            .bind(labeller)
            .fetch_optional(pool)
            .await?
            .unwrap_or(false),
    )
}

/// Labeller `labeller` has been through the onboarding (the first time counts).
pub async fn mark_onboarded(pool: &SqlitePool, labeller: i64, now: UnixMillis) -> Result<()> {
    sqlx::query("UPDATE labellers SET onboarded_at = COALESCE(onboarded_at, ?2) WHERE id = ?1")
        .bind(labeller)
        .bind(now.0)
        .execute(pool)
        .await?;
    Ok(())
}

#[derive(sqlx::FromRow)]
struct ProgressRow {
    run_id: i64,
    status: String,
    quota: Option<u32>,
    code: Option<String>,
    answered: i64,
}

/// Labeller `labeller`'s answers on each run that is not finished or that it answered in,
/// by run id, with the run's status, quota and completion code.
pub async fn progress(pool: &SqlitePool, labeller: i64) -> Result<Vec<RunProgress>> {
    let rows: Vec<ProgressRow> = sqlx::query_as(
        "SELECT r.id AS run_id, r.status, r.quota, r.completion_code AS code,
                (SELECT COUNT(*) FROM queries q JOIN labels l ON l.query_id = q.id
                 WHERE q.run_id = r.id AND l.labeller_id = ?1) AS answered
         FROM runs r ORDER BY r.id",
    )
    .bind(labeller)
    .fetch_all(pool)
    .await?;
    let mut runs = Vec::new();
    for ProgressRow {
        run_id,
        status,
        quota,
        code,
        answered,
    } in rows
    {
        let status = RunStatus::parse(&status)
            .ok_or_else(|| Error::Corrupt(format!("run {run_id} has status {status:?}")))?;
        let answered: u64 = count(answered);
        if status == RunStatus::Finished && answered == 0 {
            continue;
        }
        let done = quota.is_some_and(|q| answered >= u64::from(q));
        runs.push(RunProgress {
            run_id,
            status,
            answered,
            quota,
            completion_code: code.filter(|_| done),
        });
    }
    Ok(runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listing_runs_reads_queries_only_by_key() {
        let steps = crate::store::query_plan(LIST_SQL, rusqlite::params![0, Option::<i64>::None]);
        // Walking a run's queries (the old aggregate: `SEARCH q USING INDEX
        // queries_by_completion (run_id=?)`) or all of them would show here.
        let on_queries: Vec<&String> = steps.iter().filter(|s| s.contains(" q ")).collect();
        assert!(!on_queries.is_empty(), "{steps:?}");
        for step in on_queries {
            assert!(
                step.contains("USING INTEGER PRIMARY KEY"),
                "{step} in {steps:?}"
            );
        }
    }
}
