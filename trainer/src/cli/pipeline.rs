//! `trainer pipeline`: the whole design card in one command, on the embedded default.
//!
//! 1. a labelling server on a SQLite file in the run folder (`labels.db`), in this process;
//! 2. labellers: `--bots N` synthetic label-bots (threads, the `--teacher` flags), or with
//!    `--human` none — the labelling URL with a labeller token is printed instead;
//! 3. the RLHF trainer posting its queries to that server over HTTP (`train --server`), exactly
//!    as a trainer on another machine would, and pushing its curves to the server's `/`;
//! 4. at the end: the trainer finishes the run on the server (the labellers answer the pairs
//!    on their screens first, and every answer is used), then the summary (eval return, labels
//!    used, r̂-vs-r correlation) and the figures. With `--human` the server then stays up, so
//!    the page can say "this run is finished — thank you" and the dashboard stays readable,
//!    until Ctrl-C (or at once with `--exit-when-done`).
//!
//! Every piece is the same code the separate processes run (`server`, `label-bot`,
//! `trainer train --server`); only the process boundary is gone.

use super::plot::PlotArgs;
use super::train::{RewardSource, TrainArgs};
use super::train_rlhf::RlhfSummary;
use crate::labels::bot::{self as label_bot, BotArgs};
use crate::labels::client::ServerClient;
use anyhow::{Context, Result, bail};
use clap::Parser;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(clap::Args, Debug, Clone)]
pub struct PipelineArgs {
    /// Start no bot: print the labelling URL and a labeller token, and wait for a person.
    #[arg(long)]
    pub human: bool,
    /// Synthetic labellers answering the queries (without --human).
    #[arg(long, default_value_t = 2)]
    pub bots: usize,
    /// Where the server listens (default 127.0.0.1:8080 with --human, else a free port).
    #[arg(long)]
    pub bind: Option<std::net::SocketAddr>,
    /// With --human: stop the server as soon as training is done, instead of keeping the
    /// labelling page and the dashboard up until Ctrl-C.
    #[arg(long)]
    pub exit_when_done: bool,
    #[command(flatten)]
    pub train: TrainArgs,
}

/// Runs the pipeline and returns the trainer's summary.
pub fn run(args: &PipelineArgs) -> Result<RlhfSummary> {
    let mut train = args.train.clone();
    train.reward = RewardSource::Learned;
    if train.server.server.is_some() {
        bail!(
            "--server: the pipeline starts its own server; use `trainer train --server` for one elsewhere"
        );
    }
    if !args.human && args.bots == 0 {
        bail!("--bots must be at least 1 (or pass --human to label yourself)");
    }
    let out = train.out.clone().unwrap_or_else(|| {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        PathBuf::from(format!(
            "runs/pipeline__{}__s{}__{t}",
            train.env, train.seed
        ))
    });
    let out = match &train.resume {
        Some(dir) => dir.clone(),
        None => out,
    };
    std::fs::create_dir_all(&out)
        .with_context(|| format!("--out {}: cannot create", out.display()))?;
    train.out = Some(out.clone());

    // 1. The server, on its own tokio runtime.
    let bind = args.bind.unwrap_or(if args.human {
        "127.0.0.1:8080".parse()?
    } else {
        "127.0.0.1:0".parse()?
    });
    let admin = server::token::Token::generate("adm")?.expose().to_string();
    let db = format!("sqlite://{}", out.join("labels.db").display());
    // The server's own flags and defaults, parsed as its command line would be.
    #[derive(clap::Parser)]
    struct Serve {
        #[command(flatten)]
        args: server::config::ServeArgs,
    }
    let serve = Serve::try_parse_from([
        "server",
        "--bind",
        &bind.to_string(),
        "--database-url",
        &db,
        "--admin-token",
        &admin,
    ])?;
    let server = EmbeddedServer::start(serve.args.settings()?)?;
    let url = format!("http://{}", server.addr);
    tracing::info!(%url, database = %db, "labelling server up");

    // 2. The labellers.
    let client = ServerClient::new(&url, &admin)?;
    let new_labeller = |name: &str| -> Result<String> {
        let created = client
            .create_labeller(name)
            .map_err(|e| anyhow::anyhow!("creating labeller {name:?}: the server {e}"))?;
        Ok(created.token)
    };
    let stop = Arc::new(AtomicBool::new(false));
    let mut bots = Vec::new();
    if args.human {
        let token = new_labeller("you")?;
        println!();
        println!("Label in your browser: {url}/label?token={token}");
        println!("Progress and curves:   {url}/");
        println!("(← left, → right, ↑ equal, ↓ can't tell; the trainer waits for your labels.)");
        println!();
    } else {
        for i in 0..args.bots {
            let token = new_labeller(&format!("bot-{}", i + 1))?;
            let bot = BotArgs {
                server: url.clone(),
                token,
                teacher: train.rlhf.teacher.clone(),
                seed: train.seed.wrapping_mul(1000) + i as u64,
                max_answers: 0,
                exit_when_idle: 0.0,
                poll_seconds: 0.05,
            };
            let stop = stop.clone();
            bots.push(
                std::thread::Builder::new()
                    .name(format!("bot-{}", i + 1))
                    .spawn(move || label_bot::run_until(&bot, &stop))?,
            );
        }
        tracing::info!(bots = args.bots, teacher = ?train.rlhf.teacher.kind, "label-bots answering");
    }

    // 3. The trainer, through the server.
    train.server.server = Some(url.clone());
    train.server.admin_token = Some(admin.clone());
    let result = super::train_rlhf::run(&train);
    stop.store(true, Ordering::Relaxed);
    let mut answered = 0;
    for b in bots {
        match b.join() {
            Ok(Ok(s)) => answered += s.answered,
            Ok(Err(e)) => tracing::warn!("a label-bot stopped: {e:#}"),
            Err(_) => tracing::warn!("a label-bot panicked"),
        }
    }
    let summary = match result {
        Ok(summary) => summary,
        Err(e) => {
            server.stop();
            return Err(e);
        }
    };

    // 4. Figures and the summary.
    let figures = out.join("figures");
    let plotted = super::plot::run(&PlotArgs {
        runs: vec![out.clone()],
        out: figures.clone(),
        smooth: 10,
    });
    if plotted.is_ok() {
        print_summary(&summary, &out, &figures, answered, args.human);
    }
    if args.human && !args.exit_when_done && plotted.is_ok() {
        println!();
        println!(
            "The run is finished; the labelling page says so. Progress and curves stay at {url}/"
        );
        println!("Press Ctrl-C to stop the server (or pass --exit-when-done next time).");
        if let Err(e) = server.wait_for_ctrl_c() {
            tracing::warn!("waiting for Ctrl-C: {e:#}; stopping the server now");
        }
    }
    server.stop();
    plotted?;
    Ok(summary)
}

