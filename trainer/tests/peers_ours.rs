//! Our half of the side-by-side benchmark (`bench/peers/bench.py`, docs/BENCHMARKS.md)
//! with tiny budgets: the driver's own `--only ours --tiny` mode runs the same `trainer train`
//! commands as the real benchmark (PPO on the true reward, then RLHF with the oracle) and parses
//! their `summary.json` as it does for the table. The Python peers (torch, Stable-Baselines3,
//! imitation) are not run here: the driver uses only Python's standard library on this path,
//! so Debian's `python3` is enough. Without a `python3` the test says so and passes.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

#[test]
fn benchmark_driver_runs_our_side_and_fills_the_table_fields() {
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("skipped: no python3 on PATH");
        return;
    }
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root");
    let out = tempfile::tempdir().expect("temp dir");
    let run = Command::new("python3")
        .arg(repo.join("bench/peers/bench.py"))
        .args(["--only", "ours", "--tiny", "--repeats", "1", "--trainer"])
        .arg(env!("CARGO_BIN_EXE_trainer"))
        .arg("--out")
        .arg(out.path())
        .output()
        .expect("run bench.py");
    assert!(
        run.status.success(),
        "bench.py --only ours --tiny failed ({}):\n{}{}",
        run.status,
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );

    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(out.path().join("results.json")).expect("results.json"),
    )
    .expect("results.json is JSON");
    let runs = report["runs"].as_array().expect("runs");
    let tasks: Vec<&str> = runs.iter().map(|r| r["task"].as_str().unwrap()).collect();
    assert_eq!(tasks, ["ppo", "rlhf"]);
    for run in runs {
        assert_eq!(run["side"], "ours");
        assert_eq!(run["ok"], true, "{run}");
        assert_eq!(run["episodes"], 3, "--tiny evaluates 3 episodes");
        for key in [
            "wall_seconds",
            "train_seconds",
            "steps_per_second",
            "max_rss_mb",
        ] {
            let v = run[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{key} missing: {run}"));
            assert!(v > 0.0, "{key} = {v}");
        }
        assert!(run["env_steps"].as_u64().unwrap() >= 2048);
        // Pendulum-v1's return over 200 steps lies in [-16.27 * 200, 0].
        let ret = run["mean_return"].as_f64().expect("mean_return");
        assert!((-3300.0..=0.0).contains(&ret), "mean_return {ret}");
    }
    let rlhf = &runs[1];
    assert_eq!(rlhf["queries"]["labelled"], 20, "{rlhf}");
    let cmd: Vec<&str> = rlhf["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for flag in ["--reward", "--teacher", "--segment-len", "--max-queries"] {
        assert!(cmd.contains(&flag), "{flag} not in {cmd:?}");
    }
    // The learned-reward defaults as a user runs them: no tuning flag.
    for flag in [
        "--ent-coef",
        "--initial-queries",
        "--steps-per-query",
        "--sync-reward",
    ] {
        assert!(!cmd.contains(&flag), "{flag} in {cmd:?}");
    }

    // The summary has every metric for our side and none for theirs (not run).
    let summary = report["summary"].as_array().expect("summary");
    assert_eq!(summary.len(), 12, "6 metrics × 2 tasks");
    for row in summary {
        assert!(row["ours"].is_number(), "{row}");
        assert!(row["theirs"].is_null(), "{row}");
    }
    let md = std::fs::read_to_string(out.path().join("results.md")).expect("results.md");
    assert!(md.contains("| ppo | env steps / training second |"), "{md}");
    assert!(md.contains("| rlhf | final eval mean return |"), "{md}");
}
