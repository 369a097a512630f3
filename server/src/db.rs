//! The store's backends and migrations: SQLite's connection pools and pragmas, and
//! PostgreSQL's pool (docs/SERVER.md "PostgreSQL"). Either is a [`Db`], whose [`Pool`]s the
//! store's functions ([`crate::store`]) take and dispatch on.
//!
//! PostgreSQL: one pool of [`DatabaseSettings::readers`] + 4 connections (8; no flag sets it)
//! serves reads and writes alike (it has no one-writer rule to queue for); the hot path runs
//! on it too ([`crate::leasing::postgres`]).
//! The rest of this doc is SQLite's.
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

use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

use anyhow::Context;
use sqlx::postgres::PgPoolOptions;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{PgPool, SqlitePool};

/// The store's migrations (`migrations/`), embedded at build time and run at start-up.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

/// The PostgreSQL store's migrations (`migrations/postgres/`): the same schema, in
/// PostgreSQL's dialect, applied by `server migrate` ([`migrate`]).
pub static POSTGRES_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/postgres");

/// Which database a `--database-url` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Backend {
    /// A SQLite file, as the `sqlite://FILE` URL [`sqlite_file_url`] gives.
    Sqlite(String),
    /// A PostgreSQL database, `postgres://…` or `postgresql://…` as given.
    Postgres(String),
}

impl Backend {
    /// The backend `url` names: `postgres://…` and `postgresql://…` are PostgreSQL, anything
    /// else must be a SQLite file ([`sqlite_file_url`]).
    pub fn parse(url: &str) -> Result<Backend, String> {
        if is_postgres(url) {
            Ok(Backend::Postgres(url.to_owned()))
        } else {
            sqlite_file_url(url).map(Backend::Sqlite)
        }
    }

    /// `"SQLite"` or `"PostgreSQL"`.
    pub fn name(&self) -> &'static str {
        match self {
            Backend::Sqlite(_) => "SQLite",
            Backend::Postgres(_) => "PostgreSQL",
        }
    }
}

fn is_postgres(url: &str) -> bool {
    ["postgres://", "postgresql://"].iter().any(|scheme| {
        url.get(..scheme.len())
            .is_some_and(|head| head.eq_ignore_ascii_case(scheme))
    })
}

/// A PostgreSQL URL fit for an error message or a log line: its password, if any, replaced
/// by `***`, in the user part (`postgres://rlhf:***@db/rlhf`) or as a `password=` parameter.
pub fn redacted(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_owned();
    };
    let authority_end = rest.find(['/', '?']).unwrap_or(rest.len());
    let (authority, tail) = rest.split_at(authority_end);
    let authority = match authority.rsplit_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _password)) => format!("{user}:***@{host}"),
            None => authority.to_owned(),
        },
        None => authority.to_owned(),
    };
    let tail = match tail.split_once('?') {
        Some((path, query)) => {
            let params: Vec<String> = query
                .split('&')
                .map(|param| match param.split_once('=') {
                    Some((name, _)) if name.eq_ignore_ascii_case("password") => {
                        format!("{name}=***")
                    }
                    _ => param.to_owned(),
                })
                .collect();
            format!("{path}?{}", params.join("&"))
        }
        None => tail.to_owned(),
    };
    format!("{scheme}://{authority}{tail}")
}

/// How long `server migrate` waits for PostgreSQL to answer a connection.
const POSTGRES_CONNECT_TIMEOUT: Duration = Duration::from_secs(30);

/// What `server migrate` did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Migrated {
    /// `"SQLite"` or `"PostgreSQL"`.
    pub backend: &'static str,
    /// The migrations applied now, in order (none: the store was up to date).
    pub applied: Vec<AppliedMigration>,
    /// The store's latest migration, after.
    pub version: i64,
}

/// One migration [`migrate`] applied.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AppliedMigration {
    /// Its file's number, `20261218000015`.
    pub version: i64,
    /// The rest of its file's name, `run counts`.
    pub description: String,
}

