//! `trainer pipeline`, the README's main job, with tiny budgets: with bots it runs to the end and
//! writes the summary and the figures; with `--human` it prints a labelling link and waits for a
//! labeller — here a label-bot signed in with the printed token — uses every answer it gave,
//! finishes the run on the server and keeps the server up until Ctrl-C.

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TINY: [&str; 16] = [
    "--total-steps",
    "6144",
    "--max-queries",
    "40",
    "--initial-queries",
    "10",
    "--steps-per-query",
    "100",
    "--reward-updates-every",
    "200",
    "--eval-every",
    "0",
    "--final-eval-episodes",
    "2",
    "--checkpoint-every",
    "0",
];

#[test]
fn the_pipeline_with_bots_ends_with_a_summary_and_figures() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");
    let output = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(["pipeline", "--bots", "2", "--seed", "3"])
        .args(TINY)
        .arg("--out")
        .arg(&out)
        .env("RUST_LOG", "warn,trainer=info")
        .env_remove("NO_COLOR")
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stdout}\n{stderr}");
    // The log names who answers (the server's labellers, here the bots), not a teacher of the
    // trainer's own; and a pipe gets no colour codes.
    let start = stderr
        .lines()
        .find(|l| l.contains("training from preferences"))
        .unwrap_or_else(|| panic!("no start line in {stderr}"));
    assert!(
        start.contains("labels=\"the labellers of http://127.0.0.1:") && !start.contains("teacher"),
        "{start}"
    );
    assert!(
        !stderr.contains('\u{1b}'),
        "escape codes in a pipe: {stderr:?}"
    );
    assert!(stdout.contains("final eval on the true reward"), "{stdout}");
    assert!(stdout.contains("40 asked"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let labelled = summary["queries"]["labelled"].as_u64().unwrap();
    assert!(labelled >= 10, "{summary}");
    assert!(out.join("labels.db").exists());
    assert!(out.join("server.json").exists());
    let figures: Vec<_> = std::fs::read_dir(out.join("figures"))
        .expect("figures folder")
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
        .collect();
    assert!(!figures.is_empty(), "no PNG figures");
}

#[test]
fn the_pipeline_for_a_human_uses_every_answer_and_stays_up_until_ctrl_c() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");
    let mut child = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args([
            "pipeline",
            "--human",
            "--bind",
            "127.0.0.1:0",
            "--seed",
            "4",
        ])
        .args(TINY)
        .arg("--out")
        .arg(&out)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("runs");
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut printed = String::new();
    let link = read_until(&mut stdout, &mut printed, "Label in your browser: ")
        .expect("the labelling link is printed");
    let link = link
        .trim_start_matches("Label in your browser: ")
        .to_string();
    let (base, token) = link.split_once("/label?token=").expect("URL with a token");

    // Nobody labels yet: the trainer waits for the initial queries.
    std::thread::sleep(Duration::from_secs(2));
    assert!(
        child.try_wait().unwrap().is_none(),
        "it must wait for labels"
    );

    // The "human": a label-bot signed in with the printed token.
    let bot = Command::new(env!("CARGO_BIN_EXE_label-bot"))
        .args(["--server", base, "--token", token, "--poll-seconds", "0.05"])
        .args(["--exit-when-idle", "10"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .expect("bot runs");
    assert!(
        read_until(&mut stdout, &mut printed, "final eval on the true reward").is_some(),
        "no summary: {printed}"
    );
    assert!(
        read_until(&mut stdout, &mut printed, "Press Ctrl-C").is_some(),
        "no Ctrl-C line: {printed}"
    );

    // Training is over, the server is still up, and it tells the labeller the run is finished.
    assert!(
        child.try_wait().unwrap().is_none(),
        "the server must stay up"
    );
    let next = reqwest::blocking::Client::new()
        .get(format!("{base}/api/v1/queries/next"))
        .bearer_auth(token)
        .send()
        .expect("the server answers");
    assert_eq!(next.status(), reqwest::StatusCode::GONE);
    assert!(next.text().unwrap().contains("run_finished"));

    // Every answer the "human" gave was used: the bot's accepted answers (one label per query)
    // are the trainer's labelled and discarded queries.
    let bot = bot.wait_with_output().expect("the bot exits once idle");
    let bot: serde_json::Value = serde_json::from_slice(&bot.stdout).expect("bot summary");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let used = summary["queries"]["labelled"].as_u64().unwrap()
        + summary["queries"]["discarded"].as_u64().unwrap();
    assert_eq!(bot["answered"].as_u64(), Some(used), "{bot} vs {summary}");
    let lines = std::fs::read_to_string(out.join("preferences.jsonl")).unwrap();
    assert_eq!(lines.lines().count() as u64, used);

    // Ctrl-C stops it cleanly.
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(killed.success());
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "Ctrl-C did not stop it"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let mut rest = String::new();
    stdout.read_to_string(&mut rest).unwrap();
    assert!(status.success(), "{printed}{rest}");
}

/// Reads lines into `printed` up to the one containing `until` (returned, trimmed); `None` at
/// the end of the output.
fn read_until(stdout: &mut impl BufRead, printed: &mut String, until: &str) -> Option<String> {
    let mut line = String::new();
    loop {
        line.clear();
        if stdout.read_line(&mut line).unwrap() == 0 {
            return None;
        }
        printed.push_str(&line);
        if line.contains(until) {
            return Some(line.trim().to_string());
        }
    }
}
