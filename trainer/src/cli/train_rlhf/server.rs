//! `--server`: the labelling server as the preference source (docs/SERVER.md) — its flags,
//! creating (or, with `--resume`, finding) the run there, and pushing the training curves to
//! its index page.

use crate::cli::train::TrainArgs;
use crate::labels::client::ServerClient;
use crate::labels::retry::with_retry;
use crate::labels::server_run::{ServerRun, ServerSourceConfig};
use crate::labels::server_source::{MetricsPusher, ServerSource};
use anyhow::{Context, Result, bail};
use std::path::Path;

/// Connects to the labelling server: creates the run there (or finds the run folder's own with
/// --resume), then starts the source on the folder's query journal.
pub(super) fn connect(
    args: &TrainArgs,
    url: &str,
    out: &Path,
    resume: bool,
    answered: &std::collections::HashSet<u64>,
) -> Result<(ServerSource, u64)> {
    let Some(token) = &args.server.admin_token else {
        bail!("--server needs --admin-token (or RLHF_ADMIN_TOKEN): the server's admin token");
    };
    let client = ServerClient::new(url, token)?;
    let path = ServerRun::path(out);
    let name = args.server.run_name.clone().unwrap_or_else(|| {
        out.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into())
    });
    // What creates the run, here or (by the source) again on a server that lost it.
    let mut new_run = wire::NewRun {
        name: name.clone(),
        env: args.env.clone(),
        config: Some(serde_json::to_value(args)?),
        quota: None,
        completion_code: None,
        // The index page's progress bar measures the labelling against it.
        budget: u32::try_from(args.rlhf.max_queries).ok(),
    };
    let run = if resume {
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!("--resume: no {} (was the run on a server?)", path.display())
        })?;
        let mut run: ServerRun = serde_json::from_str(&text)
            .with_context(|| format!("{}: unreadable", path.display()))?;
        let found = with_retry(&format!("finding run {} at {url}", run.run_id), || {
            client.find_run(run.run_id)
        })?;
        let Some(found) = found else {
            bail!(
                "--resume: the server at {url} has no run {} (is it the same database?)",
                run.run_id
            );
        };
        if found.status != wire::RunStatus::Active {
            // The run was paused or finished when it last stopped: training goes on.
            with_retry(&format!("reopening run {} at {url}", run.run_id), || {
                client.set_run_status(run.run_id, wire::RunStatus::Active)
            })?;
            tracing::info!(
                run_id = run.run_id,
                was = found.status.as_str(),
                "run active again on the labelling server"
            );
        }
        run.server = url.to_string();
        new_run.name = run.name.clone();
        run
    } else {
        let created = with_retry(&format!("creating the run at {url}"), || {
            client.create_run(&new_run)
        })?;
        ServerRun {
            server: url.to_string(),
            run_id: created.id,
            name,
            previous_run_ids: Vec::new(),
        }
    };
    run.save(&path)?;
    tracing::info!(server = url, run_id = run.run_id, name = %run.name, "asking the labelling server");
    let cfg = ServerSourceConfig {
        run,
        run_file: path,
        new_run,
        labels_required: args.server.labels_required,
        clip_seconds: args.server.clip_seconds,
        poll_interval: std::time::Duration::from_secs_f64(args.server.poll_seconds.max(0.01)),
        journal: out.join("queries.jsonl"),
    };
    ServerSource::open(client, cfg, answered)
}

/// Queues a metrics line for the server's index page.
pub(super) fn push_metrics(
    pusher: Option<&MetricsPusher>,
    step: usize,
    line: &serde_json::Map<String, serde_json::Value>,
) {
    if let Some(p) = pusher {
        p.push(
            step as u64,
            line.iter()
                .filter_map(|(k, v)| v.as_f64().map(|x| (k.clone(), x))),
        );
    }
}
