//! The `label-bot` binary: see `label-bot --help` and `trainer::label_bot`.

use clap::Parser;
use tracing_subscriber::EnvFilter;

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = trainer::label_bot::BotArgs::parse();
    match trainer::label_bot::run(&args) {
        Ok(s) => {
            tracing::info!(answered = s.answered, refused = s.refused, "label-bot done");
            println!(
                "{}",
                serde_json::json!({"answered": s.answered, "refused": s.refused})
            );
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
