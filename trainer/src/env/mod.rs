//! Environments with Gymnasium's semantics.
//!
//! `reset(seed)` → observation; `step(action)` → observation, reward, `terminated`, `truncated`.
//! As in Gymnasium, `terminated` means the task reached a terminal state (no bootstrapping) and
//! `truncated` that the time limit ([`TimeLimit`], added by [`make`] as `gym.make` does) cut the
//! episode (bootstrap from the final observation). Each environment clips its own action the way
//! its Gymnasium source does; agents clip to the action space before stepping (Gymnasium's
//! `ClipAction`, which CleanRL uses).
//!
//! - [`pendulum`]: `Pendulum-v1`, an exact port of `classic_control/pendulum.py`.
//! - [`mountain_car`]: `MountainCarContinuous-v0`, an exact port of
//!   `classic_control/continuous_mountain_car.py`.
//! - [`vec_env`]: N copies stepped together with auto-reset.
//! - `mujoco` (feature `mujoco`): Gymnasium's MuJoCo v5 tasks on MuJoCo 3.17.0 (docs/MUJOCO.md).
//! - [`mujoco_reward`]: their reward terms and health checks, which need no MuJoCo library (the
//!   env ports and [`crate::labels::true_reward`] share them).
//!
//! "Exact" includes the arithmetic types: under numpy 2 a float32 array times a Python float
//! stays float32, and both ports reproduce which intermediate values are float32 (see each file).

pub mod mountain_car;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod mujoco_reward;
pub mod pendulum;
pub mod vec_env;

pub use vec_env::{EpisodeInfo, VecEnv, VecStep};

/// What an environment is: its id, spaces, time limit and clip rate.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    /// Gymnasium id, e.g. `Pendulum-v1`.
    pub id: &'static str,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Bounds of the `Box` action space.
    pub action_low: Vec<f32>,
    pub action_high: Vec<f32>,
    /// `max_episode_steps` of Gymnasium's registration (the [`TimeLimit`]).
    pub max_episode_steps: Option<usize>,
    /// Frames per second of Gymnasium's `metadata["render_fps"]`, for playing clips back.
    pub fps: f64,
    /// Length of [`Env::state`] (Gymnasium's `env.unwrapped.state`).
    pub state_dim: usize,
}

impl EnvSpec {
    /// Clips an action into the action space, as Gymnasium's `ClipAction` wrapper does.
    pub fn clip_action(&self, action: &mut [f32]) {
        for ((a, &lo), &hi) in action
            .iter_mut()
            .zip(&self.action_low)
            .zip(&self.action_high)
        {
            *a = a.clamp(lo, hi);
        }
    }
}

/// The result of one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub obs: Vec<f32>,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
}

/// Bad input to an environment (a wrong state or action length, an unknown id).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnvError {
    #[error("unknown environment id {0:?} (known: {known})", known = KNOWN_IDS.join(", "))]
    UnknownId(String),
    #[error(
        "{0:?} is a MuJoCo task, and this build has no MuJoCo: run `bash scripts/fetch_mujoco.sh`, \
         then build with `--features trainer/mujoco` \
         (`cargo run --release -p trainer --features trainer/mujoco -- …`)"
    )]
    NeedsMujoco(String),
    #[error("{env}: state must have {expected} values, got {got}")]
    StateLength {
        env: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{env}: action must have {expected} values, got {got}")]
    ActionLength {
        env: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{env}: {what} must be finite")]
    NotFinite {
        env: &'static str,
        what: &'static str,
    },
}

/// An environment in Gymnasium's terms. Object-safe, so `make` can return any of them.
pub trait Env: Send {
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode. `Some(seed)` reseeds the environment's generator, as Gymnasium's
    /// `reset(seed=…)`; `None` continues from the current generator.
    fn reset(&mut self, seed: Option<u64>) -> Vec<f32>;
    /// Advances one step. `action.len()` must equal `spec().act_dim` (checked by callers that
    /// take outside input, e.g. `replay`).
    fn step(&mut self, action: &[f32]) -> Step;
    /// The simulator state (`env.unwrapped.state`), for replaying against other simulators.
    fn state(&self) -> Vec<f64>;
    /// Puts the simulator in `state` (and, for a [`TimeLimit`], its step counter at 0).
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError>;
    /// The last observation (of `reset`, `step` or `set_state`) unrounded, for environments
    /// whose Gymnasium observation is float64 (the MuJoCo tasks); `None` for float32 ones.
    fn obs_f64(&self) -> Option<Vec<f64>> {
        None
    }
    /// What the browser draws for the current state (a clip's `render` row), for environments
    /// whose observation alone cannot be drawn (the MuJoCo tasks; layouts in docs/MUJOCO.md);
    /// `None` otherwise.
    fn render_state(&self) -> Option<Vec<f64>> {
        None
    }
}

/// Gymnasium's `TimeLimit`: reports `truncated` once `max_episode_steps` steps have elapsed.
pub struct TimeLimit {
    inner: Box<dyn Env>,
    max_episode_steps: usize,
    elapsed: usize,
}

impl TimeLimit {
    pub fn new(inner: Box<dyn Env>, max_episode_steps: usize) -> Self {
        Self {
            inner,
            max_episode_steps,
            elapsed: 0,
        }
    }
}

impl Env for TimeLimit {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        self.elapsed = 0;
        self.inner.reset(seed)
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let mut step = self.inner.step(action);
        self.elapsed += 1;
        if self.elapsed >= self.max_episode_steps {
            step.truncated = true;
        }
        step
    }

    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.elapsed = 0;
        self.inner.set_state(state)
    }

    fn obs_f64(&self) -> Option<Vec<f64>> {
        self.inner.obs_f64()
    }

    fn render_state(&self) -> Option<Vec<f64>> {
        self.inner.render_state()
    }
}

