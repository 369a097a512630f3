//! The synthetic-labeller bot (the `label-bot` binary): a labeller of the labelling server that
//! is a program.
//!
//! It loops `GET /api/v1/queries/next` → score both clips with the same teacher code the
//! in-process RLHF loop uses ([`super::teacher::Teacher`], judging a clip only from what it
//! holds) → `POST /api/v1/queries/{id}/answer`, both through [`ServerClient`]. Several bots are a
//! crowd: with `labels_required` > 1 their answers aggregate into μ on the server.
//!
//! Retries: a server that is down or answers 5xx is retried with [`Backoff`]; an answer the
//! server refuses with 409 or 404 (the lease expired, the query completed meanwhile) is logged
//! and the bot moves on; a 401/403 stops it with a message naming `--token`.

use super::client::{CallError, ServerClient};
use super::retry::Backoff;
use super::teacher::Teacher;
use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use reqwest::StatusCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use wire::Answer;

/// `label-bot`: answer the labelling server's queries with a synthetic teacher.
#[derive(clap::Parser, Debug, Clone)]
#[command(name = "label-bot", version, about)]
pub struct BotArgs {
    /// Base URL of the labelling server.
    #[arg(long, env = "RLHF_SERVER", default_value = "http://127.0.0.1:8080")]
    pub server: String,
    /// This bot's labeller token (`server labeller add NAME` prints one).
    #[arg(long, env = "RLHF_LABELLER_TOKEN")]
    pub token: String,
    #[command(flatten)]
    pub teacher: Teacher,
    /// Seed of the teacher's randomness (stochastic, mistake).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many accepted answers (0 = never).
    #[arg(long, default_value_t = 0)]
    pub max_answers: usize,
    /// Stop after no query has been waiting for this many seconds (0 = never).
    #[arg(long, default_value_t = 0.0)]
    pub exit_when_idle: f64,
    /// Seconds between polls while no query is waiting.
    #[arg(long, default_value_t = 1.0)]
    pub poll_seconds: f64,
}

/// What a bot did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BotSummary {
    pub answered: usize,
    /// Answers the server refused with 409 (lease expired, query completed meanwhile).
    pub refused: usize,
}

/// Runs the bot until `--max-answers` or `--exit-when-idle` says stop.
pub fn run(args: &BotArgs) -> Result<BotSummary> {
    run_until(args, &AtomicBool::new(false))
}

/// As [`run`], also stopping (between queries) once `stop` is set.
pub fn run_until(args: &BotArgs, stop: &AtomicBool) -> Result<BotSummary> {
    args.teacher.validate().map_err(anyhow::Error::msg)?;
    let teacher = &args.teacher;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let client = ServerClient::new(&args.server, &args.token)?;
    let mut summary = BotSummary::default();
    let mut idle_since = Instant::now();
    let mut backoff = Backoff::default();
    loop {
        if stop.load(Ordering::Relaxed)
            || (args.max_answers > 0 && summary.answered >= args.max_answers)
        {
            return Ok(summary);
        }
        let next = match client.next_query() {
            Ok(next) => {
                backoff.reset();
                next
            }
            Err(CallError::Unavailable(why)) => {
                let wait = backoff.wait();
                tracing::warn!(%why, retry_in = ?wait, "server unavailable");
                std::thread::sleep(wait);
                continue;
            }
            Err(e) => return Err(refused_token(e)),
        };
        let Some(q) = next else {
            if args.exit_when_idle > 0.0
                && idle_since.elapsed().as_secs_f64() >= args.exit_when_idle
            {
                return Ok(summary);
            }
            std::thread::sleep(Duration::from_secs_f64(args.poll_seconds));
            continue;
        };
        let choice = teacher
            .judge(&q.left, &q.right, &mut rng)
            .map_err(|e| anyhow::anyhow!("query {}: {e}", q.query_id))?;
        let answer = Answer { choice };
        // Re-send the same answer until the server has it: answering is idempotent.
        loop {
            match client.answer(q.query_id, &answer) {
                Ok(()) => {
                    summary.answered += 1;
                    break;
                }
                // Over the server's --max-answers-per-minute: nothing stored; send it again.
                Err(CallError::Refused { status, .. })
                    if status == StatusCode::TOO_MANY_REQUESTS =>
                {
                    std::thread::sleep(Duration::from_secs(1));
                }
                Err(CallError::Refused { status, .. })
                    if status == StatusCode::CONFLICT || status == StatusCode::NOT_FOUND =>
                {
                    tracing::info!(query = q.query_id, %status, "answer refused; moving on");
                    summary.refused += 1;
                    break;
                }
                Err(CallError::Unavailable(why)) => {
                    let wait = backoff.wait();
                    tracing::warn!(%why, retry_in = ?wait, "server unavailable");
                    std::thread::sleep(wait);
                }
                Err(e) => return Err(refused_token(e)),
            }
        }
        idle_since = Instant::now();
    }
}

/// A call's failure as the bot's error: a refused token names `--token`.
fn refused_token(e: CallError) -> anyhow::Error {
    match e {
        CallError::Refused { status, body, .. }
            if status == StatusCode::UNAUTHORIZED || status == StatusCode::FORBIDDEN =>
        {
            anyhow::anyhow!("--token: the server refused it ({status}): {body}")
        }
        e => anyhow::anyhow!("the server {e}"),
    }
}
