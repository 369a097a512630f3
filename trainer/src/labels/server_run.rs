//! Which run on which server a trainer talks to: the run folder's `server.json` ([`ServerRun`])
//! and the rest of what [`super::server_source::ServerSource`] needs to reach it
//! ([`ServerSourceConfig`]). The source reads them; its worker rewrites `server.json` when the
//! server lost the run and it is created again.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Duration;
use wire::NewRun;

/// How the source talks to its run on the server.
#[derive(Clone, Debug)]
pub struct ServerSourceConfig {
    /// Which run on which server; rewritten to `run_file` when the run is created again.
    pub run: ServerRun,
    /// The run folder's `server.json`.
    pub run_file: PathBuf,
    /// The run as created (name, env, config): what creates it again on a server that lost it.
    pub new_run: NewRun,
    /// Labels each query needs from different labellers (1–9).
    pub labels_required: u8,
    /// A posted clip plays for at least this long on the labelling page ([`for_people`]).
    pub clip_seconds: f64,
    /// Time between polls of the answers.
    pub poll_interval: Duration,
    /// The journal of asked queries (`queries.jsonl` in the run folder).
    pub journal: PathBuf,
}

/// `clip` as posted for people to judge: slowed down, if need be, to play for at least
/// `seconds` on the labelling page (`--clip-seconds`), which plays `observations.len()`
/// frames at `fps`. A clip that lasts that long in real time keeps its own fps, and 0 keeps
/// every clip's. Only the playback rate changes: the steps, and so what the reward model
/// learns from, are the trainer's segments as they are. The server takes no rate below
/// [`wire::MIN_FPS`] (a frame a second), so a clip of few frames asked to last longer plays
/// at that rate, as long as it lasts then.
pub fn for_people(clip: &wire::Clip, seconds: f64) -> wire::Clip {
    let frames = clip.observations.len() as f64;
    let mut slowed = clip.clone();
    if seconds > 0.0 && frames / clip.fps < seconds {
        slowed.fps = (frames / seconds).max(wire::MIN_FPS);
    }
    slowed
}

/// What a run folder's `server.json` holds: which run on which server it is.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ServerRun {
    pub server: String,
    pub run_id: i64,
    pub name: String,
    /// Earlier ids of this run, oldest first: runs the server lost (a fresh database), each
    /// created again under the next id. Their answers are in `preferences.jsonl`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub previous_run_ids: Vec<i64>,
}

impl ServerRun {
    pub fn path(out: &Path) -> PathBuf {
        out.join("server.json")
    }

    /// Writes `path` whole or not at all (a temporary file renamed over it).
    pub fn save(&self, path: &Path) -> Result<()> {
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(self)?)
            .with_context(|| format!("{}: cannot write", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot write", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(steps: usize, fps: f64) -> wire::Clip {
        wire::Clip {
            env: "Pendulum-v1".into(),
            fps,
            observations: vec![vec![1.0, 0.0, 0.0]; steps + 1],
            actions: vec![vec![0.0]; steps],
            render: None,
        }
    }

    #[test]
    fn a_short_clip_is_slowed_to_last_the_seconds_and_nothing_else_changes() {
        // Pendulum's 25 steps (26 frames) at 30 fps last 0.87 s: 1.75 s at 14.86 fps.
        let pendulum = clip(25, 30.0);
        let posted = for_people(&pendulum, 1.75);
        assert!((posted.fps - 26.0 / 1.75).abs() < 1e-12, "{}", posted.fps);
        assert!((posted.observations.len() as f64 / posted.fps - 1.75).abs() < 1e-12);
        assert_eq!(
            wire::Clip {
                fps: 30.0,
                ..posted
            },
            pendulum
        );
        // Hopper's 25 steps at 125 fps (0.2 s) likewise.
        assert!((for_people(&clip(25, 125.0), 1.75).fps - 26.0 / 1.75).abs() < 1e-12);
    }

    #[test]
    fn a_clip_long_enough_in_real_time_and_zero_seconds_keep_their_fps() {
        assert_eq!(for_people(&clip(90, 30.0), 1.75).fps, 30.0);
        assert_eq!(for_people(&clip(25, 30.0), 0.0).fps, 30.0);
    }

    #[test]
    fn a_clip_is_never_slowed_below_the_servers_lowest_rate() {
        // 2 frames for 10 s would be 0.2 fps: the server refuses that; 1 fps, 2 s, it takes.
        let posted = for_people(&clip(1, 30.0), 10.0);
        assert_eq!(posted.fps, wire::MIN_FPS);
        assert_eq!(posted.validate(), Ok(()));
    }
}
