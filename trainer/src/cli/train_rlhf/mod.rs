//! `trainer train --reward learned`: the RLHF loop ([`crate::rlhf::Rlhf`]) with a synthetic
//! teacher, writing a run folder:
//!
//! - `config.json` — every setting (PPO's and RLHF's), so the run can be reproduced or resumed;
//! - `metrics.jsonl` — one JSON object per PPO batch (names in docs/RLHF.md);
//! - `preferences.jsonl` — every answered query as it arrives: both clips, the labels, μ;
//! - with `--server`: `server.json` (which run on which labelling server) and `queries.jsonl`,
//!   the journal of every query asked, from which a resumed run re-posts the unanswered ones;
//! - `checkpoints/` — `agent_<step>.safetensors`, `reward_model_<step>.safetensors`, and the
//!   `*_latest` pair with `state.json` that `--resume DIR` continues from;
//! - `agent.safetensors`, `reward_model.safetensors` — the final policy and reward model;
//! - `summary.json` — the final deterministic evaluation on the true reward, the late-training
//!   correlation, the query counts and the wall-time split.
//!
//! Resuming restores the policy (weights and observation statistics), the reward model, the
//! preference set and the counters; PPO's and the reward model's Adam moments and generators
//! start afresh, so a resumed run is close to, not identical with, an uninterrupted one.
//!
//! The loop is `cli::train`'s [`run_loop`]; [`RlhfRun`] is what plugs into it. The files:
//! [`server`] (`--server`: the labelling server as the source), [`resume`] (the
//! resume state, `--resume DIR`), [`output`] (`preferences.jsonl`, `summary.json`).

mod output;
mod resume;
mod server;

pub use output::{PreferenceRecord, RlhfSummary, late_mean};
pub use resume::ResumeState;

use super::train::{
    Batch, Hooks, TrainArgs, checkpoint_meta, create_run_folder, run_loop, validate,
};
use crate::labels::server_source::{MetricsPusher, RunCloser};
use crate::labels::{PreferenceSource, TeacherSource};
use crate::ppo::{EvalResult, Ppo};
use crate::rlhf::Rlhf;
use crate::rlhf::fit::RewardLearner;
use crate::rlhf::trainer::seeds;
use anyhow::Result;
use indicatif::ProgressBar;
use output::{Timings, write_answers};
use resume::{checkpoint, load_preferences, restore};
use server::{connect, push_metrics};
use std::io::{BufWriter, Write};
use std::path::Path;

