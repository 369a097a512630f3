//! `trainer train`: PPO on an environment, writing a run folder:
//!
//! - `config.json` — every setting of the run (so it can be reproduced),
//! - `metrics.jsonl` — one JSON object per PPO update, with CleanRL's metric names,
//! - `checkpoints/agent_<step>.safetensors` — periodic checkpoints,
//! - `agent.safetensors` — the final policy, found by `eval --checkpoint DIR`,
//! - `summary.json` — the final deterministic evaluation and the wall-time split.
//!
//! With `--reward learned` the policy learns from preferences instead (see
//! [`super::train_rlhf`] for the extra files: reward model, preference set, resume state).

use crate::env::VecEnv;
use crate::ppo::{Ppo, PpoConfig, evaluate};
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Where the policy's reward comes from.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardSource {
    /// The environment's own reward (plain PPO).
    #[value(name = "true")]
    True,
    /// A reward model fitted to a teacher's preferences between segments (RLHF).
    Learned,
}

#[derive(clap::Args, Clone, Debug, Serialize, Deserialize)]
pub struct TrainArgs {
    /// Gymnasium id of the environment.
    #[arg(long, default_value = "Pendulum-v1")]
    pub env: String,
    /// Reward the policy learns from.
    #[arg(long, value_enum, default_value_t = RewardSource::True)]
    pub reward: RewardSource,
    /// Environment steps to train for (summed over the env copies).
    #[arg(long, default_value_t = 200_000)]
    pub total_steps: usize,
    /// Seed of every random number in the run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run folder (default: runs/<env>__s<seed>__<unix time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Evaluate deterministically every this many env steps (0 = only at the end).
    #[arg(long, default_value_t = 20_000)]
    pub eval_every: usize,
    /// Episodes per periodic evaluation.
    #[arg(long, default_value_t = 10)]
    pub eval_episodes: usize,
    /// Episodes of the final evaluation.
    #[arg(long, default_value_t = 100)]
    pub final_eval_episodes: usize,
    /// Seed of the evaluation episodes' resets (episode k uses seed + k).
    #[arg(long, default_value_t = 10_000)]
    pub eval_seed: u64,
    /// Save a checkpoint every this many env steps (0 = only the final one).
    #[arg(long, default_value_t = 100_000)]
    pub checkpoint_every: usize,
    /// Continue the run in this folder from its latest checkpoint (its config.json is used;
    /// --total-steps may extend it).
    #[arg(long)]
    #[serde(skip)]
    pub resume: Option<PathBuf>,
    #[command(flatten)]
    pub ppo: PpoConfig,
    /// RLHF settings (used with --reward learned).
    #[command(flatten)]
    #[serde(default)]
    pub rlhf: crate::rlhf::RlhfConfig,
    /// Where the preferences come from (with --reward learned): a labelling server.
    #[command(flatten)]
    #[serde(default)]
    pub server: super::train_rlhf::ServerArgs,
}

/// PPO settings that a learned-reward run uses unless its command line sets them: PPO's own
/// defaults are for the true reward (docs/RLHF.md, "Defaults").
pub mod learned_defaults {
    /// Entropy bonus: a policy chasing a changing reward needs to keep exploring (seed §4.1).
    pub const ENT_COEF: f64 = 0.05;
    /// Initial log σ of the policy (σ ≈ 2.7, PPO's default 1): a policy that starts out
    /// exploring widely did not settle into pushing one way forever from some starts, which a
    /// narrow one sometimes did on a reward learned from its early clips (docs/RLHF.md, "The
    /// saturation trap").
    pub const INIT_LOG_STD: f32 = 1.0;
    /// Bound penalty on the policy's mean: without it a mean ran to ±5 … ±13 where every
    /// sample clips to the same torque, and the policy never tried another there (docs/RLHF.md,
    /// "The saturation trap"); 0.1 was too weak.
    pub const BOUND_COEF: f64 = 1.0;
}

impl TrainArgs {
    /// With `--reward learned`, the PPO flags for which `explicit(id)` is false (left at PPO's
    /// defaults by the user) take the learned-reward values of [`learned_defaults`]; and a
    /// `--steps-per-query` given without `--query-until` turns the spread schedule off, so the
    /// rate asked for is the rate used.
    pub fn apply_learned_defaults(&mut self, explicit: impl Fn(&str) -> bool) {
        if self.reward != RewardSource::Learned {
            return;
        }
        if !explicit("ent_coef") {
            self.ppo.ent_coef = learned_defaults::ENT_COEF;
        }
        // --seed-defaults reproduces the recorded runs, which started from PPO's σ.
        if !explicit("init_log_std") && !self.rlhf.seed_defaults {
            self.ppo.init_log_std = learned_defaults::INIT_LOG_STD;
        }
        if !explicit("bound_coef") && !self.rlhf.seed_defaults {
            self.ppo.bound_coef = learned_defaults::BOUND_COEF;
        }
        if self.rlhf.seed_defaults {
            let seed = crate::rlhf::RlhfConfig::seed();
            let r = &mut self.rlhf;
            // Every RLHF field whose default differs from the seed's.
            macro_rules! seed_value {
                ($($field:ident),*) => {$(
                    if !explicit(stringify!($field)) {
                        r.$field = seed.$field;
                    }
                )*};
            }
            seed_value!(
                initial_queries,
                query_until,
                reward_tail,
                reward_minibatches,
                ensemble,
                adaptive_l2,
                assume_random_labeller
            );
        }
        if explicit("steps_per_query") && !explicit("query_until") {
            self.rlhf.query_until = 0.0;
        }
    }
}

