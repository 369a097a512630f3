//! `train --server` when the labelling server misbehaves (docs/PIPELINE.md, "Survives the
//! server going away"):
//!
//! - something else answers at the address, 200 with an HTML page: the trainer stops at once
//!   with an error naming the endpoint and the start of the body, rather than retrying forever;
//! - the server restarts on a fresh database mid-run, on the same port: the trainer creates its
//!   run again, records the new id in `server.json` and re-posts the queries not answered yet;
//!   the run ends with all its labels, and no answered query is asked again.
//!
//! The real server runs in-process (a runtime thread per start, 127.0.0.1; `common::Server`);
//! the fake one is a few lines over a `TcpListener`.

mod common;

use common::{ADMIN, Server};
use std::collections::HashSet;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use trainer::labels::bot::{self as label_bot, BotArgs};
use trainer::labels::teacher::Teacher;

/// How long a leased query stays leased: short, so a bot that stops frees its queries soon.
const LEASE: Duration = Duration::from_secs(5);

/// The trainer's flags: every query asked up front (`--initial-queries` = `--max-queries`),
/// so the run cannot start PPO before all of them are answered, then a tiny PPO budget.
fn trainer(base: &str, out: &Path, queries: &str) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_trainer"));
    cmd.args([
        "train",
        "--reward",
        "learned",
        "--seed",
        "5",
        "--ent-coef",
        "0.05",
    ])
    .args(["--total-steps", "2048", "--max-queries", queries])
    .args(["--initial-queries", queries, "--steps-per-query", "1000"])
    .args(["--reward-updates-every", "1000", "--eval-every", "0"])
    .args(["--final-eval-episodes", "1", "--checkpoint-every", "0"])
    .args([
        "--sync-reward",
        "--poll-seconds",
        "0.1",
        "--no-push-metrics",
    ])
    .args(["--server", base, "--admin-token", ADMIN])
    .arg("--out")
    .arg(out)
    .env("RUST_LOG", "warn")
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    cmd
}

/// A child that is killed when dropped, so a failing test leaves nothing running.
struct Killed(Option<Child>);

impl Killed {
    /// Waits for the exit, killing the child after `limit`; returns its output and wall time.
    fn wait(mut self, limit: Duration) -> (Output, Duration) {
        let mut child = self.0.take().expect("waited once");
        let start = Instant::now();
        while child.try_wait().expect("try_wait").is_none() && start.elapsed() < limit {
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = child.kill();
        (child.wait_with_output().expect("output"), start.elapsed())
    }
}

impl Drop for Killed {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// An HTTP server that is not the labelling API: runs and queries are accepted as the API would
/// (so the trainer gets going), but `what` answers 200 with a sign-in page.
fn fake_server(html_on: &'static str) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
    let base = format!("http://{}", listener.local_addr().unwrap());
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            let mut reader = BufReader::new(stream);
            let mut request = String::new();
            let mut length = 0usize;
            loop {
                let mut line = String::new();
                if reader.read_line(&mut line).unwrap_or(0) == 0 || line == "\r\n" {
                    break;
                }
                if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                    length = v.trim().parse().unwrap_or(0);
                }
                if request.is_empty() {
                    request = line;
                }
            }
            let mut body = vec![0; length];
            let _ = reader.read_exact(&mut body);
            let (status, kind, body) = if request.contains(html_on) {
                (
                    "200 OK",
                    "text/html",
                    "<!DOCTYPE html><html><head><title>Sign in</title></head>\
                     <body><form>proxy login</form></body></html>"
                        .to_string(),
                )
            } else if request.starts_with("POST /api/v1/runs ") {
                let run = wire::Run {
                    id: 7,
                    name: "run".into(),
                    env: "Pendulum-v1".into(),
                    config: None,
                    created_at: "2026-12-13T00:00:00Z".into(),
                    status: wire::RunStatus::Active,
                    quota: None,
                    completion_code: None,
                    budget: None,
                    counts: wire::QueryCounts::default(),
                };
                (
                    "201 Created",
                    "application/json",
                    serde_json::to_string(&run).unwrap(),
                )
            } else if request.starts_with("POST /api/v1/runs/7/queries ") {
                ("201 Created", "application/json", r#"{"ids":[]}"#.into())
            } else {
                ("404 Not Found", "text/plain", String::new())
            };
            let mut stream = reader.into_inner();
            let _ = write!(
                stream,
                "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\n\
                 Connection: close\r\n\r\n{body}",
                body.len()
            );
        }
    });
    base
}

