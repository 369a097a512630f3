//! The `runs` table: a run, its env, and where its queries stand.

use wire::{QueryCounts, Run, RunProgress, RunStatus};

use super::Sql;
use super::error::{Error, Result, count};
use crate::clock::UnixMillis;
use crate::db::Pool;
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

const INSERT_SQL: Sql = Sql {
    sqlite: "INSERT INTO runs (name, env, config, created_at, quota, completion_code, budget)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7) RETURNING id",
    postgres: "INSERT INTO runs (name, env, config, created_at, quota, completion_code, budget)
         VALUES ($1, $2, $3, $4, $5, $6, $7) RETURNING id",
};

/// Store a new run; its id.
pub async fn insert(writer: &Pool, run: &RunDraft<'_>) -> Result<i64> {
    // As i64: sqlx has no `u32` for PostgreSQL.
    let quota = run.quota.quota.map(i64::from);
    let budget = run.budget.map(i64::from);
    Ok(on_pool!(writer, INSERT_SQL, |p, sql| {
        sqlx::query_scalar(sql)
            .bind(run.name.as_str())
            .bind(run.env.as_str())
            .bind(run.config)
            .bind(run.created_at.0)
            .bind(quota)
            .bind(run.quota.completion_code.as_deref())
            .bind(budget)
            .fetch_one(p)
            .await?
    }))
}

#[derive(sqlx::FromRow)]
struct RunRow {
    id: i64,
    name: String,
    env: String,
    config: Option<String>,
    created_at: i64,
    status: String,
    quota: Option<i64>,
    completion_code: Option<String>,
    budget: Option<i64>,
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
const LIST_SQL: Sql = Sql {
    sqlite: LIST_SQLITE,
    postgres: LIST_POSTGRES,
};

const LIST_SQLITE: &str = "SELECT r.id, r.name, r.env, r.config, r.created_at, r.status, r.quota,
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

/// [`LIST_SQLITE`] in PostgreSQL's dialect (no planner hint: a plain join).
const LIST_POSTGRES: &str = "SELECT r.id, r.name, r.env, r.config, r.created_at, r.status,
       r.quota, r.completion_code, r.budget, c.posted AS total, c.complete, c.discarded,
       COALESCE(l.leased, 0) AS leased
     FROM runs r
     JOIN run_counts c ON c.run_id = r.id
     LEFT JOIN (
       SELECT q.run_id, COUNT(DISTINCT s.query_id) AS leased
       FROM leases s JOIN queries q ON q.id = s.query_id
       WHERE s.expires_at > $1 AND q.completed_seq IS NULL
         AND q.gold IS NULL AND q.repeat_of IS NULL
       GROUP BY q.run_id) l ON l.run_id = r.id
     WHERE $2::BIGINT IS NULL OR r.id = $2
     ORDER BY r.id";

/// All runs, or only `only`, with their query counts as of now ([`LIST_SQL`]).
pub async fn list(pool: &Pool, only: Option<i64>) -> Result<Vec<Run>> {
    let rows: Vec<RunRow> = on_pool!(pool, LIST_SQL, |p, sql| {
        sqlx::query_as(sql)
            .bind(UnixMillis::now().0)
            .bind(only)
            .fetch_all(p)
            .await?
    });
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
        quota: row.quota.and_then(|q| u32::try_from(q).ok()),
        completion_code: row.completion_code,
        budget: row.budget.and_then(|b| u32::try_from(b).ok()),
        counts: QueryCounts {
            pending: count(row.total - row.complete - row.discarded - row.leased),
            leased: count(row.leased),
            complete: count(row.complete),
            discarded: count(row.discarded),
        },
    })
}

