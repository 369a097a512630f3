//! The MuJoCo v5 tasks' reward terms and health checks — Gymnasium 1.4.0's `*_v5.py` with
//! their default arguments — as plain functions of the numbers they read, in numpy 2's
//! arithmetic types and summation order. One definition serves both users:
//!
//! - the env ports in `env::mujoco` (feature `mujoco`) feed them from the simulator;
//! - [`crate::env::true_reward`] feeds them from a clip's render rows, so the label-bot scores
//!   MuJoCo clips without the MuJoCo library, and its result equals the env's to the last bit
//!   (`tests/mujoco_true_reward.rs`).
//!
//! Each task's module has its `FRAME_SKIP` and its XML's `timestep` (`dt` = their product, as
//! `MujocoEnv.dt`; a test in `env::mujoco` checks it against the loaded model), its weights,
//! `is_healthy` (`terminated = not is_healthy` for the tasks that terminate) and `reward`.
//! The float32 control costs follow NEP 50: a float32 action, squared and summed by numpy,
//! times a Python float stays float32, and is widened where it meets the float64 terms.

/// `1.0 / 0.0` for the healthy terms.
fn indicator(ok: bool, value: f64) -> f64 {
    if ok { value } else { 0.0 }
}

/// `InvertedPendulum-v5`: `reward = int(not terminated)`.
pub mod inverted_pendulum {
    pub const FRAME_SKIP: usize = 2;
    pub const TIMESTEP: f64 = 0.02;

    /// `not (not isfinite(obs).all() or |qpos[1]| > 0.2)` (`qpos[1]`, the hinge, is `obs[1]`,
    /// so it is finite when the observation is).
    pub fn is_healthy(obs_finite: bool, hinge: f64) -> bool {
        obs_finite && hinge.abs() <= 0.2
    }

    pub fn reward(healthy: bool) -> f64 {
        super::indicator(healthy, 1.0)
    }
}

/// `InvertedDoublePendulum-v5`: `alive_bonus − dist_penalty − vel_penalty`.
pub mod inverted_double_pendulum {
    pub const FRAME_SKIP: usize = 5;
    pub const TIMESTEP: f64 = 0.01;
    pub const HEALTHY_REWARD: f64 = 10.0;

    /// `terminated = y <= 1`, y the height of the pole's tip (`site_xpos[0][2]`); as in
    /// Gymnasium, a NaN height does not terminate.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub fn is_healthy(tip_y: f64) -> bool {
        !(tip_y <= 1.0)
    }

    /// `dist_penalty = 0.01 x² + (y − 2)²` of the tip, `vel_penalty = 1e-3 v1² + 5e-3 v2²` of
    /// `qvel[1..3]`. numpy's `**` on float64 scalars is libm's pow, not always the rounded
    /// x·x; `black_box` keeps LLVM from rewriting pow(x, 2) into x·x.
    pub fn reward(healthy: bool, tip_x: f64, tip_y: f64, v1: f64, v2: f64) -> f64 {
        let two = std::hint::black_box(2.0f64);
        let dist_penalty = 0.01 * tip_x.powf(two) + (tip_y - 2.0).powf(two);
        let vel_penalty = 0.001 * v1.powf(two) + 0.005 * v2.powf(two);
        let alive_bonus = super::indicator(healthy, HEALTHY_REWARD);
        alive_bonus - dist_penalty - vel_penalty
    }
}

/// `Reacher-v5`: `−‖fingertip − target‖ − Σa²` (after the step); never terminates.
pub mod reacher {
    use super::np_sum_f32;

    pub const FRAME_SKIP: usize = 2;
    pub const TIMESTEP: f64 = 0.01;
    pub const REWARD_DIST_WEIGHT: f64 = 1.0;
    pub const REWARD_CONTROL_WEIGHT: f64 = 1.0;

    /// `np.linalg.norm(v) = sqrt(v.dot(v))`: numpy's OpenBLAS ddot sums a 3-vector as a chain
    /// of fused multiply-adds on x86-64 with FMA.
    pub fn reward(fingertip_minus_target: [f64; 3], action: &[f32]) -> f64 {
        let v = fingertip_minus_target;
        let sq = v[2].mul_add(v[2], v[1].mul_add(v[1], v[0] * v[0]));
        let reward_dist = -sq.sqrt() * REWARD_DIST_WEIGHT;
        let sq: Vec<f32> = action.iter().map(|a| a * a).collect();
        let reward_ctrl = -np_sum_f32(&sq) * REWARD_CONTROL_WEIGHT as f32;
        reward_dist + f64::from(reward_ctrl)
    }
}

