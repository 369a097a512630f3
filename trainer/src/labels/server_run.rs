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
    /// Time between polls of the answers.
    pub poll_interval: Duration,
    /// The journal of asked queries (`queries.jsonl` in the run folder).
    pub journal: PathBuf,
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
