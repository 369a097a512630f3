//! Spawning the real application on 127.0.0.1:0 with a fresh store, and a client for it.
//!
//! The store is a SQLite file in a temporary folder, or (with [`Store::Postgres`]) a schema of
//! its own on the PostgreSQL cluster `RLHF_TEST_POSTGRES_URL` names ([`PgSchema`]). The
//! contract tests run on both: [`on_both_backends!`] makes a `sqlite::` and a `postgres::`
//! test of each; the `postgres::` ones pass as skipped, saying so, when the variable is not
//! set, and fail in CI (`CI=true`), as the migration tests of `postgres.rs` do.
//!
//! Logs are printed only when `TEST_LOG` is set (`TEST_LOG=1 cargo test -p server --test api`).

use std::sync::{Arc, LazyLock};
use std::time::Duration;

use reqwest::{Response, StatusCode};
use serde_json::{Value, json};
use server::config::{AnswerRules, Settings};
use server::db::{DatabaseSettings, Synchronous};
use server::startup::Application;
use sqlx::{PgPool, SqlitePool};
use tempfile::TempDir;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

pub const ADMIN_TOKEN: &str = "adm_test-admin-token-0123456789abcdef";

static TRACING: LazyLock<()> = LazyLock::new(|| {
    if std::env::var_os("TEST_LOG").is_some() {
        server::telemetry::init("info,sqlx=warn", std::io::stdout, true);
    } else {
        server::telemetry::init("off", std::io::sink, false);
    }
});

/// The PostgreSQL cluster to test against, if there is one (see the module doc).
pub fn postgres_url() -> Option<String> {
    match std::env::var("RLHF_TEST_POSTGRES_URL") {
        Ok(url) if !url.is_empty() => Some(url),
        _ if std::env::var("CI").is_ok_and(|ci| ci == "true") => panic!(
            "RLHF_TEST_POSTGRES_URL is not set, and CI runs the PostgreSQL tests: run \
             `eval \"$(bash scripts/start_postgres.sh)\"` first (scripts/test.sh does)"
        ),
        _ => {
            eprintln!(
                "skipped: RLHF_TEST_POSTGRES_URL is not set (eval \"$(bash \
                 scripts/start_postgres.sh)\" starts a cluster for these tests)"
            );
            None
        }
    }
}

/// A fresh schema on the test cluster, and the URL whose connections work in it (its
/// `search_path`); dropped by [`PgSchema::drop`] (the throwaway cluster takes the rest).
#[derive(Debug, Clone)]
pub struct PgSchema {
    /// The cluster's URL, as given.
    pub admin_url: String,
    pub name: String,
    /// `admin_url` with `options=-csearch_path=NAME`.
    pub url: String,
}

impl PgSchema {
    /// `None` (after saying so) when there is no cluster to test against.
    pub async fn new() -> Option<PgSchema> {
        let admin_url = postgres_url()?;
        let mut bytes = [0u8; 8];
        getrandom::fill(&mut bytes).expect("random bytes");
        let name = format!(
            "rlhf_test_{}",
            bytes.iter().map(|b| format!("{b:02x}")).collect::<String>()
        );
        let admin = PgPool::connect(&admin_url)
            .await
            .unwrap_or_else(|err| panic!("connecting to {admin_url}: {err}"));
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE SCHEMA {name}")))
            .execute(&admin)
            .await
            .expect("create the test's schema");
        admin.close().await;
        let separator = if admin_url.contains('?') { '&' } else { '?' };
        let url = format!("{admin_url}{separator}options=-csearch_path%3D{name}");
        Some(PgSchema {
            admin_url,
            name,
            url,
        })
    }

    pub fn settings(&self) -> DatabaseSettings {
        DatabaseSettings {
            url: self.url.clone(),
            synchronous: Synchronous::Normal,
            readers: 4,
        }
    }

    pub async fn pool(&self) -> PgPool {
        sqlx::postgres::PgPoolOptions::new()
            .max_connections(4)
            .connect(&self.url)
            .await
            .expect("connect in the test's schema")
    }

    pub async fn drop(self) {
        let admin = PgPool::connect(&self.admin_url).await.expect("connect");
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!(
            "DROP SCHEMA {} CASCADE",
            self.name
        )))
        .execute(&admin)
        .await
        .expect("drop the test's schema");
        admin.close().await;
    }
}

