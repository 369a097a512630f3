//! The `trainer` command line: `train`, `eval`, `replay`, `plot`, `bench`, `bench-rlhf`, `pipeline`,
//! `study`.
//!
//! `pipeline` (the labelling server in this process) is the cargo feature `pipeline`, on by
//! default; the rest of the crate never links the server.

pub mod bench;
#[cfg(feature = "pipeline")]
pub mod pipeline;
pub mod plot;
pub mod replay;
pub mod study;
pub mod train;
pub mod train_rlhf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::io::Read;
use std::path::PathBuf;

/// Reinforcement learning from human preferences: PPO on Gymnasium-exact environments.
#[derive(Parser, Debug)]
#[command(name = "trainer", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Train a policy (PPO) and write a run folder with config, metrics and checkpoints.
    Train(Box<train::TrainArgs>),
    /// The whole pipeline on the embedded default: a labelling server on a SQLite file, label-bots
    /// (or, with --human, you in the browser), and the RLHF trainer asking it; ends with a summary
    /// and figures.
    #[cfg(feature = "pipeline")]
    Pipeline(Box<pipeline::PipelineArgs>),
    /// Evaluate a checkpoint deterministically on the true reward; the last stdout line is JSON.
    Eval(EvalArgs),
    /// Step an environment from a given state through given actions (JSON on stdin and stdout).
    Replay,
    /// Draw PNG and SVG figures of run folders (runs differing only in seed: mean ± std).
    Plot(plot::PlotArgs),
    /// Print the RLHF pipeline's speed figures: r̂ inference, reward-model update, and the
    /// wall-time split of a whole run (async and --sync-reward).
    BenchRlhf(BenchRlhfArgs),
    /// Print speed figures: env steps/s, policy inference, PPO update, a short run.
    Bench(bench::BenchArgs),
    /// Run a set of configurations × seeds (the seed's §4 experiments), then write figures and
    /// a summary table; resumable (`trainer study --list` shows the shipped sets).
    Study(study::StudyArgs),
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// A checkpoint file, or a run folder (its final `agent.safetensors` is used).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Episodes to average over.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Seed of the first episode's reset (episode k uses seed + k).
    #[arg(long, default_value_t = 10_000)]
    pub seed: u64,
}

#[derive(clap::Args, Debug)]
pub struct BenchRlhfArgs {
    /// Env steps of the whole-run benchmark (the figure quoted in the docs is 1,000,000; 0 = skip it).
    #[arg(long, default_value_t = 1_000_000)]
    pub run_steps: usize,
}

impl Cli {
    /// Parses a command line (`argv[0]` first) and applies the learned-reward defaults
    /// ([`train::TrainArgs::apply_learned_defaults`]) to the PPO flags the user left unset.
    pub fn parse_args<I, T>(argv: I) -> Result<Self, clap::Error>
    where
        I: IntoIterator<Item = T>,
        T: Into<std::ffi::OsString> + Clone,
    {
        use clap::{CommandFactory, FromArgMatches};
        let matches = Self::command().try_get_matches_from(argv)?;
        let mut cli = Self::from_arg_matches(&matches)?;
        let explicit = |sub: &str, id: &str| {
            matches.subcommand_matches(sub).is_some_and(|m| {
                m.value_source(id)
                    .is_some_and(|s| s != clap::parser::ValueSource::DefaultValue)
            })
        };
        match &mut cli.command {
            Command::Train(args) => args.apply_learned_defaults(|id| explicit("train", id)),
            #[cfg(feature = "pipeline")]
            Command::Pipeline(args) => {
                args.train.reward = train::RewardSource::Learned;
                args.train
                    .apply_learned_defaults(|id| explicit("pipeline", id));
                if args.human && !explicit("pipeline", "max_pending") {
                    args.train.rlhf.max_pending = pipeline::HUMAN_MAX_PENDING;
                }
            }
            _ => {}
        }
        Ok(cli)
    }

    /// [`Cli::parse_args`] on the process's arguments; prints the error and exits on bad input.
    pub fn parse_env() -> Self {
        Self::parse_args(std::env::args_os()).unwrap_or_else(|e| e.exit())
    }
}

/// Logs to stderr, at `info` unless `RUST_LOG` says otherwise (stdout is for results); in
/// colour only on a terminal without `NO_COLOR` (a log file gets no escape codes).
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(colour_stderr())
        .init();
}

/// Whether stderr is a terminal and `NO_COLOR` is unset or empty.
fn colour_stderr() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(args) => {
            // The RLHF run plugs into the same loop (`train::run_loop`) as plain PPO.
            if args.reward == train::RewardSource::Learned || args.resume.is_some() {
                train_rlhf::run(&args).map(|_| ())
            } else {
                train::run(&args)
            }
        }
        #[cfg(feature = "pipeline")]
        Command::Pipeline(args) => pipeline::run(&args).map(|_| ()),
        Command::Eval(args) => {
            let path = train::resolve_checkpoint(&args.checkpoint)?;
            let (agent, _) = crate::ppo::Agent::load(&path)?;
            let result = crate::ppo::evaluate(&agent, args.episodes, args.seed)?;
            println!("{}", serde_json::to_string(&result)?);
            Ok(())
        }
        Command::Replay => {
            let mut text = String::new();
            std::io::stdin().read_to_string(&mut text)?;
            let out = replay::replay(&replay::parse_input(&text)?)?;
            println!("{}", serde_json::to_string(&out)?);
            Ok(())
        }
        Command::Bench(args) => bench::run(&args),
        Command::Plot(args) => plot::run(&args),
        Command::Study(args) => study::run(&args),
        Command::BenchRlhf(args) => bench::run_rlhf(args.run_steps),
    }
}
