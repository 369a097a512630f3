//! The task's true reward of one transition, computed from what a clip holds: the observation
//! before the step, the action, the observation after it, and the env's render rows at both
//! (a teacher judges a clip only from its contents, as a person in the browser does). Each
//! registered environment's row in [`super::REGISTRY`] names its function here
//! ([`pendulum_step`], [`mountain_car_step`], [`mujoco_step`]); [`transition_reward`] and
//! [`clip_rewards`] look it up by id. The tests step the real environments and compare, step
//! by step, terminal steps included.
//!
//! - `Pendulum-v1`: the reward depends on the state before the step; θ = atan2(sin θ, cos θ)
//!   and θ̇ are read back from the float32 observation `[cos θ, sin θ, θ̇]`, so the result
//!   agrees with the env's to ~1e-6 (the env uses its float64 state).
//! - `MountainCarContinuous-v0`: `−0.1·a²` of the unclipped action, plus 100 when the next
//!   observation is at the goal (position ≥ 0.45 and velocity ≥ 0, compared in float32).
//! - The eight MuJoCo v5 tasks ([`mujoco_reward`]): the env ports' own reward terms and health
//!   checks ([`crate::env::mujoco_reward`], one definition for both), fed with the float64
//!   numbers each task puts at the head of its render row (x positions, the inputs of the
//!   health checks, the pendulum's tip, the fingertip and target, Ant's contact forces;
//!   layouts in docs/MUJOCO.md) and the float32 action: the result equals the env's reward to
//!   the last bit. No MuJoCo library is needed here, so the label-bot scores MuJoCo clips
//!   without the `mujoco` feature.
//!
//! **The absorbing state.** A step taken *from* a terminal state (the env's own termination
//! condition, read from the same numbers) earns 0, whatever its terms would say: after a
//! termination the episode is over, and a clip that continues past it is the collector's
//! padding (`rlhf::segment`'s `TerminatedSegments::Pad`). Real steps never start at a terminal
//! state (the env resets), so this changes no real step's reward; it keeps e.g.
//! MountainCar's goal bonus or InvertedDoublePendulum's distance penalty from being counted
//! again on every padded step.

use crate::env::mujoco_reward::{
    ant, half_cheetah, hopper, inverted_double_pendulum, inverted_pendulum, reacher, swimmer,
    walker2d,
};
use crate::env::{mountain_car, pendulum};

/// Why a clip's true reward cannot be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NoRewardFunction {
    #[error(
        "no true-reward function for environment {0:?} (known: Pendulum-v1, MountainCarContinuous-v0 and the MuJoCo v5 tasks)"
    )]
    UnknownEnv(String),
    #[error(
        "{env}: the true reward needs render rows of at least {need} numbers (the env's render_state); the clip has {got:?}"
    )]
    Render {
        env: String,
        need: usize,
        got: Option<usize>,
    },
}

/// One step of a clip, as the teacher sees it.
#[derive(Clone, Copy, Debug)]
pub struct ClipStep<'a> {
    pub obs: &'a [f64],
    pub action: &'a [f64],
    pub next_obs: &'a [f64],
    /// The env's render rows at `obs` and at `next_obs`, when the clip has them.
    pub render: Option<&'a [f64]>,
    pub next_render: Option<&'a [f64]>,
}

/// The true reward of one step of a clip of `env`: its registered reward function.
pub fn transition_reward(env: &str, step: &ClipStep) -> Result<f64, NoRewardFunction> {
    let registered =
        super::registered(env).ok_or_else(|| NoRewardFunction::UnknownEnv(env.to_string()))?;
    (registered.reward)(step)
}

/// `Pendulum-v1`'s reward of a clip's step, from the observation before it.
pub fn pendulum_step(step: &ClipStep) -> Result<f64, NoRewardFunction> {
    let obs = step.obs;
    let th = obs[1].atan2(obs[0]);
    Ok(pendulum::reward(th, obs[2], step.action[0] as f32))
}

