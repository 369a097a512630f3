//! `trainer replay`: steps an environment from a given simulator state through given actions,
//! for checking our dynamics against other simulators (the parity tests use it against
//! Gymnasium 1.4.0 recordings).
//!
//! stdin: `{"env": "<id>", "state": [...], "actions": [[...], ...]}` — `state` is Gymnasium's
//! `env.unwrapped.state`; the time limit's step counter starts at 0.
//! stdout: `{"steps": [{"obs": [...], "reward": r, "terminated": b, "truncated": b}, ...]}`.
//! Actions go to the environment raw, as `gym.make`'s env receives them (each env clips its
//! own); stepping continues after termination or truncation, as Gymnasium allows.

use crate::env::make;
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayInput {
    pub env: String,
    pub state: Vec<f64>,
    pub actions: Vec<Vec<f32>>,
}

#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct ReplayStep {
    /// The float32 observation widened to f64, so any JSON reader gets the exact value.
    pub obs: Vec<f64>,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
}

#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct ReplayOutput {
    pub steps: Vec<ReplayStep>,
}

/// Runs one replay.
pub fn replay(input: &ReplayInput) -> Result<ReplayOutput> {
    let mut env = make(&input.env)?;
    let spec = env.spec().clone();
    env.reset(Some(0));
    env.set_state(&input.state)?;
    let mut steps = Vec::with_capacity(input.actions.len());
    for (t, a) in input.actions.iter().enumerate() {
        if a.len() != spec.act_dim {
            bail!(
                "actions[{t}] must have {} values for {}, got {}",
                spec.act_dim,
                spec.id,
                a.len()
            );
        }
        if !a.iter().all(|x| x.is_finite()) {
            bail!("actions[{t}] must be finite numbers");
        }
        let s = env.step(a);
        steps.push(ReplayStep {
            obs: s.obs.iter().map(|&x| x as f64).collect(),
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
        });
    }
    Ok(ReplayOutput { steps })
}

/// Parses the input JSON with an error that names what is wrong.
pub fn parse_input(text: &str) -> Result<ReplayInput> {
    serde_json::from_str(text)
        .context("replay: stdin must be one JSON object {\"env\", \"state\", \"actions\"}")
}
