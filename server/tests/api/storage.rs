//! The store underneath the API: a migration that moves data, and the WAL kept bounded.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use server::checkpoint::{CheckpointOutcome, CheckpointPolicy, checkpoint_pass};
use server::clock::UnixMillis;
use server::db::{DatabaseSettings, Db, Synchronous};
use server::writer::Writer;
use sqlx::SqlitePool;
use sqlx::sqlite::SqliteConnectOptions;
use tempfile::TempDir;
use wire::Choice;

use crate::helpers::{clip, restart_with, test_settings};

/// Apply the migrations older than `before` (by file name) to a new database at `file`.
async fn migrate_up_to(file: &Path, before: &str) -> SqlitePool {
    let old = TempDir::new().expect("temp dir");
    let all = Path::new(env!("CARGO_MANIFEST_DIR")).join("../migrations");
    for entry in std::fs::read_dir(&all).expect("migrations folder") {
        let path = entry.expect("entry").path();
        let name = path
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        // SQLite's migrations only, not the folder `postgres/`.
        if name.ends_with(".sql") && name.as_str() < before {
            std::fs::copy(&path, old.path().join(&name)).expect("copy");
        }
    }
    let pool = SqlitePool::connect_with(
        SqliteConnectOptions::new()
            .filename(file)
            .create_if_missing(true),
    )
    .await
    .expect("database");
    sqlx::migrate::Migrator::new(old.path())
        .await
        .expect("old migrations")
        .run(&pool)
        .await
        .expect("migrated");
    pool
}

#[tokio::test]
async fn moving_the_clips_to_their_own_table_keeps_every_clip() {
    let dir = TempDir::new().expect("temp dir");
    let settings = test_settings(&dir);
    let file = dir.path().join("test.db");
    let pool = migrate_up_to(&file, "20261213000005").await;
    let (left, right) = (clip(3).to_string(), clip(4).to_string());
    sqlx::query("INSERT INTO runs (id, name, env, created_at) VALUES (1, 'old', 'Pendulum-v1', 0)")
        .execute(&pool)
        .await
        .expect("run");
    sqlx::query(
        "INSERT INTO queries (run_id, client_id, labels_required, created_at, left_clip, right_clip)
         VALUES (1, 'q0', 1, 0, ?1, ?2)",
    )
    .bind(&left)
    .bind(&right)
    .execute(&pool)
    .await
    .expect("query in the old schema");
    pool.close().await;

    let app = restart_with(Arc::new(dir), settings).await;
    let labeller = app.create_labeller("after-migration").await;
    let response = app.next(&labeller).await;
    assert_eq!(response.status(), reqwest::StatusCode::OK);
    let leased: serde_json::Value = response.json().await.expect("json");
    assert_eq!(leased["left"].to_string(), left);
    assert_eq!(leased["right"].to_string(), right);
    assert_eq!(app.count("query_clips").await, 1);
}

#[tokio::test]
async fn counting_an_existing_store_once_gives_the_old_counts() {
    let dir = TempDir::new().expect("temp dir");
    let settings = test_settings(&dir);
    let file = dir.path().join("test.db");
    let pool = migrate_up_to(&file, "20261218000015").await;
    let far = UnixMillis::now().0 + 3_600_000;
    for statement in [
        "INSERT INTO runs (id, name, env, created_at) VALUES (1, 'r', 'Pendulum-v1', 0),
           (2, 'empty', 'Pendulum-v1', 0)",
        "INSERT INTO labellers (id, name, token_hash, created_at) VALUES (1, 'l', zeroblob(32), 0)",
        // Open; complete; discarded (incomparable only); a gold pair; open and leased.
        "INSERT INTO queries (id, run_id, client_id, labels_required, created_at, n_left,
           n_incomparable, completed_seq, gold) VALUES
           (1, 1, 'open', 1, 0, 0, 0, NULL, NULL), (2, 1, 'complete', 1, 0, 1, 0, 1, NULL),
           (3, 1, 'discarded', 1, 0, 0, 1, 2, NULL), (4, 1, 'gold', 1, 0, 0, 0, NULL, 'left'),
           (5, 1, 'leased', 1, 0, 0, 0, NULL, NULL)",
    ] {
        sqlx::query(statement)
            .execute(&pool)
            .await
            .expect("old rows");
    }
    for id in 1..=5 {
        sqlx::query(
            "INSERT INTO query_clips (query_id, left_clip, right_clip) VALUES (?1, ?2, ?2)",
        )
        .bind(id)
        .bind(clip(3).to_string())
        .execute(&pool)
        .await
        .expect("clips");
    }
    sqlx::query(
        "INSERT INTO leases (query_id, labeller_id, leased_at, expires_at) VALUES (5, 1, 0, ?1)",
    )
    .bind(far)
    .execute(&pool)
    .await
    .expect("a live lease");
    pool.close().await;

    let app = restart_with(Arc::new(dir), settings).await;
    let counts: Vec<(i64, wire::QueryCounts)> = app
        .runs()
        .await
        .into_iter()
        .map(|r| (r.id, r.counts))
        .collect();
    let c = |pending, leased, complete, discarded| wire::QueryCounts {
        pending,
        leased,
        complete,
        discarded,
    };
    assert_eq!(counts, vec![(1, c(1, 1, 1, 1)), (2, c(0, 0, 0, 0))]);
}

