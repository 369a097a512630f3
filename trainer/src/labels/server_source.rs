//! The labelling server as a [`PreferenceSource`] (docs/PIPELINE.md, "The trainer against any
//! server"): queries are posted to `POST /api/v1/runs/{id}/queries`, people or bots answer them
//! in the browser or by API, and answers come back from
//! `GET /api/v1/runs/{id}/preferences?after=<cursor>` with μ already aggregated over the labels.
//!
//! The loop never waits on the network: [`ServerSource::ask`] writes the queries to the run
//! folder's journal (`queries.jsonl`) and hands them to a worker thread
//! ([`super::server_worker`]), which posts them, polls the answers and pushes the trainer's
//! metrics over a [`ServerClient`]. When the server is down or slow the worker retries with
//! backoff and keeps every pair: a pair leaves the outbox only once the server has
//! acknowledged it, and a retried post creates nothing twice (the `client_id` of query `n` is
//! `q<n>`, unique in the run). When the server has lost the run (a fresh database), the worker
//! creates it again and re-posts every pair still unanswered. The journal lets a resumed
//! trainer re-post and adopt the queries that were still unanswered when it stopped.

use super::client::ServerClient;
use super::server_run::ServerSourceConfig;
use super::server_worker::{Shared, State, Worker, client_id};
use super::source::{Answered, PreferenceSource, Query};
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::io::{BufRead, Write};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use wire::MetricPoint;

/// Metric points kept for the server at most (older ones are dropped when it is away long).
const METRICS_KEPT: usize = 10_000;

/// One line of the journal: a query as asked.
#[derive(Debug, Serialize, Deserialize)]
struct JournalEntry {
    id: u64,
    client_id: String,
    left: wire::Clip,
    right: wire::Clip,
}

/// Pushes the trainer's metrics to the run's page on the server (through the source's worker).
#[derive(Clone)]
pub struct MetricsPusher {
    shared: Arc<Shared>,
}

impl MetricsPusher {
    /// Queues one point; non-finite values are left out (JSON has no NaN).
    pub fn push(&self, step: u64, values: impl IntoIterator<Item = (String, f64)>) {
        let values: BTreeMap<String, f64> = values
            .into_iter()
            .filter(|(_, v)| v.is_finite())
            .take(wire::MAX_METRICS_PER_POINT)
            .collect();
        let mut s = self.shared.lock();
        s.metrics.push_back(MetricPoint { step, values });
        while s.metrics.len() > METRICS_KEPT {
            s.metrics.pop_front();
            s.metrics_dropped += 1;
        }
        self.shared.wake.notify_one();
    }
}

/// The labelling server as the loop's preference source.
pub struct ServerSource {
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
    journal: std::io::BufWriter<std::fs::File>,
}

impl ServerSource {
    /// Starts the worker for `cfg.run`. The journal is read first: its queries whose ids are
    /// not in `answered` are re-posted (idempotent) and adopted as pending. Returns the source
    /// and the largest query id in the journal (0 when empty), from which the loop must continue
    /// counting.
    pub fn open(
        client: ServerClient,
        cfg: ServerSourceConfig,
        answered: &HashSet<u64>,
    ) -> Result<(Self, u64)> {
        let mut state = State::default();
        let mut max_id = 0;
        if cfg.journal.exists() {
            let file = std::fs::File::open(&cfg.journal)
                .with_context(|| format!("{}: cannot open", cfg.journal.display()))?;
            for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
                let line = line?;
                let Ok(e) = serde_json::from_str::<JournalEntry>(&line) else {
                    // A line cut short by a crash mid-write is the only one that may be bad.
                    tracing::warn!(line = i + 1, file = %cfg.journal.display(), "skipping an unreadable journal line");
                    continue;
                };
                max_id = max_id.max(e.id);
                if !answered.contains(&e.id) {
                    state.outbox.push_back(Query {
                        id: e.id,
                        left: e.left,
                        right: e.right,
                    });
                }
            }
        }
        if !state.outbox.is_empty() {
            tracing::info!(
                pending = state.outbox.len(),
                "re-posting the unanswered queries of the journal"
            );
        }
        let journal = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&cfg.journal)
            .with_context(|| format!("{}: cannot write", cfg.journal.display()))?;
        let shared = Arc::new(Shared {
            state: Mutex::new(state),
            wake: Condvar::new(),
            done: Condvar::new(),
        });
        let worker = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("server-source".into())
                .spawn(move || Worker::new(client, cfg, shared).run())?
        };
        Ok((
            Self {
                shared,
                worker: Some(worker),
                journal: std::io::BufWriter::new(journal),
            },
            max_id,
        ))
    }

    /// A handle for pushing metrics to the run's page.
    pub fn metrics(&self) -> MetricsPusher {
        MetricsPusher {
            shared: self.shared.clone(),
        }
    }

    /// A handle that finishes the run at the end of training.
    pub fn closer(&self) -> RunCloser {
        RunCloser {
            shared: self.shared.clone(),
        }
    }
}

/// Ends the run on the server when training is over ([`RunCloser::finish`]).
pub struct RunCloser {
    shared: Arc<Shared>,
}

impl RunCloser {
    /// Stops asking and finishes the run on the server (the worker's `finish_run`: pause,
    /// let the labellers answer the pairs they have on screen, mark it finished, read every
    /// answer); returns every answer that arrived and the loop has not polled. Blocks until
    /// then, calling `on_wait` with what it waits for every few seconds. The loop must not
    /// ask again afterwards (the server refuses queries to a finished run).
    pub fn finish(&self, mut on_wait: impl FnMut(&str)) -> Result<Vec<Answered>> {
        let mut s = self.shared.lock();
        s.finish = true;
        s.outbox.clear();
        self.shared.wake.notify_all();
        let mut said: Option<String> = None;
        while !s.finished {
            if let Some(status) = s.status.clone()
                && said.as_ref() != Some(&status)
            {
                on_wait(&status);
                said = Some(status);
            }
            s = self
                .shared
                .done
                .wait_timeout(s, std::time::Duration::from_millis(200))
                .expect("the server worker panicked")
                .0;
        }
        if let Some(why) = s.fatal.take() {
            bail!("finishing the run: {why}");
        }
        Ok(std::mem::take(&mut s.answered))
    }
}

impl PreferenceSource for ServerSource {
    fn ask(&mut self, queries: Vec<Query>) -> Result<()> {
        for q in &queries {
            let e = JournalEntry {
                id: q.id,
                client_id: client_id(q.id),
                left: q.left.clone(),
                right: q.right.clone(),
            };
            serde_json::to_writer(&mut self.journal, &e)?;
            self.journal.write_all(b"\n")?;
        }
        self.journal.flush()?;
        let mut s = self.shared.lock();
        s.outbox.extend(queries);
        self.shared.wake.notify_one();
        Ok(())
    }

    fn poll(&mut self) -> Result<Vec<Answered>> {
        let mut s = self.shared.lock();
        if let Some(why) = s.fatal.take() {
            bail!("{why}");
        }
        Ok(std::mem::take(&mut s.answered))
    }

    fn pending(&self) -> usize {
        let s = self.shared.lock();
        s.outbox.len() + s.posted.len()
    }

    fn status(&self) -> Option<String> {
        self.shared.lock().status.clone()
    }
}

impl Drop for ServerSource {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.wake.notify_one();
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}
