//! The true reward of a MuJoCo clip, computed from the clip alone (`env::true_reward`), equals
//! the env's reward on every step, terminal steps included: over the replayed Gymnasium
//! fixtures (`fixtures/mujoco_*.json`, from their recorded start states) and over random
//! episodes from seeded resets (uniform actions within the bounds and within twice the
//! bounds, where MuJoCo clamps the control but the control cost sees the raw action).
//!
//! Each step is scored as the teacher scores it: the f32 observations widened to f64, the
//! action, and the env's render rows before and after the step (`Env::render_state`, called
//! before any reset). Tolerance 1e-6 relative (+1e-9 absolute); prints how many steps were
//! bit-exact (run with `--nocapture`).
#![cfg(feature = "mujoco")]

use rand::{RngExt, SeedableRng};
use serde::Deserialize;
use trainer::env::true_reward::{ClipStep, MujocoTask, clip_rewards, transition_reward};
use trainer::env::{Env, make};

#[derive(Deserialize)]
struct Fixture {
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    state: Vec<f64>,
    actions: Vec<Vec<f32>>,
}

#[derive(Default)]
struct Tally {
    steps: usize,
    exact: usize,
    terminal: usize,
    max_rel: f64,
}

fn widen(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| v as f64).collect()
}

/// Steps `env` with `action`, scores the step from the clip's view and compares; returns
/// whether the episode ended.
fn check_step(
    env: &mut dyn Env,
    id: &str,
    obs: &mut Vec<f64>,
    action: &[f32],
    t: &mut Tally,
) -> bool {
    let render = env.render_state().unwrap();
    let s = env.step(action);
    let next_render = env.render_state().unwrap();
    let next_obs = widen(&s.obs);
    let ours = transition_reward(
        id,
        &ClipStep {
            obs,
            action: &widen(action),
            next_obs: &next_obs,
            render: Some(&render),
            next_render: Some(&next_render),
        },
    )
    .unwrap();
    let rel = (ours - s.reward).abs() / s.reward.abs().max(1e-3);
    assert!(
        (ours - s.reward).abs() <= 1e-6 * s.reward.abs() + 1e-9,
        "{id} step {}: clip reward {ours}, env reward {} (terminated {})",
        t.steps,
        s.reward,
        s.terminated
    );
    t.steps += 1;
    t.exact += (ours == s.reward) as usize;
    t.terminal += s.terminated as usize;
    t.max_rel = t.max_rel.max(rel);
    *obs = next_obs;
    s.terminated || s.truncated
}

fn check(task: MujocoTask, fixture: &str) -> Tally {
    let id = task.id();
    let mut t = Tally::default();
    // The recorded Gymnasium cases, from their start states.
    let path = format!("{}/tests/fixtures/{fixture}", env!("CARGO_MANIFEST_DIR"));
    let fx: Fixture = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    for case in &fx.cases {
        let mut env = make(id).unwrap();
        env.reset(Some(0));
        env.set_state(&case.state).unwrap();
        let mut obs = env
            .obs_f64()
            .unwrap()
            .iter()
            .map(|&x| x as f32 as f64)
            .collect();
        for a in &case.actions {
            if check_step(env.as_mut(), id, &mut obs, a, &mut t) {
                break;
            }
        }
    }
    // Random episodes, to their ends (termination or the time limit).
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for (episode, scale) in [(0u64, 1.0f32), (1, 2.0), (2, 1.0), (3, 2.0)] {
        let mut env = make(id).unwrap();
        let spec = env.spec().clone();
        let mut obs = widen(&env.reset(Some(100 + episode)));
        loop {
            let a: Vec<f32> = spec
                .action_low
                .iter()
                .zip(&spec.action_high)
                .map(|(&lo, &hi)| scale * (lo + (hi - lo) * rng.random::<f32>()))
                .collect();
            if check_step(env.as_mut(), id, &mut obs, &a, &mut t) {
                break;
            }
        }
    }
    println!(
        "{id}: {} steps, {} terminal, max rel Δ {:.1e}, bit-exact {}/{}",
        t.steps, t.terminal, t.max_rel, t.exact, t.steps
    );
    t
}

fn check_terminating(task: MujocoTask, fixture: &str) {
    let t = check(task, fixture);
    assert!(t.terminal > 0, "{task:?}: no terminal step was checked");
}

#[test]
fn inverted_pendulum() {
    check_terminating(
        MujocoTask::InvertedPendulum,
        "mujoco_inverted_pendulum_v5.json",
    );
}

#[test]
fn inverted_double_pendulum() {
    check_terminating(
        MujocoTask::InvertedDoublePendulum,
        "mujoco_inverted_double_pendulum_v5.json",
    );
}

#[test]
fn reacher() {
    check(MujocoTask::Reacher, "mujoco_reacher_v5.json");
}