/// Apply the migrations the store at `settings.url` lacks (`server migrate`): SQLite's
/// (`migrations/`, creating the file as the server would) or PostgreSQL's
/// (`migrations/postgres/`, in a database that must exist). sqlx runs each migration in a
/// transaction of its own; on PostgreSQL under an advisory lock, so replicas migrating at
/// once apply each migration once.
pub async fn migrate(settings: &DatabaseSettings) -> anyhow::Result<Migrated> {
    let backend = Backend::parse(&settings.url).map_err(|err| anyhow::anyhow!("{err}"))?;
    let name = backend.name();
    let migrator = match backend {
        Backend::Sqlite(_) => &MIGRATOR,
        Backend::Postgres(_) => &POSTGRES_MIGRATOR,
    };
    let (before, after) = match backend {
        Backend::Sqlite(url) => {
            // Opening the store migrates it; what it held before is read without creating it.
            let before = sqlite_applied(&url).await?;
            let db = Db::connect(settings).await?;
            let after = applied_versions_sqlite(db.writer.sqlite().expect("a SQLite store")).await;
            db.close().await;
            (before, after?)
        }
        Backend::Postgres(url) => {
            use sqlx::Connection as _;
            let where_ = || format!("connecting to PostgreSQL at {}", redacted(&url));
            // A host that drops packets would otherwise hold `migrate` for minutes.
            let mut conn =
                tokio::time::timeout(POSTGRES_CONNECT_TIMEOUT, sqlx::PgConnection::connect(&url))
                    .await
                    .map_err(|_| {
                        anyhow::anyhow!("no answer in {}s", POSTGRES_CONNECT_TIMEOUT.as_secs())
                    })
                    .with_context(where_)?
                    .with_context(where_)?;
            let migrated = async {
                let before = applied_versions_postgres(&mut conn).await?;
                POSTGRES_MIGRATOR
                    .run(&mut conn)
                    .await
                    .context("running the PostgreSQL migrations")?;
                let after = applied_versions_postgres(&mut conn).await?;
                anyhow::Ok((before, after))
            }
            .await
            .with_context(|| format!("migrating PostgreSQL at {}", redacted(&url)));
            // Closing only says goodbye to the server; a failure there changes nothing.
            let _ = conn.close().await;
            migrated?
        }
    };
    Ok(Migrated {
        backend: name,
        applied: after
            .iter()
            .filter(|version| !before.contains(version))
            .map(|&version| AppliedMigration {
                version,
                description: migrator
                    .iter()
                    .find(|migration| migration.version == version)
                    .map(|migration| migration.description.to_string())
                    .unwrap_or_default(),
            })
            .collect(),
        version: after.iter().copied().max().unwrap_or(0),
    })
}

/// The migrations recorded in a SQLite file that may not exist yet (none then).
async fn sqlite_applied(url: &str) -> anyhow::Result<Vec<i64>> {
    let options = SqliteConnectOptions::from_str(url)
        .with_context(|| format!("parsing database url {url:?}"))?;
    if !options.get_filename().exists() {
        return Ok(Vec::new());
    }
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .context("opening the database")?;
    let versions = applied_versions_sqlite(&pool).await;
    pool.close().await;
    versions
}

/// The versions sqlx recorded in `_sqlx_migrations` as applied (none before the first).
async fn applied_versions_sqlite(pool: &SqlitePool) -> anyhow::Result<Vec<i64>> {
    let exists: bool = sqlx::query_scalar(
        "SELECT COUNT(*) > 0 FROM sqlite_schema WHERE type = 'table' AND name = '_sqlx_migrations'",
    )
    .fetch_one(pool)
    .await
    .context("looking for the migrations table")?;
    if !exists {
        return Ok(Vec::new());
    }
    sqlx::query_scalar("SELECT version FROM _sqlx_migrations WHERE success ORDER BY version")
        .fetch_all(pool)
        .await
        .context("reading the applied migrations")
}

/// As [`applied_versions_sqlite`], in PostgreSQL (the table on the connection's
/// `search_path`, where sqlx creates it).
async fn applied_versions_postgres(conn: &mut sqlx::PgConnection) -> anyhow::Result<Vec<i64>> {
    let exists: bool = sqlx::query_scalar("SELECT to_regclass('_sqlx_migrations') IS NOT NULL")
        .fetch_one(&mut *conn)
        .await
        .context("looking for the migrations table")?;
    if !exists {
        return Ok(Vec::new());
    }
    sqlx::query_scalar("SELECT version FROM _sqlx_migrations WHERE success ORDER BY version")
        .fetch_all(&mut *conn)
        .await
        .context("reading the applied migrations")
}

