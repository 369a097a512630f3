//! `trainer bench`: the speed figures of the trainer core, measured in one process so they can
//! be compared as ratios (the machine is shared and noisy; medians over many repetitions).

use crate::env::{VecEnv, make};
use crate::nn::{Adam, Mlp, MlpCache, clip_grad_norm};
use crate::ppo::{Ppo, PpoConfig};
use anyhow::Result;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Env steps of the whole-run benchmark (the figure is 1,000,000).
    #[arg(long, default_value_t = 1_000_000)]
    pub run_steps: usize,
    /// Skip the whole-run benchmark.
    #[arg(long)]
    pub no_run: bool,
}

/// Median wall time of `f` in microseconds over `reps` calls (after a warm-up).
pub fn median_us(reps: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..reps.div_ceil(10) {
        f();
    }
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}

pub fn run(args: &BenchArgs) -> Result<()> {
    println!("# trainer bench (median over repetitions; one core)");
    for id in [crate::env::pendulum::ID, crate::env::mountain_car::ID] {
        let mut env = make(id)?;
        env.reset(Some(0));
        let n = 1_000_000;
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let actions: Vec<f32> = (0..1024).map(|_| rng.random_range(-1.0..1.0)).collect();
        let s = Instant::now();
        for i in 0..n {
            let st = env.step(&actions[i % 1024..i % 1024 + 1]);
            if st.terminated || st.truncated {
                env.reset(None);
            }
        }
        let sps = n as f64 / s.elapsed().as_secs_f64();
        let mut venv = VecEnv::new(id, 8)?;
        venv.reset(0);
        let s = Instant::now();
        let steps = 200_000;
        for i in 0..steps / 8 {
            black_box(venv.step(&actions[(i % 100) * 8..(i % 100) * 8 + 8]));
        }
        let vsps = steps as f64 / s.elapsed().as_secs_f64();
        println!(
            "env {id:<26} {:>12.0} steps/s single, {:>12.0} steps/s VecEnv(8)",
            sps, vsps
        );
    }

    #[cfg(feature = "mujoco")]
    crate::env::mujoco::bench();

    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut mlp = Mlp::new(&[3, 64, 64, 1], 2f32.sqrt(), 1.0, &mut rng);
    let x1 = [0.1f32, -0.5, 0.3];
    let mut out = [0.0f32];
    let single = median_us(200_000, || mlp.forward_one(black_box(&x1), &mut out));
    println!("mlp 3→64→64→1 single-sample forward        {single:>9.2} µs   (target ≤ 3 µs)");
    for b in [64usize, 1024] {
        let xb: Vec<f32> = (0..b * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let t = median_us(2000, || {
            black_box(mlp.forward(black_box(&xb), b));
        });
        println!(
            "mlp 3→64→64→1 batched forward, batch {b:<5} {t:>9.2} µs   ({:.3} µs/sample)",
            t / b as f64
        );
    }
    let xb: Vec<f32> = (0..64 * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
    let dy: Vec<f32> = (0..64).map(|_| rng.random_range(-1.0..1.0)).collect();
    let lens: Vec<usize> = mlp.params().iter().map(|p| p.len()).collect();
    let mut adam = Adam::new(&lens, 1e-4, 1e-5);
    let mut cache = MlpCache::default();
    let mut grads = mlp.zeros_like();
    let step = median_us(20_000, || {
        grads.zero();
        mlp.forward_cached(&xb, 64, &mut cache);
        mlp.backward(&mut cache, &dy, &mut grads, None);
        let mut g = grads.params_mut();
        clip_grad_norm(&mut g, 0.5);
        let g: Vec<&[f32]> = g.into_iter().map(|x| &*x).collect();
        adam.step(&mut mlp.params_mut(), &g);
    });
    println!(
        "mlp 3→64→64→1 train step, batch 64 (fwd+bwd+clip+Adam) {step:>7.2} µs   (target ≤ 120 µs)"
    );

    // One PPO update on Pendulum: 4×1024 rollout, 10 epochs of 64-sample minibatches.
    let cfg = PpoConfig::default();
    let mut envs = VecEnv::new("Pendulum-v1", cfg.num_envs)?;
    envs.reset(0);
    let mut ppo = Ppo::new(cfg.clone(), "Pendulum-v1", 3, 1, 0, 10 * cfg.batch_size());
    ppo.iterate(&mut envs); // warm-up
    let mut per_mb = Vec::new();
    let mut per_step_policy = Vec::new();
    for _ in 0..3 {
        let m = ppo.iterate(&mut envs);
        let n_mb = m.epochs * cfg.batch_size().div_ceil(cfg.minibatch_size);
        per_mb.push(m.time_update.as_secs_f64() * 1e6 / n_mb as f64);
        per_step_policy.push(m.time_policy.as_secs_f64() * 1e6 / cfg.num_steps as f64);
    }
    per_mb.sort_by(|a, b| a.total_cmp(b));
    per_step_policy.sort_by(|a, b| a.total_cmp(b));
    println!(
        "ppo minibatch update (actor+critic, batch 64) {:>9.2} µs   (incl. GAE share)",
        per_mb[1]
    );
    println!(
        "ppo rollout policy per vector step (4 envs)   {:>9.2} µs   (sample, log-prob, value)",
        per_step_policy[1]
    );

    if !args.no_run {
        let cfg = PpoConfig::default();
        let mut envs = VecEnv::new("Pendulum-v1", cfg.num_envs)?;
        envs.reset(1);
        let mut ppo = Ppo::new(cfg, "Pendulum-v1", 3, 1, 1, args.run_steps);
        let s = Instant::now();
        let (mut te, mut tp, mut tu) = (0.0, 0.0, 0.0);
        let mut last = f64::NAN;
        while ppo.global_step < args.run_steps {
            let m = ppo.iterate(&mut envs);
            te += m.time_env.as_secs_f64();
            tp += m.time_policy.as_secs_f64();
            tu += m.time_update.as_secs_f64();
            if !m.episode_returns.is_empty() {
                last = m.episode_returns.iter().sum::<f64>() / m.episode_returns.len() as f64;
            }
        }
        let wall = s.elapsed().as_secs_f64();
        println!(
            "ppo run Pendulum-v1 {} steps: {wall:.1} s wall ({:.0} steps/s): env {te:.1} s, policy {tp:.1} s, update {tu:.1} s; last training return {last:.1}",
            ppo.global_step,
            ppo.global_step as f64 / wall
        );
        crate::rlhf::bench::run(args.run_steps)?;
    }
    Ok(())
}
