//! The `label-bot` binary against the real labelling server (`common::Server`: in-process on
//! 127.0.0.1:0 with a fresh SQLite file): it fetches every waiting query, answers as the oracle
//! would, and the trainer-side view (`preferences`) gets exactly those answers as μ.

mod common;

use common::Server;
use serde_json::{Value, json};
use std::process::Command;
use std::time::Duration;
use trainer::env::make;
use trainer::labels::teacher::Teacher;
use wire::{Choice, Clip};

/// A 25-step Pendulum-v1 clip under constant torque `u` from state `[th, 0]`.
fn clip(th: f64, u: f32) -> Clip {
    let mut env = make("Pendulum-v1").unwrap();
    env.reset(Some(0));
    env.set_state(&[th, 0.0]).unwrap();
    let mut obs = vec![vec![th.cos(), th.sin(), 0.0]];
    let mut actions = Vec::new();
    for _ in 0..25 {
        let s = env.step(&[u]);
        obs.push(s.obs.iter().map(|&x| x as f64).collect());
        actions.push(vec![u as f64]);
    }
    Clip {
        env: "Pendulum-v1".into(),
        fps: 30.0,
        observations: obs,
        actions,
        render: None,
    }
}

#[test]
fn label_bot_answers_every_query_as_the_oracle() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(&dir.path().join("bot.db"), 0, Duration::from_secs(120));
    let base = server.base.clone();
    let token = server.post("/api/v1/labellers", json!({"name": "bot"}))["token"]
        .as_str()
        .unwrap()
        .to_string();
    let run = server.post("/api/v1/runs", json!({"name": "t", "env": "Pendulum-v1"}))["id"]
        .as_i64()
        .unwrap();
    let pairs: Vec<(Clip, Clip)> = vec![
        (clip(0.1, 0.0), clip(3.0, 0.0)),
        (clip(3.0, 2.0), clip(0.2, -1.0)),
        (clip(1.0, 1.0), clip(1.0, -1.0)),
        (clip(-2.0, 0.5), clip(-0.5, 0.5)),
        (clip(0.0, 0.0), clip(0.0, 0.0)),
    ];
    let queries: Vec<Value> = pairs
        .iter()
        .enumerate()
        .map(|(i, (l, r))| json!({"client_id": format!("q{i}"), "left": l, "right": r}))
        .collect();
    server.post(
        &format!("/api/v1/runs/{run}/queries"),
        json!({ "queries": queries }),
    );

    let out = Command::new(env!("CARGO_BIN_EXE_label-bot"))
        .args([
            "--server",
            &base,
            "--token",
            &token,
            "--exit-when-idle",
            "1",
            "--poll-seconds",
            "0.2",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(summary["answered"], 5);

    let prefs = server.get(&format!("/api/v1/runs/{run}/preferences?after=0&limit=100"));
    let prefs = prefs["preferences"].as_array().unwrap();
    assert_eq!(
        prefs.len(),
        5,
        "every answered query reaches the trainer's view"
    );
    let oracle = Teacher::oracle();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    for p in prefs {
        let i: usize = p["client_id"].as_str().unwrap()[1..].parse().unwrap();
        let want = oracle.judge(&pairs[i].0, &pairs[i].1, &mut rng).unwrap();
        let mu: Vec<f64> = p["mu"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(Some([mu[0], mu[1]]), want.mu(), "query {i}");
    }
    // The upright clip beats the hanging one; identical clips are equal.
    let by_id = |i: usize| {
        prefs
            .iter()
            .find(|p| p["client_id"] == format!("q{i}"))
            .unwrap()["mu"]
            .clone()
    };
    assert_eq!(by_id(0), json!([1.0, 0.0]));
    assert_eq!(by_id(4), json!([0.5, 0.5]));
    assert_eq!(
        oracle.judge(&pairs[4].0, &pairs[4].1, &mut rng).unwrap(),
        Choice::Equal
    );

    // A wrong token stops the bot with a message naming the flag.
    let bad = Command::new(env!("CARGO_BIN_EXE_label-bot"))
        .args([
            "--server",
            &base,
            "--token",
            "lab_wrong",
            "--exit-when-idle",
            "1",
        ])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("--token"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );

    server.stop();
}
