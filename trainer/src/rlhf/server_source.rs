//! The labelling server as a [`PreferenceSource`] (issue 5; DESIGN's HTTP branch): queries are
//! posted to `POST /api/v1/runs/{id}/queries`, people or bots answer them in the browser or by
//! API, and answers come back from `GET /api/v1/runs/{id}/preferences?after=<cursor>` with μ
//! already aggregated over the labels.
//!
//! The loop never waits on the network: [`ServerSource::ask`] writes the queries to the run
//! folder's journal (`queries.jsonl`) and hands them to a worker thread, which posts them,
//! polls the answers and pushes the trainer's metrics. When the server is down or slow the
//! worker retries with backoff and keeps every pair: a pair leaves the outbox only once the
//! server has acknowledged it, and a retried post creates nothing twice (the `client_id` of
//! query `n` is `q<n>`, unique in the run). The journal lets a resumed trainer re-post and
//! adopt the queries that were still unanswered when it stopped.

use super::source::{Answered, PreferenceSource, Query};
use anyhow::{Context, Result, bail};
use reqwest::StatusCode;
use reqwest::blocking::{Client, RequestBuilder};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use wire::{MetricPoint, NewMetrics, NewQueries, NewQuery, NewRun, PreferencesPage, QueryIds, Run};

/// Why a call to the server did not succeed.
#[derive(Debug)]
pub enum CallError {
    /// Not reached, timed out, or a 5xx: worth retrying.
    Unavailable(String),
    /// The server understood and said no (4xx): retrying would not help.
    Refused { status: StatusCode, body: String },
}

impl std::fmt::Display for CallError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CallError::Unavailable(why) => write!(f, "unavailable: {why}"),
            CallError::Refused { status, body } => write!(f, "refused ({status}): {body}"),
        }
    }
}

/// The admin side of the labelling API, blocking (the trainer is plain threads).
#[derive(Clone, Debug)]
pub struct ServerClient {
    http: Client,
    base: String,
    token: String,
}

impl ServerClient {
    pub fn new(base: &str, admin_token: &str) -> Result<Self> {
        let http = Client::builder()
            .connect_timeout(Duration::from_secs(2))
            .timeout(Duration::from_secs(20))
            .build()?;
        Ok(Self {
            http,
            base: base.trim_end_matches('/').to_string(),
            token: admin_token.to_string(),
        })
    }

    pub fn base(&self) -> &str {
        &self.base
    }

    fn call<T: DeserializeOwned>(&self, req: RequestBuilder) -> Result<T, CallError> {
        let resp = req
            .bearer_auth(&self.token)
            .send()
            .map_err(|e| CallError::Unavailable(e.to_string()))?;
        let status = resp.status();
        if status.is_server_error() {
            return Err(CallError::Unavailable(format!("server error {status}")));
        }
        if !status.is_success() {
            let body = resp.text().unwrap_or_default();
            return Err(CallError::Refused { status, body });
        }
        resp.json()
            .map_err(|e| CallError::Unavailable(format!("unexpected body: {e}")))
    }

    /// `POST /api/v1/runs`.
    pub fn create_run(&self, run: &NewRun) -> Result<Run, CallError> {
        self.call(
            self.http
                .post(format!("{}/api/v1/runs", self.base))
                .json(run),
        )
    }

    /// `GET /api/v1/runs`: the run with this id, if the server has it.
    pub fn find_run(&self, id: i64) -> Result<Option<Run>, CallError> {
        let list: wire::RunList = self.call(self.http.get(format!("{}/api/v1/runs", self.base)))?;
        Ok(list.runs.into_iter().find(|r| r.id == id))
    }

    /// `POST /api/v1/runs/{run_id}/queries` (idempotent by `client_id`).
    pub fn post_queries(&self, run_id: i64, body: &NewQueries) -> Result<QueryIds, CallError> {
        self.call(
            self.http
                .post(format!("{}/api/v1/runs/{run_id}/queries", self.base))
                .json(body),
        )
    }

    /// `GET /api/v1/runs/{run_id}/preferences?after=&limit=`.
    pub fn preferences(
        &self,
        run_id: i64,
        after: i64,
        limit: usize,
    ) -> Result<PreferencesPage, CallError> {
        self.call(self.http.get(format!(
            "{}/api/v1/runs/{run_id}/preferences?after={after}&limit={limit}",
            self.base
        )))
    }

    /// `POST /api/v1/runs/{run_id}/metrics` (an upsert per step and name).
    pub fn post_metrics(&self, run_id: i64, body: &NewMetrics) -> Result<(), CallError> {
        self.call::<serde_json::Value>(
            self.http
                .post(format!("{}/api/v1/runs/{run_id}/metrics", self.base))
                .json(body),
        )
        .map(|_| ())
    }
}