/// Which backend a test's app serves from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Store {
    Sqlite,
    Postgres,
}

/// For each `async fn name(store: Store)` named, a test `sqlite::name` and a test
/// `postgres::name` (skipped, saying so, without a cluster; see the module doc).
macro_rules! on_both_backends {
    // Tests of many requests at once: on a runtime of four threads.
    (multi_thread: $($test:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
                async fn $test() {
                    super::$test($crate::helpers::Store::Sqlite).await;
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
                async fn $test() {
                    if $crate::helpers::postgres_url().is_none() {
                        return;
                    }
                    super::$test($crate::helpers::Store::Postgres).await;
                }
            )*
        }
    };
    ($($test:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test]
                async fn $test() {
                    super::$test($crate::helpers::Store::Sqlite).await;
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test]
                async fn $test() {
                    if $crate::helpers::postgres_url().is_none() {
                        return;
                    }
                    super::$test($crate::helpers::Store::Postgres).await;
                }
            )*
        }
    };
}

/// A running application and what a test needs to talk to it.
pub struct TestApp {
    pub address: String,
    pub client: reqwest::Client,
    /// Holds the database file; dropped last.
    pub dir: Arc<TempDir>,
    pub settings: Settings,
    shutdown: Option<oneshot::Sender<()>>,
    handle: Option<JoinHandle<anyhow::Result<()>>>,
}

/// Settings for a fresh app in `dir`.
pub fn test_settings(dir: &TempDir) -> Settings {
    Settings {
        bind: "127.0.0.1:0".parse().expect("loopback address"),
        database: DatabaseSettings {
            url: format!("sqlite://{}", dir.path().join("test.db").display()),
            synchronous: Synchronous::Normal,
            readers: 4,
        },
        lease: Duration::from_secs(120),
        admin_token: Some(ADMIN_TOKEN.to_owned()),
        max_body_bytes: 4 * 1024 * 1024,
        web_dir: None,
        request_timeout: Duration::from_secs(30),
        check_every: 10,
        connections: server::serve::ConnectionLimits::default(),
        // The page sends an answer at once, shows no onboarding, and every pair is shown as
        // posted (so that a test's "left" is the posted left clip); tests of the undo window,
        // the onboarding and the sides (sides.rs) set their own.
        answers: AnswerRules {
            undo: Duration::ZERO,
            swap_sides: false,
            onboarding: false,
            ..AnswerRules::default()
        },
    }
}

pub async fn spawn_app() -> TestApp {
    spawn_app_with(|_| {}).await
}

/// Spawn with settings adjusted by `configure` (a short lease, a small body limit, ...).
pub async fn spawn_app_with(configure: impl FnOnce(&mut Settings)) -> TestApp {
    spawn_app_on_with(Store::Sqlite, configure).await
}

/// A fresh app on `store`.
pub async fn spawn_app_on(store: Store) -> TestApp {
    spawn_app_on_with(store, |_| {}).await
}

/// A fresh app on `store`, with settings adjusted by `configure`.
pub async fn spawn_app_on_with(store: Store, configure: impl FnOnce(&mut Settings)) -> TestApp {
    let dir = Arc::new(tempfile::tempdir().expect("temp dir"));
    let mut settings = test_settings(&dir);
    if store == Store::Postgres {
        let schema = PgSchema::new()
            .await
            .expect("a PostgreSQL cluster (RLHF_TEST_POSTGRES_URL)");
        settings.database = schema.settings();
    }
    configure(&mut settings);
    start(dir, settings).await
}

/// Another app on the same store as `app` (a second replica, on PostgreSQL), with `app`'s
/// settings.
pub async fn spawn_replica(app: &TestApp) -> TestApp {
    start(app.dir.clone(), app.settings.clone()).await
}

async fn start(dir: Arc<TempDir>, settings: Settings) -> TestApp {
    LazyLock::force(&TRACING);
    let app = Application::build(settings.clone())
        .await
        .expect("the app builds");
    let address = format!("http://127.0.0.1:{}", app.port().expect("bound port"));
    let (tx, rx) = oneshot::channel::<()>();
    let handle = tokio::spawn(app.run_until(async {
        let _ = rx.await;
    }));
    TestApp {
        address,
        client: reqwest::Client::new(),
        dir,
        settings,
        shutdown: Some(tx),
        handle: Some(handle),
    }
}

