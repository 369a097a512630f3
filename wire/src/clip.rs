//! The Clip: one trajectory segment as a person or a synthetic teacher sees it.
//!
//! A clip is a segment σ = ((o₀, a₀), …, (o_{T-1}, a_{T-1})) of the seed's §2.1 plus the final
//! observation o_T, so it holds T actions and T+1 observations. `render` carries env-specific
//! drawing state (one row per observation) where the observations alone cannot be drawn.
//! [`Clip::validate`] is the one check of a clip: the server runs it on every clip posted to it
//! (`server/src/domain.rs`, `QueryDraft::parse`); the trainer does not run it, and its tests
//! check that the clips it builds pass it (`trainer/src/rlhf/segment.rs`).

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::envs::{EnvEntry, env_entry};

/// The Gymnasium ids a clip may name: the ids of the registry ([`crate::envs::ENVS`]), where
/// each has its renderer and instruction; the teachers know their reward functions.
pub const KNOWN_ENVS: &[&str] = &crate::envs::ids::<{ crate::envs::count(None) }>(None);

/// The longest clip, in steps (actions). The paper's clips are 1–2 seconds long; 1000 steps is
/// a whole Gymnasium episode for most of these tasks.
pub const MAX_STEPS: usize = 1000;

/// The lowest frame rate a clip may ask to be played at: a second a frame (a 1000-step clip
/// then lasts under 17 minutes; below that the page would count in hours, or, at `1e-320`,
/// show "Infinity s").
pub const MIN_FPS: f64 = 1.0;

/// The highest frame rate a clip may ask to be played at: more than a screen shows (Hopper's
/// and Walker2d's Gymnasium rate, 125, is the highest of the envs).
pub const MAX_FPS: f64 = 240.0;

/// Whether `env` is one of [`KNOWN_ENVS`].
pub fn is_known_env(env: &str) -> bool {
    KNOWN_ENVS.contains(&env)
}

/// One trajectory segment: T actions, T+1 observations, optional per-frame render state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Clip {
    /// Gymnasium environment id, one of [`KNOWN_ENVS`].
    pub env: String,
    /// Frames per second the clip is meant to be played at.
    pub fps: f64,
    /// T+1 rows of equal width: o₀ … o_T.
    pub observations: Vec<Vec<f64>>,
    /// T rows of equal width: a₀ … a_{T-1}; 1 ≤ T ≤ [`MAX_STEPS`].
    pub actions: Vec<Vec<f64>>,
    /// Optional env-specific drawing state, one row per observation, rows of equal width.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub render: Option<Vec<Vec<f64>>>,
}

/// Why a clip was refused, naming the offending field as a path (`observations[3][1]`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClipError {
    /// Path of the field, relative to the clip unless [`ClipError::within`] prefixed it.
    pub field: String,
    /// What is wrong with it, in words a client can act on.
    pub reason: String,
}

impl ClipError {
    fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Prefix the field path, e.g. `within("queries[2].left")` gives `queries[2].left.fps`.
    pub fn within(mut self, prefix: &str) -> Self {
        self.field = if self.field.starts_with('[') {
            format!("{prefix}{}", self.field)
        } else {
            format!("{prefix}.{}", self.field)
        };
        self
    }
}

impl fmt::Display for ClipError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.reason)
    }
}

impl std::error::Error for ClipError {}

impl Clip {
    /// The number of steps T (actions) in the clip.
    pub fn steps(&self) -> usize {
        self.actions.len()
    }