/// How SQLite flushes commits; see the module doc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Synchronous {
    /// Durable against a process crash; fsync at checkpoints only.
    Normal,
    /// Also durable against power loss; fsync on every commit.
    Full,
}

/// `url` as the `sqlite://FILE` URL the store opens: `sqlite://FILE`, `sqlite:FILE` or a bare
/// path. Any other scheme is refused (PostgreSQL's are [`Backend::parse`]'s; a `postgres://…`
/// used to become a SQLite file under a folder `postgres:`), and so is an in-memory database,
/// which the read and write pools and the writer thread could not share (each connection would
/// get an empty database of its own).
pub fn sqlite_file_url(url: &str) -> Result<String, String> {
    let path = match url
        .strip_prefix("sqlite://")
        .or_else(|| url.strip_prefix("sqlite:"))
    {
        Some(path) => path,
        None => {
            // A scheme is two or more letters, digits, `+`, `-` or `.` before a colon (one
            // letter is a Windows drive).
            let scheme = url.split_once(':').map(|(scheme, _)| scheme).filter(|s| {
                s.len() > 1
                    && s.starts_with(|c: char| c.is_ascii_alphabetic())
                    && s.chars()
                        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '+' | '-' | '.'))
            });
            if let Some(scheme) = scheme {
                return Err(format!(
                    "database URL {url:?}: unknown scheme {scheme:?}; give sqlite://FILE or a \
                     path (or postgres://… to `server migrate`)"
                ));
            }
            url
        }
    };
    let (file, params) = path.split_once('?').unwrap_or((path, ""));
    let in_memory = file == ":memory:"
        || params
            .split('&')
            .any(|param| param.eq_ignore_ascii_case("mode=memory"));
    if in_memory {
        return Err(format!(
            "database URL {url:?}: an in-memory database cannot be shared by the server's \
             connections; give sqlite://FILE"
        ));
    }
    if file.is_empty() {
        return Err(format!(
            "database URL {url:?} names no file; give sqlite://FILE"
        ));
    }
    Ok(format!("sqlite://{path}"))
}

/// Create the database file, if it does not exist, readable and writable by its owner alone
/// (0600; its folders, if new, 0700): it holds every token's hash and every answer. SQLite
/// gives the `-wal` and `-shm` files the database file's mode. An existing file keeps its mode.
fn create_private(file: &std::path::Path) -> anyhow::Result<()> {
    #[cfg(unix)]
    use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
    if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
        let mut folder = std::fs::DirBuilder::new();
        folder.recursive(true);
        #[cfg(unix)]
        folder.mode(0o700);
        folder
            .create(dir)
            .with_context(|| format!("creating the database folder {}", dir.display()))?;
    }
    let mut open = std::fs::OpenOptions::new();
    open.write(true).create_new(true);
    #[cfg(unix)]
    open.mode(0o600);
    match open.open(file) {
        Ok(_) => Ok(()),
        Err(err) if err.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(err) => Err(err).with_context(|| format!("creating {}", file.display())),
    }
}

/// Where the store lives and how it writes.
#[derive(Debug, Clone)]
pub struct DatabaseSettings {
    /// `sqlite://path/to/file.db` (or a bare path); see [`sqlite_file_url`].
    pub url: String,
    pub synchronous: Synchronous,
    /// Connections in the read pool.
    pub readers: u32,
}

/// Why the store cannot take writes now: the 503s of writes and of `/readyz`. Everything else
/// that fails on our side stays a 500.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Unwritable {
    /// `SQLITE_FULL`: the file system holding the database (or its WAL) has no room.
    #[error("the disk holding the database is full; writes resume when space is freed")]
    DiskFull,
    /// `SQLITE_READONLY`: the file, its folder or the mount refuses writes.
    #[error("the database refuses writes (a read-only file, folder or file system)")]
    ReadOnly,
    /// The path no longer names the file the server opened ([`FileIdentity`]).
    #[error(
        "the database file was deleted or replaced while the server ran; nothing more is \
         written to it: restore it or restart the server"
    )]
    Replaced,
    /// The writer thread is gone, or has not answered a probe in time.
    #[error("the database writer is not answering")]
    WriterStopped,
}

