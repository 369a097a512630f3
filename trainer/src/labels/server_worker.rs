//! The thread behind [`super::server_source::ServerSource`]: it posts the outbox, polls the
//! answers since its cursor and pushes the metrics, round after round, over a
//! [`ServerClient`]. What it shares with the loop is [`Shared`], defined here; the source
//! holds the other end. What it does when a call fails ([`CallError`]):
//!
//! - **unavailable** (down, timed out, 5xx): waits with [`Backoff`] (0.1 s doubling to 5 s) and
//!   tries the round again; every pair is kept;
//! - **the run is gone** (the server restarted on a fresh database): creates the run again
//!   (same name, env and config), records the new id in `server.json`, and re-posts every
//!   query not yet answered; the answers already received stay with the loop;
//! - **refused** (4xx) or **another protocol** (a 2xx that is not the API's JSON): tells the
//!   loop, which stops the run with the message.
//!
//! At the end of training ([`super::server_source::RunCloser`]) it finishes the run
//! ([`Worker::finish_run`]): it posts nothing more, pauses the run (the server leases none of
//! its queries), keeps reading answers while any labeller still holds a live lease on one
//! (people finish the pair on their screen; a lease is never renewed while paused, so this
//! ends within the server's lease time), marks the run `finished` and reads the answers a
//! last time. The server orders the status change with the answers, so every answer it
//! accepted is read, and any later one is refused (409 `run_finished`, which the labelling
//! page shows as "this run is finished — thank you").

use super::client::{CallError, ServerClient};
use super::retry::{Backoff, MAX_BACKOFF};
use super::server_run::{ServerSourceConfig, for_people};
use super::source::{Answered, Query};
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use wire::{MetricPoint, NewMetrics, NewQueries, NewQuery, RunStatus};

/// Most queries per post, and most bytes of clips per post (the server's default body limit is
/// 4 MiB).
const POST_MAX_QUERIES: usize = 100;
const POST_MAX_BYTES: usize = 1 << 20;
/// Preferences per page when polling.
const PAGE: usize = 500;
/// On drop: how long the worker may still try to deliver metrics.
const FINAL_FLUSH: Duration = Duration::from_secs(5);

/// The `client_id` of query `id` on the server: `q<id>`, unique in the run.
pub(super) fn client_id(id: u64) -> String {
    format!("q{id}")
}

/// What the loop and the worker share.
#[derive(Default)]
pub(super) struct State {
    /// Asked, not yet acknowledged by the server (in asking order).
    pub outbox: VecDeque<Query>,
    /// Acknowledged, not yet answered, by `client_id`.
    pub posted: HashMap<String, Query>,
    pub answered: Vec<Answered>,
    pub metrics: VecDeque<MetricPoint>,
    pub metrics_dropped: usize,
    /// What the worker is waiting for, if anything.
    pub status: Option<String>,
    /// Why the run must stop (a refusal, another protocol), for the loop to hear at its poll.
    pub fatal: Option<String>,
    pub stop: bool,
    /// The loop asked the worker to finish the run (see the module doc).
    pub finish: bool,
    /// The run is finished on the server (or cannot be) and every answer it took is in
    /// `answered`.
    pub finished: bool,
    /// Answers for queries this source did not ask (e.g. another run's trainer). Counted only.
    pub unknown_answers: usize,
}

pub(super) struct Shared {
    pub state: Mutex<State>,
    /// Wakes the worker.
    pub wake: Condvar,
    /// Wakes whoever waits for `finished`.
    pub done: Condvar,
}

impl Shared {
    pub fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().expect("the server worker panicked")
    }
}

/// The thread that talks to the server.
pub(super) struct Worker {
    client: ServerClient,
    cfg: ServerSourceConfig,
    shared: Arc<Shared>,
    cursor: i64,
    metrics_refused: bool,
    /// How far [`Worker::finish_run`] got (it is retried after a failed call).
    closing: Closing,
}

/// The steps of finishing the run, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Closing {
    Open,
    Paused,
    Finished,
}

