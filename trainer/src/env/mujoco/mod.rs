//! Gymnasium's MuJoCo v5 tasks on the real engine (MuJoCo 3.17.0 through `mujoco-rs`), behind
//! the `mujoco` feature. See `docs/MUJOCO.md` for the set-up (`scripts/fetch_mujoco.sh`).
//!
//! Each task file ports one `gymnasium/envs/mujoco/*_v5.py` of Gymnasium 1.4.0 with its default
//! arguments, on the model file that Gymnasium loads (vendored byte for byte in
//! `trainer/assets/mujoco/`); [`model`] ports the shared `MujocoEnv`.
//!
//! - Observations are float64 in Gymnasium. [`Step::obs`](crate::env::Step) carries them
//!   rounded to f32; [`Env::obs_f64`] returns the last observation unrounded (the parity tests
//!   compare that one).
//! - Rewards follow numpy 2's arithmetic types: the control costs are float32 (a float32 action,
//!   squared and summed by numpy, times a Python float), widened where they meet float64 terms.
//! - [`Env::state`] / [`Env::set_state`] are `qpos ++ qvel`; `set_state` runs `mj_resetData`
//!   then Gymnasium's `set_state` (`mj_forward`), so a replay from a recorded start state
//!   steps exactly as the first steps after Gymnasium's `reset`.
//! - Resets draw the same distributions as Gymnasium from our own seeded generator.
//! - [`MujocoEnv::render_state`]: what the browser draws (documented per task).

pub mod ant;
pub mod half_cheetah;
pub mod hopper;
pub mod inverted_double_pendulum;
pub mod inverted_pendulum;
pub mod model;
pub mod reacher;
pub mod swimmer;
pub mod walker2d;

use crate::env::{Env, EnvError, EnvSpec};
use model::Sim;

/// The MuJoCo task ids, in the order of the paper's table.
pub const IDS: &[&str] = &[
    inverted_pendulum::ID,
    inverted_double_pendulum::ID,
    reacher::ID,
    swimmer::ID,
    half_cheetah::ID,
    hopper::ID,
    walker2d::ID,
    ant::ID,
];

/// What the MuJoCo tasks have beyond [`Env`].
pub trait MujocoEnv: Env {
    fn sim(&self) -> &Sim;
    /// The state the browser renders (layout in each task's docs).
    fn render_state(&self) -> Vec<f64>;
}

/// A task by id, without the time limit (`env::make` adds it).
pub fn make_raw(id: &str) -> Option<Box<dyn Env>> {
    Some(match id {
        inverted_pendulum::ID => Box::new(inverted_pendulum::InvertedPendulum::new()),
        inverted_double_pendulum::ID => {
            Box::new(inverted_double_pendulum::InvertedDoublePendulum::new())
        }
        reacher::ID => Box::new(reacher::Reacher::new()),
        swimmer::ID => Box::new(swimmer::Swimmer::new()),
        half_cheetah::ID => Box::new(half_cheetah::HalfCheetah::new()),
        hopper::ID => Box::new(hopper::Hopper::new()),
        walker2d::ID => Box::new(walker2d::Walker2d::new()),
        ant::ID => Box::new(ant::Ant::new()),
        _ => return None,
    })
}

/// A task by id as its concrete type behind [`MujocoEnv`] (for `render_state`), no time limit.
pub fn make_mujoco(id: &str) -> Option<Box<dyn MujocoEnv>> {
    Some(match id {
        inverted_pendulum::ID => Box::new(inverted_pendulum::InvertedPendulum::new()),
        inverted_double_pendulum::ID => {
            Box::new(inverted_double_pendulum::InvertedDoublePendulum::new())
        }
        reacher::ID => Box::new(reacher::Reacher::new()),
        swimmer::ID => Box::new(swimmer::Swimmer::new()),
        half_cheetah::ID => Box::new(half_cheetah::HalfCheetah::new()),
        hopper::ID => Box::new(hopper::Hopper::new()),
        walker2d::ID => Box::new(walker2d::Walker2d::new()),
        ant::ID => Box::new(ant::Ant::new()),
        _ => return None,
    })
}

pub(crate) fn to_f32(x: &[f64]) -> Vec<f32> {
    x.iter().map(|&v| v as f32).collect()
}

pub(crate) fn check_state(
    env: &'static str,
    spec: &EnvSpec,
    state: &[f64],
) -> Result<(), EnvError> {
    if state.len() != spec.state_dim {
        return Err(EnvError::StateLength {
            env,
            expected: spec.state_dim,
            got: state.len(),
        });
    }
    if !state.iter().all(|x| x.is_finite()) {
        return Err(EnvError::NotFinite { env, what: "state" });
    }
    Ok(())
}

/// Env steps per second of each task (uniform random actions in the action space, reset on
/// termination or truncation, one thread), as rows of (id, steps/s).
pub fn bench_rates(steps: usize) -> Vec<(&'static str, f64)> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    IDS.iter()
        .map(|&id| {
            let mut env = crate::env::make(id).expect("a known id");
            let spec = env.spec().clone();
            env.reset(Some(0));
            let mut a = vec![0.0f32; spec.act_dim];
            let t0 = std::time::Instant::now();
            for _ in 0..steps {
                for (x, (&lo, &hi)) in a
                    .iter_mut()
                    .zip(spec.action_low.iter().zip(&spec.action_high))
                {
                    *x = lo + (hi - lo) * rng.random::<f32>();
                }
                let s = env.step(&a);
                if s.terminated || s.truncated {
                    env.reset(None);
                }
            }
            (id, steps as f64 / t0.elapsed().as_secs_f64())
        })
        .collect()
}

/// Prints [`bench_rates`] (20 000 steps per task), for `trainer bench`.
pub fn bench() {
    println!("MuJoCo env steps/s (1 thread, random actions, resets included):");
    for (id, rate) in bench_rates(20_000) {
        println!("  {id:<26} {rate:>10.0}");
    }
}

/// The [`Env`] methods every task shares (fields `spec`, `sim`, `obs`; method `get_obs`).
macro_rules! common_env_methods {
    () => {
        fn spec(&self) -> &$crate::env::EnvSpec {
            &self.spec
        }

        fn state(&self) -> Vec<f64> {
            self.sim.state_vector()
        }

        fn set_state(&mut self, state: &[f64]) -> Result<(), $crate::env::EnvError> {
            $crate::env::mujoco::check_state(ID, &self.spec, state)?;
            self.sim.set_state_from_reset(state);
            self.obs = self.get_obs();
            Ok(())
        }

        fn obs_f64(&self) -> Option<Vec<f64>> {
            Some(self.obs.clone())
        }
    };
}
pub(crate) use common_env_methods;

/// The spec of a task from its loaded model.
pub(crate) fn spec_of(id: &'static str, sim: &Sim, obs_dim: usize, max_steps: usize) -> EnvSpec {
    let (action_low, action_high) = sim.action_bounds();
    EnvSpec {
        id,
        obs_dim,
        act_dim: sim.nu(),
        action_low,
        action_high,
        max_episode_steps: Some(max_steps),
        fps: sim.fps(),
        state_dim: sim.nq() + sim.nv(),
    }
}

/// `np.clip(x, lo, hi)` (NaN stays NaN, as in numpy).
pub(crate) fn clip(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}