/// A store at `dir` with one run, one labeller (id 1) and `queries` one-label queries of
/// 25-step clips, and its writer thread.
async fn store_with_queries(dir: &TempDir, queries: usize) -> (Db, Writer) {
    let db = Db::connect(&DatabaseSettings {
        url: format!("sqlite://{}", dir.path().join("wal.db").display()),
        synchronous: Synchronous::Normal,
        readers: 2,
    })
    .await
    .expect("store");
    sqlx::query("INSERT INTO runs (id, name, env, created_at) VALUES (1, 'r', 'Pendulum-v1', 0)")
        .execute(db.writer.sqlite().expect("SQLite"))
        .await
        .expect("run");
    sqlx::query(
        "INSERT INTO labellers (id, name, token_hash, created_at) VALUES (1, 'l', zeroblob(32), 0)",
    )
    .execute(db.writer.sqlite().expect("SQLite"))
    .await
    .expect("labeller");
    for k in 0..queries {
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO queries (run_id, client_id, labels_required, created_at)
             VALUES (1, ?1, 1, 0) RETURNING id",
        )
        .bind(format!("q{k}"))
        .fetch_one(db.writer.sqlite().expect("SQLite"))
        .await
        .expect("query");
        sqlx::query(
            "INSERT INTO query_clips (query_id, left_clip, right_clip) VALUES (?1, ?2, ?2)",
        )
        .bind(id)
        .bind(clip(25).to_string())
        .execute(db.writer.sqlite().expect("SQLite"))
        .await
        .expect("clips");
    }
    let rules = server::leasing::Rules {
        check_every: 0,
        swap_sides: true,
    };
    let (writer, _task) = Writer::spawn(&db, rules, server::prometheus::WriterMetrics::none())
        .await
        .expect("writer");
    (db, writer)
}

/// Labeller 1 leases and answers `n` queries, one after the other.
async fn lease_and_answer(writer: &Writer, n: usize, lease: Duration) {
    for _ in 0..n {
        let leased = writer
            .lease_next(1, UnixMillis::now(), lease)
            .await
            .expect("lease")
            .expect("a query");
        writer
            .answer(1, leased.lease.query_id, Choice::Left, UnixMillis::now())
            .await
            .expect("answer");
    }
}

/// Under sustained load no checkpoint from another connection can complete (the writer keeps
/// appending), and SQLite starts the WAL over only after a complete one; the writer's own
/// checkpoint, between two batches, does complete, and the next write starts the WAL over.
#[tokio::test]
async fn the_writer_completes_a_checkpoint_and_the_wal_starts_over() {
    let dir = TempDir::new().expect("temp dir");
    let queries = 101;
    let (db, writer) = store_with_queries(&dir, queries).await;
    let lease = Duration::from_secs(60);
    lease_and_answer(&writer, queries - 1, lease).await;

    let done = writer.checkpoint().await.expect("checkpoint");
    assert!(done.log_frames > 100, "the WAL held {done:?}");
    assert!(
        done.complete(),
        "the writer's checkpoint was partial: {done:?}"
    );
    writer
        .lease_next(1, UnixMillis::now(), lease)
        .await
        .expect("lease")
        .expect("the last query");
    let (_, log_frames, _): (i64, i64, i64) = sqlx::query_as("PRAGMA wal_checkpoint(PASSIVE)")
        .fetch_one(db.reader.sqlite().expect("SQLite"))
        .await
        .expect("pass");
    assert!(
        log_frames < 20,
        "the WAL did not start over: {log_frames} frames after {done:?}"
    );
}

/// While a labeller keeps answering, the checkpointer's catch-up passes shrink what is left
/// to copy until the writer can complete the checkpoint with a short pause.
#[tokio::test]
async fn the_checkpointer_catches_up_with_a_busy_writer_and_hands_over() {
    let dir = TempDir::new().expect("temp dir");
    let queries = 400;
    let (db, writer) = store_with_queries(&dir, queries).await;
    let lease = Duration::from_secs(60);
    // Enough answers for a WAL over the (test's small) restart size.
    lease_and_answer(&writer, 100, lease).await;
    let busy = tokio::spawn({
        let writer = writer.clone();
        async move {
            let mut answered = 0;
            while let Some(leased) = writer
                .lease_next(1, UnixMillis::now(), lease)
                .await
                .expect("lease")
            {
                writer
                    .answer(1, leased.lease.query_id, Choice::Left, UnixMillis::now())
                    .await
                    .expect("answer");
                answered += 1;
            }
            answered
        }
    });
    let policy = CheckpointPolicy {
        restart_frames: 50,
        writer_max_frames: 64,
        catch_up_passes: 16,
    };
    let outcome = checkpoint_pass(db.reader.sqlite().expect("SQLite"), &writer, &policy)
        .await
        .expect("checkpoint");
    let CheckpointOutcome::WriterCompleted(done) = outcome else {
        panic!("the writer was not handed the checkpoint: {outcome:?}");
    };
    assert!(
        done.complete(),
        "the writer's checkpoint was partial: {done:?}"
    );
    assert!(done.log_frames > 50, "the WAL held {done:?}");
    let answered = busy.await.expect("labeller task");
    assert!(answered > 0, "nothing was written during the catch-up");
}
