//! Trajectory segments (paper §2.1: σ = ((o₀, a₀), …, (o_{k−1}, a_{k−1}))) and the collector that
//! cuts the agent's trajectories into them (seed §3.2: a wrapper around the environment).
//!
//! The reward wrapper ([`super::wrapper`]) reports every transition it steps; the collector
//! groups them per env copy and emits a [`Segment`] every `segment_len` steps of one episode,
//! so all segments are equally long and Σr̂ compares like with like. A segment keeps the true
//! rewards beside it for the metrics only; teachers read a [`wire::Clip`] made from its
//! observations and actions.
//!
//! **Episode ends.** A partial segment that the time limit cuts short (truncation) is dropped:
//! the task goes on past it, so there is nothing to show. One that a *termination* cuts short
//! (Hopper falls, the pole tips over) is dropped too by default. With
//! [`TerminatedSegments::Pad`] it is padded to `segment_len` with the absorbing state (the
//! terminal observation, the last action and the terminal render row repeated, true reward 0),
//! a fixed-horizon segment in which the teacher sees the fall and that nothing is earned after
//! it (Christiano et al. 2017 ran fixed-horizon tasks; `imitation`'s "Variable horizon
//! environments considered harmful"). Teachers score a padded step 0 from the clip alone
//! ([`crate::env::true_reward::transition_reward`]: a step taken from a terminal state earns
//! nothing). On Hopper-v5 padding did not help the policy (docs/MUJOCO.md): a 25-step segment
//! cannot show what a fall costs (the rest of the episode), and a fall after a lunge forward
//! often wins its comparison.

use serde::{Deserialize, Serialize};

/// One step of one env copy, as the reward wrapper saw it.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    /// Which copy of the vectorised env stepped.
    pub env_index: usize,
    /// `(obs_dim,)`: the observation the action was taken at.
    pub obs: Vec<f32>,
    /// `(act_dim,)`: the action as the env received it (clipped to the action space).
    pub action: Vec<f32>,
    /// `(obs_dim,)`: the observation after the step (the final one if the episode ended).
    pub next_obs: Vec<f32>,
    /// The environment's own reward: for metrics only, never shown to the policy.
    pub true_reward: f64,
    /// r̂(obs, action), the reward the policy received.
    pub predicted_reward: f64,
    /// The episode ended with this step (terminated or truncated).
    pub done: bool,
    /// The episode reached a terminal state with this step (not merely the time limit).
    pub terminated: bool,
    /// The env's render state at `obs` and at `next_obs` (`Env::render_state`), for envs
    /// whose observation alone cannot be drawn; `None` otherwise.
    pub render: Option<Vec<f64>>,
    pub next_render: Option<Vec<f64>>,
}

/// `segment_len` consecutive steps of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub obs_dim: usize,
    pub act_dim: usize,
    /// `(T+1, obs_dim)`: o₀ … o_T.
    pub obs: Vec<f32>,
    /// `(T, act_dim)`: a₀ … a_{T−1}.
    pub actions: Vec<f32>,
    /// `(T,)`: the true rewards, for metrics only.
    pub true_rewards: Vec<f64>,
    /// T+1 render rows, when the env has render state.
    pub render: Option<Vec<Vec<f64>>>,
}

impl Segment {
    /// The number of steps T.
    pub fn len(&self) -> usize {
        self.true_rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.true_rewards.is_empty()
    }

    /// `(T, obs_dim + act_dim)`: the reward model's input rows [o_t, a_t] ([`features`]).
    pub fn features(&self) -> Vec<f32> {
        let (d, a) = (self.obs_dim, self.act_dim);
        features(
            self.obs
                .chunks_exact(d)
                .zip(self.actions.chunks_exact(a))
                .take(self.len()),
        )
    }

    /// The segment as the wire's clip: what a teacher (or a person) sees.
    pub fn to_clip(&self, env: &str, fps: f64) -> wire::Clip {
        let rows = |v: &[f32], w: usize| {
            v.chunks_exact(w)
                .map(|r| r.iter().map(|&x| x as f64).collect())
                .collect()
        };
        wire::Clip {
            env: env.to_string(),
            fps,
            observations: rows(&self.obs, self.obs_dim),
            actions: rows(&self.actions, self.act_dim),
            render: self.render.clone(),
        }
    }

