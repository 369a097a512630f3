//! PPO, in the shape of CleanRL's `ppo_continuous_action`.
//!
//! - [`config`]: every hyperparameter, documented, with its default (also the CLI flags).
//! - [`agent`]: the Gaussian policy and value networks, and their checkpoints.
//! - [`ppo`]: rollout, GAE, and the update loop ([`Ppo::iterate`]).
//! - `loss`: the clipped objective on a minibatch, its hand-written gradient, the Adam step.
//! - [`eval`]: deterministic evaluation on the true reward.

pub mod agent;
pub mod config;
pub mod eval;
mod loss;
#[allow(clippy::module_inception)]
pub mod ppo;

pub use agent::Agent;
pub use config::PpoConfig;
pub use eval::{EvalResult, evaluate};
pub use ppo::{Ppo, UpdateMetrics};
