//! Command line and environment: `server [serve] [flags]` and `server labeller add NAME`.
//!
//! Every flag of `serve` can also come from an `RLHF_*` environment variable. The parsed flags
//! become a [`Settings`], which is all that [`crate::startup::Application::build`] needs (tests
//! build one directly).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};

use crate::db::{DatabaseSettings, Synchronous};

/// The labelling service for learning from human preferences.
#[derive(Debug, Parser)]
#[command(name = "server", version, args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Flags of `serve`, which is what `server` alone does.
    #[command(flatten)]
    pub serve: ServeArgs,
}

impl Cli {
    /// The subcommand to run; `serve` when none was named.
    pub fn into_command(self) -> Command {
        self.command.unwrap_or(Command::Serve(self.serve))
    }
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the HTTP server (the default).
    Serve(ServeArgs),
    /// Manage labellers.
    Labeller {
        #[command(subcommand)]
        command: LabellerCommand,
    },
}

#[derive(Debug, Subcommand)]
pub enum LabellerCommand {
    /// Create a labeller and print its token (shown only once).
    Add {
        /// The labeller's display name.
        name: String,
        #[command(flatten)]
        database: DatabaseArgs,
    },
}

#[derive(Debug, Clone, Args)]
pub struct DatabaseArgs {
    /// SQLite database file, created (with its folder) on first start.
    #[arg(
        long,
        env = "RLHF_DATABASE_URL",
        default_value = "sqlite://data/rlhf.db"
    )]
    pub database_url: String,
    /// `normal`: durable against a crash of the server; `full`: also against power loss.
    #[arg(long, env = "RLHF_SYNCHRONOUS", value_enum, default_value = "normal")]
    pub synchronous: Synchronous,
}

impl DatabaseArgs {
    pub fn settings(&self) -> DatabaseSettings {
        DatabaseSettings {
            url: self.database_url.clone(),
            synchronous: self.synchronous,
            readers: 4,
        }
    }
}

#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// Address to listen on; port 0 picks a free port.
    #[arg(long, env = "RLHF_BIND", default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    #[command(flatten)]
    pub database: DatabaseArgs,
    /// How long a labeller holds a query before it goes back to the pool.
    #[arg(long, env = "RLHF_LEASE_SECONDS", default_value_t = 120,
          value_parser = clap::value_parser!(u64).range(1..=86_400))]
    pub lease_seconds: u64,
    /// The admin token. Without it the stored one is kept, or one is generated and printed once.
    #[arg(long, env = "RLHF_ADMIN_TOKEN", hide_env_values = true)]
    pub admin_token: Option<String>,
    /// Larger request bodies get 413.
    #[arg(long, env = "RLHF_MAX_BODY_BYTES", default_value_t = 4 * 1024 * 1024)]
    pub max_body_bytes: usize,
    /// Folder holding `static/` (served at /static).
    #[arg(long, env = "RLHF_WEB_DIR", default_value = default_web_dir())]
    pub web_dir: PathBuf,
}

fn default_web_dir() -> &'static str {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../web")
}

impl ServeArgs {
    pub fn settings(&self) -> Settings {
        Settings {
            bind: self.bind,
            database: self.database.settings(),
            lease: Duration::from_secs(self.lease_seconds),
            admin_token: self.admin_token.clone(),
            max_body_bytes: self.max_body_bytes,
            web_dir: self.web_dir.clone(),
            request_timeout: Duration::from_secs(30),
        }
    }
}

/// Everything the server needs to start.
#[derive(Debug, Clone)]
pub struct Settings {
    pub bind: SocketAddr,
    pub database: DatabaseSettings,
    pub lease: Duration,
    pub admin_token: Option<String>,
    pub max_body_bytes: usize,
    pub web_dir: PathBuf,
    pub request_timeout: Duration,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_subcommand_means_serve_with_defaults() {
        let cli = Cli::try_parse_from(["server"]).expect("parses");
        let Command::Serve(args) = cli.into_command() else {
            panic!("expected serve");
        };
        let settings = args.settings();
        assert_eq!(settings.bind.to_string(), "127.0.0.1:8080");
        assert_eq!(settings.lease, Duration::from_secs(120));
        assert_eq!(settings.max_body_bytes, 4 * 1024 * 1024);
        assert_eq!(settings.database.url, "sqlite://data/rlhf.db");
    }

    #[test]
    fn labeller_add_takes_a_name() {
        let cli = Cli::try_parse_from(["server", "labeller", "add", "ada"]).expect("parses");
        let Command::Labeller {
            command: LabellerCommand::Add { name, .. },
        } = cli.into_command()
        else {
            panic!("expected labeller add");
        };
        assert_eq!(name, "ada");
    }

    #[test]
    fn lease_must_be_positive() {
        assert!(Cli::try_parse_from(["server", "serve", "--lease-seconds", "0"]).is_err());
    }
}