/// Every environment id [`make`] knows: the registry's ([`wire::envs::ENVS`]), the MuJoCo
/// tasks only with the `mujoco` feature.
#[cfg(not(feature = "mujoco"))]
pub const KNOWN_IDS: &[&str] = &wire::envs::ids::<{ wire::envs::count(Some(false)) }>(Some(false));
/// Every environment id [`make`] knows: the registry's ([`wire::envs::ENVS`]).
#[cfg(feature = "mujoco")]
pub const KNOWN_IDS: &[&str] = wire::KNOWN_ENVS;

/// The MuJoCo tasks' ids in the registry ([`wire::envs::ENVS`]), with or without the `mujoco`
/// feature (a build without it says how to get them).
pub const MUJOCO_IDS: &[&str] = &wire::envs::ids::<{ wire::envs::count(Some(true)) }>(Some(true));

/// Makes an environment by its Gymnasium id, with its registered time limit, as `gym.make`.
pub fn make(id: &str) -> Result<Box<dyn Env>, EnvError> {
    let raw: Box<dyn Env> = match id {
        pendulum::ID => Box::new(pendulum::Pendulum::new()),
        mountain_car::ID => Box::new(mountain_car::MountainCarContinuous::new()),
        #[cfg(feature = "mujoco")]
        other if mujoco::IDS.contains(&other) => mujoco::make_raw(other).expect("a MuJoCo id"),
        other if !cfg!(feature = "mujoco") && MUJOCO_IDS.contains(&other) => {
            return Err(EnvError::NeedsMujoco(id.to_string()));
        }
        _ => return Err(EnvError::UnknownId(id.to_string())),
    };
    Ok(match raw.spec().max_episode_steps {
        Some(max) => Box::new(TimeLimit::new(raw, max)),
        None => raw,
    })
}

/// The spec of an environment id without building one.
pub fn spec(id: &str) -> Result<EnvSpec, EnvError> {
    make(id).map(|e| e.spec().clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn make_knows_the_ids_and_names_the_unknown() {
        for id in KNOWN_IDS {
            assert_eq!(make(id).unwrap().spec().id, *id);
        }
        let err = make("CartPole-v1").err().unwrap();
        assert!(err.to_string().contains("CartPole-v1") && err.to_string().contains("Pendulum-v1"));
    }

    #[test]
    fn a_mujoco_id_without_the_feature_says_how_to_get_it() {
        let message = EnvError::NeedsMujoco("Hopper-v5".into()).to_string();
        assert!(
            message.contains("\"Hopper-v5\"")
                && message.contains("bash scripts/fetch_mujoco.sh")
                && message.contains("--features trainer/mujoco"),
            "{message}"
        );
        #[cfg(not(feature = "mujoco"))]
        assert_eq!(
            make("Hopper-v5").err(),
            Some(EnvError::NeedsMujoco("Hopper-v5".into()))
        );
        #[cfg(feature = "mujoco")]
        assert_eq!(MUJOCO_IDS, mujoco::IDS);
    }

    #[test]
    fn time_limit_truncates_and_set_state_restarts_the_counter() {
        let mut env = make(pendulum::ID).unwrap();
        env.reset(Some(0));
        for t in 1..=200 {
            let s = env.step(&[0.0]);
            assert_eq!(s.truncated, t == 200, "step {t}");
            assert!(!s.terminated);
        }
        env.set_state(&[0.0, 0.0]).unwrap();
        assert!(!env.step(&[0.0]).truncated);
    }

    #[test]
    fn seeded_resets_repeat() {
        let mut a = make(pendulum::ID).unwrap();
        let mut b = make(pendulum::ID).unwrap();
        assert_eq!(a.reset(Some(5)), b.reset(Some(5)));
        assert_ne!(a.reset(Some(5)), a.reset(Some(6)));
    }
}