pub fn run(args: &TrainArgs) -> Result<RlhfSummary> {
    let (args, out, resume) = resume::open(args)?;
    validate(&args)?;
    create_run_folder(&args, &out)?;
    if resume.is_none() {
        for f in ["metrics.jsonl", "preferences.jsonl", "queries.jsonl"] {
            std::fs::write(out.join(f), "")?;
        }
    }
    // On resume: the preference set up to the checkpoint (the file is cut back to it).
    let kept = match &resume {
        Some(state) => load_preferences(&out, state)?,
        None => Vec::new(),
    };

    let (source, pusher, closer, journal_max): (Box<dyn PreferenceSource>, _, _, _) =
        match &args.server.server {
            None => (
                Box::new(TeacherSource::new(
                    args.rlhf.teacher.clone(),
                    args.seed ^ seeds::TEACHER,
                )),
                None,
                None,
                0,
            ),
            Some(url) => {
                let answered = kept.iter().map(|r| r.id).collect();
                let (src, max_id) = connect(&args, url, &out, resume.is_some(), &answered)?;
                let pusher = (!args.server.no_push_metrics).then(|| src.metrics());
                let closer = src.closer();
                (Box::new(src), pusher, Some(closer), max_id)
            }
        };
    let mut rlhf = match &resume {
        None => Rlhf::new(
            args.rlhf.clone(),
            args.ppo.clone(),
            &args.env,
            args.seed,
            args.total_steps,
            source,
        )?,
        Some(state) => restore(&args, &out, state, &kept, source)?,
    };
    // Queries asked after the checkpoint are adopted from the journal, not asked again.
    rlhf.queries.asked = rlhf.queries.asked.max(journal_max as usize);
    let prefs = BufWriter::new(
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(out.join("preferences.jsonl"))?,
    );
    // Who answers: the synthetic teacher in this process, or whoever labels on the server
    // (people in the browser, label-bots with teachers of their own).
    let labels = match &args.server.server {
        None => format!("the {} teacher, in process", teacher_name(&args)),
        Some(url) => format!("the labellers of {url}"),
    };
    tracing::info!(env = %args.env, seed = args.seed, total_steps = args.total_steps, labels = ?labels, out = %out.display(), "training from preferences");

    if args.ppo.ent_coef == 0.0 {
        // Seed §4.1: without an entropy bonus the policy rarely recovers from a bad phase of
        // the changing reward; the learned-reward default is 0.05 (an explicit 0 gets here).
        tracing::warn!(
            "--ent-coef 0: learning from a changing reward needs an entropy bonus (seed §4.1); the learned-reward default is 0.05"
        );
    }
    let mut run = RlhfRun {
        args: &args,
        rlhf,
        prefs,
        pusher,
        closer,
        times: Timings::default(),
        correlations: Vec::new(),
        last: Last::default(),
        learner: None,
        pending: 0,
    };
    let (summary, r) = run_loop(&args, &out, &mut run)?;
    let late = (summary.late_spearman, summary.late_pearson);
    if let Some(p) = &run.pusher {
        p.push(
            summary.global_step as u64,
            [
                ("final/mean_return".to_string(), r.mean_return),
                ("final/late_spearman".to_string(), late.0),
                ("final/late_pearson".to_string(), late.1),
            ],
        );
    }
    let pending = run.pending;
    tracing::info!(mean_return = format!("{:.1}", r.mean_return), late_spearman = format!("{:.3}", late.0), labelled = summary.queries.labelled, pending, wall_seconds = format!("{:.1}", summary.wall_seconds), out = %out.display(), "done");
    println!("{}", serde_json::to_string(&summary)?);
    Ok(summary)
}

/// The RLHF loop as [`Hooks`] of the training loop: a batch is [`Rlhf::iterate`] (PPO on r̂,
/// with the preference pipeline around it); its answers go to `preferences.jsonl`, its metrics
/// to the server's index page with `--server`; checkpoints add the reward model and the resume
/// state; the summary adds the late-training correlation and the query counts.
pub struct RlhfRun<'a> {
    args: &'a TrainArgs,
    rlhf: Rlhf,
    prefs: BufWriter<std::fs::File>,
    pusher: Option<MetricsPusher>,
    /// With `--server`: finishes the run there at the end of training.
    closer: Option<RunCloser>,
    times: Timings,
    /// (step, Spearman, Pearson) of every batch.
    correlations: Vec<(usize, f64, f64)>,
    last: Last,
    /// The reward model's learner, and the queries still unanswered, once training is over.
    learner: Option<RewardLearner>,
    pending: usize,
}

/// What the progress line shows of the last batch.
#[derive(Default)]
struct Last {
    spearman: f64,
    labelled: usize,
    pending: usize,
    update: usize,
}

