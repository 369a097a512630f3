//! Synthetic teachers: labellers simulated from the task's true reward (seed §3.3; B-Pref,
//! Lee et al. 2021, for the imperfect ones).
//!
//! A teacher sees two [`wire::Clip`]s, the same thing a person sees, and scores each from its
//! observations and actions with the env's own reward function ([`super::true_reward`]) —
//! never from a hidden field — so the same code can later judge clips fetched from the
//! labelling server. Each model, with R the segment's true return:
//!
//! | model        | answer                                                                 |
//! |--------------|------------------------------------------------------------------------|
//! | `oracle`     | the higher R wins; exact ties are `equal` (the seed's synthetic labeller) |
//! | `stochastic` | left with probability 1/(1+exp(−β(R¹−R²))) (Bradley–Terry, rationality β) |
//! | `myopic`     | the oracle on Σ γ^(T−1−t)·r_t: later steps weigh more                    |
//! | `skip`       | `incomparable` when both R are below the threshold, else the oracle     |
//! | `equal`      | `equal` when \|R¹−R²\| < the threshold, else the oracle                  |
//! | `mistake`    | the oracle's answer, left↔right flipped with probability ε              |

use super::true_reward::{NoRewardFunction, clip_rewards};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use wire::{Choice, Clip};

/// Which simulated labeller answers.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TeacherKind {
    Oracle,
    Stochastic,
    Myopic,
    Skip,
    Equal,
    Mistake,
}

/// A teacher model with its parameters (only the kind's own parameter is used).
#[derive(Clone, Debug, PartialEq)]
pub struct Teacher {
    pub kind: TeacherKind,
    /// `stochastic`: rationality β.
    pub beta: f64,
    /// `myopic`: discount γ.
    pub gamma: f64,
    /// `skip`: both returns below this → incomparable.
    pub skip_threshold: f64,
    /// `equal`: returns closer than this → equal.
    pub equal_threshold: f64,
    /// `mistake`: flip probability ε.
    pub epsilon: f64,
}

impl Teacher {
    /// The perfect labeller.
    pub fn oracle() -> Self {
        Self {
            kind: TeacherKind::Oracle,
            beta: 1.0,
            gamma: 1.0,
            skip_threshold: f64::NEG_INFINITY,
            equal_threshold: 0.0,
            epsilon: 0.0,
        }
    }

    /// The teacher `--teacher` and its parameters describe.
    pub fn from_config(cfg: &super::RlhfConfig) -> Self {
        Self {
            kind: cfg.teacher,
            beta: cfg.teacher_beta,
            gamma: cfg.teacher_gamma,
            skip_threshold: cfg.teacher_skip_threshold,
            equal_threshold: cfg.teacher_equal_threshold,
            epsilon: cfg.teacher_epsilon,
        }
    }

    /// The segment's score: its true return, discounted towards the start for `myopic`.
    fn score(&self, rewards: &[f64]) -> f64 {
        match self.kind {
            TeacherKind::Myopic => {
                let n = rewards.len();
                rewards
                    .iter()
                    .enumerate()
                    .map(|(t, r)| self.gamma.powi((n - 1 - t) as i32) * r)
                    .sum()
            }
            _ => rewards.iter().sum(),
        }
    }

    /// Which of two clips is better, by this teacher.
    pub fn judge<R: Rng + ?Sized>(
        &self,
        left: &Clip,
        right: &Clip,
        rng: &mut R,
    ) -> Result<Choice, NoRewardFunction> {
        let (r1, r2) = (
            self.score(&clip_rewards(left)?),
            self.score(&clip_rewards(right)?),
        );
        let oracle = if r1 > r2 {
            Choice::Left
        } else if r2 > r1 {
            Choice::Right
        } else {
            Choice::Equal
        };
        Ok(match self.kind {
            TeacherKind::Oracle | TeacherKind::Myopic => oracle,
            TeacherKind::Stochastic => {
                let p_left = 1.0 / (1.0 + (-self.beta * (r1 - r2)).exp());
                if rng.random_bool(p_left.clamp(0.0, 1.0)) {
                    Choice::Left
                } else {
                    Choice::Right
                }
            }
            TeacherKind::Skip if r1 < self.skip_threshold && r2 < self.skip_threshold => {
                Choice::Incomparable
            }
            TeacherKind::Skip => oracle,
            TeacherKind::Equal if (r1 - r2).abs() < self.equal_threshold => Choice::Equal,
            TeacherKind::Equal => oracle,
            TeacherKind::Mistake if rng.random_bool(self.epsilon) => match oracle {
                Choice::Left => Choice::Right,
                Choice::Right => Choice::Left,
                other => other,
            },
            TeacherKind::Mistake => oracle,
        })
    }
}