impl Unwritable {
    /// The `code` of the error body.
    pub fn code(self) -> &'static str {
        match self {
            Unwritable::DiskFull => "disk_full",
            Unwritable::ReadOnly => "database_read_only",
            Unwritable::Replaced => "database_replaced",
            Unwritable::WriterStopped => "writer_stopped",
        }
    }

    /// What an SQLite (extended) result code means for writes, if it is one of ours.
    fn from_sqlite_code(code: i32) -> Option<Unwritable> {
        // Extended codes keep the primary code in their low byte.
        match code & 0xff {
            13 => Some(Unwritable::DiskFull), // SQLITE_FULL
            8 => Some(Unwritable::ReadOnly),  // SQLITE_READONLY and its extended codes
            _ => None,
        }
    }

    /// The first cause in `err`'s chain that says the store cannot be written: one of ours,
    /// or an SQLite error from `rusqlite` (the writer thread) or `sqlx` (the pools).
    pub fn find(err: &(dyn std::error::Error + 'static)) -> Option<Unwritable> {
        let mut cause = Some(err);
        while let Some(err) = cause {
            if let Some(unwritable) = err.downcast_ref::<Unwritable>() {
                return Some(*unwritable);
            }
            if let Some(rusqlite::Error::SqliteFailure(failure, _)) =
                err.downcast_ref::<rusqlite::Error>()
            {
                return Unwritable::from_sqlite_code(failure.extended_code);
            }
            if let Some(sqlx::Error::Database(db)) = err.downcast_ref::<sqlx::Error>() {
                if db
                    .try_downcast_ref::<sqlx::postgres::PgDatabaseError>()
                    .is_some()
                {
                    // SQLSTATE: disk_full, read_only_sql_transaction (a standby).
                    return match db.code().as_deref() {
                        Some("53100") => Some(Unwritable::DiskFull),
                        Some("25006") => Some(Unwritable::ReadOnly),
                        _ => None,
                    };
                }
                return db
                    .code()
                    .and_then(|code| code.parse().ok())
                    .and_then(Unwritable::from_sqlite_code);
            }
            cause = err.source();
        }
        None
    }
}

/// Which file the server opened: its device and inode. SQLite keeps writing to an open file
/// that was deleted or renamed away (the answers would vanish at the next start), so the
/// writer compares the path's identity with this one before each batch, and `/readyz` too.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FileIdentity {
    device: u64,
    inode: u64,
}

impl FileIdentity {
    /// The identity of the file at `path` now.
    pub fn of(path: &std::path::Path) -> std::io::Result<FileIdentity> {
        let metadata = std::fs::metadata(path)?;
        #[cfg(unix)]
        let (device, inode) = {
            use std::os::unix::fs::MetadataExt;
            (metadata.dev(), metadata.ino())
        };
        #[cfg(not(unix))]
        let (device, inode) = (0, u64::from(metadata.is_file()));
        Ok(FileIdentity { device, inode })
    }

    /// `Err(Replaced)` unless `path` still names this file (a stat: about a microsecond).
    pub fn check(&self, path: &std::path::Path) -> Result<(), Unwritable> {
        match FileIdentity::of(path) {
            Ok(now) if now == *self => Ok(()),
            _ => Err(Unwritable::Replaced),
        }
    }
}

/// A pool of either backend: what the store's functions take ([`crate::store`]).
#[derive(Debug, Clone)]
pub enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

impl Pool {
    /// The SQLite pool, if this is one.
    pub fn sqlite(&self) -> Option<&SqlitePool> {
        match self {
            Pool::Sqlite(pool) => Some(pool),
            Pool::Postgres(_) => None,
        }
    }

    /// The PostgreSQL pool, if this is one.
    pub fn postgres(&self) -> Option<&PgPool> {
        match self {
            Pool::Sqlite(_) => None,
            Pool::Postgres(pool) => Some(pool),
        }
    }

