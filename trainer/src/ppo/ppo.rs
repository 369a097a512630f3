//! Proximal Policy Optimization (Schulman et al. 2017) for continuous actions, following
//! CleanRL's `ppo_continuous_action.py` step for step: rollout without gradients → bootstrap and
//! GAE(λ) backwards → flatten → epochs of shuffled minibatches (ratio, approx-KL, clip fraction,
//! normalised advantages, clipped policy and value losses, entropy bonus, global grad-norm clip)
//! → early stop on target KL → explained variance → log.
//!
//! One deviation in form, not in effect: the loop body is [`Ppo::iterate`], one rollout and one
//! update, so a caller (the `train` command, the RLHF loop) owns the outer loop, logging,
//! evaluation and checkpoints. PPO knows nothing of preferences: it learns from whatever
//! rewards its [`VecEnv`] returns, plus, with [`Ppo::iterate_relabelled`], what a caller adds to
//! them over the whole rollout at once before GAE (the RLHF loop's r̂: one batched forward
//! pass instead of one per env step).

use super::agent::Agent;
use super::config::PpoConfig;
use super::loss::{Minibatch, MinibatchGrads, MinibatchStats, minibatch_step};
use crate::env::VecEnv;
use crate::nn::gaussian::log_prob;
use crate::nn::normalize::RewardScaler;
use crate::nn::{Adam, MlpCache};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

/// What one [`Ppo::iterate`] did, with CleanRL's metric names in [`UpdateMetrics::named`].
#[derive(Clone, Debug, Default)]
pub struct UpdateMetrics {
    pub global_step: usize,
    pub update: usize,
    pub learning_rate: f64,
    /// Returns and lengths of the (true-reward or wrapped-reward) episodes finished in the rollout.
    pub episode_returns: Vec<f64>,
    pub episode_lengths: Vec<usize>,
    pub value_loss: f64,
    pub policy_loss: f64,
    pub entropy: f64,
    pub old_approx_kl: f64,
    pub approx_kl: f64,
    pub clipfrac: f64,
    /// The mean's penalty for leaving the action space (with --bound-coef > 0).
    pub bound_loss: Option<f64>,
    pub explained_variance: f64,
    /// Epochs actually run (fewer than configured if target-KL stopped them).
    pub epochs: usize,
    /// Wall time of the rollout's env stepping, the policy's inference, and the update.
    pub time_env: Duration,
    pub time_policy: Duration,
    pub time_update: Duration,
}

impl UpdateMetrics {
    /// The metrics under CleanRL's names.
    pub fn named(&self) -> Vec<(&'static str, f64)> {
        let mut m = vec![
            ("global_step", self.global_step as f64),
            ("charts/learning_rate", self.learning_rate),
            ("losses/value_loss", self.value_loss),
            ("losses/policy_loss", self.policy_loss),
            ("losses/entropy", self.entropy),
            ("losses/old_approx_kl", self.old_approx_kl),
            ("losses/approx_kl", self.approx_kl),
            ("losses/clipfrac", self.clipfrac),
            ("losses/explained_variance", self.explained_variance),
        ];
        if let Some(b) = self.bound_loss {
            m.push(("losses/bound_loss", b));
        }
        if !self.episode_returns.is_empty() {
            let n = self.episode_returns.len() as f64;
            m.push((
                "charts/episodic_return",
                self.episode_returns.iter().sum::<f64>() / n,
            ));
            m.push((
                "charts/episodic_length",
                self.episode_lengths.iter().sum::<usize>() as f64 / n,
            ));
        }
        m
    }
}

/// PPO's state between iterations: the agent, its optimiser, the generator, the counters.
pub struct Ppo {
    pub cfg: PpoConfig,
    pub agent: Agent,
    pub optimizer: Adam,
    pub rng: ChaCha8Rng,
    pub global_step: usize,
    pub update: usize,
    pub num_updates: usize,
    reward_scaler: Option<RewardScaler>,
    buf: Buffers,
}

