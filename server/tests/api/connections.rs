//! The connections the server holds (`server::serve`): a silent socket, one that trickles its
//! request head and an idle keep-alive one are closed at the header timeout while a labeller
//! keeps being served, and connections beyond `--max-connections` wait for a free slot.

use std::time::{Duration, Instant};

use reqwest::StatusCode;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::net::tcp::OwnedReadHalf;

use crate::helpers::{TestApp, query, spawn_app_with};

/// The header timeout of these tests' servers.
const LIMIT: Duration = Duration::from_secs(1);
/// How late after [`LIMIT`] a close may come on a busy machine.
const SLACK: Duration = Duration::from_millis(1500);

async fn spawn_with_limits(max_connections: usize) -> TestApp {
    spawn_app_with(|settings| {
        settings.connections.header_timeout = LIMIT;
        settings.connections.max_connections = max_connections;
    })
    .await
}

fn host(app: &TestApp) -> String {
    app.address.trim_start_matches("http://").to_owned()
}

/// Read until the server closes the socket (end of file or a reset); how long that took from
/// `since`, or `None` if it was still open after [`LIMIT`] + [`SLACK`].
async fn closed_after(reader: &mut OwnedReadHalf, since: Instant) -> Option<Duration> {
    let deadline = since + LIMIT + SLACK;
    let mut buffer = [0u8; 1024];
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, reader.read(&mut buffer)).await {
            Err(_) => return None,
            Ok(Ok(0) | Err(_)) => return Some(since.elapsed()),
            Ok(Ok(_)) => {}
        }
    }
}

#[tokio::test]
async fn slow_silent_and_idle_connections_are_closed_while_a_labeller_is_served() {
    let app = spawn_with_limits(16).await;
    let run = app.create_run("slow clients").await;
    let queries = (0..100).map(|i| query(&format!("q{i}"), 1)).collect();
    app.add_queries(run, queries).await;
    let token = app.create_labeller("ada").await;
    let addr = host(&app);

    // Opened and never written to.
    let silent = {
        let addr = addr.clone();
        tokio::spawn(async move {
            let opened = Instant::now();
            let (mut reader, _writer) = TcpStream::connect(addr)
                .await
                .expect("connect")
                .into_split();
            closed_after(&mut reader, opened).await
        })
    };
    // A request head sent a byte every 100 ms: whole after ~4 s, past the limit.
    let trickling = {
        let addr = addr.clone();
        tokio::spawn(async move {
            let opened = Instant::now();
            let (mut reader, mut writer) = TcpStream::connect(addr)
                .await
                .expect("connect")
                .into_split();
            let head = b"GET /healthz HTTP/1.1\r\nHost: localhost\r\nUser-Agent: slowloris\r\n\r\n";
            let sender = tokio::spawn(async move {
                for byte in head {
                    if writer.write_all(&[*byte]).await.is_err() {
                        return;
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            });
            let closed = closed_after(&mut reader, opened).await;
            sender.abort();
            closed
        })
    };
    // One keep-alive request answered, then nothing.
    let idle = {
        let addr = addr.clone();
        tokio::spawn(async move {
            let (mut reader, mut writer) = TcpStream::connect(addr)
                .await
                .expect("connect")
                .into_split();
            writer
                .write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n")
                .await
                .expect("send a request");
            let mut seen = Vec::new();
            let mut buffer = [0u8; 1024];
            while !String::from_utf8_lossy(&seen).contains(r#"{"status":"ok"}"#) {
                match reader.read(&mut buffer).await {
                    Ok(n) if n > 0 => seen.extend_from_slice(&buffer[..n]),
                    other => panic!(
                        "the idle socket's request was not answered: {other:?} after {:?}",
                        String::from_utf8_lossy(&seen)
                    ),
                }
            }
            let answered = Instant::now();
            let closed = closed_after(&mut reader, answered).await;
            drop(writer);
            closed
        })
    };

    // Meanwhile a labeller labels, a request every 50 ms over its own keep-alive connection.
    let started = Instant::now();
    let mut answered = 0;
    while started.elapsed() < LIMIT + SLACK {
        let response = app.next(&token).await;
        match response.status() {
            StatusCode::OK => {
                let next: wire::NextQuery = response.json().await.expect("a query");
                let response = app.answer(&token, next.query_id, "left").await;
                assert_eq!(response.status(), StatusCode::CREATED);
                answered += 1;
            }
            StatusCode::NO_CONTENT => {}
            other => panic!("the labeller got {other}"),
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(answered >= 10, "only {answered} answers");

    for (name, task) in [("silent", silent), ("trickling", trickling), ("idle", idle)] {
        let closed = task.await.expect("socket task");
        let closed = closed.unwrap_or_else(|| panic!("the {name} socket was still open"));
        assert!(
            closed >= LIMIT / 2,
            "the {name} socket was closed after {closed:?}, before the timeout"
        );
    }
}

#[tokio::test]
async fn connections_beyond_the_cap_wait_for_a_free_one() {
    let app = spawn_with_limits(2).await;
    let addr = host(&app);
    let opened = Instant::now();
    let mut held = Vec::new();
    for _ in 0..2 {
        held.push(TcpStream::connect(&addr).await.expect("connect"));
    }
    tokio::time::sleep(Duration::from_millis(100)).await;

    // Both slots are taken until the header timeout closes the silent sockets.
    let response = reqwest::Client::new()
        .get(app.url("/healthz"))
        .send()
        .await
        .expect("served once a slot is free");
    assert_eq!(response.status(), StatusCode::OK);
    let waited = opened.elapsed();
    assert!(
        waited >= LIMIT * 8 / 10 && waited < LIMIT + SLACK,
        "served after {waited:?}"
    );
    drop(held);
}
