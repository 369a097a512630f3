//! `trainer train`: its flags ([`TrainArgs`]) and the one training loop ([`run_loop`], as
//! minGPT's `Trainer.run` with callbacks), into which a run plugs its [`Hooks`]: plain PPO here
//! ([`PpoRun`]), the RLHF loop in `cli::train_rlhf`. A run folder holds:
//!
//! - `config.json` — every setting of the run (so it can be reproduced),
//! - `metrics.jsonl` — one JSON object per PPO update, with CleanRL's metric names,
//! - `checkpoints/agent_<step>.safetensors` — periodic checkpoints,
//! - `agent.safetensors` — the final policy, found by `eval --checkpoint DIR`,
//! - `summary.json` — the final deterministic evaluation and the wall-time split.
//!
//! With `--reward learned` the policy learns from preferences instead (`cli::train_rlhf`
//! writes the extra files: reward model, preference set, resume state).

use crate::env::VecEnv;
use crate::ppo::{EvalResult, Ppo, PpoConfig, evaluate};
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
    pub server: ServerArgs,
}

/// Where the preferences come from when they are not the in-process teacher's: a labelling
/// server (docs/SERVER.md), whose labellers are people in a browser or `label-bot`s.
#[derive(clap::Args, Clone, Debug, Default, Serialize, Deserialize)]
pub struct ServerArgs {
    /// Base URL of a labelling server to ask instead of the in-process teacher: queries are
    /// posted to a new run there (or, with --resume, the run's own), answers polled.
    #[arg(long)]
    pub server: Option<String>,
    /// The server's admin token (with --server). Never written to the run folder.
    #[arg(long, env = "RLHF_ADMIN_TOKEN", hide_env_values = true)]
    #[serde(skip)]
    pub admin_token: Option<String>,
    /// With --server: labels each query needs, from different labellers (1–9); μ averages them.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=9))]
    #[serde(default = "one")]
    pub labels_required: u8,
    /// With --server: a posted clip plays for at least this many seconds on the labelling
    /// page (slowed down when its steps last less in real time: 25 Pendulum steps, 0.8 s,
    /// play at 14.9 fps; 25 Hopper steps, 0.2 s, at 14.9 instead of 125). Only the playback
    /// rate: the segments the reward model learns from are unchanged. 0: real time.
    #[arg(long, default_value_t = DEFAULT_CLIP_SECONDS, value_parser = parse_clip_seconds)]
    #[serde(default = "default_clip_seconds")]
    pub clip_seconds: f64,
    /// With --server: the run's name there (default: the run folder's name).
    #[arg(long)]
    pub run_name: Option<String>,
    /// With --server: seconds between polls for answers.
    #[arg(long, default_value_t = 0.5)]
    #[serde(default = "half")]
    pub poll_seconds: f64,
    /// With --server: don't push the training curves to the server's index page.
    #[arg(long)]
    #[serde(default)]
    pub no_push_metrics: bool,
}

fn one() -> u8 {
    1
}

/// The paper's clips lasted 1–2 s: long enough for a person to see what happens.
pub const DEFAULT_CLIP_SECONDS: f64 = 1.75;

fn default_clip_seconds() -> f64 {
    DEFAULT_CLIP_SECONDS
}

fn parse_clip_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(seconds) if (0.0..=60.0).contains(&seconds) => Ok(seconds),
        _ => Err("must be a number of seconds from 0 to 60".to_owned()),
    }
}

fn half() -> f64 {
    0.5
}

/// PPO settings that a learned-reward run uses unless its command line sets them: PPO's own
/// defaults are for the true reward (docs/RLHF.md, "Defaults").
pub mod learned_defaults {
    /// Entropy bonus per action dimension: a policy chasing a changing reward needs to keep
    /// exploring (seed §4.1). `--ent-coef` defaults to this over the env's action dimensions,
    /// so the bonus is 0.05 times the policy's entropy per dimension whatever their number:
    /// 0.05 on all six dimensions of HalfCheetah-v5 held σ at the cap from the first update
    /// and the policy never learned (−220 where 0.05 / 6 reached 1,793; docs/MUJOCO.md).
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
    /// Cap on σ at twice the half action range: the entropy bonus above, in several action
    /// dimensions, otherwise grows σ without end once samples clip (Hopper-v5: σ ≈ 37, the
    /// policy falling at once); on Pendulum-v1 no run of the report studies came near it.
    pub const MAX_STD_RATIO: f64 = 2.0;
    /// `--alive-bonus` on a task whose episodes end in failure (`EnvSpec::ends_in_failure`;
    /// 0 on the others): r̂ has zero mean on the labelled steps and no preference between two
    /// clips of the same length can show a reward paid on every step alive, so without it a
    /// fall cost the policy nothing (Hopper-v5 stalled at a fifth of PPO; docs/MUJOCO.md).
    pub const ALIVE_BONUS: f64 = 2.0;
}