#[test]
fn swimmer() {
    check(MujocoTask::Swimmer, "mujoco_swimmer_v5.json");
}

#[test]
fn half_cheetah() {
    check(MujocoTask::HalfCheetah, "mujoco_half_cheetah_v5.json");
}

#[test]
fn hopper() {
    check_terminating(MujocoTask::Hopper, "mujoco_hopper_v5.json");
}

#[test]
fn walker2d() {
    check_terminating(MujocoTask::Walker2d, "mujoco_walker2d_v5.json");
}

#[test]
fn ant() {
    check_terminating(MujocoTask::Ant, "mujoco_ant_v5.json");
}

/// The same through a whole `wire::Clip`, as the teacher (and the label-bot) gets it.
#[test]
fn clip_rewards_of_a_hopper_clip_are_the_env_rewards() {
    let mut env = make("Hopper-v5").unwrap();
    let spec = env.spec().clone();
    let mut clip = wire::Clip {
        env: spec.id.to_string(),
        fps: spec.fps,
        observations: vec![widen(&env.reset(Some(5)))],
        actions: vec![],
        render: Some(vec![env.render_state().unwrap()]),
    };
    let mut rewards = vec![];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    for _ in 0..60 {
        let a: Vec<f32> = (0..spec.act_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let s = env.step(&a);
        clip.observations.push(widen(&s.obs));
        clip.actions.push(widen(&a));
        clip.render
            .as_mut()
            .unwrap()
            .push(env.render_state().unwrap());
        rewards.push(s.reward);
        if s.terminated {
            break;
        }
    }
    clip.validate().unwrap();
    assert_eq!(clip_rewards(&clip).unwrap(), rewards);
}

/// A segment that a termination cuts short is padded by the collector with the absorbing
/// state (`TerminatedSegments::Pad`); from the clip alone, its real steps score the env's
/// rewards and every padded step 0, on every terminating task (InvertedDoublePendulum's
/// distance penalty and Ant's contact cost would not be 0 on a repeated terminal state).
#[test]
fn a_padded_terminal_segment_scores_the_env_rewards_then_zero() {
    use trainer::rlhf::segment::{SegmentCollector, TerminatedSegments, Transition};
    const LEN: usize = 25;
    for task in [
        MujocoTask::InvertedPendulum,
        MujocoTask::InvertedDoublePendulum,
        MujocoTask::Hopper,
        MujocoTask::Walker2d,
        MujocoTask::Ant,
    ] {
        let mut padded_segments = 0;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        // Episodes until one's last segment needed padding (Ant falls rarely: 2× actions).
        for seed in 0..40 {
            let mut env = make(task.id()).unwrap();
            let spec = env.spec().clone();
            let mut c =
                SegmentCollector::new(1, LEN, spec.obs_dim, spec.act_dim, TerminatedSegments::Pad);
            let mut obs = env.reset(Some(seed));
            let mut render = env.render_state();
            let mut rewards = Vec::new();
            let mut last = None;
            let terminated = loop {
                let a: Vec<f32> = spec
                    .action_low
                    .iter()
                    .zip(&spec.action_high)
                    .map(|(&lo, &hi)| 2.0 * (lo + (hi - lo) * rng.random::<f32>()))
                    .collect();
                let s = env.step(&a);
                let next_render = env.render_state();
                rewards.push(s.reward);
                let tr = Transition {
                    env_index: 0,
                    obs: std::mem::replace(&mut obs, s.obs.clone()),
                    action: a.clone(),
                    next_obs: s.obs.clone(),
                    true_reward: s.reward,
                    predicted_reward: 0.0,
                    done: s.terminated || s.truncated,
                    terminated: s.terminated,
                    render: std::mem::replace(&mut render, next_render.clone()),
                    next_render,
                };
                if let Some(seg) = c.push(&tr) {
                    last = Some(seg);
                }
                if tr.done {
                    break tr.terminated;
                }
            };
            let real = rewards.len() % LEN;
            if real == 0 || !terminated {
                continue; // no padding needed (or the time limit ended it)
            }
            let seg = last.expect("the terminated episode's last segment is kept");
            let clip = seg.to_clip(task.id(), spec.fps);
            clip.validate().unwrap();
            let scored = clip_rewards(&clip).unwrap();
            assert_eq!(scored.len(), LEN, "{task:?}");
            assert_eq!(
                scored[..real],
                rewards[rewards.len() - real..],
                "{task:?}: real steps"
            );
            assert!(
                scored[real..].iter().all(|&r| r == 0.0),
                "{task:?}: {scored:?}"
            );
            assert_eq!(seg.true_rewards[real..], vec![0.0; LEN - real][..]);
            padded_segments += 1;
        }
        assert!(padded_segments > 0, "{task:?}: no episode needed padding");
    }
}
