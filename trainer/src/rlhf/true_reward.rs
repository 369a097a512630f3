//! The task's true reward of one transition, computed from what a clip holds: the observation
//! before the step, the action, and the observation after it (DESIGN: a teacher judges a clip
//! only from its contents). Each function reuses the environment's own reward function; the
//! tests step the real environments and compare.
//!
//! - `Pendulum-v1`: the reward depends on the state before the step; θ = atan2(sin θ, cos θ)
//!   and θ̇ are read back from the float32 observation `[cos θ, sin θ, θ̇]`, so the result
//!   agrees with the env's to ~1e-6 (the env uses its float64 state).
//! - `MountainCarContinuous-v0`: `−0.1·a²` of the unclipped action, plus 100 when the next
//!   observation is at the goal (position ≥ 0.45 and velocity ≥ 0, compared in float32).

use crate::env::{mountain_car, pendulum};

/// A clip's env has no reward function here (the MuJoCo tasks arrive in a later issue).
#[derive(Debug, thiserror::Error, PartialEq)]
#[error(
    "no true-reward function for environment {0:?} (known: Pendulum-v1, MountainCarContinuous-v0)"
)]
pub struct NoRewardFunction(pub String);

/// The true reward of taking `action` at `obs` and arriving at `next_obs` in `env`.
pub fn transition_reward(
    env: &str,
    obs: &[f64],
    action: &[f64],
    next_obs: &[f64],
) -> Result<f64, NoRewardFunction> {
    match env {
        pendulum::ID => {
            let th = obs[1].atan2(obs[0]);
            Ok(pendulum::reward(th, obs[2], action[0] as f32))
        }
        mountain_car::ID => {
            let terminated = next_obs[0] as f32 >= 0.45f32 && next_obs[1] as f32 >= 0.0f32;
            Ok(mountain_car::reward(action[0] as f32, terminated))
        }
        _ => Err(NoRewardFunction(env.to_string())),
    }
}

/// The per-step true rewards of a clip (T+1 observations, T actions).
pub fn clip_rewards(clip: &wire::Clip) -> Result<Vec<f64>, NoRewardFunction> {
    (0..clip.steps())
        .map(|t| {
            transition_reward(
                &clip.env,
                &clip.observations[t],
                &clip.actions[t],
                &clip.observations[t + 1],
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::make;
    use rand::{RngExt, SeedableRng};

    /// Steps the real env with random actions and compares its reward with ours.
    fn agrees_with_env(id: &str, tol: f64, steps: usize) -> usize {
        let mut env = make(id).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut obs: Vec<f64> = env.reset(Some(1)).iter().map(|&x| x as f64).collect();
        let mut goals = 0;
        for _ in 0..steps {
            // Mountain car: mostly push in the velocity's direction, so the goal is reached.
            let a: f32 = if id == mountain_car::ID {
                if obs[1] >= 0.0 {
                    rng.random_range(0.5..1.3)
                } else {
                    rng.random_range(-1.3..-0.5)
                }
            } else {
                rng.random_range(-2.5..2.5)
            };
            let s = env.step(&[a]);
            let next: Vec<f64> = s.obs.iter().map(|&x| x as f64).collect();
            let ours = transition_reward(id, &obs, &[a as f64], &next).unwrap();
            assert!(
                (ours - s.reward).abs() <= tol * (1.0 + s.reward.abs()),
                "{id}: ours {ours} env {}",
                s.reward
            );
            goals += s.terminated as usize;
            obs = if s.terminated || s.truncated {
                env.reset(None).iter().map(|&x| x as f64).collect()
            } else {
                next
            };
        }
        goals
    }

    #[test]
    fn pendulum_matches_the_env() {
        agrees_with_env(pendulum::ID, 1e-5, 5000);
    }

    #[test]
    fn mountain_car_matches_the_env_including_the_goal_bonus() {
        let goals = agrees_with_env(mountain_car::ID, 1e-12, 20_000);
        assert!(
            goals > 0,
            "the test never reached the goal, so the bonus went untested"
        );
    }

    #[test]
    fn unknown_env_is_named() {
        let e = transition_reward("Hopper-v5", &[0.0], &[0.0], &[0.0]).unwrap_err();
        assert!(e.to_string().contains("Hopper-v5"));
    }
}
