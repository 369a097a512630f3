//! Deterministic evaluation on the true reward: the policy's mean action, clipped to the action
//! space, over many episodes with seeds `seed, seed + 1, …`.

use super::agent::Agent;
use crate::env::{EnvError, make};
use serde::Serialize;

/// The result of an evaluation, as `eval` prints it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EvalResult {
    pub env: String,
    pub episodes: usize,
    pub mean_return: f64,
    pub std_return: f64,
    #[serde(skip)]
    pub returns: Vec<f64>,
}

/// Runs `episodes` full episodes of `agent.env_id` with deterministic actions.
pub fn evaluate(agent: &Agent, episodes: usize, seed: u64) -> Result<EvalResult, EnvError> {
    let mut env = make(&agent.env_id)?;
    let spec = env.spec().clone();
    let mut action = vec![0.0f32; spec.act_dim];
    let mut returns = Vec::with_capacity(episodes);
    for ep in 0..episodes {
        let mut obs = env.reset(Some(seed + ep as u64));
        let mut ret = 0.0;
        loop {
            agent.act_deterministic(&obs, &mut action);
            spec.clip_action(&mut action);
            let step = env.step(&action);
            ret += step.reward;
            obs = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
        returns.push(ret);
    }
    let n = returns.len().max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    Ok(EvalResult {
        env: agent.env_id.clone(),
        episodes,
        mean_return: mean,
        std_return: std,
        returns,
    })
}