impl TestApp {
    /// Shut down gracefully and wait until the store is closed.
    pub async fn stop(mut self) -> (Arc<TempDir>, Settings) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(handle) = self.handle.take() {
            handle
                .await
                .expect("server task")
                .expect("server ran cleanly");
        }
        (self.dir.clone(), self.settings.clone())
    }

    /// Stop, then start a new app on the same database file.
    pub async fn restart(self) -> TestApp {
        let (dir, settings) = self.stop().await;
        start(dir, settings).await
    }

    /// Whether this app serves from PostgreSQL.
    pub fn on_postgres(&self) -> bool {
        server::db::Backend::parse(&self.settings.database.url)
            .is_ok_and(|backend| matches!(backend, server::db::Backend::Postgres(_)))
    }

    /// A direct connection to the PostgreSQL schema, for checking what was (not) written.
    pub async fn pg(&self) -> PgPool {
        sqlx::postgres::PgPoolOptions::new()
            .max_connections(2)
            .connect(&self.settings.database.url)
            .await
            .expect("connect to the test schema")
    }

    /// A direct connection to the database file, for checking what was (not) written.
    pub async fn db(&self) -> SqlitePool {
        SqlitePool::connect(&self.settings.database.url)
            .await
            .expect("open the test database")
    }

    pub async fn count(&self, table: &str) -> i64 {
        let sql = match table {
            "labellers" => "SELECT COUNT(*) FROM labellers",
            "runs" => "SELECT COUNT(*) FROM runs",
            "queries" => "SELECT COUNT(*) FROM queries",
            "labels" => "SELECT COUNT(*) FROM labels",
            "leases" => "SELECT COUNT(*) FROM leases",
            "query_clips" => "SELECT COUNT(*) FROM query_clips",
            other => panic!("no count for {other}"),
        };
        if self.on_postgres() {
            let pool = self.pg().await;
            let n = sqlx::query_scalar(sql)
                .fetch_one(&pool)
                .await
                .expect("count");
            pool.close().await;
            return n;
        }
        let pool = self.db().await;
        let n = sqlx::query_scalar(sql)
            .fetch_one(&pool)
            .await
            .expect("count");
        pool.close().await;
        n
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.address)
    }

    pub async fn get(&self, path: &str, token: Option<&str>) -> Response {
        let mut req = self.client.get(self.url(path));
        if let Some(token) = token {
            req = req.bearer_auth(token);
        }
        req.send().await.expect("request sent")
    }

    pub async fn post(&self, path: &str, token: Option<&str>, body: &Value) -> Response {
        let mut req = self.client.post(self.url(path)).json(body);
        if let Some(token) = token {
            req = req.bearer_auth(token);
        }
        req.send().await.expect("request sent")
    }

    /// POST a raw body declared as JSON.
    pub async fn post_raw(&self, path: &str, token: Option<&str>, body: String) -> Response {
        let mut req = self
            .client
            .post(self.url(path))
            .header("content-type", "application/json")
            .body(body);
        if let Some(token) = token {
            req = req.bearer_auth(token);
        }
        req.send().await.expect("request sent")
    }

    pub async fn create_run(&self, name: &str) -> i64 {
        let response = self
            .post(
                "/api/v1/runs",
                Some(ADMIN_TOKEN),
                &json!({"name": name, "env": "Pendulum-v1", "config": {"seed": 1}}),
            )
            .await;
        assert_eq!(response.status(), StatusCode::CREATED);
        response.json::<wire::Run>().await.expect("a run").id
    }

    /// A new labeller's token.
    pub async fn create_labeller(&self, name: &str) -> String {
        let response = self
            .post(
                "/api/v1/labellers",
                Some(ADMIN_TOKEN),
                &json!({"name": name}),
            )
            .await;
        assert_eq!(response.status(), StatusCode::CREATED);
        let created: wire::CreatedLabeller = response.json().await.expect("a labeller");
        created.token
    }

    pub async fn post_queries(&self, run_id: i64, queries: Vec<Value>) -> Response {
        self.post(
            &format!("/api/v1/runs/{run_id}/queries"),
            Some(ADMIN_TOKEN),
            &json!({ "queries": queries }),
        )
        .await
    }

    /// Post and return the ids, asserting success.
    pub async fn add_queries(&self, run_id: i64, queries: Vec<Value>) -> Vec<i64> {
        let response = self.post_queries(run_id, queries).await;
        assert!(response.status().is_success(), "{}", response.status());
        response.json::<wire::QueryIds>().await.expect("ids").ids
    }

    /// `PATCH /api/v1/runs/{run_id}` with `body`, as `token`.
    pub async fn patch_run(&self, run_id: i64, token: Option<&str>, body: &Value) -> Response {
        let mut req = self
            .client
            .patch(self.url(&format!("/api/v1/runs/{run_id}")))
            .json(body);
        if let Some(token) = token {
            req = req.bearer_auth(token);
        }
        req.send().await.expect("request sent")
    }

    /// Set run `run_id`'s status with the admin token; the run as returned.
    pub async fn set_status(&self, run_id: i64, status: &str) -> wire::Run {
        let response = self
            .patch_run(run_id, Some(ADMIN_TOKEN), &json!({ "status": status }))
            .await;
        assert_eq!(response.status(), StatusCode::OK, "PATCH run {run_id}");
        response.json().await.expect("run")
    }

    pub async fn next(&self, token: &str) -> Response {
        self.get("/api/v1/queries/next", Some(token)).await
    }

    /// The id of the query leased to `token`, or `None` on 204.
    pub async fn next_id(&self, token: &str) -> Option<i64> {
        let response = self.next(token).await;
        match response.status() {
            StatusCode::OK => Some(
                response
                    .json::<wire::NextQuery>()
                    .await
                    .expect("a query")
                    .query_id,
            ),
            StatusCode::NO_CONTENT => None,
            other => panic!("next: unexpected {other}"),
        }
    }

    pub async fn answer(&self, token: &str, query_id: i64, choice: &str) -> Response {
        self.post(
            &format!("/api/v1/queries/{query_id}/answer"),
            Some(token),
            &json!({ "choice": choice }),
        )
        .await
    }

    pub async fn preferences(&self, run_id: i64, after: i64) -> wire::PreferencesPage {
        let response = self
            .get(
                &format!("/api/v1/runs/{run_id}/preferences?after={after}"),
                Some(ADMIN_TOKEN),
            )
            .await;
        assert_eq!(response.status(), StatusCode::OK);
        response.json().await.expect("a page")
    }

    pub async fn runs(&self) -> Vec<wire::Run> {
        let response = self.get("/api/v1/runs", Some(ADMIN_TOKEN)).await;
        assert_eq!(response.status(), StatusCode::OK);
        response.json::<wire::RunList>().await.expect("runs").runs
    }
}

