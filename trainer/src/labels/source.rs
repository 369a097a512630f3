//! Where answers come from: the one seam between the RLHF loop and its labellers, whoever
//! they are (one `PreferenceSource` trait). The loop asks about pairs of clips and later receives answered
//! pairs; it never waits for an answer (unless `--max-pending` queries are unanswered). Two
//! implementations: [`TeacherSource`] here (a synthetic teacher answering in-process, for fast
//! experiments), and [`super::server_source::ServerSource`], the labelling server's HTTP client
//! (post the queries, poll `preferences` with a cursor).

use super::teacher::Teacher;
use crate::env::true_reward::NoRewardFunction;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wire::{Choice, Clip, Counts};

/// A query: two clips to compare, with the loop's id for it.
#[derive(Clone, Debug, PartialEq)]
pub struct Query {
    pub id: u64,
    pub left: Clip,
    pub right: Clip,
}

/// A query with its answer: the labels it got.
#[derive(Clone, Debug, PartialEq)]
pub struct Answered {
    pub query: Query,
    pub counts: Counts,
}

impl Answered {
    /// A query answered by one label.
    pub fn single(query: Query, choice: Choice) -> Self {
        Self {
            query,
            counts: Counts::from_choices([choice]),
        }
    }

    /// μ over (left, right) from the seed's table, averaged over the labels that are not
    /// incomparable (`None`: all incomparable, discarded): [`Counts::mu`].
    pub fn mu(&self) -> Option<[f64; 2]> {
        self.counts.mu()
    }
}

/// Ask about pairs; collect answered pairs.
pub trait PreferenceSource: Send {
    /// Hands new queries to the labellers. Never blocks on their answers.
    fn ask(&mut self, queries: Vec<Query>) -> anyhow::Result<()>;
    /// Answers that arrived since the last call (incomparable ones included: the loop
    /// discards them and counts them).
    fn poll(&mut self) -> anyhow::Result<Vec<Answered>>;
    /// Queries asked and not yet answered.
    fn pending(&self) -> usize;
    /// What the source is waiting for, if anything (e.g. an unreachable server), for the
    /// progress line.
    fn status(&self) -> Option<String> {
        None
    }
}

/// A synthetic teacher answering each query at once, with its own seeded generator.
pub struct TeacherSource {
    teacher: Teacher,
    rng: ChaCha8Rng,
    answered: Vec<Answered>,
}

impl TeacherSource {
    pub fn new(teacher: Teacher, seed: u64) -> Self {
        Self {
            teacher,
            rng: ChaCha8Rng::seed_from_u64(seed),
            answered: Vec::new(),
        }
    }
}

impl PreferenceSource for TeacherSource {
    fn ask(&mut self, queries: Vec<Query>) -> anyhow::Result<()> {
        for q in queries {
            let choice = self
                .teacher
                .judge(&q.left, &q.right, &mut self.rng)
                .map_err(|e: NoRewardFunction| anyhow::anyhow!("teacher: {e}"))?;
            self.answered.push(Answered::single(q, choice));
        }
        Ok(())
    }

    fn poll(&mut self) -> anyhow::Result<Vec<Answered>> {
        Ok(std::mem::take(&mut self.answered))
    }

    fn pending(&self) -> usize {
        0
    }
}
