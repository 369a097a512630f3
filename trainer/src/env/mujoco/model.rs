//! What every MuJoCo task shares: Gymnasium 1.4.0's `gymnasium/envs/mujoco/mujoco_env.py`
//! (`MujocoEnv`) over mujoco-rs. The reward terms, and the numpy sums they use, are in
//! [`crate::env::mujoco_reward`].
//!
//! Exactness, step by step as `MujocoEnv` does it:
//! - `reset`: `mj_resetData`, then the task's `reset_model` draws noise and calls `set_state`.
//! - `set_state(qpos, qvel)`: writes both and runs `mj_forward` (no `mj_resetData` in Gymnasium;
//!   [`Sim::set_state_from_reset`], which the replay path uses, resets first so that a recorded
//!   start state steps exactly like the first step after `reset`: the solver's warm start
//!   `qacc_warmstart` is zero then).
//! - `do_simulation(action, frame_skip)`: `data.ctrl[:] = action` (the float32 action widened to
//!   float64, *not* clipped: the XML's `ctrllimited`/`ctrlrange` clamps inside MuJoCo), then
//!   `mj_step` `frame_skip` times, then `mj_rnePostConstraint` (which fills `cfrc_ext`).
//! - `dt = model.opt.timestep * frame_skip`; `render_fps = round(1 / dt)`.
//! - the action space is `actuator_ctrlrange` cast to float32.

use mujoco_rs::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::sync::Arc;

/// A loaded model and its simulation data, stepped as Gymnasium's `MujocoEnv`.
pub struct Sim {
    data: MjData<Arc<MjModel>>,
    frame_skip: usize,
    /// `model.opt.timestep * frame_skip`.
    pub dt: f64,
    /// `data.qpos` / `data.qvel` right after loading (`MujocoEnv.init_qpos/init_qvel`).
    pub init_qpos: Vec<f64>,
    pub init_qvel: Vec<f64>,
    /// The environment's generator (Gymnasium's `np_random`: ours is ChaCha8, same
    /// distributions, not the same stream).
    pub rng: ChaCha8Rng,
}

impl Sim {
    /// Loads a vendored model (an XML string from `trainer/assets/mujoco/`).
    pub fn load(xml: &str, frame_skip: usize) -> Self {
        let model = Arc::new(
            MjModel::from_xml_string(xml).expect("the vendored Gymnasium model loads in MuJoCo"),
        );
        let dt = model.opt().timestep * frame_skip as f64;
        let data = MjData::new(model);
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        Self {
            data,
            frame_skip,
            dt,
            init_qpos,
            init_qvel,
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }

    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    pub fn nq(&self) -> usize {
        self.init_qpos.len()
    }

    pub fn nv(&self) -> usize {
        self.init_qvel.len()
    }

    pub fn nu(&self) -> usize {
        self.model().actuator_ctrlrange().len()
    }

    /// The `Box` action space: `actuator_ctrlrange` as float32.
    pub fn action_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let r = self.model().actuator_ctrlrange();
        (
            r.iter().map(|b| b[0] as f32).collect(),
            r.iter().map(|b| b[1] as f32).collect(),
        )
    }

    /// `render_fps = int(np.round(1.0 / dt))`.
    pub fn fps(&self) -> f64 {
        (1.0 / self.dt).round()
    }

    /// `MujocoEnv.reset`'s start: reseeds (if asked) and runs `mj_resetData`.
    pub fn reset_data(&mut self, seed: Option<u64>) {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        self.data.reset();
    }

    /// `MujocoEnv.set_state`: qpos, qvel, `mj_forward`.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// `mj_resetData` then [`Sim::set_state`]: the state a Gymnasium `reset` leaves when its
    /// noisy draw happened to be `qpos ++ qvel`. `state` is `qpos ++ qvel`.
    pub fn set_state_from_reset(&mut self, state: &[f64]) {
        let nq = self.nq();
        self.data.reset();
        self.set_state(&state[..nq], &state[nq..]);
    }

