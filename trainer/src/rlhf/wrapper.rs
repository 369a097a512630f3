//! The reward wrapper (seed §3.2): an [`Env`] around any environment that hands the policy
//! r̂(o, a) from the latest published reward model instead of the true reward, and reports
//! every transition — with the true reward kept aside — to the segment collector.
//!
//! PPO trains on a [`crate::env::VecEnv`] of these and never learns that its reward is learned.
//! Per step the wrapper does one atomic load (has a new model been published?), one forward
//! pass of each ensemble member (~1 µs), and one channel send.

use super::refit::{Published, Snapshot};
use super::segment::Transition;
use crate::env::{Env, EnvError, EnvSpec, Step};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::Sender;
use std::time::Instant;

pub struct RewardWrapper {
    inner: Box<dyn Env>,
    env_index: usize,
    snapshot: Arc<Snapshot>,
    model: Arc<Published>,
    /// The observation the next action will be taken at, and its render state.
    last_obs: Vec<f32>,
    last_render: Option<Vec<f64>>,
    transitions: Sender<Transition>,
    /// Nanoseconds spent predicting r̂, summed over all wrappers (for the speed split).
    predict_nanos: Arc<AtomicU64>,
}

impl RewardWrapper {
    pub fn new(
        inner: Box<dyn Env>,
        env_index: usize,
        snapshot: Arc<Snapshot>,
        transitions: Sender<Transition>,
        predict_nanos: Arc<AtomicU64>,
    ) -> Self {
        let model = snapshot.load();
        Self {
            inner,
            env_index,
            snapshot,
            model,
            last_obs: Vec::new(),
            last_render: None,
            transitions,
            predict_nanos,
        }
    }
}

impl Env for RewardWrapper {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        let obs = self.inner.reset(seed);
        self.last_obs.clone_from(&obs);
        self.last_render = self.inner.render_state();
        obs
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let t = Instant::now();
        if self.snapshot.version() != self.model.version {
            self.model = self.snapshot.load();
        }
        let r_hat = self.model.model.predict(&self.last_obs, action);
        self.predict_nanos
            .fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
        let step = self.inner.step(action);
        let next_render = self.inner.render_state();
        let tr = Transition {
            env_index: self.env_index,
            obs: std::mem::replace(&mut self.last_obs, step.obs.clone()),
            action: action.to_vec(),
            next_obs: step.obs.clone(),
            true_reward: step.reward,
            predicted_reward: r_hat,
            done: step.terminated || step.truncated,
            render: std::mem::replace(&mut self.last_render, next_render.clone()),
            next_render,
        };
        // The loop may have stopped listening (e.g. during the final evaluation); that's fine.
        let _ = self.transitions.send(tr);
        Step {
            reward: r_hat,
            ..step
        }
    }

    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.inner.set_state(state)
    }

    fn obs_f64(&self) -> Option<Vec<f64>> {
        self.inner.obs_f64()
    }

    fn render_state(&self) -> Option<Vec<f64>> {
        self.inner.render_state()
    }
}