    fn empty(obs_dim: usize, act_dim: usize) -> Self {
        Segment {
            obs_dim,
            act_dim,
            obs: Vec::new(),
            actions: Vec::new(),
            true_rewards: Vec::new(),
            render: None,
        }
    }
}

/// The reward model's input `(T, obs_dim + act_dim)`: one row [o_t, a_t] per step, in f32.
/// The one feature function: a segment's f32 rows and a clip's f64 rows (the same numbers
/// widened, so narrowing them back is exact) give the same input.
pub fn features<'a, X: Copy + Into<f64> + 'a>(
    steps: impl Iterator<Item = (&'a [X], &'a [X])>,
) -> Vec<f32> {
    let mut x = Vec::new();
    for (o, a) in steps {
        x.extend(o.iter().chain(a).map(|&v| v.into() as f32));
    }
    x
}

/// [`features`] of a clip (T actions, so the last of its T+1 observations is not a row).
pub fn clip_features(clip: &wire::Clip) -> Vec<f32> {
    features(
        clip.observations
            .iter()
            .zip(&clip.actions)
            .map(|(o, a)| (o.as_slice(), a.as_slice())),
    )
}

/// What the collector does with a partial segment that a termination cuts short.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TerminatedSegments {
    /// Pad it to full length with the absorbing terminal state, frozen: the last observation
    /// and the last action repeated, true reward 0.
    Pad,
    /// The same with a zero action on the padded steps (worse on Hopper-v5: docs/MUJOCO.md).
    PadZero,
    /// Drop it, as a truncated one (the behaviour before the flag existed).
    Drop,
}

/// Cuts each env copy's stream of transitions into segments.
pub struct SegmentCollector {
    segment_len: usize,
    obs_dim: usize,
    act_dim: usize,
    terminated: TerminatedSegments,
    partial: Vec<Segment>,
}

impl SegmentCollector {
    pub fn new(
        num_envs: usize,
        segment_len: usize,
        obs_dim: usize,
        act_dim: usize,
        terminated: TerminatedSegments,
    ) -> Self {
        Self {
            segment_len,
            obs_dim,
            act_dim,
            terminated,
            partial: vec![Segment::empty(obs_dim, act_dim); num_envs],
        }
    }

    /// Adds one transition; returns the segment it completes, if any.
    pub fn push(&mut self, tr: &Transition) -> Option<Segment> {
        let seg = &mut self.partial[tr.env_index];
        if seg.obs.is_empty() {
            seg.obs.extend_from_slice(&tr.obs);
            seg.render = tr.render.clone().map(|r| vec![r]);
        }
        seg.actions.extend_from_slice(&tr.action);
        seg.true_rewards.push(tr.true_reward);
        seg.obs.extend_from_slice(&tr.next_obs);
        // Render rows are kept only while every step has one.
        seg.render = match (seg.render.take(), &tr.next_render) {
            (Some(mut rows), Some(r)) => {
                rows.push(r.clone());
                Some(rows)
            }
            _ => None,
        };
        if tr.terminated {
            match self.terminated {
                TerminatedSegments::Pad => seg.pad_absorbing(self.segment_len, false),
                TerminatedSegments::PadZero => seg.pad_absorbing(self.segment_len, true),
                TerminatedSegments::Drop => {}
            }
        }
        let full = seg.len() == self.segment_len;
        let out = full.then(|| std::mem::replace(seg, Segment::empty(self.obs_dim, self.act_dim)));
        if tr.done {
            // A segment never crosses an episode boundary; a partial one is dropped.
            self.partial[tr.env_index] = Segment::empty(self.obs_dim, self.act_dim);
        }
        out
    }
}

