//! The `admin_token` and `labellers` tables: only the SHA-256 of a token is ever stored.

use super::Sql;
use super::error::Result;
use crate::clock::UnixMillis;
use crate::db::Pool;
use crate::domain::LabellerName;
use crate::token::TokenHash;

/// Every enabled labeller as (id, stored token hash).
pub async fn labellers(reader: &Pool) -> Result<Vec<(i64, Vec<u8>)>> {
    Ok(on_pool!(reader, p => {
        sqlx::query_as("SELECT id, token_hash FROM labellers WHERE disabled_at IS NULL")
            .fetch_all(p)
            .await?
    }))
}

const LABELLER_BY_HASH: Sql = Sql {
    sqlite: "SELECT id, token_hash FROM labellers WHERE token_hash = ?1 AND disabled_at IS NULL",
    postgres: "SELECT id, token_hash FROM labellers WHERE token_hash = $1 AND disabled_at IS NULL",
};

/// The enabled labeller stored with token hash `hash`, as (id, stored token hash).
pub async fn labeller_by_hash(reader: &Pool, hash: &TokenHash) -> Result<Option<(i64, Vec<u8>)>> {
    Ok(on_pool!(reader, LABELLER_BY_HASH, |p, sql| {
        sqlx::query_as(sql)
            .bind(hash.as_bytes())
            .fetch_optional(p)
            .await?
    }))
}

const LABELLER_NAME: Sql = Sql {
    sqlite: "SELECT name FROM labellers WHERE id = ?1",
    postgres: "SELECT name FROM labellers WHERE id = $1",
};

/// The name of labeller `id`, if there is one.
pub async fn labeller_name(reader: &Pool, id: i64) -> Result<Option<String>> {
    Ok(on_pool!(reader, LABELLER_NAME, |p, sql| {
        sqlx::query_scalar(sql).bind(id).fetch_optional(p).await?
    }))
}

const INSERT_LABELLER: Sql = Sql {
    sqlite: "INSERT INTO labellers (name, token_hash, created_at) VALUES (?1, ?2, ?3) RETURNING id",
    postgres: "INSERT INTO labellers (name, token_hash, created_at) VALUES ($1, $2, $3)
               RETURNING id",
};

/// Store a new labeller; its id.
pub async fn insert_labeller(writer: &Pool, name: &LabellerName, hash: &TokenHash) -> Result<i64> {
    Ok(on_pool!(writer, INSERT_LABELLER, |p, sql| {
        sqlx::query_scalar(sql)
            .bind(name.as_str())
            .bind(hash.as_bytes())
            .bind(UnixMillis::now().0)
            .fetch_one(p)
            .await?
    }))
}

/// A labeller as the admin's list shows it, before its figures.
#[derive(sqlx::FromRow)]
pub struct LabellerRow {
    pub id: i64,
    pub name: String,
    pub created_at: i64,
    pub disabled_at: Option<i64>,
    pub answers_excluded: bool,
}

/// Every labeller, by id.
pub async fn all_labellers(reader: &Pool) -> Result<Vec<LabellerRow>> {
    Ok(on_pool!(reader, p => {
        sqlx::query_as(
            "SELECT id, name, created_at, disabled_at, answers_excluded FROM labellers ORDER BY id",
        )
        .fetch_all(p)
        .await?
    }))
}

/// Milliseconds from lease to answer of every label, as (labeller id, ms).
pub async fn answer_times(reader: &Pool) -> Result<Vec<(i64, i64)>> {
    Ok(on_pool!(reader, p => {
        sqlx::query_as("SELECT labeller_id, answered_at - leased_at FROM labels")
            .fetch_all(p)
            .await?
    }))
}

const UPDATE_LABELLER: Sql = Sql {
    sqlite: "UPDATE labellers SET
           disabled_at = CASE WHEN ?2 IS NULL THEN disabled_at
                              WHEN ?2 THEN COALESCE(disabled_at, ?3) END,
           answers_excluded = COALESCE(?4, answers_excluded)
         WHERE id = ?1",
    postgres: "UPDATE labellers SET
           disabled_at = CASE WHEN $2::BOOLEAN IS NULL THEN disabled_at
                              WHEN $2 THEN COALESCE(disabled_at, $3) END,
           answers_excluded = COALESCE($4, answers_excluded)
         WHERE id = $1",
};

/// Disable (at `now`) or enable labeller `id`, exclude its answers from μ or count them
/// again (each left as it is if `None`); `false` if there is no such labeller.
pub async fn update_labeller(
    writer: &Pool,
    id: i64,
    disabled: Option<bool>,
    exclude_answers: Option<bool>,
    now: UnixMillis,
) -> Result<bool> {
    let affected = on_pool!(writer, UPDATE_LABELLER, |p, sql| {
        sqlx::query(sql)
            .bind(id)
            .bind(disabled)
            .bind(now.0)
            .bind(exclude_answers)
            .execute(p)
            .await?
            .rows_affected()
    });
    Ok(affected == 1)
}

const SET_LABELLER_HASH: Sql = Sql {
    sqlite: "UPDATE labellers SET token_hash = ?2 WHERE id = ?1",
    postgres: "UPDATE labellers SET token_hash = $2 WHERE id = $1",
};

/// Give labeller `id` the token hash `hash` (the old token stops working); `false` if there is
/// no such labeller.
pub async fn set_labeller_hash(writer: &Pool, id: i64, hash: &TokenHash) -> Result<bool> {
    let affected = on_pool!(writer, SET_LABELLER_HASH, |p, sql| {
        sqlx::query(sql)
            .bind(id)
            .bind(hash.as_bytes())
            .execute(p)
            .await?
            .rows_affected()
    });
    Ok(affected == 1)
}

/// The stored admin token hash, if one was stored.
pub async fn admin_hash(writer: &Pool) -> Result<Option<Vec<u8>>> {
    Ok(on_pool!(writer, p => {
        sqlx::query_scalar("SELECT token_hash FROM admin_token WHERE id = 1")
            .fetch_optional(p)
            .await?
    }))
}

const SET_ADMIN_HASH: Sql = Sql {
    sqlite: "INSERT INTO admin_token (id, token_hash, created_at) VALUES (1, ?1, ?2)
         ON CONFLICT (id) DO UPDATE SET token_hash = excluded.token_hash,
                                        created_at = excluded.created_at
         WHERE token_hash != excluded.token_hash",
    postgres: "INSERT INTO admin_token (id, token_hash, created_at) VALUES (1, $1, $2)
         ON CONFLICT (id) DO UPDATE SET token_hash = excluded.token_hash,
                                        created_at = excluded.created_at
         WHERE admin_token.token_hash != excluded.token_hash",
};

/// Store `hash` as the admin token's, replacing any other.
pub async fn set_admin_hash(writer: &Pool, hash: &TokenHash) -> Result<()> {
    on_pool!(writer, SET_ADMIN_HASH, |p, sql| {
        sqlx::query(sql)
            .bind(hash.as_bytes())
            .bind(UnixMillis::now().0)
            .execute(p)
            .await?;
    });
    Ok(())
}