/// `--max-pending` for `--human` when not given: a person answers a pair every few seconds
/// while PPO runs a batch in well under one, so a small bound keeps the person ahead of PPO —
/// the trainer waits for them rather than asking far ahead about segments of an older policy
/// — and leaves few pairs unanswered when training ends, while still keeping the next few
/// pairs ready on the server.
pub const HUMAN_MAX_PENDING: usize = 8;

fn print_summary(s: &RlhfSummary, out: &Path, figures: &Path, bot_answers: usize, human: bool) {
    println!();
    println!(
        "RLHF on {} (seed {}), {} env steps in {:.0} s",
        s.env, s.seed, s.global_step, s.wall_seconds
    );
    println!(
        "  final eval on the true reward: {:.1} ± {:.1} over {} episodes",
        s.mean_return, s.std_return, s.episodes
    );
    println!(
        "  labels: {} asked, {} used by the reward model, {} discarded{}",
        s.queries.asked,
        s.queries.labelled,
        s.queries.discarded,
        if human {
            String::new()
        } else {
            format!(" ({bot_answers} answers by the bots)")
        }
    );
    println!(
        "  r̂ vs r over the last 10% of training: Spearman {:.2}, Pearson {:.2}",
        s.late_spearman, s.late_pearson
    );
    println!("  run folder: {}", out.display());
    println!("  figures:    {}", figures.display());
    println!("  labels db:  {}", out.join("labels.db").display());
}

/// The labelling server on a runtime of its own, until [`EmbeddedServer::stop`].
struct EmbeddedServer {
    addr: std::net::SocketAddr,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<Result<()>>>,
}

impl EmbeddedServer {
    fn start(settings: server::config::Settings) -> Result<Self> {
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (shutdown, shutdown_rx) = tokio::sync::oneshot::channel::<()>();
        let thread =
            std::thread::Builder::new()
                .name("server".into())
                .spawn(move || -> Result<()> {
                    let rt = tokio::runtime::Builder::new_multi_thread()
                        .worker_threads(2)
                        .enable_all()
                        .build()?;
                    rt.block_on(async move {
                        let app = match server::startup::Application::build(settings).await {
                            Ok(app) => app,
                            Err(e) => {
                                let _ = ready_tx.send(Err(format!("{e:#}")));
                                return Ok(());
                            }
                        };
                        let _ = ready_tx.send(app.local_addr().map_err(|e| format!("{e:#}")));
                        app.run_until(async {
                            let _ = shutdown_rx.await;
                        })
                        .await
                    })
                })?;
        let addr = ready_rx
            .recv_timeout(Duration::from_secs(60))
            .context("the labelling server did not start")?
            .map_err(|e| anyhow::anyhow!("the labelling server: {e}"))?;
        Ok(Self {
            addr,
            shutdown: Some(shutdown),
            thread: Some(thread),
        })
    }

    /// Blocks until the process receives Ctrl-C (SIGINT).
    fn wait_for_ctrl_c(&self) -> Result<()> {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?
            .block_on(tokio::signal::ctrl_c())
            .context("listening for Ctrl-C")
    }

    fn stop(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            match t.join() {
                Ok(Err(e)) => tracing::warn!("the labelling server: {e:#}"),
                Err(_) => tracing::warn!("the labelling server panicked"),
                Ok(Ok(())) => {}
            }
        }
    }
}
