//! The design card's loop across real processes: a `server` on a SQLite file, a
//! `trainer train --server` on Pendulum-v1, and two `label-bot`s with the oracle teacher.
//! Midway the server is killed (SIGKILL) and restarted on the same file and port; the run must
//! finish, its answers must reach the reward model (r̂ correlates with r), and no answer the
//! server accepted may be lost.
//!
//! The binaries are the workspace's own, found next to this test's executable (`cargo test
//! --workspace` builds them); when they are missing they are built first.

mod support;

use anyhow::{Context, Result};
use reqwest::blocking::Client;
use std::collections::HashMap;
use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use support::{
    ADMIN, BotReport, Proc, admin_get, bin, free_port, new_labeller, run_id, start_bot, wait_ready,
};

/// The server on `dir`'s SQLite file, leases of 3 s (a lease lost in the kill comes back soon).
fn start_server(dir: &Path, port: u16) -> Proc {
    let url = format!("sqlite://{}", dir.join("labels.db").display());
    support::start_server(&url, port, 3)
}

/// Every preference of the run, following the cursor to the end.
fn all_preferences(client: &Client, url: &str, run: i64) -> Result<Vec<wire::Preference>> {
    let (mut all, mut after) = (Vec::new(), 0);
    loop {
        let page: wire::PreferencesPage = admin_get(
            client,
            &format!("{url}/api/v1/runs/{run}/preferences?after={after}&limit=500"),
        )?;
        let n = page.preferences.len();
        all.extend(page.preferences);
        after = page.next_cursor;
        if n < 500 {
            return Ok(all);
        }
    }
}

#[test]
fn server_trainer_and_two_bots_survive_a_server_restart() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let port = free_port();
    let url = format!("http://127.0.0.1:{port}");
    let client = Client::builder().timeout(Duration::from_secs(10)).build()?;

    let mut server = start_server(dir.path(), port);
    wait_ready(&client, &url)?;

    let mut bots: Vec<Proc> = (1..=2)
        .map(|i| {
            start_bot(
                &url,
                &new_labeller(&client, &url, &format!("bot-{i}"))?.token,
                i,
                20,
            )
        })
        .collect::<Result<_>>()?;

    let out = dir.path().join("run");
    let mut trainer = Proc(
        Command::new(bin("trainer"))
            .args(["train", "--env", "Pendulum-v1", "--reward", "learned"])
            .args([
                "--server",
                &url,
                "--admin-token",
                ADMIN,
                "--poll-seconds",
                "0.05",
            ])
            .args([
                "--total-steps",
                "80000",
                "--seed",
                "1",
                "--ent-coef",
                "0.05",
            ])
            .args(["--max-queries", "500", "--steps-per-query", "150"])
            .args(["--initial-queries", "50", "--max-pending", "20"])
            .args(["--eval-every", "0", "--final-eval-episodes", "10"])
            .args(["--checkpoint-every", "0", "--out"])
            .arg(&out)
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .spawn()?,
        "trainer",
    );

    // Midway (a third of the budget answered), kill the server and restart it on the same file.
    let run_id = run_id(&out)?;
    let t = Instant::now();
    let before_kill = loop {
        let stats: wire::RunStats =
            admin_get(&client, &format!("{url}/api/v1/runs/{run_id}/stats"))?;
        if stats.counts.complete >= 170 {
            break stats.counts.complete;
        }
        assert!(
            trainer.0.try_wait()?.is_none(),
            "the trainer ended before the server was killed"
        );
        assert!(t.elapsed() < Duration::from_secs(300), "labelling stalled");
        std::thread::sleep(Duration::from_millis(50));
    };
    server.kill()?;
    std::thread::sleep(Duration::from_secs(2));
    let _server = start_server(dir.path(), port);
    wait_ready(&client, &url)?;

    let status = trainer.wait_exit(Duration::from_secs(600))?;
    assert!(status.success(), "the trainer failed: {status}");
    let (mut bot_answers, mut bot_refused) = (0, 0);
    for b in &mut bots {
        let report = BotReport::of(b)?;
        bot_answers += report.answered;
        bot_refused += report.refused;
    }

    // The answers reached the reward model, which learned the task's reward.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;
    let labelled = summary["queries"]["labelled"]
        .as_u64()
        .context("labelled")?;
    let spearman = summary["late_spearman"].as_f64().context("late_spearman")?;
    eprintln!(
        "answered before the kill {before_kill}; labels used by the reward model {labelled}; \
         bots' accepted answers {bot_answers} (refused {bot_refused}); late Spearman \
         {spearman:.3}; eval {}",
        summary["mean_return"]
    );
    assert!(
        labelled >= 400,
        "only {labelled} labels reached the reward model"
    );
    assert!(summary["reward_updates"].as_u64().unwrap_or(0) > 0);
    // Pearson, not Spearman: once the policy holds the pendulum up, the batch's true rewards
    // span a narrow range and their rank order is noise (Spearman 0.26–0.71 in repeated runs).
    let pearson = summary["late_pearson"].as_f64().context("late_pearson")?;
    assert!(
        pearson > 0.5,
        "late Pearson of r̂ vs r {pearson} (Spearman {spearman})"
    );

    // Nothing accepted was lost: every answer a bot was told is stored is in the database, once.
    let stats: wire::RunStats = admin_get(&client, &format!("{url}/api/v1/runs/{run_id}/stats"))?;
    let stored: u64 = stats.labellers.iter().map(|l| l.answers).sum();
    assert_eq!(
        stored, bot_answers,
        "answers stored vs accepted by the server"
    );
    let prefs = all_preferences(&client, &url, run_id)?;
    assert_eq!(
        prefs.len() as u64,
        stats.counts.complete + stats.counts.discarded
    );
    // ... and every label the trainer used is the server's, with the same μ.
    let by_client: HashMap<String, Option<[f64; 2]>> =
        prefs.into_iter().map(|p| (p.client_id, p.mu)).collect();
    let file = std::fs::File::open(out.join("preferences.jsonl"))?;
    let mut used = 0;
    for line in std::io::BufReader::new(file).lines() {
        let rec: serde_json::Value = serde_json::from_str(&line?)?;
        let id = rec["id"].as_u64().context("id")?;
        let mu: Option<[f64; 2]> = serde_json::from_value(rec["mu"].clone())?;
        assert_eq!(by_client.get(&format!("q{id}")), Some(&mu), "query {id}");
        used += 1;
    }
    assert_eq!(
        used,
        labelled + summary["queries"]["discarded"].as_u64().unwrap_or(0)
    );
    Ok(())
}

