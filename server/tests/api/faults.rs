//! A store that stops taking writes (issue 18, item 5 and its faults): `/readyz` says so, writes
//! are 503 naming why, reads go on, nothing acknowledged is lost, and a store that refuses
//! writes at start-up stops the server there.
//!
//! The read-only file and the full disk are made in a user and mount namespace of the server
//! binary's own (`unshare -rm`: a bind mount, a small tmpfs), which needs no root; where user
//! namespaces are off, those two tests say so on stderr and pass without running.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::{ADMIN_TOKEN, error_code, query, spawn_app};

/// A fresh server is ready (a probe write commits through the writer thread); once its database
/// file is deleted, or replaced by another, it is not: `/readyz` and every write are 503
/// `database_replaced` (SQLite would go on writing to the deleted file, and the answers would
/// be gone at the next start), while `/healthz` still answers. Before, there was no `/readyz`.
#[tokio::test]
async fn readyz_is_503_and_writes_are_refused_once_the_database_file_is_deleted_or_replaced() {
    for replace in [false, true] {
        let app = spawn_app().await;
        let ready = app.get("/readyz", None).await;
        assert_eq!(ready.status(), StatusCode::OK);
        let run = app.create_run("r").await;
        let token = app.create_labeller("ada").await;
        let ids = app
            .add_queries(run, vec![query("a", 1), query("b", 1)])
            .await;
        assert_eq!(app.next_id(&token).await, Some(ids[0]));

        let file = app.dir.path().join("test.db");
        if replace {
            std::fs::copy(&file, app.dir.path().join("copy.db")).expect("copy");
            std::fs::rename(app.dir.path().join("copy.db"), &file).expect("replace");
        } else {
            std::fs::remove_file(&file).expect("delete");
        }
        let ready = app.get("/readyz", None).await;
        assert_eq!(ready.status(), StatusCode::SERVICE_UNAVAILABLE, "{replace}");
        assert_eq!(error_code(ready).await, "database_replaced");
        let answer = app.answer(&token, ids[0], "left").await;
        assert_eq!(answer.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert!(answer.headers().contains_key("retry-after"));
        assert_eq!(error_code(answer).await, "database_replaced");
        let next = app.next(&token).await;
        assert_eq!(next.status(), StatusCode::SERVICE_UNAVAILABLE);
        let post = app.post_queries(run, vec![query("c", 1)]).await;
        assert_eq!(post.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(error_code(post).await, "database_replaced");
        assert_eq!(app.get("/healthz", None).await.status(), StatusCode::OK);
    }
}

/// `unshare -rm true` works: user and mount namespaces are on.
fn namespaces_available() -> bool {
    let works = Command::new("unshare")
        .args(["-rm", "true"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|status| status.success());
    if !works {
        eprintln!("skipped: no user namespaces here (unshare -rm true fails)");
    }
    works
}

/// The server binary on `dir/rlhf.db`, run by `sh -c` inside a user and mount namespace of its
/// own after `mounts` (shell commands), its stdout piped and its stderr in `dir/stderr.log`.
/// The shell prints its pid, then becomes the server (`exec`), so the pid is the server's.
/// With `admin_token`, the test's admin token is given (and stored: a write); without, the
/// stored one is kept.
fn sandboxed(dir: &Path, mounts: &str, admin_token: bool) -> Command {
    let script = format!(
        "set -e; {mounts}; echo \"pid $$\"; exec \"$0\" serve --bind 127.0.0.1:0 \
         --database-url sqlite://{}/rlhf.db",
        dir.display()
    );
    let mut command = Command::new("unshare");
    command
        .args(["-rm", "sh", "-c", &script, env!("CARGO_BIN_EXE_server")])
        .current_dir(dir)
        .env("RUST_LOG", "info")
        .env("RUST_BACKTRACE", "0")
        // Every pair shown as posted, so that an answer's "left" is the stored one.
        .env("RLHF_SWAP_SIDES", "false")
        .env_remove("RLHF_ADMIN_TOKEN")
        .env_remove("RLHF_DATABASE_URL")
        .env_remove("RLHF_ADMIN_TOKEN_FILE")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.join("stderr.log")).expect("a log file"));
    if admin_token {
        command.env("RLHF_ADMIN_TOKEN", ADMIN_TOKEN);
    }
    command
}

/// A sandboxed server that printed its pid and address.
struct Sandboxed {
    child: Child,
    pid: u32,
    address: String,
}

impl Sandboxed {
    /// Start it and wait for `listening on`; `Err(its log)` if it exited instead.
    fn start(dir: &Path, mounts: &str, admin_token: bool) -> Result<Sandboxed, String> {
        let mut child = sandboxed(dir, mounts, admin_token)
            .spawn()
            .expect("unshare runs");
        let stdout = child.stdout.take().expect("piped stdout");
        let mut pid = None;
        let mut address = None;
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if let Some(p) = line.strip_prefix("pid ") {
                pid = p.parse().ok();
            }
            if let Some(a) = line.strip_prefix("listening on ") {
                address = Some(a.to_owned());
                break;
            }
        }
        match (pid, address) {
            (Some(pid), Some(address)) => Ok(Sandboxed {
                child,
                pid,
                address,
            }),
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                Err(std::fs::read_to_string(dir.join("stderr.log")).unwrap_or_default())
            }
        }
    }

    /// `path` (absolute) as the server sees it, through its own mounts.
    fn inside(&self, path: &Path) -> PathBuf {
        Path::new(&format!("/proc/{}/root", self.pid)).join(path.strip_prefix("/").expect("abs"))
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.address)
    }
}

