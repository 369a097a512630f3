//! Hardening against mistaken operators and hostile clients (issue 18): each test here goes
//! through the real server and fails without its fix; docs/SERVER.md, "Security and
//! operations", says what each promises.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use reqwest::StatusCode;

use crate::helpers::ADMIN_TOKEN;

/// The `server` binary serving a fresh database in a folder of its own, with `RUST_LOG` set
/// and its stderr in a file (read by [`ServerBinary::stop`]).
struct ServerBinary {
    child: Child,
    address: String,
    dir: tempfile::TempDir,
}

impl ServerBinary {
    /// The binary on a fresh database in a new folder, with `RUST_LOG` and no `RLHF_*`
    /// variables but `env`; `args` after the bind address and database.
    fn command(dir: &Path, rust_log: &str, args: &[&str], env: &[(&str, &str)]) -> Command {
        let mut command = Command::new(env!("CARGO_BIN_EXE_server"));
        command
            .args([
                "--bind",
                "127.0.0.1:0",
                "--database-url",
                "sqlite://rlhf.db",
            ])
            .args(args)
            .current_dir(dir)
            .env("RUST_LOG", rust_log)
            .env_remove("RLHF_DATABASE_URL")
            .env_remove("RLHF_ADMIN_TOKEN")
            .env_remove("RLHF_ADMIN_TOKEN_FILE")
            .envs(env.iter().copied());
        command
    }

    fn start(rust_log: &str, args: &[&str]) -> ServerBinary {
        Self::start_with(rust_log, args, &[])
    }

    fn start_with(rust_log: &str, args: &[&str], env: &[(&str, &str)]) -> ServerBinary {
        let dir = tempfile::tempdir().expect("temp dir");
        let stderr = std::fs::File::create(dir.path().join("stderr.log")).expect("a log file");
        let mut child = Self::command(dir.path(), rust_log, args, env)
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("the server runs");
        let stdout = child.stdout.take().expect("piped stdout");
        let address = BufReader::new(stdout)
            .lines()
            .map(|line| line.expect("a line"))
            .find_map(|line| line.strip_prefix("listening on ").map(str::to_owned));
        let Some(address) = address else {
            let _ = child.kill();
            let _ = child.wait();
            let log = std::fs::read_to_string(dir.path().join("stderr.log")).unwrap_or_default();
            panic!("the server did not start: {log}");
        };
        ServerBinary {
            child,
            address,
            dir,
        }
    }

    /// Kill it and return what it logged.
    fn stop(mut self) -> String {
        let _ = self.child.kill();
        let _ = self.child.wait();
        std::fs::read_to_string(self.dir.path().join("stderr.log")).expect("the log")
    }
}

