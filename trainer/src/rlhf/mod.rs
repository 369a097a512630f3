//! Reinforcement learning from human preferences (Christiano et al. 2017), following the seed
//! replication report's minimal pipeline (§2–§4) and the paper's optional refinements.
//!
//! The policy learns only from a reward model r̂ fitted to pairwise preferences between
//! trajectory segments. PPO is untouched: RLHF is a wrapper around the environment. Reading
//! order, one preference from the env step to the gradient step:
//!
//! - [`config`]: every knob, documented (`trainer train --reward learned --help`).
//! - [`wrapper`]: the env wrapper giving the policy r̂ and reporting transitions.
//! - [`segment`]: segments σ and the collector cutting trajectories into them.
//! - [`schedule`]: when to ask (constant, decaying, initial queries, budget).
//! - [`select`]: which pairs to ask about (random, ensemble disagreement).
//! - [`source`]: the seam to the labellers: ask about pairs, receive answers.
//! - [`server_source`]: the labelling server as the source: the journal, and a worker thread
//!   (`server_worker`) that posts, polls, retries and re-creates a run the server lost.
//! - [`server_client`]: the server's HTTP API, its failures sorted into what to do about them.
//! - [`teacher`]: synthetic labellers (oracle, B-Pref's stochastic/myopic/skip/equal/mistake).
//! - [`true_reward`]: each task's reward of a transition, from what a clip holds.
//! - [`reward_model`]: r̂, its Bradley–Terry loss and gradient, normalisation, checkpoints.
//! - [`fit`]: fitting r̂ to the preference set (bootstrap, held-out data, adaptive L2).
//! - [`refit`]: publishing r̂ to the wrappers; inline (`--sync-reward`) or on its own thread.
//! - [`correlation`]: Pearson and Spearman of r̂ against r, the seed's §4.3 diagnostics.
//! - [`trainer`]: the loop tying it together, one PPO batch at a time.
//! - [`metrics`]: what the loop reports per batch, under docs/RLHF.md's names.
//! - [`bench`]: the speed split of a whole RLHF run.

pub mod bench;
pub mod config;
pub mod correlation;
pub mod fit;
pub mod metrics;
pub mod refit;
pub mod reward_model;
pub mod schedule;
pub mod segment;
pub mod select;
pub mod server_client;
pub mod server_source;
mod server_worker;
pub mod source;
pub mod teacher;
pub mod trainer;
pub mod true_reward;
pub mod wrapper;

pub use config::RlhfConfig;
pub use metrics::{IterationMetrics, QueryCounts};
pub use reward_model::{Pair, RewardModel};
pub use source::{PreferenceSource, TeacherSource};
pub use teacher::{Teacher, TeacherKind};
pub use trainer::Rlhf;
