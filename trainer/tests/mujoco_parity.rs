//! Parity of the MuJoCo v5 ports with Gymnasium 1.4.0 + mujoco 3.17.0: every case recorded by
//! `scripts/record_mujoco_fixtures.py` in `fixtures/mujoco_*.json` is replayed from its start
//! state (`qpos ++ qvel`) through our port.
//!
//! Tolerance: observations (the float64 ones, [`Env::obs_f64`]) and rewards within
//! 1e-6 relative (plus 1e-9 absolute, for values at zero), termination and truncation flags
//! identical, on every step. The public `replay` path (f32 observations) is checked too, within
//! f32 rounding of the same. Each test prints its figures (run with `--nocapture`): cases,
//! steps, max relative differences and how many steps were bit-exact.
#![cfg(feature = "mujoco")]

use serde::Deserialize;
use trainer::cli::replay::{ReplayInput, replay};
use trainer::env::make;

#[derive(Deserialize)]
struct Fixture {
    gymnasium: String,
    mujoco: String,
    env: String,
    case_names: Vec<String>,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    env: String,
    state: Vec<f64>,
    actions: Vec<Vec<f32>>,
    steps: Vec<RecStep>,
}

#[derive(Deserialize)]
struct RecStep {
    obs: Vec<f64>,
    reward: f64,
    terminated: bool,
    truncated: bool,
}

const REL: f64 = 1e-6;
const ABS: f64 = 1e-9;

fn rel_diff(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else {
        (a - b).abs() / b.abs().max(ABS / REL)
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= REL * b.abs() + ABS
}

fn check(file: &str) {
    let path = format!("{}/tests/fixtures/{file}", env!("CARGO_MANIFEST_DIR"));
    let fx: Fixture = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(
        (fx.gymnasium.as_str(), fx.mujoco.as_str()),
        ("1.4.0", "3.17.0")
    );
    let (mut max_obs, mut max_rew, mut exact, mut total) = (0.0f64, 0.0f64, 0usize, 0usize);
    let (mut terminating, mut truncating) = (0, 0);
    for (case, label) in fx.cases.iter().zip(&fx.case_names) {
        assert_eq!(case.env, fx.env);
        let mut env = make(&case.env).unwrap();
        env.reset(Some(0));
        env.set_state(&case.state).unwrap();
        assert_eq!(
            env.state(),
            case.state,
            "{label}: set_state/state round trip"
        );
        let replayed = replay(&ReplayInput {
            env: case.env.clone(),
            state: case.state.clone(),
            actions: case.actions.clone(),
        })
        .unwrap();
        assert_eq!(replayed.steps.len(), case.steps.len());
        terminating += case.steps.iter().any(|s| s.terminated) as usize;
        truncating += case.steps.iter().any(|s| s.truncated) as usize;
        for (t, ((a, theirs), via_replay)) in case
            .actions
            .iter()
            .zip(&case.steps)
            .zip(&replayed.steps)
            .enumerate()
        {
            total += 1;
            let s = env.step(a);
            let ours = env
                .obs_f64()
                .expect("MuJoCo tasks keep the float64 observation");
            assert_eq!(
                ours.len(),
                theirs.obs.len(),
                "{label}, step {t}: obs length"
            );
            let d_obs = ours
                .iter()
                .zip(&theirs.obs)
                .map(|(&x, &y)| rel_diff(x, y))
                .fold(0.0, f64::max);
            let d_rew = rel_diff(s.reward, theirs.reward);
            max_obs = max_obs.max(d_obs);
            max_rew = max_rew.max(d_rew);
            if ours == theirs.obs && s.reward == theirs.reward {
                exact += 1;
            }
            assert!(
                ours.iter().zip(&theirs.obs).all(|(&x, &y)| close(x, y)),
                "{label}, step {t}: obs {ours:?} vs gymnasium {:?}",
                theirs.obs
            );
            assert!(
                close(s.reward, theirs.reward),
                "{label}, step {t}: reward {} vs gymnasium {}",
                s.reward,
                theirs.reward
            );
            assert_eq!(
                (s.terminated, s.truncated),
                (theirs.terminated, theirs.truncated),
                "{label}, step {t}: flags"
            );
            // The replay path: the same step with the observation rounded to f32.
            assert_eq!(
                via_replay.reward, s.reward,
                "{label}, step {t}: replay reward"
            );
            assert_eq!(
                (via_replay.terminated, via_replay.truncated),
                (s.terminated, s.truncated)
            );
            for (&r, &y) in via_replay.obs.iter().zip(&theirs.obs) {
                assert!(
                    (r - y).abs() <= (REL + 6e-8) * y.abs() + ABS + f64::from(f32::MIN_POSITIVE),
                    "{label}, step {t}: replay obs {r} vs gymnasium {y}"
                );
            }
        }
    }
    println!(
        "{}: {} cases ({terminating} terminate, {truncating} reach the time limit), {total} steps, \
         max rel Δobs {max_obs:.1e}, max rel Δreward {max_rew:.1e}, {exact}/{total} steps bit-exact",
        fx.env,
        fx.cases.len()
    );
}

#[test]
fn inverted_pendulum_v5_matches_gymnasium() {
    check("mujoco_inverted_pendulum_v5.json");
}

#[test]
fn hopper_v5_matches_gymnasium() {
    check("mujoco_hopper_v5.json");
}

#[test]
fn half_cheetah_v5_matches_gymnasium() {
    check("mujoco_half_cheetah_v5.json");
}

#[test]
fn inverted_double_pendulum_v5_matches_gymnasium() {
    check("mujoco_inverted_double_pendulum_v5.json");
}

#[test]
fn reacher_v5_matches_gymnasium() {
    check("mujoco_reacher_v5.json");
}

#[test]
fn swimmer_v5_matches_gymnasium() {
    check("mujoco_swimmer_v5.json");
}

#[test]
fn walker2d_v5_matches_gymnasium() {
    check("mujoco_walker2d_v5.json");
}

#[test]
fn ant_v5_matches_gymnasium() {
    check("mujoco_ant_v5.json");
}