    /// Check the clip: a known env id, [`MIN_FPS`] ≤ fps ≤ [`MAX_FPS`], 1 ≤ T ≤
    /// [`MAX_STEPS`], T+1 observations, rows of the env's widths ([`EnvEntry`]: observation,
    /// action and render widths; render rows only for an env that has them), and only finite
    /// numbers.
    pub fn validate(&self) -> Result<(), ClipError> {
        let Some(entry) = env_entry(&self.env) else {
            return Err(ClipError::new(
                "env",
                format!(
                    "unknown environment id {:?}; known ids are {}",
                    self.env,
                    KNOWN_ENVS.join(", ")
                ),
            ));
        };
        if !(MIN_FPS..=MAX_FPS).contains(&self.fps) {
            return Err(ClipError::new(
                "fps",
                format!("must be a number of frames per second from {MIN_FPS} to {MAX_FPS}"),
            ));
        }
        let steps = self.actions.len();
        if !(1..=MAX_STEPS).contains(&steps) {
            return Err(ClipError::new(
                "actions",
                format!("must have between 1 and {MAX_STEPS} rows (one per step), got {steps}"),
            ));
        }
        if self.observations.len() != steps + 1 {
            return Err(ClipError::new(
                "observations",
                format!(
                    "must have one more row than actions ({}), got {}",
                    steps + 1,
                    self.observations.len()
                ),
            ));
        }
        check_matrix(entry, "observations", &self.observations, entry.obs_width)?;
        check_matrix(entry, "actions", &self.actions, entry.act_width)?;
        if let Some(render) = &self.render {
            let Some(width) = entry.render_width else {
                return Err(ClipError::new(
                    "render",
                    format!(
                        "{} clips have no render rows: the labelling page draws them from \
                         their observations",
                        entry.id
                    ),
                ));
            };
            if render.len() != self.observations.len() {
                return Err(ClipError::new(
                    "render",
                    format!(
                        "must have one row per observation ({}), got {}",
                        self.observations.len(),
                        render.len()
                    ),
                ));
            }
            check_matrix(entry, "render", render, width)?;
        }
        Ok(())
    }
}

