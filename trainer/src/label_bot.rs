//! The synthetic-labeller bot (issue 5): a labeller of the labelling server that is a program.
//!
//! It loops `GET /api/v1/queries/next` → score both clips with the same teacher code the
//! in-process RLHF loop uses ([`crate::rlhf::teacher::Teacher`], judging a clip only from what
//! it holds) → `POST /api/v1/queries/{id}/answer`. Several bots are a crowd: with
//! `labels_required` > 1 their answers aggregate into μ on the server.
//!
//! Retries: a server that is down or answers 5xx is retried with exponential backoff (capped);
//! an answer the server refuses with 409 (the lease expired, the query completed meanwhile) is
//! logged and the bot moves on; a 401/403 stops it with a message naming `--token`.

use crate::rlhf::teacher::Teacher;
use anyhow::{Context, Result, bail};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use reqwest::StatusCode;
use reqwest::blocking::Client;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use wire::{Answer, NextQuery};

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
    let client = Client::builder().timeout(Duration::from_secs(30)).build()?;
    let base = args.server.trim_end_matches('/');
    let mut summary = BotSummary::default();
    let mut idle_since = Instant::now();
    let mut backoff = Duration::from_millis(100);
    loop {
        if stop.load(Ordering::Relaxed)
            || (args.max_answers > 0 && summary.answered >= args.max_answers)
        {
            return Ok(summary);
        }
        let resp = client
            .get(format!("{base}/api/v1/queries/next"))
            .bearer_auth(&args.token)
            .send();
        let resp = match retryable(resp) {
            Ok(r) => {
                backoff = Duration::from_millis(100);
                r
            }
            Err(why) => {
                tracing::warn!(%why, retry_in = ?backoff, "server unavailable");
                std::thread::sleep(backoff);
                backoff = (backoff * 2).min(Duration::from_secs(5));
                continue;
            }
        };
        match resp.status() {
            StatusCode::NO_CONTENT => {
                if args.exit_when_idle > 0.0
                    && idle_since.elapsed().as_secs_f64() >= args.exit_when_idle
                {
                    return Ok(summary);
                }
                std::thread::sleep(Duration::from_secs_f64(args.poll_seconds));
                continue;
            }
            StatusCode::OK => {}
            StatusCode::UNAUTHORIZED | StatusCode::FORBIDDEN => {
                bail!(
                    "--token: the server refused it ({}): {}",
                    resp.status(),
                    resp.text().unwrap_or_default()
                )
            }
            s => bail!(
                "GET /api/v1/queries/next answered {s}: {}",
                resp.text().unwrap_or_default()
            ),
        }
        let q: NextQuery = resp
            .json()
            .context("GET /api/v1/queries/next: unexpected body")?;
        let choice = teacher
            .judge(&q.left, &q.right, &mut rng)
            .map_err(|e| anyhow::anyhow!("query {}: {e}", q.query_id))?;
        let url = format!("{base}/api/v1/queries/{}/answer", q.query_id);
        let answer = Answer { choice };
        // Re-send the same answer until the server has it: answering is idempotent.
        loop {
            match retryable(
                client
                    .post(&url)
                    .bearer_auth(&args.token)
                    .json(&answer)
                    .send(),
            ) {
                Ok(r) if r.status().is_success() => {
                    summary.answered += 1;
                    break;
                }
                Ok(r)
                    if r.status() == StatusCode::CONFLICT
                        || r.status() == StatusCode::NOT_FOUND =>
                {
                    tracing::info!(query = q.query_id, status = %r.status(), "answer refused; moving on");
                    summary.refused += 1;
                    break;
                }
                Ok(r) => bail!(
                    "POST {url} answered {}: {}",
                    r.status(),
                    r.text().unwrap_or_default()
                ),
                Err(why) => {
                    tracing::warn!(%why, retry_in = ?backoff, "server unavailable");
                    std::thread::sleep(backoff);
                    backoff = (backoff * 2).min(Duration::from_secs(5));
                }
            }
        }
        idle_since = Instant::now();
    }
}

/// A response, unless the server could not be reached or failed (5xx): those are retried.
fn retryable(
    resp: reqwest::Result<reqwest::blocking::Response>,
) -> Result<reqwest::blocking::Response, String> {
    match resp {
        Ok(r) if r.status().is_server_error() => Err(format!("server error {}", r.status())),
        Ok(r) => Ok(r),
        Err(e) => Err(e.to_string()),
    }
}