/// `MountainCarContinuous-v0`'s reward of a clip's step (0 from the absorbing goal).
pub fn mountain_car_step(step: &ClipStep) -> Result<f64, NoRewardFunction> {
    if mountain_car_at_goal(step.obs) {
        return Ok(0.0); // the absorbing state
    }
    let next = step.next_obs;
    Ok(mountain_car::reward(
        step.action[0] as f32,
        mountain_car_at_goal(next),
    ))
}

/// A MuJoCo task's reward of a clip's step, from the render rows before and after it (0 from
/// a terminal state); refused when the clip has no long enough render rows.
pub fn mujoco_step(task: MujocoTask, step: &ClipStep) -> Result<f64, NoRewardFunction> {
    let need = task.render_head();
    let long_enough = |r: Option<&[f64]>| r.is_some_and(|r| r.len() >= need);
    match (step.render, step.next_render) {
        (Some(before), Some(after)) if long_enough(Some(before)) && long_enough(Some(after)) => {
            if task.terminates(step.obs, before) {
                return Ok(0.0); // the absorbing state
            }
            Ok(mujoco_reward(task, step, before, after))
        }
        _ => Err(NoRewardFunction::Render {
            env: task.id().to_string(),
            need,
            got: step.render.map(<[f64]>::len),
        }),
    }
}

/// MountainCarContinuous-v0's goal (position ≥ 0.45 and velocity ≥ 0, compared in float32).
fn mountain_car_at_goal(obs: &[f64]) -> bool {
    obs[0] as f32 >= 0.45f32 && obs[1] as f32 >= 0.0f32
}

/// The per-step true rewards of a clip (T+1 observations and render rows, T actions).
pub fn clip_rewards(clip: &wire::Clip) -> Result<Vec<f64>, NoRewardFunction> {
    let row = |t: usize| {
        clip.render
            .as_ref()
            .and_then(|r| r.get(t))
            .map(Vec::as_slice)
    };
    (0..clip.steps())
        .map(|t| {
            transition_reward(
                &clip.env,
                &ClipStep {
                    obs: &clip.observations[t],
                    action: &clip.actions[t],
                    next_obs: &clip.observations[t + 1],
                    render: row(t),
                    next_render: row(t + 1),
                },
            )
        })
        .collect()
}

/// The MuJoCo v5 tasks (ids as in `env::mujoco`, which is behind the `mujoco` feature).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MujocoTask {
    InvertedPendulum,
    InvertedDoublePendulum,
    Reacher,
    Swimmer,
    HalfCheetah,
    Hopper,
    Walker2d,
    Ant,
}

/// Ant's bodies, world included (`cfrc_ext` has a row for each).
const ANT_BODIES: usize = 14;

impl MujocoTask {
    pub const ALL: [MujocoTask; 8] = [
        Self::InvertedPendulum,
        Self::InvertedDoublePendulum,
        Self::Reacher,
        Self::Swimmer,
        Self::HalfCheetah,
        Self::Hopper,
        Self::Walker2d,
        Self::Ant,
    ];

