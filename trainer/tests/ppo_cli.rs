//! PPO end to end: it learns Pendulum-v1 from the true reward in a short budget, and the
//! `train` → `eval` command-line round trip works as documented.

use std::process::Command;
use trainer::env::VecEnv;
use trainer::ppo::{Ppo, PpoConfig, evaluate};

/// A random policy scores about −1200 on Pendulum-v1; 60k steps of PPO with the defaults get
/// most seeds near the swing-up (−150 … −300 over 10 episodes). −500 leaves room for noise
/// and still fails if learning breaks.
#[test]
fn ppo_learns_pendulum_in_60k_steps() {
    let cfg = PpoConfig::default();
    let mut envs = VecEnv::new("Pendulum-v1", cfg.num_envs).unwrap();
    envs.reset(1);
    let total = 60_000;
    let mut ppo = Ppo::new(cfg, "Pendulum-v1", 3, 1, 1, total);
    let before = evaluate(&ppo.agent, 10, 10_000).unwrap().mean_return;
    while ppo.global_step < total {
        ppo.iterate(&mut envs);
    }
    let after = evaluate(&ppo.agent, 10, 10_000).unwrap().mean_return;
    println!("eval mean return: {before:.1} before, {after:.1} after {total} steps");
    assert!(
        before < -900.0,
        "an untrained policy should not swing up ({before})"
    );
    assert!(after > -500.0, "PPO should learn the swing-up ({after})");
}

#[test]
fn train_writes_a_run_folder_that_eval_reads() {
    let dir = std::env::temp_dir().join(format!("ppo-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let exe = env!("CARGO_BIN_EXE_trainer");
    let out = Command::new(exe)
        .args([
            "train",
            "--env",
            "MountainCarContinuous-v0",
            "--total-steps",
            "2048",
            "--num-steps",
            "128",
        ])
        .args([
            "--eval-every",
            "1024",
            "--eval-episodes",
            "1",
            "--final-eval-episodes",
            "2",
            "--checkpoint-every",
            "1024",
        ])
        .arg("--out")
        .arg(&dir)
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
        "agent.safetensors",
        "summary.json",
        "checkpoints/agent_1024.safetensors",
    ] {
        assert!(dir.join(f).exists(), "missing {f}");
    }
    let metrics = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = metrics
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "2048 steps / (4 envs × 128) = 4 updates");
    for key in [
        "global_step",
        "losses/approx_kl",
        "losses/value_loss",
        "losses/entropy",
        "charts/SPS",
    ] {
        assert!(lines[0].get(key).is_some(), "metric {key} missing");
    }
    assert!(lines[1].get("eval/mean_return").is_some());

    let ev = Command::new(exe)
        .args(["eval", "--episodes", "3", "--checkpoint"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        ev.status.success(),
        "{}",
        String::from_utf8_lossy(&ev.stderr)
    );
    let stdout = String::from_utf8_lossy(&ev.stdout);
    let last: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(last["env"], "MountainCarContinuous-v0");
    assert_eq!(last["episodes"], 3);
    assert!(last["mean_return"].is_number() && last["std_return"].is_number());

    let bad = Command::new(exe)
        .args(["eval", "--checkpoint", "/nonexistent/run"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--checkpoint /nonexistent/run"));
    let bad = Command::new(exe)
        .args(["train", "--env", "Nope-v0"])
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("--env: unknown environment id \"Nope-v0\"")
    );
    let bad = Command::new(exe)
        .args(["train", "--minibatch-size", "1"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--minibatch-size"));
    std::fs::remove_dir_all(&dir).unwrap();
}
