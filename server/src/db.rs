//! The SQLite store: connection pools, pragmas and migrations.
//!
//! SQLite allows one writer at a time, so writes go through a pool of exactly one connection:
//! writers queue in the pool (asynchronously, in order) instead of spinning on `SQLITE_BUSY`.
//! Reads go through a second pool of several connections; in WAL mode they never block the
//! writer nor wait for it. Every write transaction still starts with `BEGIN IMMEDIATE`, so the
//! store stays correct when another process (`server labeller add`) writes at the same time.
//!
//! Checkpoints (copying the WAL back into the database file) are [`crate::checkpoint`]'s.
//!
//! Durability: WAL with `synchronous = NORMAL` (the default here) makes a transaction durable
//! against a crash of the process as soon as `COMMIT` returns — the WAL is written before the
//! commit returns — but the last transactions may roll back on power loss or an OS crash,
//! since the WAL is fsynced only at checkpoints. `--synchronous full` fsyncs every commit.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use anyhow::Context;
use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

/// The store's migrations (`migrations/`), embedded at build time and run at start-up.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

/// How SQLite flushes commits; see the module doc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Synchronous {
    /// Durable against a process crash; fsync at checkpoints only.
    Normal,
    /// Also durable against power loss; fsync on every commit.
    Full,
}

/// Where the store lives and how it writes.
#[derive(Debug, Clone)]
pub struct DatabaseSettings {
    /// `sqlite://path/to/file.db` (or a bare path). Must be a file: two pools share it.
    pub url: String,
    pub synchronous: Synchronous,
    /// Connections in the read pool.
    pub readers: u32,
}

/// The two pools over one database file.
#[derive(Debug, Clone)]
pub struct Db {
    /// Exactly one connection: every write but the hot path's goes here.
    pub writer: SqlitePool,
    /// Several connections for reads.
    pub reader: SqlitePool,
    /// The database file.
    pub file: PathBuf,
    pub synchronous: Synchronous,
}

impl Db {
    /// Open (creating the file and its folder if needed), configure and migrate the store.
    pub async fn connect(settings: &DatabaseSettings) -> anyhow::Result<Db> {
        let url = if settings.url.starts_with("sqlite:") {
            settings.url.clone()
        } else {
            format!("sqlite://{}", settings.url)
        };
        let options = SqliteConnectOptions::from_str(&url)
            .with_context(|| format!("parsing database url {url:?}"))?;
        let file = options.get_filename().to_owned();
        anyhow::ensure!(
            !file.as_os_str().is_empty() && file != Path::new(":memory:"),
            "the database must be a file (the read and write pools share it), got {url:?}"
        );
        if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("creating the database folder {}", dir.display()))?;
        }
        let options = options
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(match settings.synchronous {
                Synchronous::Normal => SqliteSynchronous::Normal,
                Synchronous::Full => SqliteSynchronous::Full,
            })
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(5));
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .min_connections(1)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options.clone().pragma("wal_autocheckpoint", "0"))
            .await
            .with_context(|| format!("opening {}", file.display()))?;
        MIGRATOR.run(&writer).await.context("running migrations")?;
        let reader = SqlitePoolOptions::new()
            .max_connections(settings.readers.max(1))
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options)
            .await
            .with_context(|| format!("opening {} for reading", file.display()))?;
        Ok(Db {
            writer,
            reader,
            file,
            synchronous: settings.synchronous,
        })
    }

    /// A connection of its own for [`crate::writer`] (leases and answers), configured as the
    /// pools' are: WAL, the chosen `synchronous`, foreign keys, a busy timeout, and no
    /// automatic checkpoints. Its statement journals (the undo log of one statement inside
    /// a batch, needed since triggers and foreign keys can fail half-way) stay in memory: on
    /// a file they spilled past 64 KiB, and writing them was a third of the writer's time. Its writes and the write pool's take turns through SQLite's
    /// lock (`BEGIN IMMEDIATE` with the busy timeout).
    pub fn open_batch_writer(&self) -> anyhow::Result<rusqlite::Connection> {
        let open = || -> rusqlite::Result<rusqlite::Connection> {
            let conn = rusqlite::Connection::open(&self.file)?;
            conn.busy_timeout(Duration::from_secs(5))?;
            // Pragmas from constants (a pragma's value cannot be a bound parameter).
            let synchronous = match self.synchronous {
                Synchronous::Normal => "NORMAL",
                Synchronous::Full => "FULL",
            };
            conn.execute_batch(&format!(
                "PRAGMA journal_mode = WAL; PRAGMA synchronous = {synchronous};
                 PRAGMA foreign_keys = ON; PRAGMA wal_autocheckpoint = 0;
                 PRAGMA temp_store = MEMORY;"
            ))?;
            conn.set_prepared_statement_cache_capacity(32);
            Ok(conn)
        };
        open().with_context(|| format!("opening {} for the writer", self.file.display()))
    }

    /// Close both pools; the last connection to close checkpoints the WAL into the main file.
    pub async fn close(&self) {
        self.reader.close().await;
        self.writer.close().await;
    }
}
