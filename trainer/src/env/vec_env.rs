//! N copies of an environment stepped together, with auto-reset (Gymnasium's `SyncVectorEnv`
//! in its same-step mode): when a copy's episode ends, its next observation is already the
//! reset one, and the final observation is returned beside it for bootstrapping a truncation.

use super::{Env, EnvError, EnvSpec, make};

/// A finished episode's true undiscounted return and length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeInfo {
    pub ret: f64,
    pub length: usize,
}

/// One step of all copies.
#[derive(Clone, Debug, Default)]
pub struct VecStep {
    /// `(N, obs_dim)`: the next observations (reset ones where an episode ended).
    pub obs: Vec<f32>,
    /// `(N,)`
    pub rewards: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// For each copy whose episode ended: its last observation, before the reset.
    pub final_obs: Vec<Option<Vec<f32>>>,
    /// Episodes that ended this step.
    pub episodes: Vec<EpisodeInfo>,
}

/// N environments of one id.
pub struct VecEnv {
    envs: Vec<Box<dyn Env>>,
    spec: EnvSpec,
    obs: Vec<f32>,
    returns: Vec<f64>,
    lengths: Vec<usize>,
}

impl VecEnv {
    /// `n` copies of the environment `id`, made as [`make`] does.
    pub fn new(id: &str, n: usize) -> Result<Self, EnvError> {
        let envs = (0..n).map(|_| make(id)).collect::<Result<Vec<_>, _>>()?;
        Ok(Self::from_envs(envs))
    }

    /// Wraps already-made environments (all of one spec), e.g. reward-wrapped ones.
    pub fn from_envs(envs: Vec<Box<dyn Env>>) -> Self {
        assert!(!envs.is_empty(), "a VecEnv needs at least one environment");
        let spec = envs[0].spec().clone();
        let n = envs.len();
        Self {
            obs: vec![0.0; n * spec.obs_dim],
            envs,
            spec,
            returns: vec![0.0; n],
            lengths: vec![0; n],
        }
    }

    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Resets copy `i` with seed `seed + i`, as Gymnasium's vector `reset(seed=seed)`.
    pub fn reset(&mut self, seed: u64) -> &[f32] {
        let d = self.spec.obs_dim;
        for (i, env) in self.envs.iter_mut().enumerate() {
            let o = env.reset(Some(seed + i as u64));
            self.obs[i * d..(i + 1) * d].copy_from_slice(&o);
        }
        self.returns.fill(0.0);
        self.lengths.fill(0);
        &self.obs
    }

    /// The current observations `(N, obs_dim)`.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// Steps every copy with its row of `actions (N, act_dim)`.
    pub fn step(&mut self, actions: &[f32]) -> VecStep {
        let (n, d, a) = (self.envs.len(), self.spec.obs_dim, self.spec.act_dim);
        assert_eq!(
            actions.len(),
            n * a,
            "VecEnv::step: actions must be (N, act_dim)"
        );
        let mut out = VecStep {
            obs: vec![0.0; n * d],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            final_obs: vec![None; n],
            episodes: Vec::new(),
        };
        for (i, env) in self.envs.iter_mut().enumerate() {
            let step = env.step(&actions[i * a..(i + 1) * a]);
            self.returns[i] += step.reward;
            self.lengths[i] += 1;
            out.rewards[i] = step.reward;
            out.terminated[i] = step.terminated;
            out.truncated[i] = step.truncated;
            let next = if step.terminated || step.truncated {
                out.episodes.push(EpisodeInfo {
                    ret: self.returns[i],
                    length: self.lengths[i],
                });
                self.returns[i] = 0.0;
                self.lengths[i] = 0;
                out.final_obs[i] = Some(step.obs);
                env.reset(None)
            } else {
                step.obs
            };
            out.obs[i * d..(i + 1) * d].copy_from_slice(&next);
        }
        self.obs.copy_from_slice(&out.obs);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_resets_and_reports_episodes() {
        let mut v = VecEnv::new("Pendulum-v1", 3).unwrap();
        v.reset(10);
        let mut episodes = 0;
        for t in 1..=400 {
            let s = v.step(&[0.0, 1.0, -1.0]);
            if t % 200 == 0 {
                assert!(s.truncated.iter().all(|&x| x));
                assert!(s.final_obs.iter().all(|o| o.is_some()));
                assert_eq!(s.episodes.len(), 3);
                assert!(s.episodes.iter().all(|e| e.length == 200 && e.ret < 0.0));
                episodes += 3;
            } else {
                assert!(s.final_obs.iter().all(|o| o.is_none()));
            }
        }
        assert_eq!(episodes, 6);
    }

    #[test]
    fn copies_are_seeded_apart() {
        let mut v = VecEnv::new("Pendulum-v1", 2).unwrap();
        let o = v.reset(0).to_vec();
        assert_ne!(o[..3], o[3..]);
    }
}