impl TrainArgs {
    /// With `--reward learned`, the PPO flags for which `explicit(id)` is false (left at PPO's
    /// defaults by the user) take the learned-reward values of [`learned_defaults`]; and a
    /// `--steps-per-query` given without `--query-until` turns the spread schedule off, so the
    /// rate asked for is the rate used.
    pub fn apply_learned_defaults(&mut self, explicit: impl Fn(&str) -> bool) {
        self.rlhf.fold_aliases();
        if self.reward != RewardSource::Learned {
            return;
        }
        // An unknown env is reported where the run builds it.
        let spec = crate::env::spec(&self.env).ok();
        if !explicit("ent_coef") {
            let dims = spec.as_ref().map_or(1, |s| s.act_dim.max(1));
            self.ppo.ent_coef = learned_defaults::ENT_COEF / dims as f64;
        }
        // --seed-defaults reproduces the recorded runs, which started from PPO's σ.
        if !explicit("init_log_std") && !self.rlhf.seed_defaults {
            self.ppo.init_log_std = learned_defaults::INIT_LOG_STD;
        }
        if !explicit("bound_coef") && !self.rlhf.seed_defaults {
            self.ppo.bound_coef = learned_defaults::BOUND_COEF;
        }
        if !explicit("max_std_ratio") && !self.rlhf.seed_defaults {
            self.ppo.max_std_ratio = learned_defaults::MAX_STD_RATIO;
        }
        if !explicit("alive_bonus")
            && !self.rlhf.seed_defaults
            && spec.as_ref().is_some_and(|s| s.ends_in_failure)
        {
            self.rlhf.alive_bonus = learned_defaults::ALIVE_BONUS;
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
                reward_tail_anneal,
                reward_minibatches,
                ensemble,
                adaptive_l2,
                assume_random_labeller
            );
            // `--disagreement` is the old name of a --query-selection (folded above).
            if !explicit("query_selection") && !explicit("disagreement") {
                r.query_selection = seed.query_selection;
            }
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

/// What a run plugs into [`run_loop`], the one training loop (minGPT's `Trainer.run` with its
/// callbacks): plain PPO ([`PpoRun`]) and the RLHF loop (`cli::train_rlhf`).
pub trait Hooks {
    /// What `summary.json` holds for this kind of run.
    type Summary: Serialize;
    /// The PPO learner the loop steps, evaluates and checkpoints.
    fn ppo(&self) -> &Ppo;
    /// Before the first batch, with the progress bar running (the RLHF loop asks its initial
    /// queries here).
    fn start(&mut self, _bar: &ProgressBar) -> Result<()> {
        Ok(())
    }
    /// One PPO batch.
    fn iterate(&mut self) -> Result<Batch>;
    /// The batch's finished metrics line (evaluation included), before it is written.
    fn on_line(&mut self, _line: &serde_json::Map<String, serde_json::Value>) {}
    /// A periodic checkpoint into `checkpoints/` (`metrics.jsonl` is flushed first).
    fn checkpoint(&mut self, out: &Path, seed: u64) -> Result<()>;
    /// The progress bar's message, given the mean of the recent training returns.
    fn progress(&self, recent_return: f64) -> String;
    /// The progress line logged when the bar is hidden (every few updates).
    fn log_progress(&self, recent_return: f64);
    /// After the last batch, before `agent.safetensors` is saved and the policy evaluated.
    fn finish_training(&mut self, _out: &Path, _seed: u64) -> Result<()> {
        Ok(())
    }
    /// What `summary.json` holds, from the wall time and the final evaluation.
    fn summary(&self, wall_seconds: f64, eval: &EvalResult) -> Self::Summary;
}

/// One PPO batch, as the loop needs it.
pub struct Batch {
    /// The batch's metrics under their namespaced names (`global_step`, `losses/…`, …).
    pub line: serde_json::Map<String, serde_json::Value>,
    /// True returns of the training episodes that ended in the batch (for the progress bar).
    pub true_returns: Vec<f64>,
}

/// The one training loop: PPO batches until `--total-steps`, each a line of `metrics.jsonl`
/// (with `charts/SPS`, `time/wall_seconds` and, every `--eval-every` steps, `eval/…`), a
/// checkpoint every `--checkpoint-every` steps, then `agent.safetensors`, the final evaluation
/// and `summary.json`. The run folder exists already (see [`create_run_folder`]); a resumed run
/// continues from its learner's `global_step`, appending to `metrics.jsonl`.
pub fn run_loop<H: Hooks>(
    args: &TrainArgs,
    out: &Path,
    hooks: &mut H,
) -> Result<(H::Summary, EvalResult)> {
    let mut metrics = std::io::BufWriter::new(
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(out.join("metrics.jsonl"))?,
    );
    let start = Instant::now();
    let bar = ProgressBar::new(args.total_steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps {per_sec} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(hooks.ppo().global_step as u64);
    hooks.start(&bar)?;
    let (mut next_eval, mut next_ckpt) = (
        next_multiple(hooks.ppo().global_step, args.eval_every),
        next_multiple(hooks.ppo().global_step, args.checkpoint_every),
    );
    let mut recent = std::collections::VecDeque::new();
    while hooks.ppo().global_step < args.total_steps {
        let Batch {
            mut line,
            true_returns,
        } = hooks.iterate()?;
        let step = hooks.ppo().global_step;
        let elapsed = start.elapsed().as_secs_f64();
        line.insert(
            "charts/SPS".into(),
            serde_json::json!(step as f64 / elapsed),
        );
        line.insert("time/wall_seconds".into(), serde_json::json!(elapsed));
        if args.eval_every > 0 && step >= next_eval {
            next_eval = next_multiple(step, args.eval_every);
            let r = evaluate(&hooks.ppo().agent, args.eval_episodes, args.eval_seed)?;
            line.insert("eval/mean_return".into(), serde_json::json!(r.mean_return));
            line.insert("eval/std_return".into(), serde_json::json!(r.std_return));
        }
        hooks.on_line(&line);
        writeln!(metrics, "{}", serde_json::Value::Object(line))?;
        if args.checkpoint_every > 0 && step >= next_ckpt {
            next_ckpt = next_multiple(step, args.checkpoint_every);
            metrics.flush()?;
            hooks.checkpoint(out, args.seed)?;
        }
        recent.extend(true_returns);
        while recent.len() > 20 {
            recent.pop_front();
        }
        bar.set_position(step.min(args.total_steps) as u64);
        if !recent.is_empty() {
            let mean = recent.iter().sum::<f64>() / recent.len() as f64;
            bar.set_message(hooks.progress(mean));
            if bar.is_hidden() {
                hooks.log_progress(mean);
            }
        }
    }
    bar.finish_and_clear();
    metrics.flush()?;
    let wall = start.elapsed().as_secs_f64();
    hooks.finish_training(out, args.seed)?;
    let ppo = hooks.ppo();
    ppo.agent.save(
        &out.join("agent.safetensors"),
        checkpoint_meta(ppo.global_step, args.seed),
    )?;
    let r = evaluate(&ppo.agent, args.final_eval_episodes, args.eval_seed)?;
    let summary = hooks.summary(wall, &r);
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    Ok((summary, r))
}

/// The settings' checks common to every run.
pub fn validate(args: &TrainArgs) -> Result<()> {
    args.ppo.validate().map_err(anyhow::Error::msg)?;
    if args.total_steps == 0 {
        bail!("--total-steps must be positive");
    }
    Ok(())
}

/// Makes the run folder: `checkpoints/` and `config.json`.
pub fn create_run_folder(args: &TrainArgs, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out.join("checkpoints"))
        .with_context(|| format!("--out {}: cannot create", out.display()))?;
    std::fs::write(out.join("config.json"), serde_json::to_string_pretty(args)?)?;
    Ok(())
}

/// `trainer train --reward true`: plain PPO on the environment's reward.
pub fn run(args: &TrainArgs) -> Result<()> {
    validate(args)?;
    let mut envs =
        VecEnv::new(&args.env, args.ppo.num_envs).map_err(|e| anyhow::anyhow!("--env: {e}"))?;
    let out = args.out.clone().unwrap_or_else(|| {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        PathBuf::from(format!("runs/{}__s{}__{t}", args.env, args.seed))
    });
    create_run_folder(args, &out)?;
    std::fs::write(out.join("metrics.jsonl"), "")?;
    let spec = envs.spec().clone();
    let ppo = Ppo::new(
        args.ppo.clone(),
        spec.id,
        spec.obs_dim,
        spec.act_dim,
        args.seed,
        args.total_steps,
    );
    envs.reset(args.seed);
    tracing::info!(env = %args.env, seed = args.seed, total_steps = args.total_steps, out = %out.display(), "training");
    let mut run = PpoRun {
        args,
        ppo,
        envs,
        update: 0,
        times: [Duration::ZERO; 3],
    };
    let (summary, r) = run_loop(args, &out, &mut run)?;
    tracing::info!(
        mean_return = format!("{:.1}", r.mean_return),
        episodes = r.episodes,
        wall_seconds = format!("{:.1}", summary.wall_seconds),
        out = %out.display(),
        "done"
    );
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}

/// Plain PPO as [`Hooks`]: the batch is PPO's own, with the environment's reward.
pub struct PpoRun<'a> {
    args: &'a TrainArgs,
    ppo: Ppo,
    envs: VecEnv,
    /// The last batch's update number.
    update: usize,
    /// Env stepping, policy inference, PPO update.
    times: [Duration; 3],
}

impl Hooks for PpoRun<'_> {
    type Summary = Summary;

