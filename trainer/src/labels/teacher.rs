//! Synthetic teachers: labellers simulated from the task's true reward (seed §3.3; B-Pref,
//! Lee et al. 2021, for the imperfect ones).
//!
//! A teacher sees two [`wire::Clip`]s, the same thing a person sees, and scores each from its
//! observations and actions with the env's own reward function ([`crate::env::true_reward`]) —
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

use crate::env::true_reward::{NoRewardFunction, clip_rewards};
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

/// A teacher model with its parameters (only the kind's own parameter is used). It is also the
/// command line's teacher flags (`train --reward learned` and `label-bot` share them) and their
/// keys in a run's `config.json`.
#[derive(clap::Args, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Teacher {
    /// Who answers the queries: oracle (higher true return wins, exact ties equal) or one of
    /// B-Pref's imperfect teachers: stochastic, myopic, skip, equal, mistake.
    #[arg(id = "teacher", long = "teacher", value_enum, default_value_t = TeacherKind::Oracle)]
    #[serde(rename = "teacher")]
    pub kind: TeacherKind,
    /// stochastic: rationality β in P[σ¹≻σ²] = 1/(1+exp(−β(R¹−R²))).
    #[arg(id = "teacher_beta", long = "teacher-beta", default_value_t = 1.0)]
    #[serde(rename = "teacher_beta")]
    pub beta: f64,
    /// myopic: discount γ of a step's reward by its distance from the segment's end.
    #[arg(id = "teacher_gamma", long = "teacher-gamma", default_value_t = 0.9)]
    #[serde(rename = "teacher_gamma")]
    pub gamma: f64,
    /// skip: both segments' true returns below this → incomparable (discarded).
    #[arg(id = "teacher_skip_threshold", long = "teacher-skip-threshold", default_value_t = -100.0, allow_negative_numbers = true)]
    #[serde(rename = "teacher_skip_threshold")]
    pub skip_threshold: f64,
    /// equal: true returns closer than this → equal (μ = 0.5, 0.5).
    #[arg(
        id = "teacher_equal_threshold",
        long = "teacher-equal-threshold",
        default_value_t = 1.0
    )]
    #[serde(rename = "teacher_equal_threshold")]
    pub equal_threshold: f64,
    /// mistake: probability ε of flipping the oracle's answer.
    #[arg(
        id = "teacher_epsilon",
        long = "teacher-epsilon",
        default_value_t = 0.1
    )]
    #[serde(rename = "teacher_epsilon")]
    pub epsilon: f64,
}

/// The command line's defaults.
impl Default for Teacher {
    fn default() -> Self {
        Self {
            kind: TeacherKind::Oracle,
            beta: 1.0,
            gamma: 0.9,
            skip_threshold: -100.0,
            equal_threshold: 1.0,
            epsilon: 0.1,
        }
    }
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

    /// Checks the parameters, naming the flag that is off.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=1.0).contains(&self.epsilon) {
            return Err("--teacher-epsilon must be in [0, 1]".into());
        }
        if !(self.beta > 0.0 && (0.0..=1.0).contains(&self.gamma)) {
            return Err("--teacher-beta must be positive and --teacher-gamma in [0, 1]".into());
        }
        Ok(())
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
