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
//! The files: [`server`] (`--server`: the labelling server as the source), [`resume`] (the
//! resume state, `--resume DIR`), [`output`] (`preferences.jsonl`, `summary.json`).

mod output;
mod resume;
mod server;

pub use output::{PreferenceRecord, RlhfSummary, late_mean};
pub use resume::ResumeState;
pub use server::ServerArgs;

use super::train::{TrainArgs, checkpoint_meta};
use crate::labels::{PreferenceSource, TeacherSource};
use crate::ppo::evaluate;
use crate::rlhf::Rlhf;
use crate::rlhf::trainer::seeds;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use output::{Timings, write_answers};
use resume::{checkpoint, load_preferences, restore};
use server::{connect, push_metrics};
use std::io::Write;
use std::time::Instant;

pub fn run(args: &TrainArgs) -> Result<RlhfSummary> {
    let (args, out, resume) = resume::open(args)?;
    args.ppo.validate().map_err(anyhow::Error::msg)?;
    if args.total_steps == 0 {
        bail!("--total-steps must be positive");
    }
    std::fs::create_dir_all(out.join("checkpoints"))
        .with_context(|| format!("--out {}: cannot create", out.display()))?;
    std::fs::write(
        out.join("config.json"),
        serde_json::to_string_pretty(&args)?,
    )?;
    let append = |name: &str| -> Result<std::io::BufWriter<std::fs::File>> {
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(out.join(name))?;
        Ok(std::io::BufWriter::new(f))
    };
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

    let (source, pusher, journal_max): (Box<dyn PreferenceSource>, _, _) = match &args.server.server
    {
        None => (
            Box::new(TeacherSource::new(
                args.rlhf.teacher.clone(),
                args.seed ^ seeds::TEACHER,
            )),
            None,
            0,
        ),
        Some(url) => {
            let answered = kept.iter().map(|r| r.id).collect();
            let (src, max_id) = connect(&args, url, &out, resume.is_some(), &answered)?;
            let pusher = (!args.server.no_push_metrics).then(|| src.metrics());
            (Box::new(src), pusher, max_id)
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
    let mut metrics = append("metrics.jsonl")?;
    let mut prefs = append("preferences.jsonl")?;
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
    let start = Instant::now();
    let bar = ProgressBar::new(args.total_steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps {per_sec} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(rlhf.ppo.global_step as u64);
    {
        let bar = bar.clone();
        rlhf.set_on_wait(move |msg| {
            if bar.is_hidden() {
                tracing::info!("{msg}");
            } else {
                bar.set_message(msg.to_string());
            }
        });
    }
    let initial = rlhf.initial_queries()?;
    write_answers(&mut prefs, &initial, 0)?;
    let mut t = Timings::default();
    let (mut next_eval, mut next_ckpt) = (
        next_multiple(rlhf.ppo.global_step, args.eval_every),
        next_multiple(rlhf.ppo.global_step, args.checkpoint_every),
    );
    let mut correlations: Vec<(usize, f64, f64)> = Vec::new();
    let mut recent = std::collections::VecDeque::new();
    while rlhf.ppo.global_step < args.total_steps {
        let m = rlhf.iterate()?;
        let step = rlhf.ppo.global_step;
        t.add(&m);
        write_answers(&mut prefs, &m.answers, step)?;
        correlations.push((step, m.spearman, m.pearson));
        let mut line: serde_json::Map<String, serde_json::Value> = m
            .named()
            .into_iter()
            .map(|(k, v)| (k, serde_json::json!(v)))
            .collect();
        let elapsed = start.elapsed().as_secs_f64();
        line.insert(
            "charts/SPS".into(),
            serde_json::json!(step as f64 / elapsed),
        );
        line.insert("time/wall_seconds".into(), serde_json::json!(elapsed));
        if args.eval_every > 0 && step >= next_eval {
            next_eval = next_multiple(step, args.eval_every);
            let r = evaluate(&rlhf.ppo.agent, args.eval_episodes, args.eval_seed)?;
            line.insert("eval/mean_return".into(), serde_json::json!(r.mean_return));
            line.insert("eval/std_return".into(), serde_json::json!(r.std_return));
        }
        push_metrics(pusher.as_ref(), step, &line);
        writeln!(metrics, "{}", serde_json::Value::Object(line))?;
        if args.checkpoint_every > 0 && step >= next_ckpt {
            next_ckpt = next_multiple(step, args.checkpoint_every);
            metrics.flush()?;
            prefs.flush()?;
            checkpoint(&rlhf, &out, args.seed)?;
        }
        recent.extend(m.true_returns.iter().copied());
        while recent.len() > 20 {
            recent.pop_front();
        }
        bar.set_position(step.min(args.total_steps) as u64);
        if !recent.is_empty() {
            let mean = recent.iter().sum::<f64>() / recent.len() as f64;
            let mut msg = format!(
                "return {mean:.1}  spearman {:.2}  labels {}",
                m.spearman, m.queries.labelled
            );
            if args.server.server.is_some() {
                msg.push_str(&format!(" ({} pending)", m.pending));
            }
            if let Some(status) = rlhf.source_status() {
                msg.push_str(&format!(" — {status}"));
            }
            bar.set_message(msg);
            if bar.is_hidden() && m.ppo.update % 20 == 0 {
                tracing::info!(
                    step,
                    recent_return = format!("{mean:.1}"),
                    spearman = format!("{:.2}", m.spearman),
                    labelled = m.queries.labelled,
                    pending = m.pending,
                    "progress"
                );
            }
        }
    }
    bar.finish_and_clear();
    metrics.flush()?;
    prefs.flush()?;
    let wall = start.elapsed().as_secs_f64();
    let learner = rlhf.finish();
    let pending = rlhf.pending();
    rlhf.ppo.agent.save(
        &out.join("agent.safetensors"),
        checkpoint_meta(rlhf.ppo.global_step, args.seed),
    )?;
    learner.model.save(
        &out.join("reward_model.safetensors"),
        checkpoint_meta(rlhf.ppo.global_step, args.seed),
    )?;
    let r = evaluate(&rlhf.ppo.agent, args.final_eval_episodes, args.eval_seed)?;
    let late = late_mean(&correlations);
    let summary = RlhfSummary {
        env: args.env.clone(),
        seed: args.seed,
        global_step: rlhf.ppo.global_step,
        episodes: r.episodes,
        mean_return: r.mean_return,
        std_return: r.std_return,
        late_spearman: late.0,
        late_pearson: late.1,
        queries: rlhf.queries,
        reward_updates: learner.stats.updates,
        wall_seconds: wall,
        env_seconds: (t.env - t.predict).as_secs_f64(),
        reward_predict_seconds: t.predict.as_secs_f64(),
        policy_seconds: t.policy.as_secs_f64(),
        update_seconds: t.update.as_secs_f64(),
        reward_train_seconds: learner.stats.train_seconds,
        rlhf_loop_seconds: t.rlhf.as_secs_f64(),
    };
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    if let Some(p) = &pusher {
        p.push(
            rlhf.ppo.global_step as u64,
            [
                ("final/mean_return".to_string(), r.mean_return),
                ("final/late_spearman".to_string(), late.0),
                ("final/late_pearson".to_string(), late.1),
            ],
        );
    }
    tracing::info!(mean_return = format!("{:.1}", r.mean_return), late_spearman = format!("{:.3}", late.0), labelled = rlhf.queries.labelled, pending, wall_seconds = format!("{wall:.1}"), out = %out.display(), "done");
    println!("{}", serde_json::to_string(&summary)?);
    Ok(summary)
}

/// The first multiple of `every` above `step` (`usize::MAX` when `every` is 0: never).
/// The `--teacher` value, as typed (`oracle`, `mistake`, …).
fn teacher_name(args: &TrainArgs) -> String {
    clap::ValueEnum::to_possible_value(&args.rlhf.teacher.kind)
        .map(|v| v.get_name().to_owned())
        .unwrap_or_else(|| format!("{:?}", args.rlhf.teacher.kind))
}

fn next_multiple(step: usize, every: usize) -> usize {
    step.checked_div(every)
        .map_or(usize::MAX, |k| (k + 1) * every)
}
