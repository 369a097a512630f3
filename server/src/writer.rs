//! The one writer of the hot path: leases and answers from every labeller go through a single
//! thread that runs whatever has queued up as one batch in one transaction (group commit).
//!
//! SQLite writes one transaction at a time, and a commit costs a WAL write (and, with
//! `--synchronous full`, an fsync). Under load many labellers wait at once; committing their
//! operations together costs one commit instead of many, and the operations still apply one
//! after the other in arrival order, exactly as if each had its own transaction. Every caller
//! gets its result only after the batch has committed, so a 201 still means "in the WAL".
//!
//! The thread owns its own connection (a synchronous binding, `rusqlite`) and the lease
//! [`Book`]: a batch is one hand-off from the async handlers to the thread and back, not one
//! per statement, and each statement is prepared once and reused.
//!
//! If a batch fails to commit, every caller in it gets an error and the book is read again
//! from the store, which rolled the batch back. A failure that says the store cannot take
//! writes (a full disk, a read-only file: [`Unwritable`]) reaches the caller as such, and the
//! route answers 503. Before each batch the thread checks that the database path still names
//! the file it opened ([`crate::db::FileIdentity`]); if it does not, the batch fails as
//! [`Unwritable::Replaced`] instead of committing answers to a deleted file. Both operations are idempotent (an answer
//! retried is a 200, a lease asked again is handed back), so a client that retries after an
//! error ends up right.
//!
//! On PostgreSQL the same handle calls [`crate::leasing::postgres`] instead: each lease and
//! answer is a transaction of its own on the pool, decided in the database (several replicas
//! share it, so no one process may keep the book), and there is no thread, no batch and no
//! WAL to checkpoint. Handlers cannot tell the two apart.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use rusqlite::{Connection, TransactionBehavior};
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;
use wire::{Choice, RunStatus};

use crate::clock::UnixMillis;
use crate::db::{Db, FileIdentity, Unwritable};
use crate::leasing::postgres::Leasing;
use crate::leasing::{AnswerOutcome, Book, Lease, Rules};
use crate::prometheus::WriterMetrics;

/// A lease with what the labeller needs to see: the query's run and its clips, as stored
/// (the lease says which to show on the left: [`Lease::swapped`]).
#[derive(Debug)]
pub struct LeasedQuery {
    pub lease: Lease,
    pub run_id: i64,
    /// The left clip's JSON.
    pub left: String,
    /// The right clip's JSON.
    pub right: String,
}

/// What `PRAGMA wal_checkpoint` reports: frames in the WAL and frames copied back into the
/// database file. When they are equal the checkpoint is complete, and the next write starts
/// the WAL over from its beginning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WalCheckpoint {
    pub log_frames: i64,
    pub checkpointed_frames: i64,
}

impl WalCheckpoint {
    pub fn complete(&self) -> bool {
        self.log_frames == self.checkpointed_frames
    }
}

/// Run `PRAGMA wal_checkpoint(PASSIVE)` (never waits for a lock) on `conn`.
pub fn checkpoint(conn: &Connection) -> rusqlite::Result<WalCheckpoint> {
    conn.query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |row| {
        Ok(WalCheckpoint {
            log_frames: row.get(1)?,
            checkpointed_frames: row.get(2)?,
        })
    })
}

/// The most operations committed together.
const MAX_BATCH: usize = 256;

/// A handle to the hot path: the writer thread (SQLite) or the database's own leasing
/// (PostgreSQL); cheap to clone.
#[derive(Debug, Clone)]
pub struct Writer {
    hot: Hot,
}

#[derive(Debug, Clone)]
enum Hot {
    Sqlite(mpsc::Sender<Job>),
    Postgres(Leasing),
}