impl Drop for Sandboxed {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A database whose file refuses writes (bind-mounted read-only) stops the server at start-up
/// with a line saying so. Before, it served: `/healthz` 200, every write a 500.
#[test]
fn a_database_that_refuses_writes_stops_the_server_at_start_up() {
    if !namespaces_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("rlhf.db");
    // A first start creates and migrates the database; it is killed once it serves.
    drop(Sandboxed::start(dir.path(), "true", true).expect("the first start serves"));
    let read_only = format!(
        "mount --bind {f} {f}; mount -o remount,bind,ro {f}",
        f = file.display()
    );
    let started = Instant::now();
    // Without an admin token nothing else writes at start-up (the stored one is kept).
    match Sandboxed::start(dir.path(), &read_only, false) {
        Ok(_) => panic!("the server started on a read-only database"),
        Err(log) => {
            assert!(log.contains("does not take writes"), "{log}");
            assert!(log.contains("read-only"), "{log}");
        }
    }
    assert!(started.elapsed() < Duration::from_secs(20));
}

/// A burst of answers on a disk that fills up (the database on a 16 MiB tmpfs, then a file
/// taking the rest): writes that find no room are 503 `disk_full` with `Retry-After`, reads go
/// on, and once the file is removed the same labeller finishes the run; every answer that got
/// its 201 is among the run's preferences with its choice. Before, a full disk was a 500.
#[tokio::test]
async fn a_full_disk_refuses_writes_with_503_keeps_reads_and_loses_no_acknowledged_answer() {
    if !namespaces_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let disk = dir.path().join("disk");
    std::fs::create_dir(&disk).expect("mount point");
    let server = Sandboxed::start(
        &disk,
        &format!("mount -t tmpfs -o size=16m tmpfs {}", disk.display()),
        true,
    )
    .expect("the server starts on the tmpfs");
    let client = reqwest::Client::new();
    let admin = |request: reqwest::RequestBuilder| request.bearer_auth(ADMIN_TOKEN);
    let run: wire::Run = admin(client.post(server.url("/api/v1/runs")))
        .json(&json!({"name": "full", "env": "Pendulum-v1", "config": {}}))
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("a run");
    let labeller: wire::CreatedLabeller = admin(client.post(server.url("/api/v1/labellers")))
        .json(&json!({"name": "ada"}))
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("a labeller");
    let queries = 300;
    for batch in 0..queries / 30 {
        let posted = admin(client.post(server.url(&format!("/api/v1/runs/{}/queries", run.id))))
            .json(&json!({"queries": (0..30)
                .map(|i| query(&format!("q{batch}-{i}"), 1))
                .collect::<Vec<_>>()}))
            .send()
            .await
            .expect("sent");
        assert_eq!(posted.status(), StatusCode::CREATED);
    }

    // Fill the file system, as the server sees it.
    let filler = server.inside(&disk.join("filler"));
    {
        use std::io::Write;
        let mut file = std::fs::File::create(&filler).expect("the filler");
        let chunk = vec![0u8; 64 * 1024];
        while file.write_all(&chunk).is_ok() {}
        let _ = file.sync_all();
    }

    let mut acknowledged = std::collections::HashMap::new();
    let mut refused = 0;
    let mut pending: Option<(i64, &str)> = None;
    let started = Instant::now();
    loop {
        assert!(
            started.elapsed() < Duration::from_secs(90),
            "the run never finished: {} answers, {refused} refused",
            acknowledged.len()
        );
        if refused >= 3 && filler.exists() {
            // Reads go on while writes are refused; then the space comes back.
            let runs = admin(client.get(server.url("/api/v1/runs")))
                .send()
                .await
                .expect("sent");
            assert_eq!(runs.status(), StatusCode::OK);
            let page = admin(
                client.get(server.url(&format!("/api/v1/runs/{}/preferences?after=0", run.id))),
            )
            .send()
            .await
            .expect("sent");
            assert_eq!(page.status(), StatusCode::OK);
            std::fs::remove_file(&filler).expect("free the space");
        }
        let (query_id, choice) = match pending {
            Some(pair) => pair,
            None => {
                let next = client
                    .get(server.url("/api/v1/queries/next"))
                    .bearer_auth(&labeller.token)
                    .send()
                    .await
                    .expect("sent");
                match next.status() {
                    StatusCode::NO_CONTENT => break,
                    StatusCode::OK => {
                        let leased: wire::NextQuery = next.json().await.expect("a query");
                        let choice = if leased.query_id % 2 == 0 {
                            "left"
                        } else {
                            "right"
                        };
                        (leased.query_id, choice)
                    }
                    StatusCode::SERVICE_UNAVAILABLE => {
                        assert_eq!(error_code(next).await, "disk_full");
                        refused += 1;
                        continue;
                    }
                    other => panic!("next: {other}: {}", next.text().await.unwrap_or_default()),
                }
            }
        };
        let answer = client
            .post(server.url(&format!("/api/v1/queries/{query_id}/answer")))
            .bearer_auth(&labeller.token)
            .json(&json!({ "choice": choice }))
            .send()
            .await
            .expect("sent");
        match answer.status() {
            StatusCode::CREATED | StatusCode::OK => {
                acknowledged.insert(query_id, choice);
                pending = None;
            }
            StatusCode::SERVICE_UNAVAILABLE => {
                assert!(answer.headers().contains_key("retry-after"));
                assert_eq!(error_code(answer).await, "disk_full");
                refused += 1;
                pending = Some((query_id, choice));
            }
            other => panic!(
                "answer: {other}: {}",
                answer.text().await.unwrap_or_default()
            ),
        }
    }
    assert!(refused >= 3, "the disk never filled: {refused} refusals");
    assert_eq!(acknowledged.len(), queries);
    let mut stored = std::collections::HashMap::new();
    let mut after = 0;
    loop {
        let page: wire::PreferencesPage = admin(client.get(server.url(&format!(
            "/api/v1/runs/{}/preferences?after={after}",
            run.id
        ))))
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("a page");
        if page.preferences.is_empty() {
            break;
        }
        for preference in page.preferences {
            let choice = if preference.counts.left == 1 {
                "left"
            } else {
                "right"
            };
            assert_eq!(preference.counts.left + preference.counts.right, 1);
            stored.insert(preference.query_id, choice);
        }
        after = page.next_cursor;
    }
    assert_eq!(stored, acknowledged, "every acknowledged answer, as given");
    let ready = client
        .get(server.url("/readyz"))
        .send()
        .await
        .expect("sent");
    assert_eq!(ready.status(), StatusCode::OK, "ready again");
}
