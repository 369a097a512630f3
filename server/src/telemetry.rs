//! Logging: `tracing` to a writer of the caller's choice, filtered by `RUST_LOG`.

use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::MakeWriter;

/// The server's filter when `RUST_LOG` is unset (the load benchmark installs the same, so
/// that it pays for the same spans).
pub const SERVER_FILTER: &str = "info,tower_http=info,sqlx=warn";

/// Install the global subscriber; `default_filter` applies when `RUST_LOG` is unset.
/// Does nothing if one is already installed (tests call this once per test).
pub fn init<W>(default_filter: &str, writer: W)
where
    W: for<'a> MakeWriter<'a> + Send + Sync + 'static,
{
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default_filter));
    let _already_set = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer)
        .try_init();
}