#[derive(Debug)]
enum Job {
    /// Take in newly posted queries now (every batch does so first; this one does nothing
    /// else), so that the first lease after a large post does not pay for reading it.
    Refresh,
    /// Checkpoint the WAL from the writer's own connection, between two batches.
    Checkpoint {
        reply: oneshot::Sender<anyhow::Result<WalCheckpoint>>,
    },
    Lease {
        labeller: i64,
        now: UnixMillis,
        lease: Duration,
        reply: oneshot::Sender<anyhow::Result<Option<LeasedQuery>>>,
    },
    Answer {
        labeller: i64,
        query_id: i64,
        choice: Choice,
        now: UnixMillis,
        reply: oneshot::Sender<anyhow::Result<AnswerOutcome>>,
    },
    RunStatus {
        run: i64,
        status: RunStatus,
        reply: oneshot::Sender<anyhow::Result<bool>>,
    },
    /// `/readyz`'s probe: a write committed with the batch ([`PROBE_SQL`]).
    Probe {
        now: UnixMillis,
        reply: oneshot::Sender<anyhow::Result<()>>,
    },
}

/// The probe's write: one row of its own table, rewritten, so that a probe goes down the
/// same path as an answer (the write lock, the WAL, the commit) and leaves nothing behind.
const PROBE_SQL: &str = "INSERT INTO readiness (id, probed_at) VALUES (1, ?1)
     ON CONFLICT (id) DO UPDATE SET probed_at = excluded.probed_at";

/// What one job produced, held until the batch commits.
enum Done {
    Lease(
        oneshot::Sender<anyhow::Result<Option<LeasedQuery>>>,
        rusqlite::Result<Option<LeasedQuery>>,
    ),
    Answer(
        oneshot::Sender<anyhow::Result<AnswerOutcome>>,
        rusqlite::Result<AnswerOutcome>,
    ),
    RunStatus(
        oneshot::Sender<anyhow::Result<bool>>,
        rusqlite::Result<bool>,
    ),
    Probe(oneshot::Sender<anyhow::Result<()>>, rusqlite::Result<()>),
}

/// Why a whole batch failed, as each of its callers gets it: the message, and whether it
/// means that the store cannot take writes.
#[derive(Debug, Clone)]
struct Failure {
    message: String,
    unwritable: Option<Unwritable>,
}

impl Failure {
    fn new(context: &str, err: &(dyn std::error::Error + 'static)) -> Failure {
        Failure {
            message: format!("{context}: {err}"),
            unwritable: Unwritable::find(err),
        }
    }

    fn error(&self) -> anyhow::Error {
        match self.unwritable {
            Some(unwritable) => anyhow::Error::new(unwritable).context(self.message.clone()),
            None => anyhow::anyhow!("{}", self.message),
        }
    }
}

impl Writer {
    /// Open the writer's connection to `db`'s file, read the book (handing out queries by
    /// `rules`, see [`Book`]) and start the thread. The thread ends when every `Writer`
    /// handle has been dropped and the queue is empty.
    pub async fn spawn(
        db: &Db,
        rules: Rules,
        metrics: WriterMetrics,
    ) -> anyhow::Result<(Writer, JoinHandle<()>)> {
        let Some(sqlite) = db.sqlite.clone() else {
            let pool = db
                .writer
                .postgres()
                .context("a store without a SQLite file")?;
            let hot = Hot::Postgres(Leasing::new(pool.clone(), rules));
            return Ok((Writer { hot }, tokio::spawn(async {})));
        };
        let file = sqlite.path.clone();
        let identity = sqlite.identity;
        let (conn, book) = tokio::task::spawn_blocking(move || -> anyhow::Result<_> {
            let conn = Db::open_batch_writer(&sqlite)?;
            let book =
                Book::load(&conn, UnixMillis::now(), rules).context("reading the lease book")?;
            Ok((conn, book))
        })
        .await
        .context("the writer's start-up panicked")??;
        let (jobs, queue) = mpsc::channel(4 * MAX_BATCH);
        // A thread of its own, named so that profiles and `top -H` show it.
        let (finished, on_finish) = oneshot::channel::<()>();
        std::thread::Builder::new()
            .name("rlhf-writer".to_owned())
            .spawn(move || {
                run(
                    conn,
                    book,
                    queue,
                    rules,
                    &Opened { file, identity },
                    &metrics,
                );
                let _ = finished.send(());
            })
            .context("starting the writer thread")?;
        let thread = tokio::spawn(async move {
            let _ = on_finish.await;
        });
        Ok((
            Writer {
                hot: Hot::Sqlite(jobs),
            },
            thread,
        ))
    }