    fn ppo(&self) -> &Ppo {
        &self.ppo
    }

    fn iterate(&mut self) -> Result<Batch> {
        let m = self.ppo.iterate(&mut self.envs);
        self.times[0] += m.time_env;
        self.times[1] += m.time_policy;
        self.times[2] += m.time_update;
        self.update = m.update;
        Ok(Batch {
            line: m
                .named()
                .into_iter()
                .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
                .collect(),
            true_returns: m.episode_returns,
        })
    }

    fn checkpoint(&mut self, out: &Path, seed: u64) -> Result<()> {
        let step = self.ppo.global_step;
        let p = out
            .join("checkpoints")
            .join(format!("agent_{step}.safetensors"));
        self.ppo.agent.save(&p, checkpoint_meta(step, seed))
    }

    fn progress(&self, recent_return: f64) -> String {
        format!("return {recent_return:.1}")
    }

    fn log_progress(&self, recent_return: f64) {
        if self.update.is_multiple_of(10) {
            tracing::info!(
                step = self.ppo.global_step,
                recent_return = format!("{recent_return:.1}"),
                "progress"
            );
        }
    }

    fn summary(&self, wall_seconds: f64, r: &EvalResult) -> Summary {
        Summary {
            env: self.args.env.clone(),
            seed: self.args.seed,
            global_step: self.ppo.global_step,
            episodes: r.episodes,
            mean_return: r.mean_return,
            std_return: r.std_return,
            wall_seconds,
            env_seconds: self.times[0].as_secs_f64(),
            policy_seconds: self.times[1].as_secs_f64(),
            update_seconds: self.times[2].as_secs_f64(),
        }
    }
}

