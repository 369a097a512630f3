//! The `label-bot` binary: see `label-bot --help` and `trainer::labels::bot`.

use clap::Parser;

fn main() -> std::process::ExitCode {
    trainer::cli::init_logging();
    let args = trainer::labels::bot::BotArgs::parse();
    match trainer::labels::bot::run(&args) {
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
