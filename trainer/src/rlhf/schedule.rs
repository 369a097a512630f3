//! When to ask: the query schedule (seed §3.1 item 3, §4.2; paper §2.2 and appendix A).
//!
//! - `constant`: one query every `steps_per_query` env steps (the seed's 1 per 1000);
//! - `decaying`: the paper's rate, proportional to 2·10⁶/(T+2·10⁶) after T env steps, starting
//!   at 1/`steps_per_query`: the number due by T is (2·10⁶/steps_per_query)·ln(1 + T/2·10⁶);
//! - `initial_queries` more are asked about a random policy's segments before PPO starts;
//! - nothing past `max_queries` in total (initial ones included).

use super::config::{RlhfConfig, ScheduleKind};

/// The paper's decay constant: the rate halves after this many env steps.
pub const DECAY_STEPS: f64 = 2e6;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuerySchedule {
    pub kind: ScheduleKind,
    pub steps_per_query: usize,
    pub initial_queries: usize,
    pub max_queries: usize,
}

impl QuerySchedule {
    /// The schedule of a run of `total_steps` env steps: with `--query-until F` the online
    /// queries (the budget less the initial ones) are spread over the first F·total_steps,
    /// otherwise one per `--steps-per-query`.
    pub fn from_config(cfg: &RlhfConfig, total_steps: usize) -> Self {
        let online = cfg.max_queries.saturating_sub(cfg.initial()).max(1);
        let steps_per_query = if cfg.query_until > 0.0 {
            ((cfg.query_until * total_steps as f64) / online as f64)
                .floor()
                .max(1.0) as usize
        } else {
            cfg.steps_per_query
        };
        Self {
            kind: cfg.schedule,
            steps_per_query,
            initial_queries: cfg.initial(),
            max_queries: cfg.max_queries,
        }
    }

    /// Total queries that should have been asked once PPO has taken `env_steps` steps
    /// (initial ones included, the budget applied).
    pub fn due(&self, env_steps: usize) -> usize {
        let spq = self.steps_per_query as f64;
        let online = match self.kind {
            ScheduleKind::Constant => env_steps / self.steps_per_query,
            ScheduleKind::Decaying => {
                ((DECAY_STEPS / spq) * (env_steps as f64 / DECAY_STEPS).ln_1p() + 1e-9).floor()
                    as usize
            }
        };
        (self.initial_queries + online).min(self.max_queries)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sched(kind: ScheduleKind, initial: usize, max: usize) -> QuerySchedule {
        QuerySchedule {
            kind,
            steps_per_query: 1000,
            initial_queries: initial,
            max_queries: max,
        }
    }

    #[test]
    fn constant_one_per_thousand_over_a_million_steps() {
        let s = sched(ScheduleKind::Constant, 50, usize::MAX);
        assert_eq!(s.due(0), 50);
        assert_eq!(s.due(999), 50);
        assert_eq!(s.due(1000), 51);
        assert_eq!(s.due(1_000_000), 1050);
        // Counting by PPO batches of 4096 steps gives the same total.
        let mut asked = 0;
        let mut step = 0;
        while step < 1_000_000 {
            step = (step + 4096).min(1_000_000);
            asked = s.due(step);
        }
        assert_eq!(asked, 1050);
        assert_eq!(
            sched(ScheduleKind::Constant, 200, 1000).due(1_000_000),
            1000,
            "the budget caps it"
        );
    }

    #[test]
    fn query_until_spends_the_online_budget_by_that_fraction_of_training() {
        let cfg = |max, initial, until| crate::rlhf::RlhfConfig {
            max_queries: max,
            initial_queries: Some(initial),
            query_until: until,
            ..Default::default()
        };
        // 900 online queries over the first 500k of 1M steps: one per 555 steps.
        let s = QuerySchedule::from_config(&cfg(1000, 100, 0.5), 1_000_000);
        assert_eq!(s.steps_per_query, 555);
        assert_eq!(s.due(0), 100);
        assert_eq!(s.due(250_000), 100 + 450);
        // Spent by the fraction (555 × 900 = 499,500), not before.
        assert!(s.due(499_499) < 1000 && s.due(499_500) == 1000);
        // The same fraction of a shorter run and a smaller budget.
        let s = QuerySchedule::from_config(&cfg(300, 25, 0.5), 249_856);
        assert_eq!(s.due(124_928), 300);
        assert!(s.due(120_000) < 300);
        // Off: --steps-per-query as given.
        let s = QuerySchedule::from_config(&cfg(1000, 0, 0.0), 1_000_000);
        assert_eq!(s.steps_per_query, 1000);
    }

    #[test]
    fn decaying_halves_the_rate_after_two_million_steps() {
        let s = sched(ScheduleKind::Decaying, 0, usize::MAX);
        // ∫₀^T 2e6/(t+2e6) dt / 1000 = 2000·ln(1 + T/2e6).
        assert_eq!(s.due(1_000_000), (2000.0 * 1.5f64.ln()) as usize); // 810
        assert_eq!(s.due(2_000_000), (2000.0 * 2f64.ln()) as usize); // 1386
        // Early on it matches the constant schedule.
        assert_eq!(s.due(10_000), 9);
        let rate_late = (s.due(2_010_000) - s.due(2_000_000)) as f64 / 10.0;
        assert!((rate_late - 0.5).abs() <= 0.1, "{rate_late}");
    }
}