#[test]
fn a_killed_trainer_resumes_its_run_and_adopts_its_unanswered_queries() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let port = free_port();
    let url = format!("http://127.0.0.1:{port}");
    let client = Client::builder().timeout(Duration::from_secs(10)).build()?;
    let _server = start_server(dir.path(), port);
    wait_ready(&client, &url)?;
    let token = new_labeller(&client, &url, "bot")?.token;
    let mut bot = Proc(
        Command::new(bin("label-bot"))
            .args([
                "--server",
                &url,
                "--token",
                &token,
                "--poll-seconds",
                "0.05",
            ])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .spawn()?,
        "label-bot",
    );
    let out = dir.path().join("run");
    let train = |extra: &[&str]| -> Result<Proc> {
        Ok(Proc(
            Command::new(bin("trainer"))
                .args(["train", "--admin-token", ADMIN, "--poll-seconds", "0.05"])
                .args(extra)
                .env("RUST_LOG", "warn")
                .stdout(Stdio::null())
                .spawn()?,
            "trainer",
        ))
    };
    let out_s = out.to_string_lossy().into_owned();
    let mut first = train(&[
        "--env",
        "Pendulum-v1",
        "--reward",
        "learned",
        "--server",
        &url,
        "--seed",
        "2",
        "--total-steps",
        "40960",
        "--max-queries",
        "400",
        "--steps-per-query",
        "100",
        "--initial-queries",
        "20",
        "--checkpoint-every",
        "8192",
        "--eval-every",
        "0",
        "--final-eval-episodes",
        "2",
        "--out",
        &out_s,
    ])?;
    // Kill it (SIGKILL) once a checkpoint exists and it has gone on past it.
    let t = Instant::now();
    while !out.join("checkpoints/state.json").exists() {
        assert!(first.0.try_wait()?.is_none(), "the trainer ended early");
        assert!(t.elapsed() < Duration::from_secs(300), "no checkpoint");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(100));
    assert!(
        first.0.try_wait()?.is_none(),
        "the trainer finished before it could be killed"
    );
    first.0.kill()?;
    first.0.wait()?;

    let mut second = train(&["--resume", &out_s, "--total-steps", "40960"])?;
    assert!(
        second.wait_exit(Duration::from_secs(600))?.success(),
        "resume failed"
    );
    let _ = bot.0.kill();

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;
    assert!(summary["global_step"].as_u64().context("global_step")? >= 40960);
    let asked = summary["queries"]["asked"].as_u64().context("asked")?;
    // The journal: every query asked, once per id, none beyond the count.
    let mut journal = std::collections::HashSet::new();
    for line in std::io::BufReader::new(std::fs::File::open(out.join("queries.jsonl"))?).lines() {
        let v: serde_json::Value = match serde_json::from_str(&line?) {
            Ok(v) => v,
            Err(_) => continue, // a line cut by the kill
        };
        let id = v["id"].as_u64().context("id")?;
        assert!(id <= asked, "journal id {id} beyond {asked} asked");
        assert!(journal.insert(id), "query {id} asked twice");
    }
    // The server holds exactly those queries: re-posting after the resume created none twice.
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("server.json"))?)?;
    let run_id = run["run_id"].as_i64().context("run_id")?;
    let stats: wire::RunStats = admin_get(&client, &format!("{url}/api/v1/runs/{run_id}/stats"))?;
    let c = stats.counts;
    assert_eq!(
        c.pending + c.leased + c.complete + c.discarded,
        journal.len() as u64
    );
    // Each answer the resumed run used is recorded once.
    let mut seen = std::collections::HashSet::new();
    for line in std::io::BufReader::new(std::fs::File::open(out.join("preferences.jsonl"))?).lines()
    {
        let rec: serde_json::Value = serde_json::from_str(&line?)?;
        assert!(
            seen.insert(rec["id"].as_u64().context("id")?),
            "an answer used twice"
        );
    }
    let used = summary["queries"]["labelled"].as_u64().unwrap_or(0)
        + summary["queries"]["discarded"].as_u64().unwrap_or(0);
    assert_eq!(seen.len() as u64, used);
    eprintln!(
        "resumed: {asked} asked, {used} used, {} on the server",
        journal.len()
    );
    Ok(())
}