/// `Swimmer-v5`: `forward − 1e-4 Σa²`; never terminates.
pub mod swimmer {
    use super::ctrl_cost_f32;

    pub const FRAME_SKIP: usize = 4;
    pub const TIMESTEP: f64 = 0.01;
    pub const FORWARD_REWARD_WEIGHT: f64 = 1.0;
    pub const CTRL_COST_WEIGHT: f64 = 1e-4;

    /// `x_velocity`: `(x_after − x_before) / dt` of the root's x.
    pub fn reward(x_velocity: f64, action: &[f32]) -> f64 {
        let forward = FORWARD_REWARD_WEIGHT * x_velocity;
        forward - f64::from(ctrl_cost_f32(CTRL_COST_WEIGHT, action))
    }
}

/// `HalfCheetah-v5`: `forward − 0.1 Σa²`; never terminates.
pub mod half_cheetah {
    use super::ctrl_cost_f32;

    pub const FRAME_SKIP: usize = 5;
    pub const TIMESTEP: f64 = 0.01;
    pub const FORWARD_REWARD_WEIGHT: f64 = 1.0;
    pub const CTRL_COST_WEIGHT: f64 = 0.1;

    /// `x_velocity`: `(x_after − x_before) / dt` of the root's x.
    pub fn reward(x_velocity: f64, action: &[f32]) -> f64 {
        let forward = FORWARD_REWARD_WEIGHT * x_velocity;
        forward - f64::from(ctrl_cost_f32(CTRL_COST_WEIGHT, action))
    }
}

/// `Hopper-v5`: `forward + 1·is_healthy − 1e-3 Σa²`.
pub mod hopper {
    use super::{ctrl_cost_f32, indicator};

    pub const FRAME_SKIP: usize = 4;
    pub const TIMESTEP: f64 = 0.002;
    pub const FORWARD_REWARD_WEIGHT: f64 = 1.0;
    pub const CTRL_COST_WEIGHT: f64 = 0.001;
    pub const HEALTHY_REWARD: f64 = 1.0;
    pub const HEALTHY_STATE_RANGE: (f64, f64) = (-100.0, 100.0);
    pub const HEALTHY_Z_RANGE: (f64, f64) = (0.7, f64::INFINITY);
    pub const HEALTHY_ANGLE_RANGE: (f64, f64) = (-0.2, 0.2);

    /// `state_ok`: every entry of `(qpos ++ qvel)[2:]` in [`HEALTHY_STATE_RANGE`]; z = qpos[1],
    /// angle = qpos[2]; all strict, so NaN is unhealthy.
    pub fn is_healthy(z: f64, angle: f64, state_ok: bool) -> bool {
        state_ok
            && HEALTHY_Z_RANGE.0 < z
            && z < HEALTHY_Z_RANGE.1
            && HEALTHY_ANGLE_RANGE.0 < angle
            && angle < HEALTHY_ANGLE_RANGE.1
    }

    /// `x_velocity`: `(x_after − x_before) / dt` of the root's x.
    pub fn reward(x_velocity: f64, healthy: bool, action: &[f32]) -> f64 {
        let rewards = FORWARD_REWARD_WEIGHT * x_velocity + indicator(healthy, HEALTHY_REWARD);
        rewards - f64::from(ctrl_cost_f32(CTRL_COST_WEIGHT, action))
    }
}

/// `Walker2d-v5`: `forward + 1·is_healthy − 1e-3 Σa²`.
pub mod walker2d {
    use super::{ctrl_cost_f32, indicator};

    pub const FRAME_SKIP: usize = 4;
    pub const TIMESTEP: f64 = 0.002;
    pub const FORWARD_REWARD_WEIGHT: f64 = 1.0;
    pub const CTRL_COST_WEIGHT: f64 = 1e-3;
    pub const HEALTHY_REWARD: f64 = 1.0;
    pub const HEALTHY_Z_RANGE: (f64, f64) = (0.8, 2.0);
    pub const HEALTHY_ANGLE_RANGE: (f64, f64) = (-1.0, 1.0);

    /// z = qpos[1], angle = qpos[2]; all strict.
    pub fn is_healthy(z: f64, angle: f64) -> bool {
        HEALTHY_Z_RANGE.0 < z
            && z < HEALTHY_Z_RANGE.1
            && HEALTHY_ANGLE_RANGE.0 < angle
            && angle < HEALTHY_ANGLE_RANGE.1
    }

