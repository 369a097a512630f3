//! Durability: every answer that got a 201 is in the store after the server stops — both
//! after a graceful stop and after the process is killed (SIGKILL) — and the binary's
//! first start, `labeller add` and restarts behave as documented.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::{ADMIN_TOKEN, TestApp, query, spawn_app};

/// Lease and answer every query of `run_id` with `labeller`; returns (id, choice) per 201.
async fn answer_all(app_url: &str, client: &reqwest::Client, labeller: &str) -> Vec<(i64, String)> {
    let choices = ["left", "right", "equal", "incomparable"];
    let mut accepted = vec![];
    loop {
        let response = client
            .get(format!("{app_url}/api/v1/queries/next"))
            .bearer_auth(labeller)
            .send()
            .await
            .expect("sent");
        if response.status() == StatusCode::NO_CONTENT {
            return accepted;
        }
        let shown = response.json::<wire::NextQuery>().await.expect("query");
        let id = shown.query_id;
        let choice = choices[accepted.len() % 4];
        // `query()`'s left clip is the shorter: a lease that shows it on the right (the
        // server binary's default, `--swap-sides`) stores "left" as "right".
        let swapped = shown.left.observations.len() > shown.right.observations.len();
        let posted = wire::Choice::parse(choice).expect("a choice");
        let posted = if swapped { posted.mirrored() } else { posted };
        let response = client
            .post(format!("{app_url}/api/v1/queries/{id}/answer"))
            .bearer_auth(labeller)
            .json(&json!({ "choice": choice }))
            .send()
            .await
            .expect("sent");
        assert_eq!(response.status(), StatusCode::CREATED);
        accepted.push((id, posted.as_str().to_owned()));
    }
}

async fn stored_labels(app: &TestApp) -> Vec<(i64, String)> {
    let pool = app.db().await;
    let rows = sqlx::query_as("SELECT query_id, choice FROM labels ORDER BY query_id")
        .fetch_all(&pool)
        .await
        .expect("labels");
    pool.close().await;
    rows
}

#[tokio::test]
async fn answers_survive_a_restart() {
    let app = spawn_app().await;
    let run_id = app.create_run("r").await;
    app.add_queries(
        run_id,
        (0..20).map(|i| query(&format!("q{i}"), 1)).collect(),
    )
    .await;
    let labeller = app.create_labeller("ada").await;
    let accepted = answer_all(&app.address, &app.client, &labeller).await;
    assert_eq!(accepted.len(), 20);

    let app = app.restart().await;
    assert_eq!(stored_labels(&app).await, accepted);
    let page = app.preferences(run_id, 0).await;
    assert_eq!(page.preferences.len(), 20);
    // The labeller's token still works and nothing is offered twice.
    assert_eq!(app.next(&labeller).await.status(), StatusCode::NO_CONTENT);
}

/// The `server` binary as a child process, its stdout lines read until it listens.
struct ServerProcess {
    child: Child,
    address: String,
    printed: Vec<String>,
}

