//! PPO's hyperparameters, in one documented place. The doc line of each field is also its
//! `--help` text. Defaults are CleanRL's `ppo_continuous_action` except where a comment says
//! why Pendulum-v1 wants otherwise. The defaults were chosen by a sweep on Pendulum-v1 (200k
//! steps, 3–8 seeds, deterministic eval over 100 episodes; see README "PPO on the true reward"),
//! starting from rl-zoo's tuned Pendulum settings (4 envs × 1024 steps, γ 0.9, λ 0.95,
//! 10 epochs, lr 1e-3, which reach only about −480 there without gSDE).

use serde::{Deserialize, Serialize};

#[derive(clap::Args, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoConfig {
    /// Parallel environment copies in a rollout.
    #[arg(long, default_value_t = 4)]
    pub num_envs: usize,
    /// Steps per environment copy in a rollout (the batch is num_envs × num_steps).
    #[arg(long, default_value_t = 256)]
    // more, smaller updates learn Pendulum faster than 1024
    pub num_steps: usize,
    /// Adam learning rate (annealed linearly to 0 unless --no-anneal-lr).
    #[arg(long, default_value_t = 1e-3)] // rl-zoo Pendulum; CleanRL 3e-4
    pub learning_rate: f32,
    /// Keep the learning rate constant instead of annealing it to 0.
    #[arg(long)]
    pub no_anneal_lr: bool,
    /// Discount factor γ.
    #[arg(long, default_value_t = 0.95)]
    // swing-ups need ~20 steps of foresight; rl-zoo 0.9, CleanRL 0.99
    pub gamma: f64,
    /// GAE λ.
    #[arg(long, default_value_t = 0.95)]
    pub gae_lambda: f64,
    /// Samples per minibatch.
    #[arg(long, default_value_t = 64)]
    pub minibatch_size: usize,
    /// Passes over the batch per update.
    #[arg(long, default_value_t = 10)]
    pub update_epochs: usize,
    /// Don't normalise advantages within each minibatch.
    #[arg(long)]
    pub no_norm_adv: bool,
    /// PPO's clipping ε for the probability ratio.
    #[arg(long, default_value_t = 0.2)]
    pub clip_coef: f64,
    /// Clip the value loss around the old values, as CleanRL does (off: it slowed Pendulum).
    #[arg(long)]
    pub clip_vloss: bool,
    /// Entropy bonus coefficient (the seed's key finding: 0.01–0.1 for RLHF; a --reward learned
    /// run uses 0.05 unless this flag is given).
    #[arg(long, default_value_t = 0.0)]
    pub ent_coef: f64,
    /// Penalty that keeps the policy's mean inside the action space: this coefficient times
    /// the batch mean of Σⱼ max(0, |zⱼ| − 1.1)², zⱼ the mean rescaled so the bounds are ±1
    /// (rl_games' bounds loss). Without it a mean can drift far past a bound where every sample
    /// clips to the same action, and that state's action is never explored again (0 = off;
    /// a --reward learned run uses 1 unless this flag is given: docs/RLHF.md).
    #[arg(long, default_value_t = 0.0)]
    #[serde(default)]
    pub bound_coef: f64,
    /// Cap on the policy's σ, as a multiple of half the action range (0 = none): past a few
    /// half-ranges nearly every sample clips to a bound, so more σ changes nothing the env
    /// sees and only earns entropy bonus, which then grows σ without end (Hopper-v5 with
    /// --ent-coef 0.05: σ ≈ 37). A --reward learned run uses 2 unless this flag is given.
    #[arg(long, default_value_t = 0.0)]
    #[serde(default)]
    pub max_std_ratio: f64,
    /// Value-loss coefficient.
    #[arg(long, default_value_t = 0.5)]
    pub vf_coef: f64,
    /// Global gradient-norm clip.
    #[arg(long, default_value_t = 0.5)]
    pub max_grad_norm: f32,
    /// Stop an update's epochs early when the approximate KL exceeds this (0 = never).
    #[arg(long, default_value_t = 0.0)]
    pub target_kl: f64,
    /// Hidden layer width of the policy and value MLPs (two hidden layers).
    #[arg(long, default_value_t = 64)]
    pub hidden: usize,
    /// Initial log standard deviation of the Gaussian policy (a --reward learned run uses 1,
    /// σ ≈ 2.7, unless this flag is given: exploring the whole action range while the first
    /// rewards are learned kept policies out of the saturation trap, docs/RLHF.md).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub init_log_std: f32,
    /// Don't normalise observations with running statistics (CleanRL normalises and clips ±10).
    #[arg(long)]
    pub no_norm_obs: bool,
    /// Don't scale rewards by the running std of the discounted return (Gymnasium's
    /// NormalizeReward, on by default as in CleanRL).
    #[arg(long)]
    pub no_norm_reward: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            num_envs: 4,
            num_steps: 256,
            learning_rate: 1e-3,
            no_anneal_lr: false,
            gamma: 0.95,
            gae_lambda: 0.95,
            minibatch_size: 64,
            update_epochs: 10,
            no_norm_adv: false,
            clip_coef: 0.2,
            clip_vloss: false,
            ent_coef: 0.0,
            bound_coef: 0.0,
            max_std_ratio: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: 0.0,
            hidden: 64,
            init_log_std: 0.0,
            no_norm_obs: false,
            no_norm_reward: false,
        }
    }
}

impl PpoConfig {
    /// Samples per rollout.
    pub fn batch_size(&self) -> usize {
        self.num_envs * self.num_steps
    }

    /// Checks the values make sense, naming the flag that doesn't.
    pub fn validate(&self) -> Result<(), String> {
        let checks: [(bool, &str); 10] = [
            (self.num_envs >= 1, "--num-envs must be at least 1"),
            (self.num_steps >= 1, "--num-steps must be at least 1"),
            (
                self.minibatch_size >= 2,
                "--minibatch-size must be at least 2",
            ),
            (
                self.minibatch_size <= self.batch_size(),
                "--minibatch-size must not exceed num_envs × num_steps",
            ),
            (
                self.learning_rate > 0.0 && self.learning_rate.is_finite(),
                "--learning-rate must be positive",
            ),
            (
                (0.0..=1.0).contains(&self.gamma),
                "--gamma must be in [0, 1]",
            ),
            (
                (0.0..=1.0).contains(&self.gae_lambda),
                "--gae-lambda must be in [0, 1]",
            ),
            (self.hidden >= 1, "--hidden must be at least 1"),
            (
                self.bound_coef >= 0.0 && self.bound_coef.is_finite(),
                "--bound-coef must be 0 or positive",
            ),
            (
                self.max_std_ratio >= 0.0 && self.max_std_ratio.is_finite(),
                "--max-std-ratio must be 0 (no cap) or positive",
            ),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, msg)) => Err(msg.to_string()),
            None => Ok(()),
        }
    }
}