    /// `x_velocity`: `(x_after − x_before) / dt` of the root's x.
    pub fn reward(x_velocity: f64, healthy: bool, action: &[f32]) -> f64 {
        let rewards = FORWARD_REWARD_WEIGHT * x_velocity + indicator(healthy, HEALTHY_REWARD);
        rewards - f64::from(ctrl_cost_f32(CTRL_COST_WEIGHT, action))
    }
}

/// `Ant-v5`: `forward + 1·is_healthy − (0.5 Σa² + 5e-4 Σ clip(cfrc_ext, −1, 1)²)`.
pub mod ant {
    use super::{ctrl_cost_f32, indicator, np_sum_f64};

    pub const FRAME_SKIP: usize = 5;
    pub const TIMESTEP: f64 = 0.01;
    pub const FORWARD_REWARD_WEIGHT: f64 = 1.0;
    pub const CTRL_COST_WEIGHT: f64 = 0.5;
    pub const CONTACT_COST_WEIGHT: f64 = 5e-4;
    pub const HEALTHY_REWARD: f64 = 1.0;
    pub const HEALTHY_Z_RANGE: (f64, f64) = (0.2, 1.0);
    pub const CONTACT_FORCE_RANGE: (f64, f64) = (-1.0, 1.0);

    /// The state finite and `0.2 <= z <= 1.0` (inclusive), z of the torso.
    pub fn is_healthy(state_finite: bool, z: f64) -> bool {
        state_finite && HEALTHY_Z_RANGE.0 <= z && z <= HEALTHY_Z_RANGE.1
    }

    /// `x_velocity` of the torso (body 1's `xpos`); `contact_forces`: `clip(cfrc_ext, −1, 1)`
    /// of all bodies, world included, row-major (84 numbers).
    pub fn reward(x_velocity: f64, healthy: bool, action: &[f32], contact_forces: &[f64]) -> f64 {
        let forward = x_velocity * FORWARD_REWARD_WEIGHT;
        let rewards = forward + indicator(healthy, HEALTHY_REWARD);
        let ctrl_cost = f64::from(ctrl_cost_f32(CTRL_COST_WEIGHT, action));
        let sq: Vec<f64> = contact_forces.iter().map(|f| f * f).collect();
        let contact_cost = CONTACT_COST_WEIGHT * np_sum_f64(&sq);
        rewards - (ctrl_cost + contact_cost)
    }
}

/// numpy's `add.reduce` of a contiguous 1-D array (`np.sum`), for float32 or float64: the
/// identity `-0.0` plus numpy's `pairwise_sum` (fewer than 8 items: left to right; up to 128:
/// eight interleaved accumulators combined as `((r0+r1)+(r2+r3))+((r4+r5)+(r6+r7))`, then the
/// rest left to right). Longer arrays recurse in numpy; our arrays have at most 84 items.
macro_rules! np_sum {
    ($name:ident, $t:ty) => {
        pub fn $name(a: &[$t]) -> $t {
            let n = a.len();
            assert!(
                n <= 128,
                "np_sum: numpy splits arrays over 128 items further"
            );
            let res = if n < 8 {
                a.iter().fold(-0.0, |acc, &x| acc + x)
            } else {
                let mut r = [0.0; 8];
                r.copy_from_slice(&a[..8]);
                let mut i = 8;
                while i < n - n % 8 {
                    for j in 0..8 {
                        r[j] += a[i + j];
                    }
                    i += 8;
                }
                let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
                while i < n {
                    res += a[i];
                    i += 1;
                }
                res
            };
            -0.0 + res
        }
    };
}

np_sum!(np_sum_f32, f32);
np_sum!(np_sum_f64, f64);

/// `weight * np.sum(np.square(action))` with a float32 `action` and a Python-float `weight`:
/// float32 throughout (NEP 50), widened to float64 where it meets the float64 reward terms.
pub fn ctrl_cost_f32(weight: f64, action: &[f32]) -> f32 {
    let sq: Vec<f32> = action.iter().map(|a| a * a).collect();
    weight as f32 * np_sum_f32(&sq)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn np_sum_orders_like_numpy() {
        // 8 items: pairwise, which differs from left to right for these values.
        let a = [1e8f32, 1.0, -1e8, 1.0, 3.0, 0.5, 0.25, 7.0];
        let left: f32 = a.iter().sum();
        let pw = ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
        assert_eq!(np_sum_f32(&a), pw);
        assert_ne!(left, pw);
        assert_eq!(np_sum_f64(&[1.0, 2.0, 3.0]), 6.0);
        assert_eq!(np_sum_f64(&[]), -0.0);
    }
}