/// What `summary.json` holds.
#[derive(Debug, Serialize, Deserialize)]
pub struct Summary {
    pub env: String,
    pub seed: u64,
    pub global_step: usize,
    pub episodes: usize,
    pub mean_return: f64,
    pub std_return: f64,
    pub wall_seconds: f64,
    pub env_seconds: f64,
    pub policy_seconds: f64,
    pub update_seconds: f64,
}

/// `DIR` → `DIR/agent.safetensors` when DIR is a run folder; a file is used as it is.
pub fn resolve_checkpoint(path: &Path) -> Result<PathBuf> {
    if path.is_dir() {
        let p = path.join("agent.safetensors");
        if !p.exists() {
            bail!(
                "--checkpoint {}: the folder has no agent.safetensors (is the run finished?)",
                path.display()
            );
        }
        Ok(p)
    } else if path.exists() {
        Ok(path.to_path_buf())
    } else {
        bail!("--checkpoint {}: no such file or folder", path.display())
    }
}

pub fn run(args: &TrainArgs) -> Result<()> {
    if args.reward == RewardSource::Learned || args.resume.is_some() {
        return super::train_rlhf::run(args).map(|_| ());
    }
    args.ppo.validate().map_err(anyhow::Error::msg)?;
    if args.total_steps == 0 {
        bail!("--total-steps must be positive");
    }
    let mut envs =
        VecEnv::new(&args.env, args.ppo.num_envs).map_err(|e| anyhow::anyhow!("--env: {e}"))?;
    let out = args.out.clone().unwrap_or_else(|| {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        PathBuf::from(format!("runs/{}__s{}__{t}", args.env, args.seed))
    });
    std::fs::create_dir_all(out.join("checkpoints"))
        .with_context(|| format!("--out {}: cannot create", out.display()))?;
    std::fs::write(out.join("config.json"), serde_json::to_string_pretty(args)?)?;
    let mut metrics = std::io::BufWriter::new(std::fs::File::create(out.join("metrics.jsonl"))?);

    let spec = envs.spec().clone();
    let mut ppo = Ppo::new(
        args.ppo.clone(),
        spec.id,
        spec.obs_dim,
        spec.act_dim,
        args.seed,
        args.total_steps,
    );
    envs.reset(args.seed);
    tracing::info!(env = %args.env, seed = args.seed, total_steps = args.total_steps, out = %out.display(), "training");

    let bar = ProgressBar::new(args.total_steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps {per_sec} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let start = Instant::now();
    let (mut t_env, mut t_policy, mut t_update) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
    let (mut next_eval, mut next_ckpt) = (args.eval_every, args.checkpoint_every);
    let mut recent = std::collections::VecDeque::new();
    while ppo.global_step < args.total_steps {
        let m = ppo.iterate(&mut envs);
        t_env += m.time_env;
        t_policy += m.time_policy;
        t_update += m.time_update;
        let mut line: serde_json::Map<String, serde_json::Value> = m
            .named()
            .into_iter()
            .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
            .collect();
        let elapsed = start.elapsed().as_secs_f64();
        line.insert(
            "charts/SPS".into(),
            serde_json::json!(ppo.global_step as f64 / elapsed),
        );
        line.insert("time/wall_seconds".into(), serde_json::json!(elapsed));
        if args.eval_every > 0 && ppo.global_step >= next_eval {
            next_eval += args.eval_every;
            let r = evaluate(&ppo.agent, args.eval_episodes, args.eval_seed)?;
            line.insert("eval/mean_return".into(), serde_json::json!(r.mean_return));
            line.insert("eval/std_return".into(), serde_json::json!(r.std_return));
        }
        writeln!(metrics, "{}", serde_json::Value::Object(line))?;
        for r in &m.episode_returns {
            recent.push_back(*r);
            if recent.len() > 20 {
                recent.pop_front();
            }
        }
        if args.checkpoint_every > 0 && ppo.global_step >= next_ckpt {
            next_ckpt += args.checkpoint_every;
            let p = out
                .join("checkpoints")
                .join(format!("agent_{}.safetensors", ppo.global_step));
            ppo.agent
                .save(&p, checkpoint_meta(ppo.global_step, args.seed))?;
        }
        bar.set_position(ppo.global_step.min(args.total_steps) as u64);
        if !recent.is_empty() {
            let mean = recent.iter().sum::<f64>() / recent.len() as f64;
            bar.set_message(format!("return {mean:.1}"));
            if bar.is_hidden() && m.update.is_multiple_of(10) {
                tracing::info!(
                    step = ppo.global_step,
                    recent_return = format!("{mean:.1}"),
                    "progress"
                );
            }
        }
    }
    bar.finish_and_clear();
    metrics.flush()?;
    let wall = start.elapsed().as_secs_f64();
    ppo.agent.save(
        &out.join("agent.safetensors"),
        checkpoint_meta(ppo.global_step, args.seed),
    )?;
    let r = evaluate(&ppo.agent, args.final_eval_episodes, args.eval_seed)?;
    let summary = Summary {
        env: args.env.clone(),
        seed: args.seed,
        global_step: ppo.global_step,
        episodes: r.episodes,
        mean_return: r.mean_return,
        std_return: r.std_return,
        wall_seconds: wall,
        env_seconds: t_env.as_secs_f64(),
        policy_seconds: t_policy.as_secs_f64(),
        update_seconds: t_update.as_secs_f64(),
    };
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    tracing::info!(
        mean_return = format!("{:.1}", r.mean_return),
        episodes = r.episodes,
        wall_seconds = format!("{wall:.1}"),
        out = %out.display(),
        "done"
    );
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}

pub(crate) fn checkpoint_meta(step: usize, seed: u64) -> HashMap<String, String> {
    HashMap::from([
        ("global_step".into(), step.to_string()),
        ("seed".into(), seed.to_string()),
    ])
}
