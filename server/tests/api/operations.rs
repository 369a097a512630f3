//! What an operator watches (issue 18, item 13): `GET /metrics` in Prometheus' text format,
//! admin only, and `--log-format json` for log shippers.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use reqwest::StatusCode;

use crate::helpers::{ADMIN_TOKEN, query, spawn_app};

/// The value of the one sample line of `text` named `name` whose labels include every one of
/// `labels` (`key="value"`); panics if there is none or more than one.
fn sample(text: &str, name: &str, labels: &[&str]) -> f64 {
    let lines: Vec<&str> = text
        .lines()
        .filter(|line| {
            let (series, _) = line.rsplit_once(' ').unwrap_or((line, ""));
            let series_name = series.split('{').next().unwrap_or("");
            series_name == name && labels.iter().all(|label| series.contains(label))
        })
        .collect();
    assert_eq!(lines.len(), 1, "{name} {labels:?} in:\n{text}");
    let value = lines[0].rsplit_once(' ').expect("a value").1;
    value.parse().expect("a number")
}

/// `/metrics` is the admin's (401 without a token, 403 with a labeller's); it counts responses
/// by route pattern, method and status (an id never makes a series of its own), times them in
/// histogram buckets, and reports the writer's batches and queue, the lease book, the WAL and
/// the queries by state. Before, there was no `/metrics`.
#[tokio::test]
async fn metrics_are_the_admins_and_count_requests_by_route_status_and_the_stores_state() {
    let app = spawn_app().await;
    assert_eq!(
        app.get("/metrics", None).await.status(),
        StatusCode::UNAUTHORIZED
    );
    let run = app.create_run("r").await;
    let token = app.create_labeller("ada").await;
    assert_eq!(
        app.get("/metrics", Some(&token)).await.status(),
        StatusCode::FORBIDDEN
    );
    let ids = app
        .add_queries(run, vec![query("a", 1), query("b", 1), query("c", 1)])
        .await;
    let leased = app.next_id(&token).await.expect("a query");
    assert_eq!(
        app.answer(&token, leased, "left").await.status(),
        StatusCode::CREATED
    );
    assert_eq!(
        app.answer(&token, leased, "left").await.status(),
        StatusCode::OK
    );
    assert_eq!(
        app.get("/api/v1/runs/999/stats", Some(ADMIN_TOKEN))
            .await
            .status(),
        StatusCode::NOT_FOUND
    );
    assert_eq!(
        app.get("/no/such/page", None).await.status(),
        StatusCode::NOT_FOUND
    );

    let response = app.get("/metrics", Some(ADMIN_TOKEN)).await;
    assert_eq!(response.status(), StatusCode::OK);
    let content_type = response.headers()["content-type"].to_str().expect("ascii");
    assert!(content_type.starts_with("text/plain"), "{content_type}");
    let text = response.text().await.expect("text");

    let answer = r#"route="/api/v1/queries/{id}/answer""#;
    let requests = "rlhf_http_requests_total";
    assert_eq!(sample(&text, requests, &[answer, r#"status="201""#]), 1.0);
    assert_eq!(sample(&text, requests, &[answer, r#"status="200""#]), 1.0);
    assert_eq!(
        sample(
            &text,
            requests,
            &[r#"route="/api/v1/runs/{run_id}/stats""#, r#"status="404""#]
        ),
        1.0
    );
    assert_eq!(
        sample(
            &text,
            requests,
            &[r#"route="unmatched""#, r#"status="404""#]
        ),
        1.0
    );
    assert!(
        !text.contains(&format!("/queries/{leased}/")),
        "an id as a route"
    );
    let duration = "rlhf_http_request_duration_seconds_count";
    assert_eq!(sample(&text, duration, &[answer, r#"method="POST""#]), 2.0);
    let buckets = "rlhf_http_request_duration_seconds_bucket";
    assert_eq!(
        sample(&text, buckets, &[answer, r#"le="+Inf""#]),
        2.0,
        "a histogram, not a summary"
    );
    // The writer ran at least the probe, the lease and two answers, in batches.
    assert!(sample(&text, "rlhf_writer_batch_size_count", &[]) >= 3.0);
    assert!(sample(&text, "rlhf_writer_batch_seconds_count", &[]) >= 3.0);
    assert_eq!(sample(&text, "rlhf_writer_queue_depth", &[]), 0.0);
    assert_eq!(sample(&text, "rlhf_lease_book_open_queries", &[]), 2.0);
    assert!(sample(&text, "rlhf_lease_book_parked_entries", &[]) >= 0.0);
    assert_eq!(
        sample(&text, "rlhf_queries", &[r#"state="completed""#]),
        1.0
    );
    assert_eq!(sample(&text, "rlhf_queries", &[r#"state="free""#]), 2.0);
    assert_eq!(sample(&text, "rlhf_queries", &[r#"state="full""#]), 0.0);
    assert!(sample(&text, "rlhf_wal_bytes", &[]) > 0.0);
    assert_eq!(ids.len(), 3);
}

/// `--log-format json` writes every log line as one JSON object (here a request's span at
/// `RUST_LOG=debug`, and the shutdown line), never coloured. Before, the flag did not exist.
#[tokio::test]
async fn log_format_json_writes_one_json_object_a_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let stderr = std::fs::File::create(dir.path().join("stderr.log")).expect("a log file");
    let mut child = Command::new(env!("CARGO_BIN_EXE_server"))
        .args([
            "--bind",
            "127.0.0.1:0",
            "--database-url",
            "sqlite://rlhf.db",
            "--log-format",
            "json",
        ])
        .current_dir(dir.path())
        .env("RUST_LOG", "debug,sqlx=warn,hyper=info")
        .env("RLHF_ADMIN_TOKEN", ADMIN_TOKEN)
        .env_remove("RLHF_DATABASE_URL")
        .env_remove("RLHF_ADMIN_TOKEN_FILE")
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .expect("the server runs");
    let stdout = child.stdout.take().expect("piped stdout");
    let address = BufReader::new(stdout)
        .lines()
        .map_while(Result::ok)
        .find_map(|line| line.strip_prefix("listening on ").map(str::to_owned))
        .expect("it serves");
    let ready = reqwest::get(format!("{address}/readyz"))
        .await
        .expect("sent");
    assert_eq!(ready.status(), StatusCode::OK);
    // SIGTERM: the server logs that it is shutting down, and stops.
    let killed = Command::new("kill")
        .arg(child.id().to_string())
        .status()
        .expect("kill runs");
    assert!(killed.success());
    let _ = child.wait();
    let log = std::fs::read_to_string(dir.path().join("stderr.log")).expect("the log");
    let lines: Vec<&str> = log.lines().filter(|line| !line.is_empty()).collect();
    assert!(lines.len() >= 2, "{log}");
    for line in &lines {
        let object: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        assert!(object["level"].is_string(), "{line}");
        assert!(object["timestamp"].is_string(), "{line}");
        assert!(!line.contains('\u{1b}'), "coloured: {line}");
    }
    assert!(log.contains("shutting down"), "{log}");
    assert!(log.contains(r#""path":"/readyz""#), "{log}");
}