#[test]
fn a_server_answering_html_stops_the_trainer_naming_the_endpoint() {
    for (html_on, endpoint) in [
        ("/preferences?", "GET /api/v1/runs/7/preferences"),
        ("POST /api/v1/runs ", "POST /api/v1/runs"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let base = fake_server(html_on);
        let child = trainer(&base, &dir.path().join("run"), "4")
            .spawn()
            .expect("trainer");
        let (out, took) = Killed(Some(child)).wait(Duration::from_secs(60));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{endpoint}: {stderr}");
        assert!(took < Duration::from_secs(20), "{endpoint}: took {took:?}");
        let error = stderr
            .lines()
            .find(|l| l.starts_with("error:"))
            .unwrap_or_else(|| panic!("{endpoint}: no error line in {stderr}"));
        assert!(error.contains(endpoint), "{error}");
        assert!(error.contains("200 OK"), "{error}");
        assert!(error.contains("<!DOCTYPE html>"), "{error}");
        assert!(!stderr.contains("is unavailable"), "retried: {stderr}");
    }
}

/// What these tests ask of the server beyond [`common::Server`]'s admin calls.
impl Server {
    /// A label-bot answering as the oracle, `max` answers at most (0: until stopped).
    fn bot(&self, name: &str, max: usize, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<usize> {
        let token = self.post("/api/v1/labellers", serde_json::json!({ "name": name }))["token"]
            .as_str()
            .unwrap()
            .to_string();
        let args = BotArgs {
            server: self.base.clone(),
            token,
            teacher: Teacher::oracle(),
            seed: 1,
            max_answers: max,
            exit_when_idle: 0.0,
            poll_seconds: 0.05,
        };
        std::thread::spawn(move || label_bot::run_until(&args, &stop).expect("bot").answered)
    }

    /// The client_ids of the run's answered queries.
    fn answered(&self, run: i64) -> HashSet<String> {
        let page = self.get(&format!(
            "/api/v1/runs/{run}/preferences?after=0&limit=1000"
        ));
        page["preferences"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["client_id"].as_str().unwrap().to_string())
            .collect()
    }

    fn runs(&self) -> Vec<serde_json::Value> {
        self.get("/api/v1/runs")["runs"].as_array().unwrap().clone()
    }
}

#[test]
fn a_server_that_lost_its_database_gets_the_run_again() {
    const QUERIES: usize = 20;
    const BEFORE: usize = 8;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let first = Server::start(&dir.path().join("first.db"), 0, LEASE);
    // Another run first, so the trainer's id (2) differs from the one it gets on a fresh file (1).
    first.post(
        "/api/v1/runs",
        serde_json::json!({"name": "other", "env": "Pendulum-v1"}),
    );
    let child = trainer(&first.base, &out, &QUERIES.to_string())
        .spawn()
        .expect("trainer");
    let child = Killed(Some(child));

    // BEFORE answers on the first database, then time for the trainer to poll them.
    let stop = Arc::new(AtomicBool::new(false));
    assert_eq!(
        first.bot("bot-1", BEFORE, stop.clone()).join().unwrap(),
        BEFORE
    );
    let old_id = first
        .runs()
        .iter()
        .find(|r| r["name"] == "run")
        .expect("the trainer's run")["id"]
        .as_i64()
        .unwrap();
    assert_eq!(old_id, 2);
    let before = first.answered(old_id);
    assert_eq!(before.len(), BEFORE);
    std::thread::sleep(Duration::from_secs(2));

    // The server comes back on the same port with an empty database.
    let port = first.port();
    first.stop();
    let second = Server::start(&dir.path().join("second.db"), port, LEASE);
    let bot = second.bot("bot-2", 0, stop.clone());
    let (output, took) = child.wait(Duration::from_secs(240));
    stop.store(true, Ordering::Relaxed);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "took {took:?}: {stderr}");
    bot.join().unwrap();

    // Every query answered once, and only once, across the two runs.
    let prefs: Vec<u64> = std::fs::read_to_string(out.join("preferences.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["id"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(prefs.len(), QUERIES, "{prefs:?}");
    assert_eq!(
        prefs.iter().collect::<HashSet<_>>().len(),
        QUERIES,
        "{prefs:?}"
    );

    let runs = second.runs();
    assert_eq!(runs.len(), 1, "{runs:?}");
    let new_id = runs[0]["id"].as_i64().unwrap();
    assert_eq!(runs[0]["name"], "run");
    let server_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("server.json")).unwrap()).unwrap();
    assert_eq!(server_json["run_id"], new_id, "{server_json}");
    assert_eq!(server_json["previous_run_ids"], serde_json::json!([old_id]));

    // The new run holds exactly the queries the first one had not answered.
    let counts = &runs[0]["counts"];
    let total: u64 = ["pending", "leased", "complete", "discarded"]
        .iter()
        .map(|k| counts[k].as_u64().unwrap())
        .sum();
    assert_eq!(total as usize, QUERIES - BEFORE, "{counts}");
    let after = second.answered(new_id);
    assert!(
        after.is_disjoint(&before),
        "asked again: {:?}",
        after.intersection(&before)
    );
    assert_eq!(after.len() + before.len(), QUERIES);
    assert!(stderr.contains("no longer has run 2"), "{stderr}");

    // The clips were posted to play for --clip-seconds (1.75 s: 26 frames at 14.9 fps, not
    // Pendulum's 30), also when posted again; the run folder keeps the trainer's own.
    let export = reqwest::blocking::Client::new()
        .get(format!("{}/api/v1/runs/{new_id}/export", second.base))
        .bearer_auth(ADMIN)
        .send()
        .and_then(|r| r.text())
        .expect("export");
    let mut exported = 0;
    for line in export.lines() {
        let preference: wire::ExportedPreference = serde_json::from_str(line).unwrap();
        for clip in [&preference.left, &preference.right] {
            assert_eq!(clip.observations.len(), 26);
            assert!((clip.fps - 26.0 / 1.75).abs() < 1e-9, "{}", clip.fps);
        }
        exported += 1;
    }
    assert_eq!(exported, QUERIES - BEFORE);
    for line in std::fs::read_to_string(out.join("queries.jsonl"))
        .unwrap()
        .lines()
    {
        let asked: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(asked["left"]["fps"], 30.0, "{line}");
    }
    second.stop();
}