/// The first multiple of `every` above `step` (`usize::MAX` when `every` is 0: never).
fn next_multiple(step: usize, every: usize) -> usize {
    step.checked_div(every)
        .map_or(usize::MAX, |k| (k + 1) * every)
}

pub(crate) fn checkpoint_meta(step: usize, seed: u64) -> HashMap<String, String> {
    HashMap::from([
        ("global_step".into(), step.to_string()),
        ("seed".into(), seed.to_string()),
    ])
}

#[cfg(test)]
mod tests {
    use crate::cli::{Cli, Command};
    use crate::rlhf::QuerySelection;

    fn parse(flags: &[&str]) -> super::TrainArgs {
        let argv = ["trainer", "train", "--reward", "learned"]
            .iter()
            .chain(flags);
        match Cli::parse_args(argv).expect("parses").command {
            Command::Train(args) => *args,
            _ => unreachable!("train"),
        }
    }

    #[test]
    fn disagreement_is_a_query_selection_and_its_old_flag_still_works() {
        assert_eq!(parse(&[]).rlhf.query_selection, QuerySelection::Entropy);
        let seed = parse(&["--seed-defaults"]);
        assert_eq!(seed.rlhf.query_selection, QuerySelection::Random);
        for flags in [
            &["--disagreement"][..],
            &["--query-selection", "disagreement"],
            &["--seed-defaults", "--disagreement"],
            &["--seed-defaults", "--query-selection", "disagreement"],
        ] {
            let args = parse(flags);
            assert_eq!(args.rlhf.query_selection, QuerySelection::Disagreement);
            assert!(!args.rlhf.disagreement, "folded into --query-selection");
            let json = serde_json::to_value(&args).expect("serialises");
            assert_eq!(json["rlhf"]["query_selection"], "disagreement");
            assert!(json["rlhf"].get("disagreement").is_none());
        }
    }

    #[test]
    fn an_old_config_json_with_the_disagreement_bool_still_reads() {
        let args = parse(&[]);
        for (old, want) in [
            (true, QuerySelection::Disagreement),
            (false, QuerySelection::Random),
        ] {
            let mut json = serde_json::to_value(&args).expect("serialises");
            let rlhf = json["rlhf"].as_object_mut().expect("an object");
            rlhf.remove("query_selection");
            rlhf.insert("disagreement".into(), old.into());
            let back: super::TrainArgs = serde_json::from_value(json).expect("reads");
            assert_eq!(back.rlhf.selection(), want);
        }
        // Written before the choice existed: random pairs, what that run asked.
        let mut json = serde_json::to_value(&args).expect("serialises");
        json["rlhf"]
            .as_object_mut()
            .unwrap()
            .remove("query_selection");
        let back: super::TrainArgs = serde_json::from_value(json).expect("reads");
        assert_eq!(back.rlhf.selection(), QuerySelection::Random);
    }
}