fn start_binary(db_url: &str, admin_token: Option<&str>) -> ServerProcess {
    let mut command = Command::new(env!("CARGO_BIN_EXE_server"));
    command
        .args(["serve", "--bind", "127.0.0.1:0", "--database-url", db_url])
        .env("RUST_LOG", "warn")
        .env_remove("RLHF_ADMIN_TOKEN")
        .stdout(Stdio::piped())
        .stderr(if std::env::var_os("TEST_LOG").is_some() {
            Stdio::inherit()
        } else {
            Stdio::null()
        });
    if let Some(token) = admin_token {
        command.args(["--admin-token", token]);
    }
    let mut child = command.spawn().expect("the server binary starts");
    let stdout = child.stdout.take().expect("piped stdout");
    let mut printed = vec![];
    for line in BufReader::new(stdout).lines() {
        let line = line.expect("a line of stdout");
        let listening = line.strip_prefix("listening on ").map(str::to_owned);
        printed.push(line);
        if let Some(address) = listening {
            return ServerProcess {
                child,
                address,
                printed,
            };
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("the server exited before listening: {printed:?}");
}

impl Drop for ServerProcess {
    /// A failing test must not leave a server running.
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[tokio::test]
async fn answers_survive_killing_the_process() {
    let dir = tempfile::tempdir().expect("temp dir");
    let db_url = format!("sqlite://{}", dir.path().join("killed.db").display());
    let client = reqwest::Client::new();

    let mut server = start_binary(&db_url, Some(ADMIN_TOKEN));
    let base = server.address.clone();
    let admin_post = async |path: &str, body: serde_json::Value| {
        let response = client
            .post(format!("{base}{path}"))
            .bearer_auth(ADMIN_TOKEN)
            .json(&body)
            .send()
            .await
            .expect("sent");
        assert!(
            response.status().is_success(),
            "{path}: {}",
            response.status()
        );
        response.json::<serde_json::Value>().await.expect("JSON")
    };
    let run = admin_post("/api/v1/runs", json!({"name": "r", "env": "Pendulum-v1"})).await;
    let run_id = run["id"].as_i64().expect("id");
    let queries: Vec<_> = (0..30).map(|i| query(&format!("q{i}"), 1)).collect();
    admin_post(
        &format!("/api/v1/runs/{run_id}/queries"),
        json!({ "queries": queries }),
    )
    .await;
    let labeller = admin_post("/api/v1/labellers", json!({"name": "ada"})).await;
    let token = labeller["token"].as_str().expect("token").to_owned();
    let accepted = answer_all(&base, &client, &token).await;
    assert_eq!(accepted.len(), 30);

    server.child.kill().expect("SIGKILL");
    server.child.wait().expect("reaped");

    let mut server = start_binary(&db_url, Some(ADMIN_TOKEN));
    let page: wire::PreferencesPage = client
        .get(format!(
            "{}/api/v1/runs/{run_id}/preferences?limit=1000",
            server.address
        ))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("page");
    let mut stored: Vec<(i64, String)> = page
        .preferences
        .iter()
        .map(|p| {
            let choice = wire::Choice::ALL
                .into_iter()
                .find(|c| wire::Counts::from_choices([*c]) == p.counts)
                .expect("one label");
            (p.query_id, choice.as_str().to_owned())
        })
        .collect();
    stored.sort();
    assert_eq!(stored, accepted);
    server.child.kill().expect("stop");
    server.child.wait().expect("reaped");
}

#[tokio::test]
async fn the_first_start_prints_an_admin_token_once_and_labeller_add_prints_a_token_and_its_link() {
    let dir = tempfile::tempdir().expect("temp dir");
    let db_url = format!("sqlite://{}", dir.path().join("nested/first.db").display());

    let mut server = start_binary(&db_url, None);
    let admin = server.printed[0]
        .rsplit(' ')
        .next()
        .filter(|t| t.starts_with("adm_"))
        .unwrap_or_else(|| panic!("no admin token in {:?}", server.printed))
        .to_owned();
    server.child.kill().expect("stop");
    server.child.wait().expect("reaped");

    let output = Command::new(env!("CARGO_BIN_EXE_server"))
        .args(["labeller", "add", "ada", "--database-url", &db_url])
        .args(["--bind", "127.0.0.1:9123"])
        .env("RUST_LOG", "warn")
        .env_remove("RLHF_PUBLIC_URL")
        .output()
        .expect("labeller add runs");
    assert!(output.status.success());
    // stdout is the token alone, for `TOKEN=$(server labeller add ada)`.
    let stdout = String::from_utf8(output.stdout).expect("utf-8");
    let token = stdout.trim_end().to_owned();
    assert!(
        token.starts_with("lab_") && !token.contains(char::is_whitespace),
        "stdout is not a token alone: {stdout:?}"
    );
    // stderr has the sign-in link a labeller needs, on the bound address.
    let stderr = String::from_utf8(output.stderr).expect("utf-8");
    let link = format!("http://127.0.0.1:9123/label?token={token}");
    assert!(stderr.contains(&link), "no {link} in {stderr:?}");

    let mut server = start_binary(&db_url, None);
    assert_eq!(
        server.printed.len(),
        1,
        "no second admin token: {:?}",
        server.printed
    );
    let client = reqwest::Client::new();
    let status = |path: &'static str, token: String| {
        let request = client
            .get(format!("{}{path}", server.address))
            .bearer_auth(token);
        async move { request.send().await.expect("sent").status() }
    };
    assert_eq!(status("/api/v1/runs", admin.clone()).await, StatusCode::OK);
    assert_eq!(
        status("/api/v1/queries/next", token).await,
        StatusCode::NO_CONTENT
    );
    assert_eq!(
        status("/api/v1/runs", "adm_guess".into()).await,
        StatusCode::UNAUTHORIZED
    );
    server.child.kill().expect("stop");
    server.child.wait().expect("reaped");
}
