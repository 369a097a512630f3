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
//! - [`crate::labels`]: who answers — the seam to the labellers (`PreferenceSource`), the
//!   synthetic teachers, and the labelling server as a source.
//! - [`reward_model`]: r̂, its Bradley–Terry loss and gradient, normalisation, checkpoints.
//! - [`fit`]: fitting r̂ to the preference set (bootstrap, held-out data, adaptive L2).
//! - [`refit`]: publishing r̂ to the wrappers; inline (`--sync-reward`) or on its own thread.
//! - [`correlation`]: Pearson and Spearman of r̂ against r, the seed's §4.3 diagnostics.
//! - [`trainer`]: the loop tying it together, one PPO batch at a time.
//! - [`metrics`]: what the loop reports per batch, under docs/RLHF.md's names.

pub mod config;
pub mod correlation;
pub mod fit;
pub mod metrics;
pub mod refit;
pub mod reward_model;
pub mod schedule;
pub mod segment;
pub mod select;
pub mod trainer;
pub mod wrapper;

pub use config::{QuerySelection, RlhfConfig};
pub use metrics::{IterationMetrics, QueryTotals};
pub use reward_model::{Pair, RewardModel};
pub use trainer::Rlhf;