/// Calls `f` until it does not fail with [`CallError::Unavailable`], sleeping with
/// exponential backoff (0.1 s doubling to 5 s) and logging what it waits for. A refusal is
/// returned as an error naming `what`; `--admin-token` is named when the token was refused.
pub fn with_retry<T>(what: &str, mut f: impl FnMut() -> Result<T, CallError>) -> Result<T> {
    let mut backoff = Duration::from_millis(100);
    let mut attempts = 0;
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(CallError::Unavailable(why)) => {
                attempts += 1;
                if attempts == 1 || attempts % 5 == 0 {
                    tracing::warn!(%why, attempts, retry_in = ?backoff, "waiting for the labelling server: {what}");
                }
                std::thread::sleep(backoff);
                backoff = (backoff * 2).min(MAX_BACKOFF);
            }
            Err(CallError::Refused { status, body })
                if status == StatusCode::UNAUTHORIZED || status == StatusCode::FORBIDDEN =>
            {
                bail!("--admin-token: the server refused it while {what} ({status}): {body}")
            }
            Err(e) => bail!("{what}: the server {e}"),
        }
    }
}

const MAX_BACKOFF: Duration = Duration::from_secs(5);
/// Most queries per post, and most bytes of clips per post (the server's default body limit is
/// 4 MiB).
const POST_MAX_QUERIES: usize = 100;
const POST_MAX_BYTES: usize = 1 << 20;
/// Preferences per page when polling.
const PAGE: usize = 500;
/// Metric points kept for the server at most (older ones are dropped when it is away long).
const METRICS_KEPT: usize = 10_000;
/// On drop: how long the worker may still try to deliver metrics.
const FINAL_FLUSH: Duration = Duration::from_secs(5);

/// How the source talks to its run on the server.
#[derive(Clone, Debug)]
pub struct ServerSourceConfig {
    pub run_id: i64,
    /// Labels each query needs from different labellers (1–9).
    pub labels_required: u8,
    /// Time between polls of the answers.
    pub poll_interval: Duration,
    /// The journal of asked queries (`queries.jsonl` in the run folder).
    pub journal: PathBuf,
}

/// One line of the journal: a query as asked.
#[derive(Debug, Serialize, Deserialize)]
struct JournalEntry {
    id: u64,
    client_id: String,
    left: wire::Clip,
    right: wire::Clip,
}

fn client_id(id: u64) -> String {
    format!("q{id}")
}

/// What the loop and the worker share.
#[derive(Default)]
struct State {
    /// Asked, not yet acknowledged by the server (in asking order).
    outbox: VecDeque<Query>,
    /// Acknowledged, not yet answered, by `client_id`.
    posted: HashMap<String, Query>,
    answered: Vec<Answered>,
    metrics: VecDeque<MetricPoint>,
    metrics_dropped: usize,
    /// What the worker is waiting for, if anything.
    status: Option<String>,
    /// A refusal (4xx) the loop must hear about.
    fatal: Option<String>,
    stop: bool,
    /// Answers for queries this source did not ask (e.g. another run's trainer). Counted only.
    unknown_answers: usize,
}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().expect("the server worker panicked")
    }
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
    /// Starts the worker for `cfg.run_id`. The journal is read first: its queries whose ids are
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
            bail!("the labelling server refused a request: {why}");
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

/// The thread that talks to the server.
struct Worker {
    client: ServerClient,
    cfg: ServerSourceConfig,
    shared: Arc<Shared>,
    cursor: i64,
    metrics_refused: bool,
}

impl Worker {
    fn new(client: ServerClient, cfg: ServerSourceConfig, shared: Arc<Shared>) -> Self {
        Self {
            client,
            cfg,
            shared,
            cursor: 0,
            metrics_refused: false,
        }
    }