/// A valid Pendulum-v1 clip of `steps` steps.
pub fn clip(steps: usize) -> Value {
    clip_marked(steps, 0.5)
}

/// A valid Pendulum-v1 clip of `steps` steps whose angular velocity reads `mark` throughout
/// (clips with different marks are different clips).
pub fn clip_marked(steps: usize, mark: f64) -> Value {
    let observations: Vec<[f64; 3]> = (0..=steps)
        .map(|t| {
            let theta = 0.1 * t as f64;
            [theta.cos(), theta.sin(), mark]
        })
        .collect();
    let actions: Vec<[f64; 1]> = (0..steps).map(|t| [(t as f64 * 0.3).sin()]).collect();
    json!({"env": "Pendulum-v1", "fps": 30, "observations": observations, "actions": actions})
}

/// A query with `client_id`, needing `labels` labels. Its pair is its own: queries with
/// different `client_id`s are not duplicates of one another.
pub fn query(client_id: &str, labels: u8) -> Value {
    let mark = client_id
        .bytes()
        .fold(0.5, |acc: f64, b| acc * 1.01 + f64::from(b) * 1e-3);
    json!({"client_id": client_id, "left": clip_marked(10, mark), "right": clip(12),
           "labels_required": labels})
}

/// The error code of an error response.
pub async fn error_code(response: Response) -> String {
    let body: wire::ErrorBody = response.json().await.expect("our error shape");
    body.error.code
}

/// Start an app on an existing folder with the given settings (after [`TestApp::stop`]).
pub async fn restart_with(dir: Arc<TempDir>, settings: Settings) -> TestApp {
    start(dir, settings).await
}

impl TestApp {
    /// The status of an admin GET.
    pub async fn get_owned(&self, path: String) -> StatusCode {
        self.get(&path, Some(ADMIN_TOKEN)).await.status()
    }
}
