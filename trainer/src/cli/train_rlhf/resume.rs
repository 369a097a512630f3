//! `--resume DIR`: the resume state a checkpoint writes, and rebuilding the loop from a run
//! folder — its config, latest checkpoint, preference set and metrics cut back to the
//! checkpoint's step.

use super::output::PreferenceRecord;
use crate::cli::train::TrainArgs;
use crate::cli::train::checkpoint_meta;
use crate::labels::PreferenceSource;
use crate::ppo::Agent;
use crate::rlhf::fit::{FitConfig, RewardLearner};
use crate::rlhf::trainer::seeds;
use crate::rlhf::{Pair, QueryTotals, RewardModel, Rlhf};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// What `checkpoints/state.json` holds: where a resumed run continues from.
#[derive(Debug, Serialize, Deserialize)]
pub struct ResumeState {
    pub global_step: usize,
    pub update: usize,
    pub queries: QueryTotals,
}

/// The settings, the run folder and (with `--resume`) the state to continue from: a resumed
/// run takes its folder's `config.json`, with `--total-steps` raised to the command line's, the
/// admin token from the command line, and `--server` if given (the server may have moved).
pub(super) fn open(args: &TrainArgs) -> Result<(TrainArgs, PathBuf, Option<ResumeState>)> {
    Ok(match &args.resume {
        Some(dir) => {
            let text = std::fs::read_to_string(dir.join("config.json"))
                .with_context(|| format!("--resume {}: no config.json", dir.display()))?;
            let mut saved: TrainArgs = serde_json::from_str(&text)
                .with_context(|| format!("--resume {}: bad config.json", dir.display()))?;
            saved.total_steps = saved.total_steps.max(args.total_steps);
            saved.server.admin_token = args.server.admin_token.clone();
            if args.server.server.is_some() {
                saved.server.server = args.server.server.clone();
            }
            let state: ResumeState = serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoints/state.json")).with_context(|| format!("--resume {}: no checkpoints/state.json (no checkpoint was written yet)", dir.display()))?)?;
            (saved, dir.clone(), Some(state))
        }
        None => {
            let out = args.out.clone().unwrap_or_else(|| {
                let t = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0);
                PathBuf::from(format!("runs/{}__rlhf__s{}__{t}", args.env, args.seed))
            });
            (args.clone(), out, None)
        }
    })
}

/// Writes the periodic and the `*_latest` checkpoints and the resume state.
pub(super) fn checkpoint(rlhf: &Rlhf, out: &Path, seed: u64) -> Result<()> {
    let step = rlhf.ppo.global_step;
    let dir = out.join("checkpoints");
    let meta = checkpoint_meta(step, seed);
    let model = rlhf.snapshot().load();
    rlhf.ppo
        .agent
        .save(&dir.join(format!("agent_{step}.safetensors")), meta.clone())?;
    model.model.save(
        &dir.join(format!("reward_model_{step}.safetensors")),
        meta.clone(),
    )?;
    rlhf.ppo
        .agent
        .save(&dir.join("agent_latest.safetensors"), meta.clone())?;
    model
        .model
        .save(&dir.join("reward_model_latest.safetensors"), meta)?;
    let state = ResumeState {
        global_step: step,
        update: rlhf.ppo.update,
        queries: rlhf.queries,
    };
    std::fs::write(
        dir.join("state.json"),
        serde_json::to_string_pretty(&state)?,
    )?;
    Ok(())
}

/// The preference set of a resumed run: every answer up to the checkpoint. Later ones are
/// dropped, and the file is rewritten without them so it matches the restored state (a
/// server-backed run gets them again from the server: their queries are still in the journal).
pub(super) fn load_preferences(out: &Path, state: &ResumeState) -> Result<Vec<PreferenceRecord>> {
    let file = std::fs::File::open(out.join("preferences.jsonl"))
        .context("--resume: no preferences.jsonl")?;
    let (mut kept, mut lines) = (Vec::new(), String::new());
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line?;
        let rec: PreferenceRecord = serde_json::from_str(&line)
            .with_context(|| format!("preferences.jsonl line {}", i + 1))?;
        if rec.step <= state.global_step && rec.id as usize <= state.queries.asked {
            lines.push_str(&line);
            lines.push('\n');
            kept.push(rec);
        }
    }
    std::fs::write(out.join("preferences.jsonl"), lines)?;
    Ok(kept)
}

/// Rebuilds the loop from a run folder's latest checkpoint and preference set.
pub(super) fn restore(
    args: &TrainArgs,
    out: &Path,
    state: &ResumeState,
    kept: &[PreferenceRecord],
    source: Box<dyn PreferenceSource>,
) -> Result<Rlhf> {
    let dir = out.join("checkpoints");
    let model = RewardModel::load(&dir.join("reward_model_latest.safetensors"))?;
    let mut learner = RewardLearner::new(
        model,
        FitConfig::from_config(&args.rlhf),
        args.seed ^ seeds::REWARD_FIT ^ state.global_step as u64,
    );
    learner.add(
        kept.iter()
            .filter_map(|rec| Pair::from_answer(&rec.left, &rec.right, rec.counts))
            .collect(),
    );
    truncate_metrics(&out.join("metrics.jsonl"), state.global_step)?;
    let seed = args.seed ^ state.global_step as u64;
    let mut rlhf = Rlhf::with_learner(
        args.rlhf.clone(),
        args.ppo.clone(),
        &args.env,
        seed,
        args.total_steps,
        source,
        learner,
    )?;
    let (agent, _) = Agent::load(&dir.join("agent_latest.safetensors"))?;
    rlhf.ppo.agent = agent;
    rlhf.restore_counters(state.global_step, state.update, state.queries);
    tracing::info!(
        step = state.global_step,
        labelled = state.queries.labelled,
        "resumed"
    );
    Ok(rlhf)
}

/// Drops metrics lines past the checkpoint's step.
fn truncate_metrics(path: &Path, step: usize) -> Result<()> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let kept: String = text
        .lines()
        .filter(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .and_then(|v| v.get("global_step").and_then(|s| s.as_f64()))
                .is_some_and(|s| s as usize <= step)
        })
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(path, kept)?;
    Ok(())
}