    async fn close(&self) {
        match self {
            Pool::Sqlite(pool) => pool.close().await,
            Pool::Postgres(pool) => pool.close().await,
        }
    }
}

/// The SQLite file a [`Db`] serves from: what the writer thread opens and the checks of
/// [`FileIdentity`] compare.
#[derive(Debug, Clone)]
pub struct SqliteFile {
    /// The database file.
    pub path: PathBuf,
    /// The file [`Db::connect`] opened, to notice it being deleted or replaced.
    pub identity: FileIdentity,
    pub synchronous: Synchronous,
}

/// The store: SQLite's two pools over one database file, or one PostgreSQL pool (both
/// fields then hold it).
#[derive(Debug, Clone)]
pub struct Db {
    /// SQLite: exactly one connection, every write but the hot path's goes here.
    pub writer: Pool,
    /// SQLite: several connections for reads.
    pub reader: Pool,
    /// The SQLite file; `None` on PostgreSQL.
    pub sqlite: Option<SqliteFile>,
}

/// How long the PostgreSQL pool waits for a connection (and for PostgreSQL at start-up).
const POSTGRES_ACQUIRE_TIMEOUT: Duration = Duration::from_secs(30);

impl Db {
    /// Open (creating the file and its folder if needed), configure and migrate the store:
    /// a SQLite file, or a PostgreSQL database (which must exist; its migrations run under
    /// sqlx's advisory lock, so replicas starting at once apply each once).
    pub async fn connect(settings: &DatabaseSettings) -> anyhow::Result<Db> {
        let url = match Backend::parse(&settings.url).map_err(|err| anyhow::anyhow!("{err}"))? {
            Backend::Sqlite(url) => url,
            Backend::Postgres(url) => return Db::connect_postgres(&url, settings).await,
        };
        let options = SqliteConnectOptions::from_str(&url)
            .with_context(|| format!("parsing database url {url:?}"))?;
        let file = options.get_filename().to_owned();
        create_private(&file)?;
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
        let identity = FileIdentity::of(&file)
            .with_context(|| format!("reading the identity of {}", file.display()))?;
        Ok(Db {
            writer: Pool::Sqlite(writer),
            reader: Pool::Sqlite(reader),
            sqlite: Some(SqliteFile {
                path: file,
                identity,
                synchronous: settings.synchronous,
            }),
        })
    }

    async fn connect_postgres(url: &str, settings: &DatabaseSettings) -> anyhow::Result<Db> {
        // One line each, naming the URL without its password (sqlx's errors do not name it).
        let pool = PgPoolOptions::new()
            .max_connections(settings.readers.max(1) + 4)
            .acquire_timeout(POSTGRES_ACQUIRE_TIMEOUT)
            .connect(url)
            .await
            .map_err(|err| {
                anyhow::anyhow!("connecting to PostgreSQL at {}: {err}", redacted(url))
            })?;
        POSTGRES_MIGRATOR
            .run(&pool)
            .await
            .map_err(|err| anyhow::anyhow!("migrating PostgreSQL at {}: {err}", redacted(url)))?;
        Ok(Db {
            writer: Pool::Postgres(pool.clone()),
            reader: Pool::Postgres(pool),
            sqlite: None,
        })
    }