/// Rollout storage `(T, N, …)` flattened, and reusable minibatch scratch.
#[derive(Default)]
struct Buffers {
    obs: Vec<f32>,
    actions: Vec<f32>,
    logprobs: Vec<f64>,
    rewards: Vec<f64>,
    values: Vec<f64>,
    /// V of the state after each step: 0 after termination, V(final obs) after truncation.
    next_values: Vec<f64>,
    /// 1 where the episode continues past the step, 0 where it ended.
    continues: Vec<f64>,
    advantages: Vec<f64>,
    returns: Vec<f64>,
    /// For [`Relabel`]: the observations as the envs gave them and the actions as the envs
    /// got them (clipped), `(T, N, …)`.
    raw_obs: Vec<f32>,
    env_actions: Vec<f32>,
    actor_cache: MlpCache,
    critic_cache: MlpCache,
}

/// Adds rewards to a collected rollout: called with the observations each action was taken at
/// `(T·N, obs_dim)`, the actions as the envs got them `(T·N, act_dim)` and the rewards the envs
/// returned `(T·N)`, in `(T, N)` order, before rewards are scaled and GAE runs.
pub type Relabel<'a> = &'a mut dyn FnMut(&[f32], &[f32], &mut [f64]);

impl Ppo {
    /// A fresh agent for `envs`' spec, everything drawn from `seed`.
    pub fn new(
        cfg: PpoConfig,
        env_id: &str,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        total_steps: usize,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut agent = Agent::new(
            env_id,
            obs_dim,
            act_dim,
            cfg.hidden,
            !cfg.no_norm_obs,
            &mut rng,
        );
        agent.actor.log_std.fill(cfg.init_log_std);
        let lens: Vec<usize> = agent.params().iter().map(|p| p.len()).collect();
        let optimizer = Adam::new(&lens, cfg.learning_rate, 1e-5); // CleanRL: eps=1e-5
        let num_updates = total_steps.div_ceil(cfg.batch_size()).max(1);
        let reward_scaler =
            (!cfg.no_norm_reward).then(|| RewardScaler::new(cfg.num_envs, cfg.gamma));
        Self {
            cfg,
            agent,
            optimizer,
            rng,
            global_step: 0,
            update: 0,
            num_updates,
            reward_scaler,
            buf: Buffers::default(),
        }
    }

    /// One rollout of `num_steps` in every env copy, then one PPO update.
    pub fn iterate(&mut self, envs: &mut VecEnv) -> UpdateMetrics {
        self.iterate_relabelled(envs, None)
    }