/// The env and status of run `run_id`, if there is such a run.
pub async fn env_and_status(pool: &Pool, run_id: i64) -> Result<Option<(String, RunStatus)>> {
    const ENV_AND_STATUS: Sql = Sql {
        sqlite: "SELECT env, status FROM runs WHERE id = ?1",
        postgres: "SELECT env, status FROM runs WHERE id = $1",
    };
    let row: Option<(String, String)> = on_pool!(pool, ENV_AND_STATUS, |p, sql| {
        sqlx::query_as(sql).bind(run_id).fetch_optional(p).await?
    });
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
pub async fn all_finished(pool: &Pool) -> Result<bool> {
    Ok(on_pool!(pool, p => {
        sqlx::query_scalar(
            "SELECT EXISTS (SELECT 1 FROM runs)
                AND NOT EXISTS (SELECT 1 FROM runs WHERE status != 'finished')",
        )
        .fetch_one(p)
        .await?
    }))
}

/// The env of run `run_id`, if there is such a run.
pub async fn env(pool: &Pool, run_id: i64) -> Result<Option<String>> {
    const ENV: Sql = Sql {
        sqlite: "SELECT env FROM runs WHERE id = ?1",
        postgres: "SELECT env FROM runs WHERE id = $1",
    };
    Ok(on_pool!(pool, ENV, |p, sql| {
        sqlx::query_scalar(sql)
            .bind(run_id)
            .fetch_optional(p)
            .await?
    }))
}

/// Whether labeller `labeller` has been through the labelling page's onboarding.
pub async fn onboarded(pool: &Pool, labeller: i64) -> Result<bool> {
    const ONBOARDED: Sql = Sql {
        sqlite: "SELECT onboarded_at IS NOT NULL FROM labellers WHERE id = ?1",
        postgres: "SELECT onboarded_at IS NOT NULL FROM labellers WHERE id = $1",
    };
    let onboarded: Option<bool> = on_pool!(pool, ONBOARDED, |p, sql| {
        sqlx::query_scalar(sql)
            .bind(labeller)
            .fetch_optional(p)
            .await?
    });
    Ok(onboarded.unwrap_or(false))
}

/// Labeller `labeller` has been through the onboarding (the first time counts).
pub async fn mark_onboarded(pool: &Pool, labeller: i64, now: UnixMillis) -> Result<()> {
    const MARK_ONBOARDED: Sql = Sql {
        sqlite: "UPDATE labellers SET onboarded_at = COALESCE(onboarded_at, ?2) WHERE id = ?1",
        postgres: "UPDATE labellers SET onboarded_at = COALESCE(onboarded_at, $2) WHERE id = $1",
    };
    on_pool!(pool, MARK_ONBOARDED, |p, sql| {
        sqlx::query(sql)
            .bind(labeller)
            .bind(now.0)
            .execute(p)
            .await?;
    });
    Ok(())
}

#[derive(sqlx::FromRow)]
struct ProgressRow {
    run_id: i64,
    status: String,
    quota: Option<i64>,
    code: Option<String>,
    answered: i64,
}

/// Labeller `labeller`'s answers on each run that is not finished or that it answered in,
/// by run id, with the run's status, quota and completion code.
pub async fn progress(pool: &Pool, labeller: i64) -> Result<Vec<RunProgress>> {
    const PROGRESS: Sql = Sql {
        sqlite: "SELECT r.id AS run_id, r.status, r.quota, r.completion_code AS code,
                (SELECT COUNT(*) FROM queries q JOIN labels l ON l.query_id = q.id
                 WHERE q.run_id = r.id AND l.labeller_id = ?1) AS answered
         FROM runs r ORDER BY r.id",
        postgres: "SELECT r.id AS run_id, r.status, r.quota, r.completion_code AS code,
                (SELECT COUNT(*) FROM queries q JOIN labels l ON l.query_id = q.id
                 WHERE q.run_id = r.id AND l.labeller_id = $1) AS answered
         FROM runs r ORDER BY r.id",
    };
    let rows: Vec<ProgressRow> = on_pool!(pool, PROGRESS, |p, sql| {
        sqlx::query_as(sql).bind(labeller).fetch_all(p).await?
    });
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
        let quota = quota.and_then(|q| u32::try_from(q).ok());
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
        let steps =
            crate::store::query_plan(LIST_SQL.sqlite, rusqlite::params![0, Option::<i64>::None]);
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
