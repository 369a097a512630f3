//! What the tests that talk to a labelling server share: the real server, run in-process on
//! its own runtime thread on 127.0.0.1 with a SQLite file, and its admin API.
//!
//! Each test binary that says `mod common;` compiles this file; not every one uses every item.
#![allow(dead_code)]

use std::path::Path;
use std::time::Duration;

/// The servers' admin token.
pub const ADMIN: &str = "adm_trainer-tests-token-0123456789";

/// The labelling server on its own runtime thread, until [`Server::stop`].
pub struct Server {
    pub base: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Serves the database file `db` on 127.0.0.1:`port` (0: any free port); a leased query
    /// goes back to the queue after `lease`.
    pub fn start(db: &Path, port: u16, lease: Duration) -> Self {
        let settings = server::config::Settings {
            bind: format!("127.0.0.1:{port}").parse().unwrap(),
            database: server::db::DatabaseSettings {
                url: format!("sqlite://{}", db.display()),
                synchronous: server::db::Synchronous::Normal,
                readers: 2,
            },
            lease,
            admin_token: Some(ADMIN.to_string()),
            max_body_bytes: 4 * 1024 * 1024,
            web_dir: None,
            request_timeout: Duration::from_secs(30),
            check_every: 10,
            connections: server::serve::ConnectionLimits::default(),
            answers: server::config::AnswerRules::default(),
        };
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Runtime::new().unwrap();
            rt.block_on(async move {
                let app = server::startup::Application::build(settings).await.unwrap();
                addr_tx
                    .send(format!("http://127.0.0.1:{}", app.port().unwrap()))
                    .unwrap();
                app.run_until(async {
                    let _ = stop_rx.await;
                })
                .await
                .unwrap();
            });
        });
        let base = addr_rx.recv().expect("the server started");
        Self {
            base,
            stop: Some(stop),
            thread: Some(thread),
        }
    }

    pub fn port(&self) -> u16 {
        self.base.rsplit(':').next().unwrap().parse().unwrap()
    }

    /// An admin request to `path`; panics unless it succeeds.
    pub fn admin(
        &self,
        method: reqwest::Method,
        path: &str,
        body: serde_json::Value,
    ) -> serde_json::Value {
        let r = reqwest::blocking::Client::new()
            .request(method, format!("{}{path}", self.base))
            .bearer_auth(ADMIN)
            .json(&body)
            .send()
            .unwrap();
        assert!(r.status().is_success(), "{path}: {}", r.status());
        r.json().unwrap()
    }

    pub fn post(&self, path: &str, body: serde_json::Value) -> serde_json::Value {
        self.admin(reqwest::Method::POST, path, body)
    }

    pub fn get(&self, path: &str) -> serde_json::Value {
        self.admin(reqwest::Method::GET, path, serde_json::json!({}))
    }

    /// Stops the server and waits for its thread.
    pub fn stop(mut self) {
        let _ = self.stop.take().unwrap().send(());
        self.thread
            .take()
            .unwrap()
            .join()
            .expect("the server stopped");
    }
}