    /// `"SQLite"` or `"PostgreSQL"`.
    pub fn backend(&self) -> &'static str {
        match self.writer {
            Pool::Sqlite(_) => "SQLite",
            Pool::Postgres(_) => "PostgreSQL",
        }
    }

    /// `Err(Replaced)` if the SQLite file the server opened is no longer at its path
    /// ([`FileIdentity::check`]); always `Ok` on PostgreSQL.
    pub fn check_file(&self) -> Result<(), Unwritable> {
        match &self.sqlite {
            Some(file) => file.identity.check(&file.path),
            None => Ok(()),
        }
    }

    /// Where the store is, for a log line or an error: the file, or "PostgreSQL".
    pub fn describe(&self) -> String {
        match &self.sqlite {
            Some(file) => file.path.display().to_string(),
            None => "PostgreSQL".to_owned(),
        }
    }

    /// A connection of its own for [`crate::writer`] (leases and answers), configured as the
    /// pools' are: WAL, the chosen `synchronous`, foreign keys, a busy timeout, and no
    /// automatic checkpoints. Its statement journals (the undo log of one statement inside
    /// a batch, needed since triggers and foreign keys can fail half-way) stay in memory: on
    /// a file they spilled past 64 KiB, and writing them was a third of the writer's time. Its writes and the write pool's take turns through SQLite's
    /// lock (`BEGIN IMMEDIATE` with the busy timeout).
    pub fn open_batch_writer(file: &SqliteFile) -> anyhow::Result<rusqlite::Connection> {
        let open = || -> rusqlite::Result<rusqlite::Connection> {
            let conn = rusqlite::Connection::open(&file.path)?;
            conn.busy_timeout(Duration::from_secs(5))?;
            // Pragmas from constants (a pragma's value cannot be a bound parameter).
            let synchronous = match file.synchronous {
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
        open().with_context(|| format!("opening {} for the writer", file.path.display()))
    }

    /// Close both pools; the last connection to close checkpoints the WAL into the main file.
    pub async fn close(&self) {
        self.reader.close().await;
        self.writer.close().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_a_sqlite_url_and_anything_else_is_refused() {
        for (given, url) in [
            ("sqlite://data/rlhf.db", "sqlite://data/rlhf.db"),
            ("sqlite:data/rlhf.db", "sqlite://data/rlhf.db"),
            ("data/rlhf.db", "sqlite://data/rlhf.db"),
            ("/tmp/x.db", "sqlite:///tmp/x.db"),
            ("sqlite://x.db?mode=rwc", "sqlite://x.db?mode=rwc"),
            ("C:/data/x.db", "sqlite://C:/data/x.db"),
        ] {
            assert_eq!(sqlite_file_url(given).as_deref(), Ok(url), "{given}");
        }
        for (given, says) in [
            ("postgres://host/db", "unknown scheme \"postgres\""),
            ("mysql://host/db", "unknown scheme \"mysql\""),
            ("file:x.db", "unknown scheme \"file\""),
            ("sqlite::memory:", "in-memory"),
            ("sqlite://:memory:", "in-memory"),
            (":memory:", "in-memory"),
            ("sqlite://x.db?mode=memory", "in-memory"),
            ("sqlite://?mode=memory&cache=shared", "in-memory"),
            ("sqlite://", "names no file"),
            ("", "names no file"),
        ] {
            let err = sqlite_file_url(given).expect_err(given);
            assert!(err.contains(says), "{given}: {err}");
            assert!(!err.contains('\n'), "{given}: one line");
        }
    }

    #[test]
    fn postgres_urls_are_postgres_and_anything_else_is_a_sqlite_file() {
        for url in [
            "postgres://rlhf@db/rlhf",
            "postgresql://db/rlhf",
            "POSTGRES://db/rlhf",
        ] {
            assert_eq!(Backend::parse(url), Ok(Backend::Postgres(url.to_owned())));
        }
        assert_eq!(
            Backend::parse("data/rlhf.db"),
            Ok(Backend::Sqlite("sqlite://data/rlhf.db".to_owned()))
        );
        assert!(Backend::parse("mysql://db/rlhf").is_err());
    }

    #[test]
    fn a_redacted_url_keeps_everything_but_the_password() {
        for (url, shown) in [
            (
                "postgres://rlhf:s3cret@db:5432/rlhf",
                "postgres://rlhf:***@db:5432/rlhf",
            ),
            ("postgres://rlhf@db/rlhf", "postgres://rlhf@db/rlhf"),
            ("postgres://db/rlhf", "postgres://db/rlhf"),
            (
                "postgres://rlhf:p@ss@db/rlhf?sslmode=require",
                "postgres://rlhf:***@db/rlhf?sslmode=require",
            ),
            (
                "postgres://rlhf@db/rlhf?sslmode=require&password=s3cret",
                "postgres://rlhf@db/rlhf?sslmode=require&password=***",
            ),
            ("postgres://rlhf:s3cret@db", "postgres://rlhf:***@db"),
            ("sqlite://data/rlhf.db", "sqlite://data/rlhf.db"),
        ] {
            assert_eq!(redacted(url), shown, "{url}");
        }
    }
}
