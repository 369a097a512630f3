//! Hardening against mistaken operators and hostile clients (issue 18): each test here goes
//! through the real server and fails without its fix; docs/SERVER.md, "Security and
//! operations", says what each promises.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A database URL that is not a SQLite file stops the server at once with one clear line,
/// and creates nothing: `postgres://…` used to start "healthy" on a SQLite file under a new
/// folder `postgres:`, and `sqlite::memory:` to fail later with "no such table".
#[test]
fn a_database_url_that_is_not_a_sqlite_file_is_refused_in_one_line() {
    for (url, says) in [
        ("postgres://host/db", "unknown scheme \"postgres\""),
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
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .expect("read the folder")
            .map(|entry| entry.expect("an entry").file_name())
            .collect();
        assert!(left.is_empty(), "{url}: it created {left:?}");
    }
}
