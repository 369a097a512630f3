//! What a run writes besides checkpoints: the lines of `preferences.jsonl`, `summary.json`,
//! and the wall-time split and late-training correlation the summary reports.

use crate::labels::source::Answered;
use crate::rlhf::QueryTotals;
use anyhow::Result;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::time::Duration;

/// One line of `preferences.jsonl`.
#[derive(Debug, Serialize, Deserialize)]
pub struct PreferenceRecord {
    pub id: u64,
    /// PPO's env step when the answer arrived.
    pub step: usize,
    pub left: wire::Clip,
    pub right: wire::Clip,
    /// The labels the query got (one, from the in-process teacher).
    pub counts: wire::Counts,
    /// μ over (left, right), written for readers of the file (derived from `counts`, which is
    /// what a resumed run reads); absent for incomparable (discarded) answers.
    pub mu: Option<[f64; 2]>,
}

/// What `summary.json` holds for an RLHF run.
#[derive(Debug, Serialize, Deserialize)]
pub struct RlhfSummary {
    pub env: String,
    pub seed: u64,
    pub global_step: usize,
    /// Final deterministic evaluation on the true reward.
    pub episodes: usize,
    pub mean_return: f64,
    pub std_return: f64,
    /// Mean per-batch Spearman and Pearson of r̂ vs r over the last 10% of PPO batches.
    pub late_spearman: f64,
    pub late_pearson: f64,
    pub queries: QueryTotals,
    pub reward_updates: usize,
    /// Wall time, and its split: env stepping (without r̂), r̂ inference in the wrappers, the
    /// policy's inference, PPO's update, the reward model's training (on its own thread unless
    /// --sync-reward, so it overlaps the rest), and the loop's own preference work.
    pub wall_seconds: f64,
    pub env_seconds: f64,
    pub reward_predict_seconds: f64,
    pub policy_seconds: f64,
    pub update_seconds: f64,
    pub reward_train_seconds: f64,
    pub rlhf_loop_seconds: f64,
}

/// Cumulative wall-time split of the loop.
#[derive(Default)]
pub(super) struct Timings {
    pub env: Duration,
    pub predict: Duration,
    pub policy: Duration,
    pub update: Duration,
    pub rlhf: Duration,
}

impl Timings {
    pub fn add(&mut self, m: &crate::rlhf::IterationMetrics) {
        self.env += m.ppo.time_env;
        self.predict += m.time_predict;
        self.policy += m.ppo.time_policy;
        self.update += m.ppo.time_update;
        self.rlhf += m.time_rlhf;
    }
}

/// Mean (Spearman, Pearson) over the last 10% of batches (NaN batches skipped).
pub fn late_mean(c: &[(usize, f64, f64)]) -> (f64, f64) {
    let tail = &c[c.len() - c.len().div_ceil(10).min(c.len())..];
    let mean = |f: &dyn Fn(&(usize, f64, f64)) -> f64| {
        let v: Vec<f64> = tail.iter().map(f).filter(|x| x.is_finite()).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    (mean(&|x| x.1), mean(&|x| x.2))
}

pub(super) fn write_answers(w: &mut impl Write, answers: &[Answered], step: usize) -> Result<()> {
    for a in answers {
        let rec = PreferenceRecord {
            id: a.query.id,
            step,
            left: a.query.left.clone(),
            right: a.query.right.clone(),
            counts: a.counts,
            mu: a.mu(),
        };
        writeln!(w, "{}", serde_json::to_string(&rec)?)?;
    }
    Ok(())
}
