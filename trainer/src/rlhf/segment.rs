//! Trajectory segments (paper §2.1: σ = ((o₀, a₀), …, (o_{k−1}, a_{k−1}))) and the collector that
//! cuts the agent's trajectories into them (seed §3.2: a wrapper around the environment).
//!
//! The reward wrapper ([`super::wrapper`]) reports every transition it steps; the collector
//! groups them per env copy and emits a [`Segment`] every `segment_len` steps of one episode
//! (a partial segment at an episode's end is dropped, so all segments are equally long and
//! Σr̂ compares like with like). A segment keeps the true rewards beside it for the metrics
//! only; teachers read a [`wire::Clip`] made from its observations and actions.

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

    /// `(T, obs_dim + act_dim)`: the reward model's input rows [o_t, a_t].
    pub fn features(&self) -> Vec<f32> {
        let (d, a) = (self.obs_dim, self.act_dim);
        let mut x = Vec::with_capacity(self.len() * (d + a));
        for t in 0..self.len() {
            x.extend_from_slice(&self.obs[t * d..(t + 1) * d]);
            x.extend_from_slice(&self.actions[t * a..(t + 1) * a]);
        }
        x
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

/// Features `(T, obs_dim + act_dim)` of a clip, for the reward model.
pub fn clip_features(clip: &wire::Clip) -> Vec<f32> {
    let mut x = Vec::new();
    for (o, a) in clip.observations.iter().zip(&clip.actions) {
        x.extend(o.iter().chain(a).map(|&v| v as f32));
    }
    x
}

/// Cuts each env copy's stream of transitions into segments.
pub struct SegmentCollector {
    segment_len: usize,
    obs_dim: usize,
    act_dim: usize,
    partial: Vec<Segment>,
}

impl SegmentCollector {
    pub fn new(num_envs: usize, segment_len: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            segment_len,
            obs_dim,
            act_dim,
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
        let full = seg.len() == self.segment_len;
        let out = full.then(|| std::mem::replace(seg, Segment::empty(self.obs_dim, self.act_dim)));
        if tr.done {
            // A segment never crosses an episode boundary; a partial one is dropped.
            self.partial[tr.env_index] = Segment::empty(self.obs_dim, self.act_dim);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tr(env_index: usize, t: usize, done: bool) -> Transition {
        Transition {
            env_index,
            obs: vec![t as f32, 0.0],
            action: vec![t as f32 * 10.0],
            next_obs: vec![t as f32 + 1.0, 0.0],
            true_reward: -(t as f64),
            predicted_reward: 0.0,
            done,
            render: Some(vec![t as f64]),
            next_render: Some(vec![t as f64 + 1.0]),
        }
    }

    #[test]
    fn cuts_every_segment_len_steps_per_copy_and_drops_partials_at_episode_ends() {
        let mut c = SegmentCollector::new(2, 3, 2, 1);
        let mut out = Vec::new();
        for t in 0..7 {
            // Copy 0 runs 7 steps in one episode; copy 1 ends its episode at step 4.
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
        assert!(clip.validate().is_ok(), "{:?}", clip.validate());
        assert_eq!(clip.steps(), 3);
        assert_eq!(clip.observations.len(), 4);
        assert_eq!(clip_features(&clip), s.features());
        assert_eq!(out[2].true_rewards, vec![-3.0, -4.0, -5.0]);
    }
}