    pub const fn id(self) -> &'static str {
        match self {
            Self::InvertedPendulum => "InvertedPendulum-v5",
            Self::InvertedDoublePendulum => "InvertedDoublePendulum-v5",
            Self::Reacher => "Reacher-v5",
            Self::Swimmer => "Swimmer-v5",
            Self::HalfCheetah => "HalfCheetah-v5",
            Self::Hopper => "Hopper-v5",
            Self::Walker2d => "Walker2d-v5",
            Self::Ant => "Ant-v5",
        }
    }

    pub fn from_id(id: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.id() == id)
    }

    /// How many leading numbers of the task's render row the reward reads (for Ant, the
    /// whole row: torso x, y, 13 bodies × 7, then 14 × 6 contact forces).
    pub fn render_head(self) -> usize {
        match self {
            Self::InvertedPendulum | Self::Swimmer => 2,
            Self::HalfCheetah | Self::Walker2d => 3,
            Self::Hopper => 4,
            Self::InvertedDoublePendulum => 5,
            Self::Reacher => 6,
            Self::Ant => 2 + 13 * 7 + ANT_BODIES * 6,
        }
    }

    /// Whether the state of observation `obs` and render row `row` is healthy, i.e. the env
    /// does not terminate there (always, for the tasks that never terminate): the env's own
    /// `is_healthy`, on the row's numbers.
    pub fn healthy(self, obs: &[f64], row: &[f64]) -> bool {
        let finite = || obs.iter().all(|x| x.is_finite());
        match self {
            Self::InvertedPendulum => inverted_pendulum::is_healthy(finite(), row[1]),
            Self::InvertedDoublePendulum => inverted_double_pendulum::is_healthy(row[2]),
            Self::Reacher | Self::Swimmer | Self::HalfCheetah => true,
            // The row's max |·| of (qpos ++ qvel)[2:] (NaN if any is NaN) stands for the range.
            Self::Hopper => {
                let state_ok = row[3] < hopper::HEALTHY_STATE_RANGE.1;
                hopper::is_healthy(row[1], row[2], state_ok)
            }
            Self::Walker2d => walker2d::is_healthy(row[1], row[2]),
            // z of the torso, the first body's position.
            Self::Ant => ant::is_healthy(finite(), row[2 + 2]),
        }
    }

    /// Whether the env terminates at this state (every terminating v5 task terminates exactly
    /// when it is unhealthy; Reacher, Swimmer and HalfCheetah never do).
    pub fn terminates(self, obs: &[f64], row: &[f64]) -> bool {
        !self.healthy(obs, row)
    }

    /// `model.opt.timestep · frame_skip`, as `MujocoEnv.dt` (timesteps of the XML files).
    fn dt(self) -> f64 {
        let (timestep, frame_skip) = match self {
            Self::InvertedPendulum => (inverted_pendulum::TIMESTEP, inverted_pendulum::FRAME_SKIP),
            Self::InvertedDoublePendulum => (
                inverted_double_pendulum::TIMESTEP,
                inverted_double_pendulum::FRAME_SKIP,
            ),
            Self::Reacher => (reacher::TIMESTEP, reacher::FRAME_SKIP),
            Self::Swimmer => (swimmer::TIMESTEP, swimmer::FRAME_SKIP),
            Self::HalfCheetah => (half_cheetah::TIMESTEP, half_cheetah::FRAME_SKIP),
            Self::Hopper => (hopper::TIMESTEP, hopper::FRAME_SKIP),
            Self::Walker2d => (walker2d::TIMESTEP, walker2d::FRAME_SKIP),
            Self::Ant => (ant::TIMESTEP, ant::FRAME_SKIP),
        };
        timestep * frame_skip as f64
    }
}