impl Drop for ServerBinary {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Tokens in a query string (the sign-in links `/label?token=…` and `/admin?token=…`) never
/// reach the log, even at `RUST_LOG=debug`, where each request's span is logged: tower-http's
/// default span recorded the whole URI, `uri=/label?token=lab_…`. The path still is.
#[tokio::test]
async fn tokens_in_query_strings_never_reach_the_log() {
    let server = ServerBinary::start("debug", &["--admin-token", ADMIN_TOKEN]);
    let client = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .expect("client");
    let created: wire::CreatedLabeller = client
        .post(format!("{}/api/v1/labellers", server.address))
        .bearer_auth(ADMIN_TOKEN)
        .json(&serde_json::json!({"name": "ada"}))
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("a labeller");
    for path in [
        format!("/label?token={}", created.token),
        format!("/admin?token={ADMIN_TOKEN}"),
        "/label?token=lab_a-token-nobody-has-0123456789".to_owned(),
    ] {
        let response = client
            .get(format!("{}{path}", server.address))
            .send()
            .await
            .expect("sent");
        assert_ne!(response.status(), StatusCode::NOT_FOUND, "{path}");
    }
    let log = server.stop();
    assert!(log.contains("/label"), "the path is logged: {log}");
    for secret in [
        created.token.as_str(),
        ADMIN_TOKEN,
        "lab_a-token-nobody-has-0123456789",
    ] {
        assert!(!log.contains(secret), "{secret} in the log: {log}");
    }
}

/// A database URL that is not a SQLite file stops the server at once with one clear line,
/// and creates nothing: `postgres://…` used to start "healthy" on a SQLite file under a new
/// folder `postgres:`, and `sqlite::memory:` to fail later with "no such table". A
/// PostgreSQL that cannot be reached is one line too, hiding the URL's password.
#[test]
fn a_database_url_that_is_not_a_sqlite_file_is_refused_in_one_line() {
    for (url, says) in [
        (
            "postgres://rlhf:s3cret@host/db",
            // Served now (docs/SERVER.md "PostgreSQL"); a host that is not there is one line.
            "connecting to PostgreSQL at postgres://rlhf:***@host/db",
        ),
        ("mysql://host/db", "unknown scheme \"mysql\""),
        ("sqlite::memory:", "in-memory"),
        ("sqlite://:memory:", "in-memory"),
        ("sqlite://x.db?mode=memory", "in-memory"),
    ] {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut server = Command::new(env!("CARGO_BIN_EXE_server"))
            .args(["--bind", "127.0.0.1:0", "--database-url", url])
            .current_dir(dir.path())
            .env("RUST_LOG", "off")
            .env_remove("RLHF_DATABASE_URL")
            .env_remove("RLHF_ADMIN_TOKEN")
            .env_remove("RUST_BACKTRACE")
            .env_remove("RUST_LIB_BACKTRACE")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the server runs");
        let started = Instant::now();
        while server.try_wait().expect("wait").is_none() {
            if started.elapsed() > Duration::from_secs(20) {
                let _ = server.kill();
                let _ = server.wait();
                panic!("{url}: the server started and kept running");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let output = server.wait_with_output().expect("its output");
        assert!(!output.status.success(), "{url}: it exited cleanly");
        let stderr = String::from_utf8_lossy(&output.stderr);
        let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{url}: {stderr}");
        assert!(lines[0].contains(says), "{url}: {stderr}");
        assert!(!stderr.contains("s3cret"), "{url}: {stderr}");
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .expect("read the folder")
            .map(|entry| entry.expect("an entry").file_name())
            .collect();
        assert!(left.is_empty(), "{url}: it created {left:?}");
    }
}

/// Run `command` to its end, which must come within 20 s (else it is killed and the test
/// fails: a server that started instead of refusing its flags).
fn exit_within_20_s(mut command: Command, what: &str) -> std::process::Output {
    let mut child = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the server runs");
    let started = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if started.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what}: the server started and kept running");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().expect("its output")
}

/// A chosen admin token has at least 32 characters, and it need not be on the command line
/// (where `ps` shows it to everyone): `RLHF_ADMIN_TOKEN` or `--admin-token-file` give it too.
/// A short one stops the server with one line naming the flag, without the token, before
/// anything is created (before, 16 characters were enough and only argv or the variable).
#[tokio::test]
async fn a_chosen_admin_token_is_long_and_can_come_from_the_environment_or_a_file() {
    let short = "adm_sixteen-chars-token";
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("admin-token");
    for (args, env, flag) in [
        (vec!["--admin-token", short], vec![], "--admin-token"),
        (vec![], vec![("RLHF_ADMIN_TOKEN", short)], "--admin-token"),
        (
            vec!["--admin-token-file", "short-token"],
            vec![],
            "--admin-token-file",
        ),
    ] {
        let run_in = tempfile::tempdir().expect("temp dir");
        std::fs::write(run_in.path().join("short-token"), format!("{short}\n")).expect("written");
        let output = exit_within_20_s(
            ServerBinary::command(run_in.path(), "off", &args, &env),
            &format!("{args:?} {env:?}"),
        );
        assert_eq!(
            output.status.code(),
            Some(2),
            "{args:?} {env:?}: a usage error"
        );
        let stderr = String::from_utf8_lossy(&output.stderr);
        let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{stderr}");
        assert!(
            lines[0].contains(flag) && lines[0].contains("at least 32"),
            "{stderr}"
        );
        assert!(!stderr.contains(short), "the token is not echoed: {stderr}");
        assert!(
            !run_in.path().join("rlhf.db").exists(),
            "nothing is created"
        );
    }

    let token = "adm_from-a-file-0123456789abcdef0123";
    std::fs::write(&file, format!("{token}\n")).expect("written");
    let from_file = ServerBinary::start(
        "off",
        &["--admin-token-file", file.to_str().expect("utf-8")],
    );
    let from_env = ServerBinary::start_with("off", &[], &[("RLHF_ADMIN_TOKEN", token)]);
    let client = reqwest::Client::new();
    for server in [&from_file, &from_env] {
        for (presented, status) in [(token, StatusCode::OK), (short, StatusCode::UNAUTHORIZED)] {
            let response = client
                .get(format!("{}/api/v1/runs", server.address))
                .bearer_auth(presented)
                .send()
                .await
                .expect("sent");
            assert_eq!(response.status(), status, "{presented}");
        }
    }
}

/// The database file (every token's hash and every answer) and its WAL are readable and
/// writable by their owner alone, and a folder the server creates for them is its owner's
/// alone (before: 0644 and 0755 under the usual umask).
#[cfg(unix)]
#[tokio::test]
async fn the_database_file_is_its_owners_alone() {
    use std::os::unix::fs::PermissionsExt;
    let app = crate::helpers::spawn_app_with(|settings| {
        let url = settings.database.url.replace("test.db", "nested/labels.db");
        settings.database.url = url;
    })
    .await;
    app.create_labeller("ada").await;
    let folder = app.dir.path().join("nested");
    let mode = |path: &Path| {
        std::fs::metadata(path)
            .unwrap_or_else(|err| panic!("{}: {err}", path.display()))
            .permissions()
            .mode()
            & 0o777
    };
    assert_eq!(mode(&folder), 0o700, "the folder");
    for file in ["labels.db", "labels.db-wal", "labels.db-shm"] {
        assert_eq!(mode(&folder.join(file)), 0o600, "{file}");
    }
    app.stop().await;
}

/// Every response says `X-Content-Type-Options: nosniff`; every HTML page, the 401 sign-in
/// page included (it had no CSP), carries a Content-Security-Policy with
/// `frame-ancestors 'none'`; and every response that carries a token is `no-store`.
#[tokio::test]
async fn security_headers_are_on_every_response() {
    let app = crate::helpers::spawn_app().await;
    let created: wire::CreatedLabeller = app
        .post(
            "/api/v1/labellers",
            Some(ADMIN_TOKEN),
            &serde_json::json!({"name": "ada"}),
        )
        .await
        .json()
        .await
        .expect("a labeller");
    let client = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .expect("client");
    let cookie = format!("rlhf_labeller={}", created.token);
    let rotate = format!("/api/v1/labellers/{}/token", created.id);
    let requests: Vec<(reqwest::RequestBuilder, bool)> = vec![
        (client.get(app.url("/")), false),
        (client.get(app.url("/label")), false),
        (client.get(app.url("/label?token=lab_not-a-token")), false),
        (
            client.get(app.url(&format!("/label?token={}", created.token))),
            true,
        ),
        (
            client.get(app.url("/label")).header("cookie", &cookie),
            false,
        ),
        (
            client.get(app.url("/admin?token=adm_wrong-token-0123456789")),
            false,
        ),
        (client.get(app.url("/static/label.js")), false),
        (client.get(app.url("/static/nothing.js")), false),
        (client.get(app.url("/healthz")), false),
        (client.get(app.url("/api/v1/openapi.json")), false),
        (client.get(app.url("/api/v1/runs")), false),
        (client.get(app.url("/api/v1/nothing")), false),
        (
            client
                .post(app.url("/api/v1/labellers"))
                .bearer_auth(ADMIN_TOKEN)
                .json(&serde_json::json!({"name": "bob"})),
            true,
        ),
        (client.post(app.url(&rotate)).bearer_auth(ADMIN_TOKEN), true),
    ];
    let mut html_pages = 0;
    for (request, carries_a_token) in requests {
        let response = request.send().await.expect("sent");
        let what = format!("{} {}", response.status(), response.url().path());
        let headers = response.headers();
        assert_eq!(headers["x-content-type-options"], "nosniff", "{what}");
        let is_html = headers
            .get("content-type")
            .is_some_and(|v| v.to_str().unwrap_or_default().starts_with("text/html"));
        if is_html {
            html_pages += 1;
            let csp = headers
                .get("content-security-policy")
                .unwrap_or_else(|| panic!("{what}: no CSP"))
                .to_str()
                .expect("ascii");
            assert!(csp.contains("frame-ancestors 'none'"), "{what}: {csp}");
            assert!(csp.contains("default-src 'none'"), "{what}: {csp}");
        }
        if carries_a_token {
            assert_eq!(headers["cache-control"], "no-store", "{what}");
        }
    }
    assert_eq!(
        html_pages, 5,
        "/, the 401 page twice, the confirmation, the labelling page"
    );
}

/// `/static/` and a name longer than a file name can be (256 bytes) is 404 in our shape,
/// from the built-in files and from `--web-dir` alike; from the folder it was 500 and an
/// ERROR line (`ENAMETOOLONG` out of tower-http's ServeDir).
#[tokio::test]
async fn a_static_name_too_long_for_a_file_is_404() {
    let web = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../web");
    let built_in = crate::helpers::spawn_app().await;
    let from_dir = crate::helpers::spawn_app_with(|settings| settings.web_dir = Some(web)).await;
    let long = "a".repeat(256);
    for app in [&built_in, &from_dir] {
        for path in [
            format!("/static/{long}"),
            format!("/static/{long}.js"),
            format!("/static/renderers/{long}"),
            format!("/static/{long}/label.js"),
        ] {
            let response = app.get(&path, None).await;
            assert_eq!(response.status(), StatusCode::NOT_FOUND, "{path}");
            assert_eq!(crate::helpers::error_code(response).await, "not_found");
        }
        let response = app.get("/static/label.js", None).await;
        assert_eq!(response.status(), StatusCode::OK);
    }
}
