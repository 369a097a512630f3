//! The `admin_token` and `labellers` tables: only the SHA-256 of a token is ever stored.

use sqlx::SqlitePool;

use super::error::Result;
use crate::clock::UnixMillis;
use crate::domain::LabellerName;
use crate::token::TokenHash;

/// Every labeller as (id, stored token hash).
pub async fn labellers(reader: &SqlitePool) -> Result<Vec<(i64, Vec<u8>)>> {
    Ok(sqlx::query_as("SELECT id, token_hash FROM labellers")
        .fetch_all(reader)
        .await?)
}

/// The labeller stored with token hash `hash`, as (id, stored token hash).
pub async fn labeller_by_hash(
    reader: &SqlitePool,
    hash: &TokenHash,
) -> Result<Option<(i64, Vec<u8>)>> {
    Ok(
        sqlx::query_as("SELECT id, token_hash FROM labellers WHERE token_hash = ?1")
            .bind(hash.as_bytes())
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