    /// `qpos ++ qvel` (`MujocoEnv.state_vector`).
    pub fn state_vector(&self) -> Vec<f64> {
        let mut s = self.data.qpos().to_vec();
        s.extend_from_slice(self.data.qvel());
        s
    }

    /// `MujocoEnv.do_simulation(action, frame_skip)`.
    pub fn do_simulation(&mut self, action: &[f32]) {
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = f64::from(a);
        }
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
    }

    /// `np_random.uniform(low, high, size=n)`: `low + (high - low) * u`, u ∈ [0, 1).
    pub fn uniform(&mut self, low: f64, high: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| low + (high - low) * self.rng.random::<f64>())
            .collect()
    }

    /// `np_random.standard_normal(n)`.
    pub fn standard_normal(&mut self, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| self.rng.sample::<f64, _>(StandardNormal))
            .collect()
    }

    /// The usual v5 reset: `init_qpos + U(-s, s)`, and for qvel either `init_qvel + U(-s, s)`
    /// (`normal_qvel = false`) or `init_qvel + s * N(0, 1)`; then `set_state`.
    pub fn reset_noisy(&mut self, scale: f64, normal_qvel: bool) {
        let (nq, nv) = (self.nq(), self.nv());
        let qpos: Vec<f64> = self
            .uniform(-scale, scale, nq)
            .iter()
            .zip(&self.init_qpos)
            .map(|(n, q)| q + n)
            .collect();
        let noise = if normal_qvel {
            self.standard_normal(nv)
                .into_iter()
                .map(|z| scale * z)
                .collect()
        } else {
            self.uniform(-scale, scale, nv)
        };
        let qvel: Vec<f64> = self
            .init_qvel
            .iter()
            .zip(&noise)
            .map(|(q, n)| q + n)
            .collect();
        self.set_state(&qpos, &qvel);
    }

    /// Body id by name (panics for a name the vendored model lacks).
    pub fn body_id(&self, name: &str) -> usize {
        self.model()
            .name_to_id(MjtObjBase::mjOBJ_BODY, name)
            .unwrap_or_else(|| panic!("body {name:?} in the vendored model"))
    }

    /// Capsule segments of the geoms in a plane, for the browser: per geom (planes skipped)
    /// `[ax, ay, bx, by, radius]`, the two end points of the geom's axis (its local z axis,
    /// ± half-length `size[1]` for capsules and cylinders, a point for spheres; boxes use
    /// their local x half-extent `size[0]` along local x) projected on world axes `(u, v)`
    /// (`(0, 2)` for the x–z plane, `(0, 1)` for x–y), and `size[0]` as the radius.
    pub fn segments(&self, u: usize, v: usize) -> Vec<f64> {
        let m = self.model();
        let (types, sizes) = (m.geom_type(), m.geom_size());
        let (pos, mat) = (self.data.geom_xpos(), self.data.geom_xmat());
        let mut out = Vec::new();
        for g in 0..types.len() {
            let (p, r, s) = (pos[g], mat[g], sizes[g]);
            let (half, axis, radius) = match types[g] {
                MjtGeomBase::mjGEOM_PLANE => continue,
                MjtGeomBase::mjGEOM_SPHERE => (0.0, [r[2], r[5], r[8]], s[0]),
                // A box: its local x extent as the segment, its smaller other extent as radius.
                MjtGeomBase::mjGEOM_BOX => (s[0], [r[0], r[3], r[6]], s[1].min(s[2])),
                _ => (s[1], [r[2], r[5], r[8]], s[0]),
            };
            out.extend_from_slice(&[
                p[u] - half * axis[u],
                p[v] - half * axis[v],
                p[u] + half * axis[u],
                p[v] + half * axis[v],
                radius,
            ]);
        }
        out
    }
}
