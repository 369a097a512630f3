//! The one writer of the hot path: leases and answers from every labeller go through a single
//! task that runs whatever has queued up as one batch in one transaction (group commit).
//!
//! SQLite writes one transaction at a time, and a commit costs a WAL write (and, with
//! `--synchronous full`, an fsync). Under load many labellers wait at once; committing their
//! operations together costs one commit instead of many, and the operations still apply one
//! after the other in arrival order, exactly as if each had its own transaction. Every caller
//! gets its result only after the batch has committed, so a 201 still means "on disk".
//!
//! If a batch fails to commit, every caller in it gets an error. Should SQLite have rolled the
//! transaction back early, some operations may have been stored all the same; both are
//! idempotent (an answer retried is a 200, a lease asked again is handed back), so a client
//! that retries after an error ends up right.

use std::time::Duration;

use anyhow::Context;
use sqlx::SqlitePool;
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;
use wire::Choice;

use crate::clock::UnixMillis;
use crate::leasing::{self, AnswerOutcome, Lease};

/// The most operations committed together.
const MAX_BATCH: usize = 256;

/// A handle to the writer task; cheap to clone.
#[derive(Debug, Clone)]
pub struct Writer {
    jobs: mpsc::Sender<Job>,
}

#[derive(Debug)]
enum Job {
    Lease {
        labeller: i64,
        now: UnixMillis,
        lease: Duration,
        reply: oneshot::Sender<anyhow::Result<Option<Lease>>>,
    },
    Answer {
        labeller: i64,
        query_id: i64,
        choice: Choice,
        now: UnixMillis,
        reply: oneshot::Sender<anyhow::Result<AnswerOutcome>>,
    },
}

/// What one job produced, held until the batch commits.
enum Done {
    Lease(
        oneshot::Sender<anyhow::Result<Option<Lease>>>,
        Result<Option<Lease>, sqlx::Error>,
    ),
    Answer(
        oneshot::Sender<anyhow::Result<AnswerOutcome>>,
        Result<AnswerOutcome, sqlx::Error>,
    ),
}

impl Writer {
    /// Start the writer task on `pool` (the one-connection write pool). The task ends when
    /// every `Writer` handle has been dropped and the queue is empty.
    pub fn spawn(pool: SqlitePool) -> (Writer, JoinHandle<()>) {
        let (jobs, queue) = mpsc::channel(4 * MAX_BATCH);
        (Writer { jobs }, tokio::spawn(run(pool, queue)))
    }

    /// [`leasing::lease_next`], committed.
    pub async fn lease_next(
        &self,
        labeller: i64,
        now: UnixMillis,
        lease: Duration,
    ) -> anyhow::Result<Option<Lease>> {
        let (reply, result) = oneshot::channel();
        self.submit(Job::Lease {
            labeller,
            now,
            lease,
            reply,
        })
        .await?;
        result.await.context("the writer dropped a lease")?
    }

    /// [`leasing::answer`], committed.
    pub async fn answer(
        &self,
        labeller: i64,
        query_id: i64,
        choice: Choice,
        now: UnixMillis,
    ) -> anyhow::Result<AnswerOutcome> {
        let (reply, result) = oneshot::channel();
        self.submit(Job::Answer {
            labeller,
            query_id,
            choice,
            now,
            reply,
        })
        .await?;
        result.await.context("the writer dropped an answer")?
    }

    async fn submit(&self, job: Job) -> anyhow::Result<()> {
        self.jobs
            .send(job)
            .await
            .map_err(|_| anyhow::anyhow!("the writer task has stopped"))
    }
}

async fn run(pool: SqlitePool, mut queue: mpsc::Receiver<Job>) {
    let mut batch = Vec::with_capacity(MAX_BATCH);
    while queue.recv_many(&mut batch, MAX_BATCH).await > 0 {
        let size = batch.len();
        if let Err(err) = run_batch(&pool, batch.drain(..)).await {
            tracing::error!(error = ?err, size, "a write batch failed");
        }
    }
}

/// Run `jobs` in one transaction and answer each caller after the commit.
async fn run_batch(pool: &SqlitePool, jobs: impl Iterator<Item = Job>) -> anyhow::Result<()> {
    let mut done = Vec::with_capacity(MAX_BATCH);
    let mut tx = match pool.begin_with("BEGIN IMMEDIATE").await {
        Ok(tx) => tx,
        Err(err) => {
            let message = format!("cannot start a write transaction: {err}");
            for job in jobs {
                job.fail(&message);
            }
            return Err(err.into());
        }
    };
    for job in jobs {
        done.push(match job {
            Job::Lease {
                labeller,
                now,
                lease,
                reply,
            } => Done::Lease(
                reply,
                leasing::lease_next(&mut tx, labeller, now, lease).await,
            ),
            Job::Answer {
                labeller,
                query_id,
                choice,
                now,
                reply,
            } => Done::Answer(
                reply,
                leasing::answer(&mut tx, labeller, query_id, choice, now).await,
            ),
        });
    }
    let committed = tx.commit().await;
    let failure = committed
        .as_ref()
        .err()
        .map(|err| format!("the write batch did not commit: {err}"));
    // A caller that went away (client disconnected) is not an error.
    for item in done {
        match item {
            Done::Lease(reply, result) => {
                let _ = reply.send(outcome(result, failure.as_deref()));
            }
            Done::Answer(reply, result) => {
                let _ = reply.send(outcome(result, failure.as_deref()));
            }
        }
    }
    committed.context("committing a write batch")
}

fn outcome<T>(result: Result<T, sqlx::Error>, failure: Option<&str>) -> anyhow::Result<T> {
    match failure {
        Some(message) => Err(anyhow::anyhow!("{message}")),
        None => result.context("a write in the batch failed"),
    }
}

impl Job {
    fn fail(self, message: &str) {
        match self {
            Job::Lease { reply, .. } => {
                let _ = reply.send(Err(anyhow::anyhow!("{message}")));
            }
            Job::Answer { reply, .. } => {
                let _ = reply.send(Err(anyhow::anyhow!("{message}")));
            }
        }
    }
}