    /// [`Book::lease_next`], committed, with the query's clips (read in the same
    /// transaction: one hand-off instead of a second trip to a read connection).
    pub async fn lease_next(
        &self,
        labeller: i64,
        now: UnixMillis,
        lease: Duration,
    ) -> anyhow::Result<Option<LeasedQuery>> {
        if let Hot::Postgres(leasing) = &self.hot {
            let leased = leasing.lease_next(labeller, now, lease).await?;
            return Ok(leased.map(|leased| LeasedQuery {
                lease: leased.lease,
                run_id: leased.run_id,
                left: leased.left,
                right: leased.right,
            }));
        }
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

    /// [`Book::answer`], committed.
    pub async fn answer(
        &self,
        labeller: i64,
        query_id: i64,
        choice: Choice,
        now: UnixMillis,
    ) -> anyhow::Result<AnswerOutcome> {
        if let Hot::Postgres(leasing) = &self.hot {
            return leasing.answer(labeller, query_id, choice, now).await;
        }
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

    /// [`Book::set_run_status`], committed: `false` if there is no such run. In the writer's
    /// order, so every answer is either committed before the change or judged after it.
    pub async fn set_run_status(&self, run: i64, status: RunStatus) -> anyhow::Result<bool> {
        if let Hot::Postgres(leasing) = &self.hot {
            return leasing.set_run_status(run, status).await;
        }
        let (reply, result) = oneshot::channel();
        self.submit(Job::RunStatus { run, status, reply }).await?;
        result.await.context("the writer dropped a run status")?
    }

    /// Ask the thread to take in new queries soon. Never waits: if the queue is full, a
    /// batch is coming anyway and it refreshes first.
    pub fn new_queries_posted(&self) {
        if let Hot::Sqlite(jobs) = &self.hot {
            let _ = jobs.try_send(Job::Refresh);
        }
    }

    /// Checkpoint the WAL between two batches, where no write can be under way.
    ///
    /// A checkpoint from another connection (the background one, see [`crate::db`]) never
    /// completes while the writer commits without pause: by the time it has copied the WAL's
    /// frames, new ones have been appended, and SQLite starts the WAL over only after a
    /// complete checkpoint. Under sustained load the WAL then grows without bound (3.8 GB in
    /// 30 s at 5,000 answers/s). Run here, right after a background pass, it only has the
    /// frames appended since to copy, and completes.
    pub async fn checkpoint(&self) -> anyhow::Result<WalCheckpoint> {
        if let Hot::Postgres(_) = &self.hot {
            anyhow::bail!("PostgreSQL has no WAL of ours to checkpoint");
        }
        let (reply, result) = oneshot::channel();
        self.submit(Job::Checkpoint { reply }).await?;
        result.await.context("the writer dropped a checkpoint")?
    }

    /// `/readyz`'s probe: a write committed through the thread like an answer. Fails as
    /// [`Unwritable`] when the store refuses it, and as [`Unwritable::WriterStopped`] when the
    /// thread is gone or has not committed it within `patience`.
    pub async fn probe(&self, patience: Duration) -> anyhow::Result<()> {
        let (reply, result) = oneshot::channel();
        let probe = async {
            if let Hot::Postgres(leasing) = &self.hot {
                return leasing.probe(UnixMillis::now()).await;
            }
            self.submit(Job::Probe {
                now: UnixMillis::now(),
                reply,
            })
            .await?;
            result
                .await
                .map_err(|_| anyhow::Error::new(Unwritable::WriterStopped))?
        };
        tokio::time::timeout(patience, probe)
            .await
            .map_err(|_| anyhow::Error::new(Unwritable::WriterStopped))
            .context("the probe was not committed in time")?
    }

    /// Jobs waiting for the thread (none on PostgreSQL, which has no queue of ours).
    pub fn queue_depth(&self) -> usize {
        match &self.hot {
            Hot::Sqlite(jobs) => jobs.max_capacity() - jobs.capacity(),
            Hot::Postgres(_) => 0,
        }
    }

    async fn submit(&self, job: Job) -> anyhow::Result<()> {
        let Hot::Sqlite(jobs) = &self.hot else {
            anyhow::bail!("the writer thread serves SQLite only");
        };
        jobs.send(job)
            .await
            .map_err(|_| anyhow::Error::new(Unwritable::WriterStopped))
    }
}

/// The database file the thread writes to, and its identity when the server opened it.
struct Opened {
    file: PathBuf,
    identity: FileIdentity,
}

/// The writer thread: take what has queued up (at least one job), run it as one batch.
fn run(
    mut conn: Connection,
    mut book: Book,
    mut queue: mpsc::Receiver<Job>,
    rules: Rules,
    opened: &Opened,
    metrics: &WriterMetrics,
) {
    let mut batch = Vec::with_capacity(MAX_BATCH);
    let mut stale = false;
    while let Some(job) = queue.blocking_recv() {
        batch.push(job);
        while batch.len() < MAX_BATCH {
            match queue.try_recv() {
                Ok(job) => batch.push(job),
                Err(_) => break,
            }
        }
        if let Err(replaced) = opened.identity.check(&opened.file) {
            tracing::error!(file = %opened.file.display(), "{replaced}");
            let failure = Failure::new("no write", &replaced);
            batch.drain(..).for_each(|job| job.fail(&failure));
            continue;
        }
        if stale {
            match Book::load(&conn, UnixMillis::now(), rules) {
                Ok(fresh) => {
                    book = fresh;
                    stale = false;
                }
                Err(err) => {
                    tracing::error!(error = ?err, "cannot read the lease book again");
                    let failure = Failure::new("the lease book cannot be read", &err);
                    batch.drain(..).for_each(|job| job.fail(&failure));
                    continue;
                }
            }
        }
        let (checkpoints, jobs): (Vec<Job>, Vec<Job>) = batch
            .drain(..)
            .partition(|job| matches!(job, Job::Checkpoint { .. }));
        let size = jobs.len();
        let started = std::time::Instant::now();
        if let Err(err) = run_batch(&mut conn, &mut book, jobs.into_iter()) {
            tracing::error!(error = ?err, size, "a write batch failed");
            stale = true;
        }
        metrics.batch_size.record(size as f64);
        metrics
            .batch_seconds
            .record(started.elapsed().as_secs_f64());
        let book_size = book.size();
        metrics.open_queries.set(book_size.open as f64);
        metrics.parked_entries.set(book_size.parked as f64);
        metrics.free_queries.set(book_size.free as f64);
        metrics
            .full_queries
            .set(book_size.open.saturating_sub(book_size.free) as f64);
        for job in checkpoints {
            if let Job::Checkpoint { reply } = job {
                let _ = reply.send(checkpoint(&conn).context("checkpointing the WAL"));
            }
        }
    }
}

/// Run `jobs` in one transaction and answer each caller after the commit.
fn run_batch(
    conn: &mut Connection,
    book: &mut Book,
    jobs: impl Iterator<Item = Job>,
) -> anyhow::Result<()> {
    let tx = match conn.transaction_with_behavior(TransactionBehavior::Immediate) {
        Ok(tx) => tx,
        Err(err) => {
            let failure = Failure::new("cannot start a write transaction", &err);
            jobs.for_each(|job| job.fail(&failure));
            return Err(err.into());
        }
    };
    if let Err(err) = book.refresh(&tx, UnixMillis::now()) {
        let failure = Failure::new("cannot read new queries", &err);
        jobs.for_each(|job| job.fail(&failure));
        return Err(err.into());
    }
    let done: Vec<Done> = jobs
        .filter_map(|job| match job {
            Job::Refresh | Job::Checkpoint { .. } => None,
            Job::Lease {
                labeller,
                now,
                lease,
                reply,
            } => Some(Done::Lease(
                reply,
                book.lease_next(&tx, labeller, now, lease)
                    .and_then(|lease| lease.map(|lease| with_clips(&tx, lease)).transpose()),
            )),
            Job::Answer {
                labeller,
                query_id,
                choice,
                now,
                reply,
            } => Some(Done::Answer(
                reply,
                book.answer(&tx, labeller, query_id, choice, now),
            )),
            Job::RunStatus { run, status, reply } => Some(Done::RunStatus(
                reply,
                book.set_run_status(&tx, run, status, UnixMillis::now()),
            )),
            Job::Probe { now, reply } => Some(Done::Probe(
                reply,
                tx.prepare_cached(PROBE_SQL)
                    .and_then(|mut probe| probe.execute([now.0]))
                    .map(|_| ()),
            )),
        })
        .collect();
    let committed = tx.commit();
    let failure = committed
        .as_ref()
        .err()
        .map(|err| Failure::new("the write batch did not commit", err));
    // A caller that went away (client disconnected) is not an error.
    for item in done {
        match item {
            Done::Lease(reply, result) => {
                let _ = reply.send(outcome(result, failure.as_ref()));
            }
            Done::Answer(reply, result) => {
                let _ = reply.send(outcome(result, failure.as_ref()));
            }
            Done::RunStatus(reply, result) => {
                let _ = reply.send(outcome(result, failure.as_ref()));
            }
            Done::Probe(reply, result) => {
                let _ = reply.send(outcome(result, failure.as_ref()));
            }
        }
    }
    committed.context("committing a write batch")
}

const CLIPS_SQL: &str = "SELECT (SELECT run_id FROM queries WHERE id = ?1), left_clip, right_clip
     FROM query_clips WHERE query_id = ?1";

/// The run and clips of a leased query (they never change once stored).
///
/// Not written as a join: SQLite re-prepares a join on `q.id = ?1` every time the bound id
/// changes (the planner propagates the constant into the join, and the bundled build with
/// STAT4 marks the statement for re-preparation), which cost a parse and a plan per lease.
fn with_clips(conn: &Connection, lease: Lease) -> rusqlite::Result<LeasedQuery> {
    conn.prepare_cached(CLIPS_SQL)?
        .query_row([lease.query_id], |row| {
            Ok(LeasedQuery {
                lease,
                run_id: row.get(0)?,
                left: row.get(1)?,
                right: row.get(2)?,
            })
        })
}

fn outcome<T>(result: rusqlite::Result<T>, failure: Option<&Failure>) -> anyhow::Result<T> {
    match failure {
        Some(failure) => Err(failure.error()),
        None => result.context("a write in the batch failed"),
    }
}

impl Job {
    fn fail(self, failure: &Failure) {
        match self {
            Job::Refresh => {}
            Job::Checkpoint { reply } => {
                let _ = reply.send(Err(failure.error()));
            }
            Job::Lease { reply, .. } => {
                let _ = reply.send(Err(failure.error()));
            }
            Job::Answer { reply, .. } => {
                let _ = reply.send(Err(failure.error()));
            }
            Job::RunStatus { reply, .. } => {
                let _ = reply.send(Err(failure.error()));
            }
            Job::Probe { reply, .. } => {
                let _ = reply.send(Err(failure.error()));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rusqlite::StatementStatus;

    use super::*;
    use crate::leasing::tests::store;
    use crate::leasing::{LABEL_SQL, LEASE_SQL, NEW_QUERIES_SQL};

    /// A statement that SQLite re-prepares costs a parse and a plan each time it runs (the
    /// join that `with_clips` once was did so on every lease).
    #[test]
    fn the_hot_statements_are_prepared_once() {
        let queries = vec![(1, 0.0); 40];
        let mut conn = store(2, &queries);
        let rules = Rules {
            check_every: 0,
            swap_sides: true,
        };
        let mut book = Book::load(&conn, UnixMillis(0), rules).expect("load");
        for step in 0..40 {
            let tx = conn.transaction().expect("transaction");
            book.refresh(&tx, UnixMillis(step)).expect("refresh");
            let labeller = 1 + step % 2;
            let lease = book
                .lease_next(&tx, labeller, UnixMillis(step), Duration::from_secs(60))
                .expect("lease")
                .expect("a query is free");
            let leased = with_clips(&tx, lease).expect("clips");
            assert_eq!(leased.run_id, 1);
            let outcome = book
                .answer(
                    &tx,
                    labeller,
                    lease.query_id,
                    Choice::Left,
                    UnixMillis(step),
                )
                .expect("answer");
            assert_eq!(outcome, AnswerOutcome::Stored { complete: true });
            tx.commit().expect("commit");
        }
        for sql in [NEW_QUERIES_SQL, LEASE_SQL, CLIPS_SQL, LABEL_SQL] {
            let statement = conn.prepare_cached(sql).expect("cached");
            assert_eq!(
                statement.get_status(StatementStatus::RePrepare),
                0,
                "re-prepared: {sql}"
            );
        }
    }
}