impl Worker {
    pub fn new(client: ServerClient, cfg: ServerSourceConfig, shared: Arc<Shared>) -> Self {
        Self {
            client,
            cfg,
            shared,
            cursor: 0,
            metrics_refused: false,
            closing: Closing::Open,
        }
    }

    pub fn run(mut self) {
        let mut backoff = Backoff::default();
        let mut stopping_since: Option<Instant> = None;
        loop {
            let (stop, finish) = {
                let s = self.shared.lock();
                (s.stop, s.finish && !s.finished)
            };
            if stop {
                stopping_since.get_or_insert_with(Instant::now);
            }
            let result = if stop {
                // Last round: deliver the metrics; queries left unposted stay in the journal.
                self.push_metrics()
            } else if finish {
                self.push_metrics().and_then(|()| self.finish_run())
            } else {
                self.post_queries()
                    .and_then(|()| self.poll_answers())
                    .and_then(|()| self.push_metrics())
            };
            let result = match result {
                // Finishing a run the server lost: nothing to finish, nothing more to read.
                Err(CallError::RunGone { endpoint }) if finish => {
                    tracing::warn!(%endpoint, "the labelling server no longer has the run; nothing to finish");
                    self.finished();
                    Ok(())
                }
                Err(CallError::RunGone { endpoint }) if !stop => self.create_run_again(&endpoint),
                other => other,
            };
            match result {
                Ok(()) => {
                    backoff.reset();
                    self.shared.lock().status = None;
                    if stop {
                        return;
                    }
                }
                Err(CallError::Unavailable(why)) => {
                    if stopping_since.is_some_and(|t| t.elapsed() > FINAL_FLUSH) {
                        return;
                    }
                    let wait = backoff.wait();
                    let mut s = self.shared.lock();
                    let kept = s.outbox.len() + s.posted.len();
                    let msg = format!(
                        "the labelling server at {} is unavailable ({why}); {kept} queries kept, retrying in {:.1} s",
                        self.client.base(),
                        wait.as_secs_f64()
                    );
                    if s.status.is_none() {
                        tracing::warn!("{msg}");
                    }
                    s.status = Some(msg);
                    let _ = self.shared.wake.wait_timeout(s, wait);
                    continue;
                }
                // Stopping: the metrics have no run to go to.
                Err(CallError::RunGone { .. }) if stop => return,
                Err(e) => {
                    let msg = format!("the labelling server at {} {e}", self.client.base());
                    tracing::error!("{msg}");
                    let mut s = self.shared.lock();
                    s.fatal = Some(msg);
                    if finish {
                        // The loop is waiting for the end, not polling: it hears of it there.
                        s.finished = true;
                        self.shared.done.notify_all();
                    }
                    if stop {
                        return;
                    }
                    // The loop hears of it at its next poll; stop posting until then.
                    let _ = self.shared.wake.wait_timeout(s, MAX_BACKOFF);
                    continue;
                }
            }
            let s = self.shared.lock();
            if (s.outbox.is_empty() || s.finish) && !s.stop {
                let _ = self.shared.wake.wait_timeout(s, self.cfg.poll_interval);
            }
        }
    }

    /// One round of finishing the run (see the module doc): pause it, read answers until no
    /// labeller holds a live lease on its queries, mark it finished, read the answers a last
    /// time. Called round after round until it has; a failed call is retried from the step
    /// it failed at.
    fn finish_run(&mut self) -> Result<(), CallError> {
        let run = self.cfg.run.run_id;
        if self.closing == Closing::Open {
            self.client.set_run_status(run, RunStatus::Paused)?;
            self.closing = Closing::Paused;
            tracing::info!(
                run_id = run,
                "run paused on the labelling server: no more pairs are handed out"
            );
        }
        if self.closing == Closing::Paused {
            self.poll_answers()?;
            let leased = match self.client.find_run(run)? {
                Some(r) => r.counts.leased,
                None => {
                    return Err(CallError::RunGone {
                        endpoint: "GET /api/v1/runs".into(),
                    });
                }
            };
            if leased > 0 {
                let msg = format!(
                    "waiting for the {leased} pairs labellers have on screen (the server's lease time at most)"
                );
                let mut s = self.shared.lock();
                if s.status.as_deref() != Some(&msg) {
                    tracing::info!("{msg}");
                }
                s.status = Some(msg);
                return Ok(());
            }
            self.client.set_run_status(run, RunStatus::Finished)?;
            self.closing = Closing::Finished;
        }
        // Every answer the server accepted was committed before `finished`: read them all.
        self.poll_answers()?;
        let unanswered = self.shared.lock().posted.len();
        tracing::info!(
            run_id = run,
            unanswered,
            "run finished on the labelling server"
        );
        self.finished();
        Ok(())
    }

