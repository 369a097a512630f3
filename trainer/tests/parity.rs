//! Parity with Gymnasium 1.4.0: every recorded case in `fixtures/` (made by
//! `scripts/record_gym_fixtures.py` from the real Gymnasium under numpy 2) is replayed through our
//! ports. Tolerances: |Δobs| ≤ 1e-5, |Δreward| ≤ 1e-4, flags identical; the ports
//! are in fact bit-exact, which the test also checks so that a regression shows at once.

use serde::Deserialize;
use std::io::Write;
use std::process::{Command, Stdio};
use trainer::cli::replay::{ReplayInput, ReplayStep, replay};

#[derive(Deserialize)]
struct Fixture {
    gymnasium: String,
    case_names: Vec<String>,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    env: String,
    state: Vec<f64>,
    actions: Vec<Vec<f32>>,
    steps: Vec<ReplayStep>,
}

fn check_file(name: &str) {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    let fx: Fixture = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(fx.gymnasium, "1.4.0");
    let (mut max_obs, mut max_rew, mut inexact, mut total) = (0.0f64, 0.0f64, 0usize, 0usize);
    for (case, label) in fx.cases.iter().zip(&fx.case_names) {
        let input = ReplayInput {
            env: case.env.clone(),
            state: case.state.clone(),
            actions: case.actions.clone(),
        };
        let out = replay(&input).unwrap();
        assert_eq!(out.steps.len(), case.steps.len(), "{label}");
        for (t, (ours, theirs)) in out.steps.iter().zip(&case.steps).enumerate() {
            total += 1;
            let d_obs = ours
                .obs
                .iter()
                .zip(&theirs.obs)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let d_rew = (ours.reward - theirs.reward).abs();
            max_obs = max_obs.max(d_obs);
            max_rew = max_rew.max(d_rew);
            if ours != theirs {
                inexact += 1;
            }
            assert!(
                d_obs <= 1e-5,
                "{label}, step {t}: obs {:?} vs gymnasium {:?}",
                ours.obs,
                theirs.obs
            );
            assert!(
                d_rew <= 1e-4,
                "{label}, step {t}: reward {} vs gymnasium {}",
                ours.reward,
                theirs.reward
            );
            assert_eq!(
                (ours.terminated, ours.truncated),
                (theirs.terminated, theirs.truncated),
                "{label}, step {t}: flags differ"
            );
        }
    }
    println!(
        "{name}: {} cases, {total} steps, max |Δobs| {max_obs:e}, max |Δreward| {max_rew:e}, {inexact} steps not bit-exact",
        fx.cases.len()
    );
    assert_eq!(
        inexact, 0,
        "{name}: {inexact} of {total} steps are within tolerance but not bit-exact"
    );
}

#[test]
fn pendulum_v1_matches_gymnasium() {
    check_file("pendulum_v1.json");
}

#[test]
fn mountain_car_continuous_v0_matches_gymnasium() {
    check_file("mountain_car_continuous_v0.json");
}

fn run_replay(stdin: &str) -> (bool, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .arg("replay")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn replay_subcommand_speaks_the_documented_json() {
    let (ok, stdout, _) = run_replay(
        r#"{"env": "Pendulum-v1", "state": [3.141592653589793, 0.0], "actions": [[5.0], [5.0]]}"#,
    );
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let steps = v["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 2);
    // Gymnasium's first step from hanging down with torque clipped to 2 (fixture case 0).
    assert_eq!(steps[0]["obs"][2].as_f64().unwrap(), 0.30000001192092896);
    assert_eq!(steps[0]["reward"].as_f64().unwrap(), -9.873604401279348);
    assert_eq!(steps[0]["terminated"], false);
    assert_eq!(steps[0]["truncated"], false);
}

#[test]
fn replay_rejects_bad_input_with_a_clear_message() {
    let cases = [
        ("not json", "JSON"),
        (
            r#"{"env": "CartPole-v1", "state": [0, 0], "actions": []}"#,
            "unknown environment id \"CartPole-v1\"",
        ),
        (
            r#"{"env": "Pendulum-v1", "state": [0], "actions": []}"#,
            "state must have 2 values",
        ),
        (
            r#"{"env": "Pendulum-v1", "state": [0, 0], "actions": [[1, 2]]}"#,
            "actions[0] must have 1 values",
        ),
        (
            r#"{"env": "Pendulum-v1", "state": [0, 0], "actions": [[1e999]]}"#,
            "JSON",
        ),
        (r#"{"env": "Pendulum-v1", "state": [0, 0]}"#, "actions"),
    ];
    for (input, want) in cases {
        let (ok, _, stderr) = run_replay(input);
        assert!(!ok, "{input} should fail");
        assert!(
            stderr.contains(want),
            "{input}: stderr {stderr:?} should mention {want:?}"
        );
    }
}
