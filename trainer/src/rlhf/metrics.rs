//! What the RLHF loop reports: the query totals, and [`IterationMetrics`], one PPO batch's
//! metrics with the preference pipeline's around it, under the namespaced names of
//! docs/RLHF.md (`charts/`, `reward/`, `queries/`, `time/`, and PPO's `losses/`).

use super::fit::FitStats;
use crate::labels::source::Answered;
use crate::ppo::UpdateMetrics;
use std::time::Duration;

/// The loop's running totals of its queries (what `summary.json` and `state.json` call
/// `queries`; not the server's per-run `wire::QueryCounts`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct QueryTotals {
    /// Queries sent to the preference source.
    pub asked: usize,
    /// Answers with a μ (left, right or equal), now in the preference set.
    pub labelled: usize,
    /// Incomparable answers, discarded.
    pub discarded: usize,
}

/// What one [`Rlhf::iterate`] did.
#[derive(Clone, Debug, Default)]
pub struct IterationMetrics {
    pub ppo: UpdateMetrics,
    /// True and predicted (Σ r̂) returns of the training episodes that ended in the batch.
    pub true_returns: Vec<f64>,
    pub predicted_returns: Vec<f64>,
    /// Correlation of r̂ with r over the batch's steps.
    pub spearman: f64,
    pub pearson: f64,
    pub queries: QueryTotals,
    /// The reward model the wrappers use now, and its learner's statistics.
    pub model_version: u64,
    pub fit: FitStats,
    /// Answers received in this iteration (the caller persists them).
    pub answers: Vec<Answered>,
    /// Wall time of r̂ inference in the wrappers and of the loop's own work (draining,
    /// segmenting, selecting, asking, and inline refits in sync mode).
    pub time_predict: Duration,
    pub time_rlhf: Duration,
    /// Wall time spent waiting for labels at the `--max-pending` bound.
    pub time_waiting: Duration,
    /// Wall time spent waiting for the reward-model thread at the `--reward-max-lag` bound
    /// (part of `time_rlhf`).
    pub time_reward_wait: Duration,
    /// Queries asked and not yet answered, after the iteration.
    pub pending: usize,
}

impl IterationMetrics {
    /// The metrics under namespaced names (see docs/RLHF.md for each).
    pub fn named(&self) -> Vec<(String, f64)> {
        let mut m: Vec<(String, f64)> = self
            .ppo
            .named()
            .into_iter()
            .filter(|(k, _)| !k.starts_with("charts/episodic"))
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
        if !self.true_returns.is_empty() {
            m.push(("charts/episodic_return".into(), mean(&self.true_returns)));
            m.push((
                "charts/predicted_return".into(),
                mean(&self.predicted_returns),
            ));
            m.push((
                "charts/episodic_length".into(),
                mean(
                    &self
                        .ppo
                        .episode_lengths
                        .iter()
                        .map(|&l| l as f64)
                        .collect::<Vec<_>>(),
                ),
            ));
        }
        m.extend([
            ("reward/spearman".to_string(), self.spearman),
            ("reward/pearson".into(), self.pearson),
            ("reward/train_loss".into(), self.fit.train_loss),
            ("reward/train_accuracy".into(), self.fit.train_accuracy),
            ("reward/val_loss".into(), self.fit.val_loss),
            ("reward/val_accuracy".into(), self.fit.val_accuracy),
            ("reward/l2".into(), self.fit.l2 as f64),
            ("reward/random_rate".into(), self.fit.random_rate),
            (
                "reward/random_rate_estimate".into(),
                self.fit.random_rate_estimate,
            ),
            ("reward/updates".into(), self.fit.updates as f64),
            ("reward/model_version".into(), self.model_version as f64),
            ("queries/asked".into(), self.queries.asked as f64),
            ("queries/labelled".into(), self.queries.labelled as f64),
            ("queries/discarded".into(), self.queries.discarded as f64),
            ("queries/pending".into(), self.pending as f64),
            (
                "time/waiting_seconds".into(),
                self.time_waiting.as_secs_f64(),
            ),
            (
                "time/reward_wait_seconds".into(),
                self.time_reward_wait.as_secs_f64(),
            ),
        ]);
        m
    }
}
