//! `train --reward learned` end to end through the binary: the run folder, `--resume DIR`
//! continuing from the latest checkpoint, and `plot` drawing PNG and SVG figures of it; with
//! the `mujoco` feature, `--never-terminate` on Hopper-v5.

use std::path::Path;
use std::process::Command;

fn lines(p: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// `config.json` of a 1-batch run with these flags.
fn config_of(name: &str, flags: &[&str]) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("rlhf-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(["train", "--total-steps", "1024", "--max-queries", "10"])
        .args(["--eval-every", "0", "--final-eval-episodes", "1"])
        .args(["--out", dir.to_str().unwrap()])
        .args(flags)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cfg = serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
    cfg.unwrap()
}

#[test]
fn learned_runs_get_the_learned_defaults_unless_a_flag_says_otherwise() {
    let c = config_of("defaults", &["--reward", "learned"]);
    assert_eq!(c["ppo"]["ent_coef"], 0.05, "{c}");
    assert_eq!(c["ppo"]["init_log_std"], 1.0);
    assert_eq!(c["ppo"]["bound_coef"], 1.0);
    assert_eq!(c["ppo"]["max_std_ratio"], 2.0);
    assert_eq!(c["rlhf"]["query_until"], 0.5);
    assert_eq!(c["rlhf"]["ensemble"], 3);
    assert_eq!(c["rlhf"]["adaptive_l2"], true);
    assert_eq!(c["rlhf"]["assume_random_labeller"], true);
    assert_eq!(c["rlhf"]["alive_bonus"], 0.0, "Pendulum-v1 never ends");
    let c = config_of(
        "explicit",
        &[
            "--reward",
            "learned",
            "--ent-coef",
            "0",
            "--steps-per-query",
            "100",
            "--adaptive-l2=false",
            "--assume-random-labeller=false",
            "--init-log-std",
            "-0.5",
            "--alive-bonus",
            "0.5",
        ],
    );
    assert_eq!(c["rlhf"]["alive_bonus"], 0.5);
    assert_eq!(c["ppo"]["ent_coef"], 0.0);
    assert_eq!(c["ppo"]["init_log_std"], -0.5);
    assert_eq!(
        c["rlhf"]["query_until"], 0.0,
        "--steps-per-query alone is the rate"
    );
    assert_eq!(c["rlhf"]["steps_per_query"], 100);
    assert_eq!(c["rlhf"]["adaptive_l2"], false);
    assert_eq!(c["rlhf"]["assume_random_labeller"], false);
    let c = config_of("seed", &["--reward", "learned", "--seed-defaults"]);
    assert_eq!(
        c["ppo"]["init_log_std"], 0.0,
        "the seed's runs started at σ = 1"
    );
    assert_eq!(c["ppo"]["bound_coef"], 0.0);
    assert_eq!(c["ppo"]["max_std_ratio"], 0.0);
    let c = config_of("true", &[]);
    assert_eq!(
        c["ppo"]["ent_coef"], 0.0,
        "PPO on the true reward keeps its own"
    );
    assert_eq!(c["ppo"]["init_log_std"], 0.0);
    assert_eq!(c["ppo"]["bound_coef"], 0.0);
    assert_eq!(c["ppo"]["max_std_ratio"], 0.0);
}

#[test]
fn learned_run_resumes_and_plots() {
    let dir = std::env::temp_dir().join(format!("rlhf-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let exe = env!("CARGO_BIN_EXE_trainer");
    let run = dir.join("run");
    let common = [
        "--reward",
        "learned",
        "--teacher",
        "mistake",
        "--steps-per-query",
        "200",
        "--reward-updates-every",
        "200",
        "--initial-queries",
        "5",
        "--eval-every",
        "4096",
        "--eval-episodes",
        "2",
        "--final-eval-episodes",
        "2",
        "--checkpoint-every",
        "4096",
        "--sync-reward",
    ];
    let out = Command::new(exe)
        .args([
            "train",
            "--total-steps",
            "8192",
            "--seed",
            "4",
            "--out",
            run.to_str().unwrap(),
        ])
        .args(common)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "config.json",
        "metrics.jsonl",
        "preferences.jsonl",
        "agent.safetensors",
        "reward_model.safetensors",
        "summary.json",
        "checkpoints/state.json",
        "checkpoints/agent_latest.safetensors",
        "checkpoints/reward_model_latest.safetensors",
    ] {
        assert!(run.join(f).exists(), "missing {f}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let asked = summary["queries"]["asked"].as_u64().unwrap();
    assert_eq!(asked, 5 + 8192 / 200);
    assert_eq!(lines(&run.join("preferences.jsonl")).len() as u64, asked);
    let m = lines(&run.join("metrics.jsonl"));
    assert_eq!(m.len(), 8);
    for key in [
        "reward/spearman",
        "reward/pearson",
        "reward/train_loss",
        "queries/labelled",
        "charts/episodic_return",
        "charts/predicted_return",
    ] {
        assert!(m.last().unwrap().get(key).is_some(), "metrics lack {key}");
    }

    // Resume from the checkpoint at 8192 steps and extend the run to 12288.
    let out = Command::new(exe)
        .args([
            "train",
            "--resume",
            run.to_str().unwrap(),
            "--total-steps",
            "12288",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = lines(&run.join("metrics.jsonl"));
    let steps: Vec<u64> = m
        .iter()
        .map(|l| l["global_step"].as_f64().unwrap() as u64)
        .collect();
    assert_eq!(steps.len(), 12, "{steps:?}");
    assert!(
        steps.windows(2).all(|w| w[0] < w[1]),
        "steps continue: {steps:?}"
    );
    assert_eq!(*steps.last().unwrap(), 12288);
    let prefs = lines(&run.join("preferences.jsonl"));
    assert_eq!(
        prefs.len() as u64,
        5 + 12288 / 200,
        "the schedule continues where it stopped"
    );

    let figs = dir.join("figs");
    let out = Command::new(exe)
        .args([
            "plot",
            run.to_str().unwrap(),
            "--out",
            figs.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in ["return", "correlation", "reward_model"] {
        let png = std::fs::read(figs.join(format!("{f}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        assert!(png.len() > 10_000, "{f}.png is suspiciously small");
        let svg = std::fs::read_to_string(figs.join(format!("{f}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("Spearman") == (f == "correlation"));
    }
}

/// `--alive-bonus` unless given: 2 on the tasks whose episodes end in failure, 0 on one that
/// never ends and with `--seed-defaults` (the recorded runs had none).
#[cfg(feature = "mujoco")]
#[test]
fn the_alive_bonus_defaults_to_two_where_episodes_end_in_failure() {
    let learned = [
        "--reward",
        "learned",
        "--num-envs",
        "1",
        "--num-steps",
        "1024",
    ];
    let bonus = |name: &str, env: &str, flags: &[&str]| {
        let flags: Vec<&str> = learned
            .iter()
            .chain(&["--env", env])
            .chain(flags)
            .copied()
            .collect();
        config_of(name, &flags)["rlhf"]["alive_bonus"].clone()
    };
    assert_eq!(bonus("hopper", "Hopper-v5", &[]), 2.0);
    assert_eq!(bonus("walker", "Walker2d-v5", &[]), 2.0);
    assert_eq!(bonus("cheetah", "HalfCheetah-v5", &[]), 0.0);
    assert_eq!(bonus("hopper-seed", "Hopper-v5", &["--seed-defaults"]), 0.0);
    assert_eq!(
        bonus("hopper-half", "Hopper-v5", &["--alive-bonus", "0.5"]),
        0.5
    );
}

/// `--ent-coef` unless given: 0.05 over the action dimensions (Pendulum-v1's 0.05 and
/// HalfCheetah-v5's six dimensions 0.05 / 6), as given when it is.
#[cfg(feature = "mujoco")]
#[test]
fn the_entropy_bonus_defaults_to_a_twentieth_per_action_dimension() {
    let ent = |name: &str, env: &str, flags: &[&str]| {
        let flags: Vec<&str> = ["--reward", "learned", "--num-envs", "1", "--env", env]
            .iter()
            .chain(flags)
            .copied()
            .collect();
        config_of(name, &flags)["ppo"]["ent_coef"].as_f64().unwrap()
    };
    assert_eq!(ent("ent-pendulum", "Pendulum-v1", &[]), 0.05);
    assert_eq!(ent("ent-cheetah", "HalfCheetah-v5", &[]), 0.05 / 6.0);
    assert_eq!(ent("ent-ant", "Ant-v5", &[]), 0.05 / 8.0);
    assert_eq!(
        ent(
            "ent-cheetah-given",
            "HalfCheetah-v5",
            &["--ent-coef", "0.05"]
        ),
        0.05
    );
}

/// A random policy whose episodes all end before `--segment-len` steps completes no segment:
/// the run stops before PPO with a message naming the flag (it waited forever before).
#[cfg(feature = "mujoco")]
#[test]
fn a_segment_longer_than_every_random_episode_is_an_error() {
    let dir = std::env::temp_dir().join(format!("rlhf-cli-stall-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args([
            "train",
            "--reward",
            "learned",
            "--env",
            "InvertedDoublePendulum-v5",
        ])
        .args([
            "--total-steps",
            "4096",
            "--segment-len",
            "25",
            "--seed",
            "1",
        ])
        .args(["--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("no complete segment") && err.contains("--segment-len 25"),
        "{err}"
    );
}

/// On InvertedPendulum-v5 a random policy's episodes rarely last 25 steps: fewer segments
/// than the default initial queries want. The run asks about those it has and trains on (it
/// stopped before PPO with "no complete segment" before).
#[cfg(feature = "mujoco")]
#[test]
fn too_few_random_segments_still_start_ppo() {
    let dir = std::env::temp_dir().join(format!("rlhf-cli-few-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args([
            "train",
            "--reward",
            "learned",
            "--env",
            "InvertedPendulum-v5",
        ])
        .args(["--total-steps", "4096", "--seed", "1"])
        .args(["--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let summary = std::fs::read_to_string(dir.join("summary.json"));
    let _ = std::fs::remove_dir_all(&dir);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("segments wanted"), "{err}");
    assert!(summary.is_ok(), "no summary.json: {err}");
}

/// `--never-terminate` reaches the policy's envs: on Hopper-v5, where this policy falls within
/// a few dozen steps, every training episode lasts the 1000-step time limit.
#[cfg(feature = "mujoco")]
#[test]
fn never_terminate_runs_hopper_episodes_to_the_time_limit() {
    let dir = std::env::temp_dir().join(format!("rlhf-cli-never-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let episode_lengths = |name: &str, flags: &[&str]| -> Vec<f64> {
        let run = dir.join(name);
        let out = Command::new(env!("CARGO_BIN_EXE_trainer"))
            .args(["train", "--reward", "learned", "--env", "Hopper-v5"])
            .args([
                "--total-steps",
                "2048",
                "--num-envs",
                "2",
                "--num-steps",
                "512",
            ])
            .args(["--initial-queries", "2", "--steps-per-query", "1000"])
            .args(["--reward-updates-every", "1000", "--sync-reward"])
            .args(["--eval-every", "0", "--checkpoint-every", "0"])
            .args(["--final-eval-episodes", "1", "--seed", "1"])
            .args(["--out", run.to_str().unwrap()])
            .args(flags)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        lines(&run.join("metrics.jsonl"))
            .iter()
            .filter_map(|l| l.get("charts/episodic_length").and_then(|v| v.as_f64()))
            .collect()
    };
    let falls = episode_lengths("terminating", &[]);
    assert!(falls.iter().any(|&l| l < 1000.0), "{falls:?}");
    let never = episode_lengths("never", &["--never-terminate"]);
    assert!(
        !never.is_empty(),
        "no episode ended within 1024 steps per env"
    );
    assert!(never.iter().all(|&l| l == 1000.0), "{never:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
