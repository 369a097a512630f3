//! The RLHF pipeline's speed figures, for `trainer bench`: r̂ inference per env step, one
//! reward-model update, and the wall time of a whole run (the 1M-step, 1000-query
//! Pendulum-v1 run) split into env stepping, r̂ inference, policy inference, PPO update,
//! reward-model training and the loop's preference work.

use super::fit::{FitConfig, RewardLearner};
use super::reward_model::{Pair, RewardModel};
use super::trainer::seeds;
use super::{Rlhf, RlhfConfig, TeacherSource};
use crate::cli::bench::median_us;
use crate::ppo::PpoConfig;
use anyhow::Result;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::{Duration, Instant};

/// The wall-time split of one whole run.
#[derive(Clone, Debug, Default)]
pub struct RunSplit {
    pub steps: usize,
    pub labelled: usize,
    pub wall: Duration,
    /// Env stepping without r̂ (PPO's env time minus the wrappers' inference time).
    pub env: Duration,
    pub reward_predict: Duration,
    pub policy: Duration,
    pub ppo_update: Duration,
    /// Busy time of the reward model's training (on its own thread unless sync).
    pub reward_train: Duration,
    /// The loop's own work: draining transitions, segments, correlations, queries, teacher.
    pub rlhf_loop: Duration,
    pub late_spearman: f64,
}

/// Runs the learned-reward defaults (oracle, 1000 queries, the entropy bonus of
/// `trainer train --reward learned`) for `steps` env steps and returns the split.
pub fn whole_run(steps: usize, sync: bool, seed: u64) -> Result<RunSplit> {
    let cfg = RlhfConfig {
        sync_reward: sync,
        ..Default::default()
    };
    let ppo = PpoConfig {
        ent_coef: crate::cli::train::learned_defaults::ENT_COEF,
        ..Default::default()
    };
    let teacher = TeacherSource::new(cfg.teacher.clone(), seed ^ seeds::TEACHER);
    let start = Instant::now();
    let mut r = Rlhf::new(cfg, ppo, "Pendulum-v1", seed, steps, Box::new(teacher))?;
    r.initial_queries()?;
    let mut s = RunSplit::default();
    let mut sp = Vec::new();
    while r.ppo.global_step < steps {
        let m = r.iterate()?;
        s.env += m.ppo.time_env.saturating_sub(m.time_predict);
        s.reward_predict += m.time_predict;
        s.policy += m.ppo.time_policy;
        s.ppo_update += m.ppo.time_update;
        s.rlhf_loop += m.time_rlhf;
        sp.push(m.spearman);
    }
    s.steps = r.ppo.global_step;
    s.labelled = r.queries.labelled;
    let learner = r.finish();
    s.wall = start.elapsed();
    s.reward_train = Duration::from_secs_f64(learner.stats.train_seconds);
    let tail = &sp[sp.len() - sp.len().div_ceil(10)..];
    s.late_spearman = tail.iter().filter(|x| x.is_finite()).sum::<f64>() / tail.len() as f64;
    Ok(s)
}

/// Prints the RLHF figures; `run_steps` = 0 skips the whole run.
pub fn run(run_steps: usize) -> Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for k in [1usize, 3] {
        let model = RewardModel::new(3, 1, 64, k, &mut rng);
        let (o, a) = ([0.3f32, -0.9, 1.5], [0.7f32]);
        let t = median_us(200_000, || {
            black_box(model.predict(black_box(&o), black_box(&a)));
        });
        println!("rlhf r̂(o, a) single step, ensemble {k}        {t:>9.2} µs");
    }
    for k in [1usize, 3] {
        let model = RewardModel::new(3, 1, 64, k, &mut rng);
        let cfg = FitConfig {
            lr: 1e-3,
            batch_size: 64,
            minibatches: 1,
            l2: 0.0,
            adaptive_l2: false,
            random_rate: 0.0,
            normalize_inputs: true,
        };
        let mut learner = RewardLearner::new(model, cfg, 0);
        let seg = |rng: &mut ChaCha8Rng| -> Vec<f32> {
            (0..25 * 4).map(|_| rng.random_range(-1.0..1.0)).collect()
        };
        learner.add(
            (0..500)
                .map(|_| Pair {
                    left: seg(&mut rng),
                    right: seg(&mut rng),
                    mu: [1.0, 0.0],
                })
                .collect(),
        );
        let t = median_us(300, || learner.update());
        println!("rlhf reward-model update (64 pairs × 2 × 25 steps), ensemble {k} {t:>9.1} µs");
    }
    if run_steps > 0 {
        for sync in [false, true] {
            let s = whole_run(run_steps, sync, 1)?;
            println!(
                "rlhf run Pendulum-v1 {} steps, {} labels ({}): {:.1} s wall: env {:.1} s, r̂ {:.1} s, policy {:.1} s, PPO update {:.1} s, reward-model training {:.1} s{}, loop {:.1} s; late Spearman {:.2}",
                s.steps,
                s.labelled,
                if sync { "--sync-reward" } else { "async refit" },
                s.wall.as_secs_f64(),
                s.env.as_secs_f64(),
                s.reward_predict.as_secs_f64(),
                s.policy.as_secs_f64(),
                s.ppo_update.as_secs_f64(),
                s.reward_train.as_secs_f64(),
                if sync {
                    " (inline, inside loop)"
                } else {
                    " (own thread)"
                },
                s.rlhf_loop.as_secs_f64(),
                s.late_spearman
            );
        }
    }
    Ok(())
}
