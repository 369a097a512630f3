//! The `trainer` binary: see `trainer --help` and the README.

fn main() -> std::process::ExitCode {
    trainer::cli::init_logging();
    let cli = trainer::cli::Cli::parse_env();
    match trainer::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