/// Gymnasium v5's reward of one step of `task` (default arguments), from the render rows
/// `before` and `after` the step, the action and the next observation: the terms of
/// [`crate::env::mujoco_reward`], which the env files in `env/mujoco/` feed from the simulator.
pub fn mujoco_reward(task: MujocoTask, step: &ClipStep, before: &[f64], after: &[f64]) -> f64 {
    let action: Vec<f32> = step.action.iter().map(|&a| a as f32).collect();
    // `(x_after − x_before) / dt` of the root's (Ant: the torso's) x, the row's first number.
    let x_velocity = (after[0] - before[0]) / task.dt();
    let healthy = task.healthy(step.next_obs, after);
    match task {
        MujocoTask::InvertedPendulum => inverted_pendulum::reward(healthy),
        // The tip's x and height, then qvel[1], qvel[2].
        MujocoTask::InvertedDoublePendulum => {
            inverted_double_pendulum::reward(healthy, after[1], after[2], after[3], after[4])
        }
        // The fingertip's then the target's position.
        MujocoTask::Reacher => reacher::reward(
            [
                after[0] - after[3],
                after[1] - after[4],
                after[2] - after[5],
            ],
            &action,
        ),
        MujocoTask::Swimmer => swimmer::reward(x_velocity, &action),
        MujocoTask::HalfCheetah => half_cheetah::reward(x_velocity, &action),
        MujocoTask::Hopper => hopper::reward(x_velocity, healthy, &action),
        MujocoTask::Walker2d => walker2d::reward(x_velocity, healthy, &action),
        // The row ends with clip(cfrc_ext, −1, 1) of every body.
        MujocoTask::Ant => {
            let forces = &after[2 + 13 * 7..2 + 13 * 7 + ANT_BODIES * 6];
            ant::reward(x_velocity, healthy, &action, forces)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::make;
    use rand::{RngExt, SeedableRng};

    /// Steps the real env with random actions and compares its reward with ours.
    fn agrees_with_env(id: &str, tol: f64, steps: usize) -> usize {
        let mut env = make(id).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut obs: Vec<f64> = env.reset(Some(1)).iter().map(|&x| x as f64).collect();
        let mut goals = 0;
        for _ in 0..steps {
            // Mountain car: mostly push in the velocity's direction, so the goal is reached.
            let a: f32 = if id == mountain_car::ID {
                if obs[1] >= 0.0 {
                    rng.random_range(0.5..1.3)
                } else {
                    rng.random_range(-1.3..-0.5)
                }
            } else {
                rng.random_range(-2.5..2.5)
            };
            let s = env.step(&[a]);
            let next: Vec<f64> = s.obs.iter().map(|&x| x as f64).collect();
            let step = ClipStep {
                obs: &obs,
                action: &[a as f64],
                next_obs: &next,
                render: None,
                next_render: None,
            };
            let ours = transition_reward(id, &step).unwrap();
            assert!(
                (ours - s.reward).abs() <= tol * (1.0 + s.reward.abs()),
                "{id}: ours {ours} env {}",
                s.reward
            );
            goals += s.terminated as usize;
            obs = if s.terminated || s.truncated {
                env.reset(None).iter().map(|&x| x as f64).collect()
            } else {
                next
            };
        }
        goals
    }

    #[test]
    fn every_buildable_registered_env_scores_its_own_steps() {
        // A registry row whose reward function is not its env's fails here: random actions
        // beyond the bounds, each step scored from what a clip would hold.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for r in super::super::REGISTRY.iter().filter(|r| r.build.is_some()) {
            let mut env = make(r.id).unwrap();
            let spec = env.spec().clone();
            // As a clip holds them: the f32 observations widened.
            let widen = |o: &[f32]| o.iter().map(|&x| x as f64).collect::<Vec<f64>>();
            let mut obs = widen(&env.reset(Some(2)));
            let mut render = env.render_state();
            for _ in 0..300 {
                let a: Vec<f64> = (0..spec.act_dim)
                    .map(|i| {
                        let hi = f64::from(spec.action_high[i]) * 1.25;
                        rng.random_range(-hi..hi) as f32 as f64
                    })
                    .collect();
                let action: Vec<f32> = a.iter().map(|&x| x as f32).collect();
                let s = env.step(&action);
                let next = widen(&s.obs);
                let next_render = env.render_state();
                let step = ClipStep {
                    obs: &obs,
                    action: &a,
                    next_obs: &next,
                    render: render.as_deref(),
                    next_render: next_render.as_deref(),
                };
                let ours = (r.reward)(&step).unwrap();
                assert!(
                    (ours - s.reward).abs() <= 1e-5 * (1.0 + s.reward.abs()),
                    "{}: ours {ours} env {}",
                    r.id,
                    s.reward
                );
                if s.terminated || s.truncated {
                    obs = widen(&env.reset(None));
                    render = env.render_state();
                } else {
                    (obs, render) = (next, next_render);
                }
            }
        }
    }

    #[test]
    fn pendulum_matches_the_env() {
        agrees_with_env(pendulum::ID, 1e-5, 5000);
    }

    #[test]
    fn mountain_car_matches_the_env_including_the_goal_bonus() {
        let goals = agrees_with_env(mountain_car::ID, 1e-12, 20_000);
        assert!(
            goals > 0,
            "the test never reached the goal, so the bonus went untested"
        );
    }

    fn step<'a>(render: Option<&'a [f64]>) -> ClipStep<'a> {
        ClipStep {
            obs: &[0.0],
            action: &[0.0],
            next_obs: &[0.0],
            render,
            next_render: render,
        }
    }

    #[test]
    fn a_step_from_a_terminal_state_scores_zero() {
        // MountainCar at the goal: without the rule each padded step would earn the 100 again.
        let goal = [0.5, 0.01];
        let at_goal = ClipStep {
            obs: &goal,
            action: &[0.0],
            next_obs: &goal,
            render: None,
            next_render: None,
        };
        assert_eq!(transition_reward(mountain_car::ID, &at_goal), Ok(0.0));
        let before = [0.44, 0.01];
        let into_goal = ClipStep {
            obs: &before,
            ..at_goal
        };
        assert_eq!(transition_reward(mountain_car::ID, &into_goal), Ok(100.0));
        // InvertedDoublePendulum with its tip down (z ≤ 1): the penalties are not counted
        // again; one step earlier, from a healthy state, they are.
        let down = [0.0, 0.3, 0.9, 0.5, 0.5];
        let up = [0.0, 0.3, 1.1, 0.5, 0.5];
        let idp = |render: &[f64], next: &[f64]| {
            transition_reward(
                "InvertedDoublePendulum-v5",
                &ClipStep {
                    obs: &[0.0; 9],
                    action: &[0.0],
                    next_obs: &[0.0; 9],
                    render: Some(render),
                    next_render: Some(next),
                },
            )
            .unwrap()
        };
        assert_eq!(idp(&down, &down), 0.0);
        assert!(idp(&up, &down) < -1.0, "{}", idp(&up, &down));
        // Hopper fallen (z ≤ 0.7) is absorbing; standing, a still step earns the alive bonus.
        let fallen = [1.0, 0.6, 0.0, 1.0];
        let standing = [1.0, 1.2, 0.0, 1.0];
        let hopper = |row: &[f64]| {
            transition_reward(
                "Hopper-v5",
                &ClipStep {
                    obs: &[0.0; 11],
                    action: &[0.0; 3],
                    next_obs: &[0.0; 11],
                    render: Some(row),
                    next_render: Some(row),
                },
            )
            .unwrap()
        };
        assert_eq!(hopper(&fallen), 0.0);
        assert_eq!(hopper(&standing), 1.0);
    }

    #[test]
    fn unknown_env_is_named() {
        let e = transition_reward("Humanoid-v5", &step(None)).unwrap_err();
        assert!(e.to_string().contains("Humanoid-v5"));
    }

    #[test]
    fn a_mujoco_clip_without_render_rows_is_refused_not_a_panic() {
        let e = transition_reward("Hopper-v5", &step(None)).unwrap_err();
        assert_eq!(
            e,
            NoRewardFunction::Render {
                env: "Hopper-v5".into(),
                need: 4,
                got: None
            }
        );
        let short = [0.0; 3];
        assert!(transition_reward("Hopper-v5", &step(Some(&short))).is_err());
        let e = transition_reward("Ant-v5", &step(Some(&short))).unwrap_err();
        assert!(e.to_string().contains("177"), "{e}");
    }

    #[test]
    fn every_registered_env_has_a_true_reward() {
        for e in wire::envs::ENVS {
            let known = [pendulum::ID, mountain_car::ID].contains(&e.id)
                || MujocoTask::from_id(e.id).is_some();
            assert!(known, "{}: no true reward in this file", e.id);
        }
    }

    #[test]
    fn every_known_mujoco_id_has_a_task() {
        for t in MujocoTask::ALL {
            assert!(wire::is_known_env(t.id()), "{t:?}");
            assert_eq!(MujocoTask::from_id(t.id()), Some(t));
        }
    }
}
