//! The WAL checkpointer. A checkpoint (copying the WAL back into the database file, with an
//! fsync) would by default run inside whichever commit crosses 1000 WAL pages, stalling every queued writer for as long
//! as the fsync takes (a few hundred ms on a busy disk). The writer therefore never
//! checkpoints on its own; [`spawn_checkpointer`] runs a passive checkpoint once a second
//! from a read connection, which never blocks the writer (and does the fsync). If the WAL
//! did not start over since the last pass (the writer never paused long enough for a pass to
//! complete), more passes follow at once, each copying what was appended during the one
//! before, until one copies at most [`WRITER_CHECKPOINT_MAX_FRAMES`]; then the writer thread
//! finishes the checkpoint between two of its batches, with only the few frames appended since
//! that pass to copy: see [`Writer::checkpoint`]. The WAL
//! file is not truncated when the WAL starts over (it is overwritten from its beginning):
//! truncating it made the writer's next batch take ~45 ms, every time. Its size is the
//! high-water mark, ~[`WAL_RESTART_FRAMES`] pages plus what two seconds of writes add.

use std::time::Duration;

use anyhow::Context;
use sqlx::SqlitePool;

use crate::writer::{WalCheckpoint, Writer};

/// A background pass that finds more frames than this in the WAL (64 MiB of 4 KiB pages: the
/// WAL has not started over for a while) starts the catch-up that ends with the writer
/// completing the checkpoint.
pub const WAL_RESTART_FRAMES: i64 = 16 * 1024;

/// The writer completes the checkpoint once a catch-up pass has copied at most this many
/// frames (1 MiB): the writer then has about as many to copy (those appended while that pass
/// ran), and its pause, mostly the fsync of what it copied, stays at a few ms. Asked after
/// the first pass, the writer had the 1,000–2,000 frames appended during a 50–140 ms pass to
/// copy and sync, and paused 30–120 ms (measured at 5,000 answers/s: p99 spikes).
pub const WRITER_CHECKPOINT_MAX_FRAMES: i64 = 256;

/// At most this many catch-up passes in a row; if the WAL still grows faster than they copy,
/// the next tick tries again.
pub const CATCH_UP_PASSES: usize = 8;

/// Checkpoint the WAL every `every` until the returned task is aborted (see the module
/// doc); when a pass finds more than [`WAL_RESTART_FRAMES`] in the WAL and leaves at most
/// [`WRITER_CHECKPOINT_MAX_FRAMES`] uncopied, `writer` completes it.
pub fn spawn_checkpointer(
    reader: &SqlitePool,
    every: Duration,
    writer: Writer,
) -> tokio::task::JoinHandle<()> {
    let reader = reader.clone();
    let policy = CheckpointPolicy::default();
    tokio::spawn(async move {
        let mut ticks = tokio::time::interval(every);
        ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            ticks.tick().await;
            if let Err(err) = checkpoint_pass(&reader, &writer, &policy).await {
                tracing::warn!(error = %format!("{err:#}"), "WAL checkpoint failed; will retry");
            }
        }
    })
}

/// `PRAGMA wal_checkpoint(PASSIVE)` on a read connection: copies what it can, never waits.
async fn passive_checkpoint(reader: &SqlitePool) -> anyhow::Result<WalCheckpoint> {
    let (_busy, log_frames, checkpointed_frames): (i64, i64, i64) =
        sqlx::query_as("PRAGMA wal_checkpoint(PASSIVE)")
            .fetch_one(reader)
            .await
            .context("passive checkpoint")?;
    Ok(WalCheckpoint {
        log_frames,
        checkpointed_frames,
    })
}

/// When the background checkpointer catches up and hands over to the writer.
#[derive(Debug, Clone, Copy)]
pub struct CheckpointPolicy {
    /// More frames than this in the WAL start the catch-up.
    pub restart_frames: i64,
    /// A catch-up pass that copied at most this many frames hands over to the writer.
    pub writer_max_frames: i64,
    /// Catch-up passes at most per tick.
    pub catch_up_passes: usize,
}

impl Default for CheckpointPolicy {
    fn default() -> Self {
        CheckpointPolicy {
            restart_frames: WAL_RESTART_FRAMES,
            writer_max_frames: WRITER_CHECKPOINT_MAX_FRAMES,
            catch_up_passes: CATCH_UP_PASSES,
        }
    }
}

/// What one tick of the checkpointer did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckpointOutcome {
    /// The WAL was small: one passive pass.
    Passive(WalCheckpoint),
    /// The writer completed the checkpoint (the WAL starts over at the next write).
    WriterCompleted(WalCheckpoint),
    /// The WAL started over during the catch-up.
    StartedOver,
    /// The catch-up passes did not shrink below the hand-over size; the next tick retries.
    StillBehind(WalCheckpoint),
}

/// One tick: a background pass; if the WAL has grown past `policy.restart_frames`, catch-up
/// passes (each copies what was appended during the one before, so they shrink quickly) until
/// one copies at most `policy.writer_max_frames`, then the writer completes the checkpoint.
pub async fn checkpoint_pass(
    reader: &SqlitePool,
    writer: &Writer,
    policy: &CheckpointPolicy,
) -> anyhow::Result<CheckpointOutcome> {
    let mut pass = passive_checkpoint(reader).await?;
    if pass.log_frames <= policy.restart_frames {
        return Ok(CheckpointOutcome::Passive(pass));
    }
    for _ in 0..policy.catch_up_passes {
        let next = passive_checkpoint(reader).await?;
        if next.log_frames < pass.log_frames {
            return Ok(CheckpointOutcome::StartedOver);
        }
        let copied = next.checkpointed_frames - pass.checkpointed_frames;
        pass = next;
        if copied <= policy.writer_max_frames {
            let done = writer.checkpoint().await?;
            tracing::debug!(?done, "the writer checkpointed the WAL");
            return Ok(CheckpointOutcome::WriterCompleted(done));
        }
    }
    Ok(CheckpointOutcome::StillBehind(pass))
}