    /// [`Ppo::iterate`] with `relabel` adding to the rollout's rewards before they are scaled
    /// (the scaling runs over the steps in order, so it is the same as scaling each step's).
    // The loops index `[t * n + i]` as CleanRL indexes its `[t, i]` tensors; iterators would hide that.
    #[allow(clippy::needless_range_loop)]
    pub fn iterate_relabelled(
        &mut self,
        envs: &mut VecEnv,
        mut relabel: Option<Relabel>,
    ) -> UpdateMetrics {
        let cfg = self.cfg.clone();
        let (n, t_max) = (cfg.num_envs, cfg.num_steps);
        let (obs_dim, act_dim) = (envs.spec().obs_dim, envs.spec().act_dim);
        assert_eq!(
            envs.num_envs(),
            n,
            "VecEnv has a different number of copies than --num-envs"
        );
        let batch = n * t_max;
        self.update += 1;
        let mut m = UpdateMetrics {
            update: self.update,
            ..Default::default()
        };

        // Annealing the learning rate: linearly from lr to 0 over the run.
        let lr = if cfg.no_anneal_lr {
            cfg.learning_rate as f64
        } else {
            let frac = 1.0 - (self.update - 1) as f64 / self.num_updates as f64;
            frac.max(0.0) * cfg.learning_rate as f64
        };
        self.optimizer.lr = lr as f32;
        m.learning_rate = lr;
        let std_cap = std_cap(&cfg, envs.spec());
        cap_log_std(&mut self.agent.actor.log_std, &std_cap);

        // ---- Rollout: act in the envs without gradients.
        let b = &mut self.buf;
        b.obs.resize(batch * obs_dim, 0.0); // (T, N, obs_dim)
        b.actions.resize(batch * act_dim, 0.0); // (T, N, act_dim)
        if relabel.is_some() {
            b.raw_obs.resize(batch * obs_dim, 0.0);
            b.env_actions.resize(batch * act_dim, 0.0);
        }
        for v in [
            &mut b.logprobs,
            &mut b.rewards,
            &mut b.values,
            &mut b.next_values,
            &mut b.continues,
        ] {
            v.resize(batch, 0.0); // (T, N)
        }
        let mut raw = envs.obs().to_vec();
        let mut env_action = vec![0.0f32; n * act_dim];
        for t in 0..t_max {
            let tp = Instant::now();
            self.global_step += n;
            if let Some(rms) = &mut self.agent.obs_rms {
                rms.update(&raw);
            }
            let mut obs = raw.clone();
            self.agent.normalize(&mut obs); // (N, obs_dim)
            let mu = self.agent.actor.mean.forward(&obs, n); // (N, act_dim)
            let log_std: Vec<f64> = self.agent.actor.log_std.iter().map(|&x| x as f64).collect();
            let v = self.agent.critic.forward(&obs, n); // (N, 1)
            let rows = t * n..(t + 1) * n;
            let act = &mut b.actions[rows.start * act_dim..rows.end * act_dim];
            self.agent.actor.sample(&mu, &mut self.rng, act);
            for i in 0..n {
                let a = &act[i * act_dim..(i + 1) * act_dim];
                let mu_i: Vec<f64> = mu[i * act_dim..(i + 1) * act_dim]
                    .iter()
                    .map(|&x| x as f64)
                    .collect();
                b.logprobs[t * n + i] = log_prob(&mu_i, &log_std, a);
                b.values[t * n + i] = v[i] as f64;
            }
            b.obs[rows.start * obs_dim..rows.end * obs_dim].copy_from_slice(&obs);
            // The env sees the action clipped to its space (Gymnasium's ClipAction); the
            // buffer keeps the sampled one, whose log-probability PPO uses.
            env_action.copy_from_slice(act);
            for row in env_action.chunks_exact_mut(act_dim) {
                envs.spec().clip_action(row);
            }
            if relabel.is_some() {
                b.raw_obs[rows.start * obs_dim..rows.end * obs_dim].copy_from_slice(&raw);
                b.env_actions[rows.start * act_dim..rows.end * act_dim]
                    .copy_from_slice(&env_action);
            }
            m.time_policy += tp.elapsed();

            let te = Instant::now();
            let step = envs.step(&env_action);
            m.time_env += te.elapsed();

            let tp = Instant::now();
            for i in 0..n {
                let done = step.terminated[i] || step.truncated[i];
                b.rewards[t * n + i] = step.rewards[i];
                b.continues[t * n + i] = if done { 0.0 } else { 1.0 };
                // Bootstrap on truncation from V(final obs), never after termination.
                b.next_values[t * n + i] = match (&step.final_obs[i], step.terminated[i]) {
                    (_, true) => 0.0,
                    (Some(fin), false) => {
                        let mut o = fin.clone();
                        self.agent.normalize(&mut o);
                        self.agent.critic.forward(&o, 1)[0] as f64
                    }
                    (None, false) => f64::NAN, // filled below from the next state's value
                };
            }
            for e in &step.episodes {
                m.episode_returns.push(e.ret);
                m.episode_lengths.push(e.length);
            }
            raw = step.obs;
            m.time_policy += tp.elapsed();
        }
        m.global_step = self.global_step;

        // ---- Rewards added over the whole rollout, then scaled step by step in order.
        if let Some(relabel) = &mut relabel {
            relabel(&b.raw_obs, &b.env_actions, &mut b.rewards);
        }
        if let Some(s) = &mut self.reward_scaler {
            for t in 0..t_max {
                let rows = t * n..(t + 1) * n;
                let done: Vec<bool> = b.continues[rows.clone()]
                    .iter()
                    .map(|&c| c == 0.0)
                    .collect();
                s.scale(&mut b.rewards[rows], &done);
            }
        }

        // ---- Bootstrap value if not done, then GAE(λ) backwards.
        let tu = Instant::now();
        let mut last = raw.clone();
        self.agent.normalize(&mut last);
        let last_v = self.agent.critic.forward(&last, n);
        for t in 0..t_max {
            for i in 0..n {
                let k = t * n + i;
                if b.next_values[k].is_nan() {
                    b.next_values[k] = if t + 1 < t_max {
                        b.values[k + n]
                    } else {
                        last_v[i] as f64
                    };
                }
            }
        }
        b.advantages.resize(batch, 0.0);
        b.returns.resize(batch, 0.0);
        let mut lastgaelam = vec![0.0f64; n];
        for t in (0..t_max).rev() {
            for i in 0..n {
                let k = t * n + i;
                let delta = b.rewards[k] + cfg.gamma * b.next_values[k] - b.values[k];
                lastgaelam[i] = delta + cfg.gamma * cfg.gae_lambda * b.continues[k] * lastgaelam[i];
                b.advantages[k] = lastgaelam[i];
                b.returns[k] = b.advantages[k] + b.values[k];
            }
        }

        // ---- Optimizing the policy and value network over shuffled minibatches.
        let mb = cfg.minibatch_size;
        let action_low = envs.spec().action_low.clone();
        let action_high = envs.spec().action_high.clone();
        let mut inds: Vec<usize> = (0..batch).collect();
        let mut grads_actor = self.agent.actor.mean.zeros_like();
        let mut grads_critic = self.agent.critic.zeros_like();
        let mut mb_obs = vec![0.0f32; mb * obs_dim];
        let mut mb_act = vec![0.0f32; mb * act_dim];
        let (mut n_mb, mut sum) = (0usize, MinibatchStats::default());
        for _epoch in 0..cfg.update_epochs {
            inds.shuffle(&mut self.rng);
            let mut epoch_kl = 0.0;
            for chunk in inds.chunks(mb) {
                let len = chunk.len();
                for (r, &k) in chunk.iter().enumerate() {
                    mb_obs[r * obs_dim..(r + 1) * obs_dim]
                        .copy_from_slice(&b.obs[k * obs_dim..(k + 1) * obs_dim]);
                    mb_act[r * act_dim..(r + 1) * act_dim]
                        .copy_from_slice(&b.actions[k * act_dim..(k + 1) * act_dim]);
                }
                let s = minibatch_step(
                    &mut self.agent,
                    &mut self.optimizer,
                    &mut MinibatchGrads {
                        actor: &mut grads_actor,
                        critic: &mut grads_critic,
                    },
                    (&mut b.actor_cache, &mut b.critic_cache),
                    &Minibatch {
                        obs: &mb_obs[..len * obs_dim],
                        actions: &mb_act[..len * act_dim],
                        logprobs: &chunk.iter().map(|&k| b.logprobs[k]).collect::<Vec<_>>(),
                        advantages: &chunk.iter().map(|&k| b.advantages[k]).collect::<Vec<_>>(),
                        returns: &chunk.iter().map(|&k| b.returns[k]).collect::<Vec<_>>(),
                        values: &chunk.iter().map(|&k| b.values[k]).collect::<Vec<_>>(),
                        low: &action_low,
                        high: &action_high,
                    },
                    &cfg,
                );
                cap_log_std(&mut self.agent.actor.log_std, &std_cap);
                epoch_kl = s.approx_kl;
                sum.add(&s);
                n_mb += 1;
            }
            m.epochs += 1;
            if cfg.target_kl > 0.0 && epoch_kl > cfg.target_kl {
                break;
            }
        }
        let nm = n_mb.max(1) as f64;
        m.policy_loss = sum.policy_loss / nm;
        m.value_loss = sum.value_loss / nm;
        m.entropy = sum.entropy / nm;
        m.old_approx_kl = sum.old_approx_kl / nm;
        m.approx_kl = sum.approx_kl / nm;
        m.clipfrac = sum.clipfrac / nm;
        m.bound_loss = (cfg.bound_coef > 0.0).then_some(sum.bound_loss / nm);
        m.explained_variance = explained_variance(&b.values, &b.returns);
        m.time_update = tu.elapsed();
        m
    }
}