    fn run(mut self) {
        let mut backoff = Duration::from_millis(100);
        let mut stopping_since: Option<Instant> = None;
        loop {
            let stop = self.shared.lock().stop;
            if stop {
                stopping_since.get_or_insert_with(Instant::now);
            }
            let result = if stop {
                // Last round: deliver the metrics; queries left unposted stay in the journal.
                self.push_metrics()
            } else {
                self.post_queries()
                    .and_then(|()| self.poll_answers())
                    .and_then(|()| self.push_metrics())
            };
            match result {
                Ok(()) => {
                    backoff = Duration::from_millis(100);
                    self.shared.lock().status = None;
                    if stop {
                        return;
                    }
                }
                Err(CallError::Unavailable(why)) => {
                    if stopping_since.is_some_and(|t| t.elapsed() > FINAL_FLUSH) {
                        return;
                    }
                    let mut s = self.shared.lock();
                    let kept = s.outbox.len() + s.posted.len();
                    let msg = format!(
                        "the labelling server at {} is unavailable ({why}); {kept} queries kept, retrying in {:.1} s",
                        self.client.base(),
                        backoff.as_secs_f64()
                    );
                    if s.status.is_none() {
                        tracing::warn!("{msg}");
                    }
                    s.status = Some(msg);
                    let _ = self.shared.wake.wait_timeout(s, backoff);
                    backoff = (backoff * 2).min(MAX_BACKOFF);
                    continue;
                }
                Err(e @ CallError::Refused { .. }) => {
                    tracing::error!(%e, "the labelling server refused a request");
                    let mut s = self.shared.lock();
                    s.fatal = Some(e.to_string());
                    if stop {
                        return;
                    }
                    // The loop hears of it at its next poll; stop posting until then.
                    let _ = self.shared.wake.wait_timeout(s, MAX_BACKOFF);
                    continue;
                }
            }
            let s = self.shared.lock();
            if s.outbox.is_empty() && !s.stop {
                let _ = self.shared.wake.wait_timeout(s, self.cfg.poll_interval);
            }
        }
    }

    /// Posts the outbox in bounded batches; a batch leaves it once acknowledged.
    fn post_queries(&mut self) -> Result<(), CallError> {
        loop {
            let batch: Vec<Query> = {
                let s = self.shared.lock();
                let mut bytes = 0;
                s.outbox
                    .iter()
                    .take(POST_MAX_QUERIES)
                    .take_while(|q| {
                        bytes += clip_bytes(&q.left) + clip_bytes(&q.right);
                        bytes <= POST_MAX_BYTES
                    })
                    .cloned()
                    .collect()
            };
            let batch = match batch.is_empty() {
                // One very large query still goes alone (the server's limit is larger).
                true => match self.shared.lock().outbox.front() {
                    Some(q) => vec![q.clone()],
                    None => return Ok(()),
                },
                false => batch,
            };
            let body = NewQueries {
                queries: batch
                    .iter()
                    .map(|q| NewQuery {
                        client_id: client_id(q.id),
                        left: q.left.clone(),
                        right: q.right.clone(),
                        labels_required: Some(self.cfg.labels_required),
                        priority: None,
                    })
                    .collect(),
            };
            self.client.post_queries(self.cfg.run_id, &body)?;
            let mut s = self.shared.lock();
            for q in s.outbox.drain(..batch.len()).collect::<Vec<_>>() {
                s.posted.insert(client_id(q.id), q);
            }
        }
    }

    /// Reads every preference completed since the cursor.
    fn poll_answers(&mut self) -> Result<(), CallError> {
        loop {
            let page = self
                .client
                .preferences(self.cfg.run_id, self.cursor, PAGE)?;
            let n = page.preferences.len();
            let mut s = self.shared.lock();
            for p in page.preferences {
                match s.posted.remove(&p.client_id) {
                    Some(query) => s.answered.push(Answered {
                        query,
                        counts: p.counts,
                        mu: p.mu,
                    }),
                    None => s.unknown_answers += 1,
                }
            }
            self.cursor = page.next_cursor;
            if n < PAGE {
                return Ok(());
            }
        }
    }

    fn push_metrics(&mut self) -> Result<(), CallError> {
        loop {
            let points: Vec<MetricPoint> = {
                let s = self.shared.lock();
                s.metrics.iter().take(1000).cloned().collect()
            };
            if points.is_empty() {
                return Ok(());
            }
            let n = points.len();
            match self
                .client
                .post_metrics(self.cfg.run_id, &NewMetrics { points })
            {
                Ok(()) => {}
                // A server without the metrics endpoint, or one that refuses a point: metrics
                // are for people watching, so say so once and drop them rather than stop.
                Err(CallError::Refused { status, body }) => {
                    if !self.metrics_refused {
                        tracing::warn!(%status, %body, "the server refused the metrics; dropping them (said once)");
                        self.metrics_refused = true;
                    }
                }
                Err(e) => return Err(e),
            }
            self.shared.lock().metrics.drain(..n);
        }
    }
}

/// Roughly the JSON size of a clip.
fn clip_bytes(c: &wire::Clip) -> usize {
    let rows = |r: &[Vec<f64>]| r.iter().map(|x| x.len()).sum::<usize>();
    64 + 12 * (rows(&c.observations) + rows(&c.actions) + c.render.as_deref().map_or(0, rows))
}

/// What a run folder's `server.json` holds: which run on which server it is.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ServerRun {
    pub server: String,
    pub run_id: i64,
    pub name: String,
}

impl ServerRun {
    pub fn path(out: &Path) -> PathBuf {
        out.join("server.json")
    }
}
