//! # trainer — reinforcement learning from human preferences
//!
//! The learning half of the project (Christiano et al. 2017, following the seed replication
//! report): environments with Gymnasium's exact dynamics, a small fast neural-net module, and
//! PPO in the shape of CleanRL's `ppo_continuous_action`.
//!
//! - [`env`]: the environment interface (Gymnasium's reset/step semantics), the ports of
//!   Pendulum-v1, MountainCarContinuous-v0 and (feature `mujoco`) the MuJoCo v5 tasks, the
//!   registry (`make` by id, each task's true reward from a clip), and the vectorised runner.
//! - [`nn`]: dense layers, tanh MLPs, the Gaussian policy head, Adam, running normalisation,
//!   safetensors checkpoints.
//! - [`ppo`]: the PPO config, agent, rollout and update, evaluation and checkpoints.
//! - [`rlhf`]: learning the reward from preferences: segments, the reward model, query
//!   schedules, the asynchronous refit, and the loop around PPO.
//! - [`labels`]: who answers the queries: the `PreferenceSource` seam, synthetic teachers, the
//!   labelling server's HTTP client and the source over it, and
//!   the `label-bot`.
//! - [`cli`]: the `trainer` binary's subcommands (`train`, `eval`, `replay`, `plot`, `bench`).
//!
//! One preference from the labeller's key press to the reward model's gradient step, file by
//! file across the crates: `docs/ARCHITECTURE.md`.

pub mod cli;
pub mod env;
pub mod labels;
pub mod nn;
pub mod ppo;
pub mod rlhf;
