//! What the end-to-end tests share: the workspace's binaries, free ports, child processes that
//! are killed when dropped, a `server serve` on a database URL, the admin calls they make, and
//! `label-bot`s with what each reports at its end.

use anyhow::{Context, Result, bail};
use reqwest::blocking::Client;
use std::io::Read;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

pub const ADMIN: &str = "adm_e2e_test_token_0123456789abcdef";

/// `target/<profile>/<name>`, building the workspace's binaries if it is not there.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test's own path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>");
    let path = dir.join(name);
    if !path.exists() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "--bins", "-p", "server", "-p", "trainer"])
            .status()
            .expect("running cargo build");
        assert!(status.success(), "cargo build --bins failed");
    }
    assert!(path.exists(), "{} was not built", path.display());
    path
}

pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

/// A child process that is killed when dropped (a failing test leaves nothing running).
pub struct Proc(pub Child, pub &'static str);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Proc {
    /// SIGKILL, and wait for it to be gone.
    pub fn kill(&mut self) -> Result<()> {
        self.0.kill()?;
        self.0.wait()?;
        Ok(())
    }

    /// Its exit status, once it ends within `limit`.
    pub fn wait_exit(&mut self, limit: Duration) -> Result<ExitStatus> {
        let t = Instant::now();
        loop {
            if let Some(s) = self.0.try_wait()? {
                return Ok(s);
            }
            if t.elapsed() > limit {
                bail!("{} did not finish within {limit:?}", self.1);
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

/// `server serve` on `127.0.0.1:port` with the store at `database_url`, the admin token
/// [`ADMIN`] and leases of `lease_seconds`.
pub fn start_server(database_url: &str, port: u16, lease_seconds: u32) -> Proc {
    let child = Command::new(bin("server"))
        .args(["serve", "--bind", &format!("127.0.0.1:{port}")])
        .args(["--database-url", database_url, "--admin-token", ADMIN])
        .args(["--lease-seconds", &lease_seconds.to_string()])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .expect("starting the server");
    Proc(child, "server")
}

/// Waits until `GET {url}/readyz` is a 200 (the server, or the balancer in front of replicas,
/// is serving with its store).
pub fn wait_ready(client: &Client, url: &str) -> Result<()> {
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(60) {
        if client
            .get(format!("{url}/readyz"))
            .send()
            .is_ok_and(|r| r.status().is_success())
        {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    bail!("the server did not become ready at {url}")
}

pub fn admin_get<T: serde::de::DeserializeOwned>(client: &Client, url: &str) -> Result<T> {
    Ok(client
        .get(url)
        .bearer_auth(ADMIN)
        .send()?
        .error_for_status()?
        .json()?)
}

pub fn new_labeller(client: &Client, url: &str, name: &str) -> Result<wire::CreatedLabeller> {
    Ok(client
        .post(format!("{url}/api/v1/labellers"))
        .bearer_auth(ADMIN)
        .json(&wire::NewLabeller { name: name.into() })
        .send()?
        .error_for_status()?
        .json()?)
}

/// The id of the run `trainer train --server … --out out` created there (its `server.json`),
/// waiting up to two minutes for it.
pub fn run_id(out: &Path) -> Result<i64> {
    let file = out.join("server.json");
    let t = Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(&file)
            && let Ok(v) = serde_json::from_str::<serde_json::Value>(&text)
            && let Some(id) = v["run_id"].as_i64()
        {
            return Ok(id);
        }
        if t.elapsed() > Duration::from_secs(120) {
            bail!("no run was created ({} never appeared)", file.display());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A `label-bot` with the oracle teacher, polling every 0.05 s, that stops after
/// `idle_seconds` without a query; its stdout is kept for [`BotReport::of`].
pub fn start_bot(url: &str, token: &str, seed: u64, idle_seconds: u32) -> Result<Proc> {
    let child = Command::new(bin("label-bot"))
        .args(["--server", url, "--token", token, "--teacher", "oracle"])
        .args(["--seed", &seed.to_string(), "--poll-seconds", "0.05"])
        .args(["--exit-when-idle", &idle_seconds.to_string()])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()?;
    Ok(Proc(child, "label-bot"))
}

/// What a `label-bot` says on its last line: the answers the server acknowledged (a 201, or a
/// 200 for its retry of one already stored), and those it refused with 409 or 404.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
pub struct BotReport {
    pub answered: u64,
    pub refused: u64,
}

impl BotReport {
    /// Waits for the bot to end (it must succeed) and reads its report.
    pub fn of(bot: &mut Proc) -> Result<BotReport> {
        let status = bot.wait_exit(Duration::from_secs(120))?;
        assert!(status.success(), "a label-bot failed: {status}");
        let mut text = String::new();
        bot.0
            .stdout
            .take()
            .context("the bot's stdout")?
            .read_to_string(&mut text)?;
        Ok(serde_json::from_str(
            text.lines().last().context("the bot's report")?,
        )?)
    }
}
