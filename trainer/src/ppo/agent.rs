//! The PPO agent: a Gaussian policy `π(a|s)` and a value function `V(s)`, separate tanh MLPs
//! of two hidden layers as in CleanRL (orthogonal init: √2 hidden, 0.01 actor head, 1.0 critic
//! head), plus the running observation statistics it was trained with.

use crate::nn::io::{self, Checkpoint};
use crate::nn::normalize::RunningMeanStd;
use crate::nn::{GaussianPolicy, Mlp};
use anyhow::{Context, Result};
use rand::Rng;
use std::collections::HashMap;
use std::path::Path;

/// Observations are clipped to ±this after normalisation (Gymnasium's wrapper default).
pub const OBS_CLIP: f32 = 10.0;

#[derive(Clone, Debug, PartialEq)]
pub struct Agent {
    pub actor: GaussianPolicy,
    pub critic: Mlp,
    /// Running observation statistics; `None` when observations are used raw.
    pub obs_rms: Option<RunningMeanStd>,
    /// The Gymnasium id the agent acts in.
    pub env_id: String,
}

impl Agent {
    pub fn new<R: Rng + ?Sized>(
        env_id: &str,
        obs_dim: usize,
        act_dim: usize,
        hidden: usize,
        norm_obs: bool,
        rng: &mut R,
    ) -> Self {
        let s2 = 2f32.sqrt();
        let critic = Mlp::new(&[obs_dim, hidden, hidden, 1], s2, 1.0, rng);
        let actor =
            GaussianPolicy::new(Mlp::new(&[obs_dim, hidden, hidden, act_dim], s2, 0.01, rng));
        Self {
            actor,
            critic,
            obs_rms: norm_obs.then(|| RunningMeanStd::new(obs_dim)),
            env_id: env_id.to_string(),
        }
    }

    pub fn obs_dim(&self) -> usize {
        self.critic.in_dim()
    }

    /// Normalises raw observations `(B, obs_dim)` in place with the current statistics.
    pub fn normalize(&self, obs: &mut [f32]) {
        if let Some(rms) = &self.obs_rms {
            rms.normalize(obs, OBS_CLIP);
        }
    }

    /// The deterministic action (the mean) for one raw observation.
    pub fn act_deterministic(&self, raw_obs: &[f32], out: &mut [f32]) {
        let mut obs = raw_obs.to_vec();
        self.normalize(&mut obs);
        self.actor.mean.forward_one(&obs, out);
    }

    /// All parameter tensors in a fixed order: actor mean MLP, log σ, critic.
    pub fn params(&self) -> Vec<&[f32]> {
        let mut p = self.actor.mean.params();
        p.push(&self.actor.log_std);
        p.extend(self.critic.params());
        p
    }

    pub fn params_mut(&mut self) -> Vec<&mut [f32]> {
        let mut p = self.actor.mean.params_mut();
        p.push(&mut self.actor.log_std);
        p.extend(self.critic.params_mut());
        p
    }

    /// Saves weights and observation statistics as safetensors, with `extra` metadata.
    pub fn save(&self, path: &Path, mut extra: HashMap<String, String>) -> Result<()> {
        let mut tensors = self.actor.mean.named("actor.mean");
        tensors.push((
            "actor.log_std".into(),
            vec![self.actor.act_dim()],
            &self.actor.log_std,
        ));
        tensors.extend(self.critic.named("critic"));
        extra.insert("env".into(), self.env_id.clone());
        extra.insert("obs_dim".into(), self.obs_dim().to_string());
        extra.insert("act_dim".into(), self.actor.act_dim().to_string());
        extra.insert("hidden".into(), self.critic.layers[0].out_dim.to_string());
        extra.insert("obs_rms".into(), serde_json::to_string(&self.obs_rms)?);
        io::save(path, &tensors, extra)
    }

    /// Loads an agent saved by [`Agent::save`], with the checkpoint's metadata.
    pub fn load(path: &Path) -> Result<(Self, HashMap<String, String>)> {
        let ck = Checkpoint::open(path)?;
        let meta = ck.metadata()?;
        let get = |k: &str| {
            meta.get(k)
                .with_context(|| format!("{}: metadata has no {k}", path.display()))
        };
        let num = |k: &str| -> Result<usize> {
            get(k)?
                .parse()
                .with_context(|| format!("{}: bad {k}", path.display()))
        };
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let mut agent = Agent::new(
            get("env")?,
            num("obs_dim")?,
            num("act_dim")?,
            num("hidden")?,
            false,
            &mut rng,
        );
        agent.obs_rms = serde_json::from_str(get("obs_rms")?)?;
        let act_dim = agent.actor.act_dim();
        let mut targets = agent.actor.mean.named_mut("actor.mean");
        targets.push((
            "actor.log_std".into(),
            vec![act_dim],
            &mut agent.actor.log_std,
        ));
        targets.extend(agent.critic.named_mut("critic"));
        ck.load_into(targets)?;
        Ok((agent, meta))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_load_round_trip() {
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
        let mut a = Agent::new("Pendulum-v1", 3, 1, 16, true, &mut rng);
        a.actor.log_std[0] = -0.3;
        a.obs_rms
            .as_mut()
            .unwrap()
            .update(&[1.0, 2.0, 3.0, 2.0, 1.0, 0.5]);
        let dir = std::env::temp_dir().join(format!("agent-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("agent.safetensors");
        a.save(&p, HashMap::from([("step".into(), "7".into())]))
            .unwrap();
        let (b, meta) = Agent::load(&p).unwrap();
        assert_eq!(a, b);
        assert_eq!(meta["step"], "7");
    }
}