    /// Tells whoever waits that the run is finished.
    fn finished(&self) {
        self.shared.lock().finished = true;
        self.shared.done.notify_all();
    }

    /// The server no longer has the run (it restarted on a fresh database): creates it again
    /// under a new id, records that in `server.json` (the old id kept in `previous_run_ids`),
    /// reads the new run's answers from the start and puts every query posted but not answered
    /// back at the head of the outbox. Answers already received stay with the loop; the
    /// `client_id`s are the same, so nothing is posted twice to one run.
    fn create_run_again(&mut self, endpoint: &str) -> Result<(), CallError> {
        let created = self.client.create_run(&self.cfg.new_run)?;
        let old = self.cfg.run.run_id;
        self.cfg.run.previous_run_ids.push(old);
        self.cfg.run.run_id = created.id;
        self.cursor = 0;
        let again = {
            let mut s = self.shared.lock();
            let mut posted: Vec<Query> = s.posted.drain().map(|(_, q)| q).collect();
            posted.sort_by_key(|q| std::cmp::Reverse(q.id));
            for q in posted {
                s.outbox.push_front(q);
            }
            s.outbox.len()
        };
        tracing::warn!(
            server = self.client.base(),
            old_run_id = old,
            run_id = created.id,
            "the labelling server no longer has run {old} ({endpoint}: 404 run not found; did it \
             start on another database?): created the run again as run {}, re-posting the {again} \
             queries not answered yet; the answers already received are kept",
            created.id
        );
        if let Err(e) = self.cfg.run.save(&self.cfg.run_file) {
            let msg = format!(
                "run {} was created again on the labelling server at {}, but not recorded: {e:#}",
                created.id,
                self.client.base()
            );
            tracing::error!("{msg}");
            self.shared.lock().fatal = Some(msg);
        }
        Ok(())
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
                        left: for_people(&q.left, self.cfg.clip_seconds),
                        right: for_people(&q.right, self.cfg.clip_seconds),
                        labels_required: Some(self.cfg.labels_required),
                        priority: None,
                        gold: None,
                        repeat_of: None,
                    })
                    .collect(),
            };
            self.client.post_queries(self.cfg.run.run_id, &body)?;
            let mut s = self.shared.lock();
            // The batch was the outbox's head, unless `RunCloser::finish` emptied the outbox
            // while it was on its way: only what is still there leaves it. The server has
            // stored the whole batch either way, so all of it is posted (its answers are read).
            let n = batch.len().min(s.outbox.len());
            s.outbox.drain(..n);
            for q in batch {
                s.posted.insert(client_id(q.id), q);
            }
        }
    }

    /// Reads every preference completed since the cursor.
    fn poll_answers(&mut self) -> Result<(), CallError> {
        loop {
            let page = self
                .client
                .preferences(self.cfg.run.run_id, self.cursor, PAGE)?;
            let n = page.preferences.len();
            let mut s = self.shared.lock();
            for p in page.preferences {
                match s.posted.remove(&p.client_id) {
                    Some(query) => s.answered.push(Answered {
                        query,
                        counts: p.counts,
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
                .post_metrics(self.cfg.run.run_id, &NewMetrics { points })
            {
                Ok(()) => {}
                // A server without the metrics endpoint, or one that refuses a point: metrics
                // are for people watching, so say so once and drop them rather than stop.
                Err(CallError::Refused { status, body, .. }) => {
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
