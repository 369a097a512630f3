//! The `admin_token` and `labellers` tables: only the SHA-256 of a token is ever stored.

use sqlx::SqlitePool;

use super::error::Result;
use crate::clock::UnixMillis;
use crate::domain::LabellerName;
use crate::token::TokenHash;

/// Every enabled labeller as (id, stored token hash).
pub async fn labellers(reader: &SqlitePool) -> Result<Vec<(i64, Vec<u8>)>> {
    Ok(
        sqlx::query_as("SELECT id, token_hash FROM labellers WHERE disabled_at IS NULL")
            .fetch_all(reader)
            .await?,
    )
}

/// The enabled labeller stored with token hash `hash`, as (id, stored token hash).
pub async fn labeller_by_hash(
    reader: &SqlitePool,
    hash: &TokenHash,
) -> Result<Option<(i64, Vec<u8>)>> {
    Ok(sqlx::query_as(
        "SELECT id, token_hash FROM labellers WHERE token_hash = ?1 AND disabled_at IS NULL",
    )
    .bind(hash.as_bytes())
    .fetch_optional(reader)
    .await?)
}

/// The name of labeller `id`, if there is one.
pub async fn labeller_name(reader: &SqlitePool, id: i64) -> Result<Option<String>> {
    Ok(
        sqlx::query_scalar("SELECT name FROM labellers WHERE id = ?1")
            .bind(id)
            .fetch_optional(reader)
            .await?,
    )
}

/// Store a new labeller; its id.
pub async fn insert_labeller(
    writer: &SqlitePool,
    name: &LabellerName,
    hash: &TokenHash,
) -> Result<i64> {
    Ok(sqlx::query_scalar(
        "INSERT INTO labellers (name, token_hash, created_at) VALUES (?1, ?2, ?3) RETURNING id",
    )
    .bind(name.as_str())
    .bind(hash.as_bytes())
    .bind(UnixMillis::now().0)
    .fetch_one(writer)
    .await?)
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
pub async fn all_labellers(reader: &SqlitePool) -> Result<Vec<LabellerRow>> {
    Ok(sqlx::query_as(
        "SELECT id, name, created_at, disabled_at, answers_excluded FROM labellers ORDER BY id",
    )
    .fetch_all(reader)
    .await?)
}

/// Milliseconds from lease to answer of every label, as (labeller id, ms).
pub async fn answer_times(reader: &SqlitePool) -> Result<Vec<(i64, i64)>> {
    Ok(
        sqlx::query_as("SELECT labeller_id, answered_at - leased_at FROM labels")
            .fetch_all(reader)
            .await?,
    )
}

/// Disable (at `now`) or enable labeller `id`, exclude its answers from μ or count them
/// again (each left as it is if `None`); `false` if there is no such labeller.
pub async fn update_labeller(
    writer: &SqlitePool,
    id: i64,
    disabled: Option<bool>,
    exclude_answers: Option<bool>,
    now: UnixMillis,
) -> Result<bool> {
    let done = sqlx::query(
        "UPDATE labellers SET
           disabled_at = CASE WHEN ?2 IS NULL THEN disabled_at
                              WHEN ?2 THEN COALESCE(disabled_at, ?3) END,
           answers_excluded = COALESCE(?4, answers_excluded)
         WHERE id = ?1",
    )
    .bind(id)
    .bind(disabled)
    .bind(now.0)
    .bind(exclude_answers)
    .execute(writer)
    .await?;
    Ok(done.rows_affected() == 1)
}

/// Give labeller `id` the token hash `hash` (the old token stops working); `false` if there is
/// no such labeller.
pub async fn set_labeller_hash(writer: &SqlitePool, id: i64, hash: &TokenHash) -> Result<bool> {
    let done = sqlx::query("UPDATE labellers SET token_hash = ?2 WHERE id = ?1")
        .bind(id)
        .bind(hash.as_bytes())
        .execute(writer)
        .await?;
    Ok(done.rows_affected() == 1)
}

/// The stored admin token hash, if one was stored.
pub async fn admin_hash(writer: &SqlitePool) -> Result<Option<Vec<u8>>> {
    Ok(
        sqlx::query_scalar("SELECT token_hash FROM admin_token WHERE id = 1")
            .fetch_optional(writer)
            .await?,
    )
}

/// Store `hash` as the admin token's, replacing any other.
pub async fn set_admin_hash(writer: &SqlitePool, hash: &TokenHash) -> Result<()> {
    sqlx::query(
        "INSERT INTO admin_token (id, token_hash, created_at) VALUES (1, ?1, ?2)
         ON CONFLICT (id) DO UPDATE SET token_hash = excluded.token_hash,
                                        created_at = excluded.created_at
         WHERE token_hash != excluded.token_hash",
    )
    .bind(hash.as_bytes())
    .bind(UnixMillis::now().0)
    .execute(writer)
    .await?;
    Ok(())
}