/// The largest log σ of each action dimension under `--max-std-ratio` (none when it is 0):
/// ln(ratio · half the action range).
fn std_cap(cfg: &PpoConfig, spec: &crate::env::EnvSpec) -> Vec<f32> {
    if cfg.max_std_ratio <= 0.0 {
        return Vec::new();
    }
    spec.action_low
        .iter()
        .zip(&spec.action_high)
        .map(|(lo, hi)| (cfg.max_std_ratio * 0.5 * (hi - lo) as f64).ln() as f32)
        .collect()
}

/// Projects the policy's log σ onto the cap (an empty cap leaves it alone).
fn cap_log_std(log_std: &mut [f32], cap: &[f32]) {
    for (l, &c) in log_std.iter_mut().zip(cap) {
        *l = l.min(c);
    }
}

/// `1 − Var(returns − values) / Var(returns)`, NaN when the returns are constant.
pub fn explained_variance(values: &[f64], returns: &[f64]) -> f64 {
    let n = returns.len() as f64;
    let mean = |x: &mut dyn Iterator<Item = f64>| x.sum::<f64>() / n;
    let my = mean(&mut returns.iter().copied());
    let vy = mean(&mut returns.iter().map(|y| (y - my).powi(2)));
    let diff: Vec<f64> = returns.iter().zip(values).map(|(y, v)| y - v).collect();
    let md = mean(&mut diff.iter().copied());
    let vd = mean(&mut diff.iter().map(|d| (d - md).powi(2)));
    if vy == 0.0 { f64::NAN } else { 1.0 - vd / vy }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn explained_variance_of_perfect_and_constant_predictions() {
        assert_eq!(explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), 1.0);
        assert_eq!(explained_variance(&[2.0, 2.0, 2.0], &[1.0, 2.0, 3.0]), 0.0);
        assert!(explained_variance(&[0.0, 1.0], &[1.0, 1.0]).is_nan());
    }

    /// The same seed gives the same metrics, bit for bit; another seed does not.
    #[test]
    fn runs_are_reproducible_from_the_seed() {
        let run = |seed| {
            let cfg = PpoConfig {
                num_steps: 64,
                update_epochs: 2,
                ..Default::default()
            };
            let mut envs = VecEnv::new("Pendulum-v1", cfg.num_envs).unwrap();
            envs.reset(seed);
            let mut ppo = Ppo::new(cfg, "Pendulum-v1", 3, 1, seed, 2048);
            (0..3)
                .map(|_| ppo.iterate(&mut envs).named())
                .collect::<Vec<_>>()
        };
        assert_eq!(format!("{:?}", run(3)), format!("{:?}", run(3)));
        assert_ne!(format!("{:?}", run(3)), format!("{:?}", run(4)));
    }

    /// Pendulum paying `f(o, a)` per step from inside the env, or 0 (for the relabel to add).
    struct Paying {
        inner: Box<dyn crate::env::Env>,
        last_obs: Vec<f32>,
        pays: bool,
    }

    fn f(obs: &[f32], action: &[f32]) -> f64 {
        obs[0] as f64 - 0.3 * obs[2] as f64 * action[0] as f64
    }

    impl crate::env::Env for Paying {
        fn spec(&self) -> &crate::env::EnvSpec {
            self.inner.spec()
        }
        fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
            self.last_obs = self.inner.reset(seed);
            self.last_obs.clone()
        }
        fn step(&mut self, action: &[f32]) -> crate::env::Step {
            let step = self.inner.step(action);
            let reward = if self.pays {
                f(&self.last_obs, action)
            } else {
                0.0
            };
            self.last_obs.clone_from(&step.obs);
            crate::env::Step { reward, ..step }
        }
        fn state(&self) -> Vec<f64> {
            self.inner.state()
        }
        fn set_state(&mut self, state: &[f64]) -> Result<(), crate::env::EnvError> {
            self.inner.set_state(state)
        }
    }

    /// Rewards added over the rollout train PPO exactly as the same rewards paid step by
    /// step: the relabel sees each step's observation and (clipped) action in `(T, N)` order,
    /// and the reward scaling and GAE after it are the same, bit for bit.
    #[test]
    fn a_relabelled_rollout_trains_as_the_same_rewards_paid_per_step() {
        let run = |pays: bool| {
            let cfg = PpoConfig {
                num_steps: 64,
                update_epochs: 2,
                ..Default::default()
            };
            let envs = (0..cfg.num_envs)
                .map(|_| {
                    Box::new(Paying {
                        inner: crate::env::make("Pendulum-v1").unwrap(),
                        last_obs: Vec::new(),
                        pays,
                    }) as Box<dyn crate::env::Env>
                })
                .collect();
            let mut envs = VecEnv::from_envs(envs);
            envs.reset(5);
            let mut ppo = Ppo::new(cfg, "Pendulum-v1", 3, 1, 5, 2048);
            let mut calls = 0;
            let metrics = (0..3)
                .map(|_| {
                    let mut relabel = |obs: &[f32], actions: &[f32], rewards: &mut [f64]| {
                        calls += 1;
                        assert_eq!((obs.len(), actions.len(), rewards.len()), (768, 256, 256));
                        for (k, r) in rewards.iter_mut().enumerate() {
                            assert!(actions[k].abs() <= 2.0, "the env's (clipped) action");
                            *r += f(&obs[3 * k..3 * k + 3], &actions[k..k + 1]);
                        }
                    };
                    let relabel: Option<Relabel> = if pays { None } else { Some(&mut relabel) };
                    ppo.iterate_relabelled(&mut envs, relabel).named()
                })
                .collect::<Vec<_>>();
            (format!("{metrics:?}"), calls)
        };
        let (per_step, none) = run(true);
        let (relabelled, calls) = run(false);
        assert_eq!((none, calls), (0, 3));
        assert_eq!(relabelled, per_step);
    }

    /// A large entropy bonus grows σ past any bound; --max-std-ratio holds it at the cap
    /// (Pendulum's half range is 2, so ratio 1.5 caps σ at 3), from the first rollout on.
    #[test]
    fn the_std_cap_holds_sigma_where_the_entropy_bonus_would_grow_it() {
        let last_log_std = |max_std_ratio| {
            let cfg = PpoConfig {
                num_steps: 64,
                update_epochs: 4,
                ent_coef: 5.0,
                learning_rate: 0.05,
                init_log_std: 1.5,
                max_std_ratio,
                ..Default::default()
            };
            let mut envs = VecEnv::new("Pendulum-v1", cfg.num_envs).unwrap();
            envs.reset(1);
            let mut ppo = Ppo::new(cfg, "Pendulum-v1", 3, 1, 1, 2048);
            for _ in 0..4 {
                ppo.iterate(&mut envs);
            }
            ppo.agent.actor.log_std[0]
        };
        let cap = 3.0f32.ln();
        assert!(last_log_std(0.0) > cap + 0.5, "without a cap σ grows");
        assert!(
            (last_log_std(1.5) - cap).abs() < 1e-6,
            "with it σ stays at 3"
        );
    }
}
