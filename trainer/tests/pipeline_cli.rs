//! `trainer pipeline`, the README's main job, with tiny budgets: with bots it runs to the end and
//! writes the summary and the figures; with `--human` it prints a labelling link and waits for a
//! labeller — here a label-bot signed in with the printed token.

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
fn the_pipeline_for_a_human_prints_a_link_and_waits_for_labels() {
    let dir = tempfile::tempdir().expect("tempdir");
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
        .arg(dir.path().join("run"))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("runs");
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut link = None;
    let mut line = String::new();
    while stdout.read_line(&mut line).unwrap() > 0 {
        if let Some(rest) = line.trim().strip_prefix("Label in your browser: ") {
            link = Some(rest.to_string());
            break;
        }
        line.clear();
    }
    let link = link.expect("the labelling link is printed");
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
        .args(["--exit-when-idle", "5"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .expect("bot runs");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(start.elapsed() < Duration::from_secs(300), "did not finish");
        std::thread::sleep(Duration::from_millis(100));
    };
    let mut rest = String::new();
    stdout.read_to_string(&mut rest).unwrap();
    assert!(status.success(), "{rest}");
    assert!(rest.contains("final eval on the true reward"), "{rest}");
    let mut bot = bot;
    let _ = bot.kill();
    let _ = bot.wait();
}
