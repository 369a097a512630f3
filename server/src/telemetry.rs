//! Logging: `tracing` to a writer of the caller's choice, filtered by `RUST_LOG`, coloured only
//! on a terminal (and never under `NO_COLOR`); as lines of text, or as one JSON object a line
//! for log shippers (`--log-format json`).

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
    init_as(LogFormat::Text, default_filter, writer, ansi);
}

/// How log lines are written (`--log-format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    /// `2026-12-18T02:29:33Z  INFO server::startup: message key=value`, for people.
    #[default]
    Text,
    /// One JSON object a line (`timestamp`, `level`, `fields.message`, `target`, the spans),
    /// for log shippers; never coloured.
    Json,
}

/// [`init`] in `format`.
pub fn init_as<W>(format: LogFormat, default_filter: &str, writer: W, ansi: bool)
where
    W: for<'a> MakeWriter<'a> + Send + Sync + 'static,
{
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default_filter));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer);
    let _already_set = match format {
        LogFormat::Text => builder.with_ansi(ansi).try_init(),
        LogFormat::Json => builder.json().with_ansi(false).try_init(),
    };
}

/// Whether log lines on stderr get colours: only when stderr is a terminal (a file or a pipe
/// would get the escape codes as text) and `NO_COLOR` is unset or empty (no-color.org).
pub fn colour_stderr() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}