impl Segment {
    /// Extends the segment to `len` steps in the absorbing state after its last observation: a
    /// freeze-frame, that observation again after each step with the last action again, true
    /// reward 0, and the last render row again (the clip's drawing stands still where the
    /// episode ended). The action is repeated, not zeroed: a zero action on every padded step
    /// is a feature the reward model can blame the fall on, and then r̂ punishes small actions
    /// everywhere (measured on Hopper-v5, docs/MUJOCO.md); so only the fallen observation tells
    /// a padded step apart.
    /// With `zero_action` the padded steps' action is 0 instead (`--terminated-segments
    /// pad-zero`).
    fn pad_absorbing(&mut self, len: usize, zero_action: bool) {
        let (d, a) = (self.obs_dim, self.act_dim);
        let last = self.obs[self.obs.len() - d..].to_vec();
        let action = if zero_action {
            vec![0.0; a]
        } else {
            self.actions[self.actions.len() - a..].to_vec()
        };
        for _ in self.len()..len {
            self.obs.extend_from_slice(&last);
            self.actions.extend_from_slice(&action);
            self.true_rewards.push(0.0);
            if let Some(rows) = &mut self.render {
                let row = rows.last().expect("a segment has T+1 render rows").clone();
                rows.push(row);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tr(env_index: usize, t: usize, done: bool) -> Transition {
        ended(env_index, t, done, false)
    }

    /// Step `t` of copy `env_index`; `done` ends the episode, `terminated` by a terminal state.
    fn ended(env_index: usize, t: usize, done: bool, terminated: bool) -> Transition {
        Transition {
            env_index,
            obs: vec![t as f32, 0.0],
            action: vec![t as f32 * 10.0],
            next_obs: vec![t as f32 + 1.0, 0.0],
            true_reward: -(t as f64),
            predicted_reward: 0.0,
            done,
            terminated,
            render: Some(vec![t as f64]),
            next_render: Some(vec![t as f64 + 1.0]),
        }
    }

    #[test]
    fn cuts_every_segment_len_steps_per_copy_and_drops_partials_at_truncations() {
        let mut c = SegmentCollector::new(2, 3, 2, 1, TerminatedSegments::Pad);
        let mut out = Vec::new();
        for t in 0..7 {
            // Copy 0 runs 7 steps in one episode; the time limit ends copy 1's at step 4.
            out.extend(c.push(&tr(0, t, false)));
            out.extend(c.push(&tr(1, t, t == 4)));
        }
        // copy 0: [0,1,2] [3,4,5]; copy 1: [0,1,2], then [3,4] dropped at the end, [5,6] partial.
        assert_eq!(out.len(), 3);
        let s = &out[0];
        assert_eq!(s.len(), 3);
        assert_eq!(s.obs, vec![0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 3.0, 0.0]);
        assert_eq!(s.actions, vec![0.0, 10.0, 20.0]);
        assert_eq!(s.true_rewards, vec![0.0, -1.0, -2.0]);
        assert_eq!(
            s.features(),
            vec![0.0, 0.0, 0.0, 1.0, 0.0, 10.0, 2.0, 0.0, 20.0]
        );
        let clip = s.to_clip("Pendulum-v1", 30.0);
        assert_eq!(
            clip.render,
            Some(vec![vec![0.0], vec![1.0], vec![2.0], vec![3.0]]),
            "T+1 render rows"
        );
        // These toy rows (2 wide) are not a real env's: the widths the server holds clips to
        // are checked against the envs in env::tests::the_wires_row_widths_are_the_envs.
        assert_eq!(clip.steps(), 3);
        assert_eq!(clip.observations.len(), 4);
        assert_eq!(clip_features(&clip), s.features());
        assert_eq!(out[2].true_rewards, vec![-3.0, -4.0, -5.0]);
    }

    #[test]
    fn a_terminated_episode_yields_its_last_segment_padded_with_the_absorbing_state() {
        let mut c = SegmentCollector::new(1, 4, 2, 1, TerminatedSegments::Pad);
        let mut out = Vec::new();
        for t in 0..6 {
            // Steps 0–3 fill a segment; the episode terminates at step 5 (two steps in).
            out.extend(c.push(&ended(0, t, t == 5, t == 5)));
        }
        assert_eq!(out.len(), 2, "the cut-short segment is kept");
        let s = &out[1];
        assert_eq!(s.len(), 4, "padded to the full length");
        // o₄, o₅, then the terminal o₆ after every padded step.
        assert_eq!(
            s.obs,
            [4.0, 0.0, 5.0, 0.0, 6.0, 0.0, 6.0, 0.0, 6.0, 0.0].to_vec()
        );
        assert_eq!(
            s.actions,
            vec![40.0, 50.0, 50.0, 50.0],
            "the last action again"
        );
        assert_eq!(s.true_rewards, vec![-4.0, -5.0, 0.0, 0.0], "reward 0");
        assert_eq!(
            s.render,
            Some(vec![vec![4.0], vec![5.0], vec![6.0], vec![6.0], vec![6.0]])
        );
        let clip = s.to_clip("Hopper-v5", 125.0);
        assert_eq!((clip.steps(), clip.observations.len()), (4, 5));
        assert_eq!(
            clip.render.as_ref().map(Vec::len),
            Some(5),
            "a render row per observation"
        );
        assert_eq!(clip_features(&clip), s.features());
        // The next episode starts a fresh segment.
        out.extend(c.push(&tr(0, 10, false)));
        assert_eq!(out.len(), 2);
    }

    #[test]
    fn pad_zero_pads_with_a_zero_action() {
        let mut c = SegmentCollector::new(1, 4, 2, 1, TerminatedSegments::PadZero);
        let out: Vec<_> = (0..2)
            .filter_map(|t| c.push(&ended(0, t, t == 1, t == 1)))
            .collect();
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].actions, vec![0.0, 10.0, 0.0, 0.0]);
        assert_eq!(
            out[0].obs,
            vec![0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 2.0, 0.0, 2.0, 0.0]
        );
    }

    #[test]
    fn a_termination_on_a_segments_last_step_needs_no_padding() {
        let mut c = SegmentCollector::new(1, 3, 2, 1, TerminatedSegments::Pad);
        let out: Vec<_> = (0..3)
            .filter_map(|t| c.push(&ended(0, t, t == 2, t == 2)))
            .collect();
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].true_rewards, vec![0.0, -1.0, -2.0]);
    }

    #[test]
    fn a_truncated_episode_and_with_drop_a_terminated_one_still_lose_their_partial_segment() {
        for (mode, terminated, kept) in [
            (TerminatedSegments::Pad, false, 0),
            (TerminatedSegments::Drop, true, 0),
            (TerminatedSegments::Pad, true, 1),
        ] {
            let mut c = SegmentCollector::new(1, 4, 2, 1, mode);
            let out: Vec<_> = (0..2)
                .filter_map(|t| c.push(&ended(0, t, t == 1, terminated && t == 1)))
                .collect();
            assert_eq!(out.len(), kept, "{mode:?}, terminated {terminated}");
        }
    }

    /// Pendulum-v1 only ever truncates, so padding changes none of its segments.
    #[test]
    fn pendulum_segments_are_the_same_with_and_without_padding() {
        let collect = |mode| {
            let mut env = crate::env::make("Pendulum-v1").unwrap();
            let mut c = SegmentCollector::new(1, 30, 3, 1, mode);
            let mut obs = env.reset(Some(7));
            let (mut out, mut episodes) = (Vec::new(), 0);
            for t in 0..450 {
                let action = vec![((t as f32) * 0.1).sin() * 2.0];
                let step = env.step(&action);
                let tr = Transition {
                    env_index: 0,
                    obs: std::mem::replace(&mut obs, step.obs.clone()),
                    action,
                    next_obs: step.obs.clone(),
                    true_reward: step.reward,
                    predicted_reward: 0.0,
                    done: step.terminated || step.truncated,
                    terminated: step.terminated,
                    render: None,
                    next_render: None,
                };
                out.extend(c.push(&tr));
                if tr.done {
                    episodes += 1;
                    obs = env.reset(None);
                }
            }
            (out, episodes)
        };
        let (pad, episodes) = collect(TerminatedSegments::Pad);
        assert_eq!(episodes, 2, "two time limits of 200 steps");
        // 200 = 6·30 + 20: each finished episode drops its last 20 steps; 50 steps left over.
        assert_eq!(pad.len(), 6 + 6 + 1);
        assert_eq!(pad, collect(TerminatedSegments::Drop).0);
    }
}