impl Hooks for RlhfRun<'_> {
    type Summary = RlhfSummary;

    fn ppo(&self) -> &Ppo {
        &self.rlhf.ppo
    }

    fn start(&mut self, bar: &ProgressBar) -> Result<()> {
        let bar = bar.clone();
        self.rlhf.set_on_wait(move |msg| {
            if bar.is_hidden() {
                tracing::info!("{msg}");
            } else {
                bar.set_message(msg.to_string());
            }
        });
        let initial = self.rlhf.initial_queries()?;
        write_answers(&mut self.prefs, &initial, 0)
    }

    fn iterate(&mut self) -> Result<Batch> {
        let m = self.rlhf.iterate()?;
        let step = self.rlhf.ppo.global_step;
        self.times.add(&m);
        write_answers(&mut self.prefs, &m.answers, step)?;
        self.correlations.push((step, m.spearman, m.pearson));
        self.last = Last {
            spearman: m.spearman,
            labelled: m.queries.labelled,
            pending: m.pending,
            update: m.ppo.update,
        };
        Ok(Batch {
            line: m
                .named()
                .into_iter()
                .map(|(k, v)| (k, serde_json::json!(v)))
                .collect(),
            true_returns: m.true_returns,
        })
    }

    fn on_line(&mut self, line: &serde_json::Map<String, serde_json::Value>) {
        push_metrics(self.pusher.as_ref(), self.rlhf.ppo.global_step, line);
    }

    fn checkpoint(&mut self, out: &Path, seed: u64) -> Result<()> {
        self.prefs.flush()?;
        checkpoint(&self.rlhf, out, seed)
    }

    fn progress(&self, mean: f64) -> String {
        let mut msg = format!(
            "return {mean:.1}  spearman {:.2}  labels {}",
            self.last.spearman, self.last.labelled
        );
        if self.args.server.server.is_some() {
            msg.push_str(&format!(" ({} pending)", self.last.pending));
        }
        if let Some(status) = self.rlhf.source_status() {
            msg.push_str(&format!(" — {status}"));
        }
        msg
    }

    fn log_progress(&self, mean: f64) {
        if self.last.update.is_multiple_of(20) {
            tracing::info!(
                step = self.rlhf.ppo.global_step,
                recent_return = format!("{mean:.1}"),
                spearman = format!("{:.2}", self.last.spearman),
                labelled = self.last.labelled,
                pending = self.last.pending,
                "progress"
            );
        }
    }

    fn finish_training(&mut self, out: &Path, seed: u64) -> Result<()> {
        // With --server: stop asking, finish the run there (the labellers answer the pairs
        // on their screens first) and take every answer that arrived since the last batch.
        let late = match &self.closer {
            Some(closer) => closer.finish(|msg| tracing::info!("{msg}"))?,
            None => Vec::new(),
        };
        let step = self.rlhf.ppo.global_step;
        write_answers(&mut self.prefs, &late, step)?;
        self.prefs.flush()?;
        let mut learner = self.rlhf.finish();
        let pairs = self.rlhf.pairs_from(&late);
        if !pairs.is_empty() {
            // One more update so the saved reward model has learned from them too.
            tracing::info!(
                answers = late.len(),
                pairs = pairs.len(),
                "the answers given at the end go into the reward model"
            );
            learner.add(pairs);
            learner.update();
        }
        self.pending = self.rlhf.pending();
        learner.model.save(
            &out.join("reward_model.safetensors"),
            checkpoint_meta(self.rlhf.ppo.global_step, seed),
        )?;
        self.learner = Some(learner);
        Ok(())
    }

    fn summary(&self, wall_seconds: f64, r: &EvalResult) -> RlhfSummary {
        let late = late_mean(&self.correlations);
        let stats = self.learner.as_ref().map(|l| &l.stats);
        let t = &self.times;
        RlhfSummary {
            env: self.args.env.clone(),
            seed: self.args.seed,
            global_step: self.rlhf.ppo.global_step,
            episodes: r.episodes,
            mean_return: r.mean_return,
            std_return: r.std_return,
            late_spearman: late.0,
            late_pearson: late.1,
            queries: self.rlhf.queries,
            reward_updates: stats.map_or(0, |s| s.updates),
            wall_seconds,
            env_seconds: t.env.as_secs_f64(),
            reward_predict_seconds: t.predict.as_secs_f64(),
            policy_seconds: t.policy.as_secs_f64(),
            update_seconds: t.update.as_secs_f64(),
            reward_train_seconds: stats.map_or(0.0, |s| s.train_seconds),
            rlhf_loop_seconds: t.rlhf.as_secs_f64(),
        }
    }
}

/// The `--teacher` value, as typed (`oracle`, `mistake`, …).
fn teacher_name(args: &TrainArgs) -> String {
    clap::ValueEnum::to_possible_value(&args.rlhf.teacher.kind)
        .map(|v| v.get_name().to_owned())
        .unwrap_or_else(|| format!("{:?}", args.rlhf.teacher.kind))
}
