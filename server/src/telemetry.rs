//! Logging: `tracing` to a writer of the caller's choice, filtered by `RUST_LOG`, coloured only
//! on a terminal (and never under `NO_COLOR`).

use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::MakeWriter;

/// The server's filter when `RUST_LOG` is unset (the load benchmark installs the same, so
/// that it pays for the same spans).
pub const SERVER_FILTER: &str = "info,tower_http=info,sqlx=warn";

/// Install the global subscriber; `default_filter` applies when `RUST_LOG` is unset; `ansi`
/// colours the lines (see [`colour_stderr`]). Does nothing if one is already installed (tests
/// call this once per test).
pub fn init<W>(default_filter: &str, writer: W, ansi: bool)
where
    W: for<'a> MakeWriter<'a> + Send + Sync + 'static,
{
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default_filter));
    let _already_set = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer)
        .with_ansi(ansi)
        .try_init();
}

/// Whether log lines on stderr get colours: only when stderr is a terminal (a file or a pipe
/// would get the escape codes as text) and `NO_COLOR` is unset or empty (no-color.org).
pub fn colour_stderr() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}