/// Rows of `width` values each (the widths of `env`'s clips), holding only finite numbers.
fn check_matrix(
    env: &EnvEntry,
    field: &str,
    rows: &[Vec<f64>],
    width: usize,
) -> Result<(), ClipError> {
    for (i, row) in rows.iter().enumerate() {
        if row.len() != width {
            return Err(ClipError::new(
                format!("{field}[{i}]"),
                format!(
                    "has {} values, but each row of a {} clip's {field} has {width}",
                    row.len(),
                    env.id
                ),
            ));
        }
        if let Some(j) = row.iter().position(|x| !x.is_finite()) {
            return Err(ClipError::new(
                format!("{field}[{i}][{j}]"),
                "must be a finite number",
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A valid Pendulum-v1 clip of `steps` steps.
    fn pendulum(steps: usize) -> Clip {
        Clip {
            env: "Pendulum-v1".into(),
            fps: 30.0,
            observations: vec![vec![1.0, 0.0, 0.1]; steps + 1],
            actions: vec![vec![0.5]; steps],
            render: None,
        }
    }

    fn field_of(clip: &Clip) -> String {
        clip.validate().expect_err("clip should be refused").field
    }

    /// A valid clip of `env` of `steps` steps, with render rows if it has them.
    fn of(env: &EnvEntry, steps: usize) -> Clip {
        Clip {
            env: env.id.into(),
            fps: 30.0,
            observations: vec![vec![0.5; env.obs_width]; steps + 1],
            actions: vec![vec![0.5; env.act_width]; steps],
            render: env.render_width.map(|w| vec![vec![0.5; w]; steps + 1]),
        }
    }

    #[test]
    fn a_well_formed_clip_passes() {
        assert_eq!(pendulum(1).validate(), Ok(()));
        assert_eq!(pendulum(MAX_STEPS).validate(), Ok(()));
    }

    #[test]
    fn every_known_env_is_accepted_and_others_are_not() {
        for env in crate::envs::ENVS {
            assert_eq!(of(env, 2).validate(), Ok(()), "{}", env.id);
        }
        for env in ["CartPole-v1", "pendulum-v1", "Hopper-v4", ""] {
            let clip = Clip {
                env: env.into(),
                ..pendulum(2)
            };
            assert_eq!(field_of(&clip), "env");
        }
    }

    #[test]
    fn fps_is_from_one_to_240() {
        for fps in [
            0.0,
            1e-320,
            0.999,
            -1.0,
            f64::NAN,
            f64::INFINITY,
            240.001,
            1000.0,
        ] {
            let clip = Clip { fps, ..pendulum(2) };
            assert_eq!(field_of(&clip), "fps", "{fps}");
        }
        for fps in [MIN_FPS, 14.86, 125.0, MAX_FPS] {
            let clip = Clip { fps, ..pendulum(2) };
            assert_eq!(clip.validate(), Ok(()), "{fps}");
        }
    }

    #[test]
    fn steps_are_bounded() {
        assert_eq!(field_of(&pendulum(0)), "actions");
        assert_eq!(field_of(&pendulum(MAX_STEPS + 1)), "actions");
    }

    #[test]
    fn observations_need_one_more_row_than_actions() {
        let mut clip = pendulum(5);
        clip.observations.pop();
        assert_eq!(field_of(&clip), "observations");
        let mut clip = pendulum(5);
        clip.observations.push(vec![0.0; 3]);
        assert_eq!(field_of(&clip), "observations");
    }

    #[test]
    fn rows_must_have_a_consistent_width() {
        let mut clip = pendulum(5);
        clip.observations[3] = vec![1.0, 2.0];
        assert_eq!(field_of(&clip), "observations[3]");
        let mut clip = pendulum(5);
        clip.actions[4] = vec![1.0, 2.0];
        assert_eq!(field_of(&clip), "actions[4]");
        let mut clip = pendulum(5);
        clip.actions = vec![vec![]; 5];
        assert_eq!(field_of(&clip), "actions[0]");
    }

    #[test]
    fn rows_have_the_widths_of_the_env() {
        // Consistent, but not Pendulum's: 100,000 values an observation, 2 an action.
        let mut clip = pendulum(2);
        clip.observations = vec![vec![0.0; 100_000]; 3];
        let err = clip.validate().expect_err("too wide");
        assert_eq!(err.field, "observations[0]");
        assert_eq!(
            err.reason,
            "has 100000 values, but each row of a Pendulum-v1 clip's observations has 3"
        );
        let mut clip = pendulum(2);
        clip.actions = vec![vec![0.0; 2]; 2];
        assert_eq!(field_of(&clip), "actions[0]");
        for env in crate::envs::ENVS {
            let mut clip = of(env, 3);
            clip.observations[1].push(0.0);
            assert_eq!(field_of(&clip), "observations[1]", "{}", env.id);
            let mut clip = of(env, 3);
            clip.actions[2].pop();
            assert_eq!(field_of(&clip), "actions[2]", "{}", env.id);
            if let Some(render) = of(env, 3).render {
                let mut clip = of(env, 3);
                let mut wide = render.clone();
                wide[3].push(0.0);
                clip.render = Some(wide);
                assert_eq!(field_of(&clip), "render[3]", "{}", env.id);
            }
        }
    }

    #[test]
    fn only_an_env_with_render_rows_takes_them() {
        let mut clip = pendulum(2);
        clip.render = Some(vec![vec![0.0, 1.0]; 3]);
        let err = clip.validate().expect_err("Pendulum has no render rows");
        assert_eq!(err.field, "render");
        assert!(
            err.reason
                .starts_with("Pendulum-v1 clips have no render rows"),
            "{}",
            err.reason
        );
        let hopper = crate::envs::env_entry("Hopper-v5").expect("registered");
        let mut clip = of(hopper, 2);
        clip.render = Some(vec![vec![0.0; 9]; 3]);
        assert_eq!(field_of(&clip), "render[0]");
    }

    #[test]
    fn numbers_must_be_finite() {
        let mut clip = pendulum(5);
        clip.observations[2][1] = f64::NAN;
        assert_eq!(field_of(&clip), "observations[2][1]");
        let mut clip = pendulum(5);
        clip.actions[0][0] = f64::NEG_INFINITY;
        assert_eq!(field_of(&clip), "actions[0][0]");
        let ip = crate::envs::env_entry("InvertedPendulum-v5").expect("registered");
        let mut clip = of(ip, 2);
        if let Some(render) = clip.render.as_mut() {
            render[1][4] = f64::INFINITY;
        }
        assert_eq!(field_of(&clip), "render[1][4]");
    }

    #[test]
    fn render_needs_one_row_per_observation() {
        let ip = crate::envs::env_entry("InvertedPendulum-v5").expect("registered");
        let mut clip = of(ip, 2);
        clip.render = Some(vec![vec![0.0; 17]; 2]);
        assert_eq!(field_of(&clip), "render");
    }

    #[test]
    fn errors_can_be_placed_within_a_request() {
        let mut clip = pendulum(2);
        clip.fps = 0.0;
        let err = clip
            .validate()
            .expect_err("bad fps")
            .within("queries[1].left");
        assert_eq!(err.field, "queries[1].left.fps");
        assert!(err.to_string().starts_with("queries[1].left.fps: "));
    }

    #[test]
    fn render_is_optional_in_json() {
        let json =
            r#"{"env":"Pendulum-v1","fps":30,"observations":[[1,0,0],[1,0,0]],"actions":[[0]]}"#;
        let clip: Clip = serde_json::from_str(json).expect("parses");
        assert_eq!(clip.render, None);
        assert_eq!(clip.validate(), Ok(()));
        let back = serde_json::to_string(&clip).expect("serialises");
        assert!(!back.contains("render"));
    }
}
