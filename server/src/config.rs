//! Command line and environment: `server [serve] [flags]`, `server labeller add NAME` and
//! `server migrate`.
//!
//! Every flag of `serve` can also come from an `RLHF_*` environment variable. The parsed flags
//! become a [`Settings`], which is all that [`crate::startup::Application::build`] needs (tests
//! build one directly).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};

use crate::db::{DatabaseSettings, Synchronous};
use crate::serve::ConnectionLimits;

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
    /// Apply the store's migrations it lacks and print them and its version: a SQLite file's
    /// (as `serve` does at start-up), or a PostgreSQL database's (`--database-url
    /// postgres://…`; the database must exist).
    Migrate {
        #[command(flatten)]
        database: DatabaseArgs,
    },
}

#[derive(Debug, Subcommand)]
pub enum LabellerCommand {
    /// Create a labeller: print its token (shown only once) on stdout, and its sign-in link.
    Add {
        /// The labeller's display name.
        name: String,
        #[command(flatten)]
        database: DatabaseArgs,
        #[command(flatten)]
        address: AddressArgs,
    },
}

/// Where labellers reach the server, for the sign-in link `labeller add` prints.
#[derive(Debug, Clone, Args)]
pub struct AddressArgs {
    /// The address the server listens on (as `serve --bind`); the link uses it unless
    /// `--public-url` is given.
    #[arg(long, env = "RLHF_BIND", default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    /// The server's address as labellers reach it (behind a proxy, or another host name),
    /// e.g. `https://label.example.org`.
    #[arg(long, env = "RLHF_PUBLIC_URL", value_parser = parse_public_url)]
    pub public_url: Option<String>,
}

impl AddressArgs {
    /// The base URL labellers open, without a trailing slash.
    pub fn base_url(&self) -> String {
        if let Some(url) = &self.public_url {
            return url.clone();
        }
        // An address that listens on every interface is not one to browse to.
        let host = match self.bind.ip() {
            ip if ip.is_unspecified() => "localhost".to_owned(),
            std::net::IpAddr::V6(ip) => format!("[{ip}]"),
            ip => ip.to_string(),
        };
        format!("http://{host}:{}", self.bind.port())
    }

    /// The link that signs a labeller in with `token` (`GET /label?token=…`).
    pub fn sign_in_link(&self, token: &str) -> String {
        format!("{}/label?token={token}", self.base_url())
    }
}

fn parse_public_url(text: &str) -> Result<String, String> {
    let url = text.trim().trim_end_matches('/');
    let rest = url
        .strip_prefix("http://")
        .or_else(|| url.strip_prefix("https://"))
        .ok_or("must start with http:// or https://")?;
    if rest.is_empty() || rest.contains(char::is_whitespace) {
        return Err("must name a host, e.g. https://label.example.org".to_owned());
    }
    Ok(url.to_owned())
}

#[derive(Debug, Clone, Args)]
pub struct DatabaseArgs {
    /// SQLite database file, created (with its folder) on first start; or a PostgreSQL
    /// database, `postgres://USER:PASSWORD@HOST/DB`, which must exist (migrated at start-up).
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
    /// How log lines are written to stderr: text for people, or one JSON object a line.
    #[arg(long, env = "RLHF_LOG_FORMAT", value_enum, default_value_t = crate::telemetry::LogFormat::Text)]
    pub log_format: crate::telemetry::LogFormat,
    /// Address to listen on; port 0 picks a free port.
    #[arg(long, env = "RLHF_BIND", default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    #[command(flatten)]
    pub database: DatabaseArgs,
    /// How long a labeller holds a query before it goes back to the pool.
    #[arg(long, env = "RLHF_LEASE_SECONDS", default_value_t = 120,
          value_parser = clap::value_parser!(u64).range(1..=86_400))]
    pub lease_seconds: u64,
    /// The admin token (at least 32 characters), replacing the stored one. Without it (or
    /// `--admin-token-file`) the stored one is kept, or one is generated and printed once.
    /// On the command line `ps` shows it to every user of the machine: prefer the
    /// environment variable or `--admin-token-file`.
    #[arg(long, env = "RLHF_ADMIN_TOKEN", hide_env_values = true)]
    pub admin_token: Option<String>,
    /// A file whose first line is the admin token (as `--admin-token`, which it excludes).
    #[arg(long, env = "RLHF_ADMIN_TOKEN_FILE", conflicts_with = "admin_token")]
    pub admin_token_file: Option<PathBuf>,
    /// Larger request bodies get 413.
    #[arg(long, env = "RLHF_MAX_BODY_BYTES", default_value_t = 4 * 1024 * 1024)]
    pub max_body_bytes: usize,
    /// Serve `static/` of this folder at /static instead of the copy built into the binary
    /// (for working on the pages' scripts and styles: `--web-dir web`).
    #[arg(long, env = "RLHF_WEB_DIR")]
    pub web_dir: Option<PathBuf>,
    /// The labelling page takes no answer before both clips have played through once.
    #[arg(long, env = "RLHF_WATCH_FIRST", default_value_t = true,
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub watch_first: bool,
    /// The labelling page holds an answer this long ("Recorded: Left — Undo") before sending
    /// it; 0 sends at once.
    #[arg(long, env = "RLHF_UNDO_SECONDS", default_value_t = 2.0,
          value_parser = parse_undo_seconds)]
    pub undo_seconds: f64,
    /// At most this many answers per labeller a minute (a token bucket holding a twelfth of
    /// it, at least one); more get 429 with Retry-After. 0: no cap.
    #[arg(long, env = "RLHF_MAX_ANSWERS_PER_MINUTE", default_value_t = 0)]
    pub max_answers_per_minute: u32,
    /// The labelling page shows a new labeller the task's instructions and two worked
    /// example pairs before its first pair (skippable, once per labeller).
    #[arg(long, env = "RLHF_ONBOARDING", default_value_t = true,
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub onboarding: bool,
    /// Show each labeller a pair in an order drawn at random for its lease (and store the
    /// answer about the pair as posted), so a leaning to one side cancels out. false: every
    /// pair as posted.
    #[arg(long, env = "RLHF_SWAP_SIDES", default_value_t = true,
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub swap_sides: bool,
    /// After this many preference answers a labeller's next pair is a check (a gold pair or a
    /// repeat of a pair it answered), if one is waiting for it. 0: never.
    #[arg(long, env = "RLHF_CHECK_EVERY", default_value_t = 10)]
    pub check_every: u32,
    /// A connection that has not sent a whole request head this many seconds after it opened
    /// or after its last response (slow, silent or idle) is closed.
    #[arg(long, env = "RLHF_HEADER_TIMEOUT_SECONDS", default_value_t = 30,
          value_parser = clap::value_parser!(u64).range(1..=3_600))]
    pub header_timeout_seconds: u64,
    /// At most this many connections at once; more wait until one closes.
    #[arg(long, env = "RLHF_MAX_CONNECTIONS", default_value_t = 512,
          value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub max_connections: u32,
}

fn parse_undo_seconds(text: &str) -> Result<f64, String> {
    let seconds: f64 = text
        .parse()
        .map_err(|_| "must be a number of seconds".to_owned())?;
    if !(0.0..=30.0).contains(&seconds) {
        return Err("must be between 0 and 30 seconds".to_owned());
    }
    Ok(seconds)
}

/// The fewest characters of an admin token chosen by the operator (a generated one has 68).
pub const MIN_ADMIN_TOKEN_CHARS: usize = 32;

/// A command-line error naming the flag, in clap's format (`error: …`, exit status 2). It never
/// holds the token itself.
fn flag_error(message: String) -> clap::Error {
    clap::Error::raw(clap::error::ErrorKind::InvalidValue, format!("{message}\n"))
}

impl ServeArgs {
    /// The admin token chosen with `--admin-token`, `RLHF_ADMIN_TOKEN` or `--admin-token-file`,
    /// checked to be at least [`MIN_ADMIN_TOKEN_CHARS`] long; `None` if none was.
    pub fn chosen_admin_token(&self) -> Result<Option<String>, clap::Error> {
        let (token, flag) = match (&self.admin_token, &self.admin_token_file) {
            (Some(token), _) => (
                token.trim().to_owned(),
                "--admin-token (RLHF_ADMIN_TOKEN)".to_owned(),
            ),
            (None, Some(file)) => {
                let flag = format!("--admin-token-file {}", file.display());
                let text = std::fs::read_to_string(file)
                    .map_err(|err| flag_error(format!("{flag}: cannot read it: {err}")))?;
                let first = text.lines().next().unwrap_or_default().trim().to_owned();
                (first, flag)
            }
            (None, None) => return Ok(None),
        };
        let chars = token.chars().count();
        if chars < MIN_ADMIN_TOKEN_CHARS {
            return Err(flag_error(format!(
                "{flag}: a chosen admin token must be at least {MIN_ADMIN_TOKEN_CHARS} characters, \
                 this one has {chars}; e.g. `od -An -N16 -tx1 /dev/urandom | tr -d ' \\n'`, \
                 or leave it out to have one generated"
            )));
        }
        Ok(Some(token))
    }

    /// The settings these flags give; an error names the flag at fault.
    pub fn settings(&self) -> Result<Settings, clap::Error> {
        Ok(Settings {
            bind: self.bind,
            database: self.database.settings(),
            lease: Duration::from_secs(self.lease_seconds),
            admin_token: self.chosen_admin_token()?,
            max_body_bytes: self.max_body_bytes,
            web_dir: self.web_dir.clone(),
            request_timeout: Duration::from_secs(30),
            check_every: self.check_every,
            connections: ConnectionLimits {
                header_timeout: Duration::from_secs(self.header_timeout_seconds),
                max_connections: self.max_connections as usize,
            },
            answers: AnswerRules {
                watch_first: self.watch_first,
                undo: Duration::from_secs_f64(self.undo_seconds),
                max_per_minute: (self.max_answers_per_minute > 0)
                    .then_some(self.max_answers_per_minute),
                swap_sides: self.swap_sides,
                onboarding: self.onboarding,
            },
        })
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
    /// `Some(dir)`: serve `dir/static/` at /static; `None`: the files built into the binary.
    pub web_dir: Option<PathBuf>,
    pub request_timeout: Duration,
    /// A check query after this many preference answers of a labeller; 0: never.
    pub check_every: u32,
    pub connections: ConnectionLimits,
    pub answers: AnswerRules,
}

/// How answers are taken: what the labelling page enforces (`watch_first`, `undo`) and the
/// server's per-labeller cap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnswerRules {
    /// The page takes no answer before both clips have played through once.
    pub watch_first: bool,
    /// The page holds an answer this long, with an Undo, before sending it.
    pub undo: Duration,
    /// At most this many answers per labeller a minute (429 beyond); `None`: no cap.
    pub max_per_minute: Option<u32>,
    /// Each lease shows its pair in a random order, and its answer is mirrored back.
    pub swap_sides: bool,
    /// The page shows a new labeller the instructions and worked examples first.
    pub onboarding: bool,
}

impl Default for AnswerRules {
    /// The flags' defaults.
    fn default() -> Self {
        AnswerRules {
            watch_first: true,
            undo: Duration::from_secs(2),
            max_per_minute: None,
            swap_sides: true,
            onboarding: true,
        }
    }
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
        let settings = args.settings().expect("valid flags");
        assert_eq!(settings.bind.to_string(), "127.0.0.1:8080");
        assert_eq!(settings.lease, Duration::from_secs(120));
        assert_eq!(settings.max_body_bytes, 4 * 1024 * 1024);
        assert_eq!(settings.database.url, "sqlite://data/rlhf.db");
        assert_eq!(settings.answers, AnswerRules::default());
        assert_eq!(settings.connections, ConnectionLimits::default());
    }

    #[test]
    fn connection_limits_come_from_their_flags() {
        let cli = Cli::try_parse_from([
            "server",
            "--header-timeout-seconds",
            "5",
            "--max-connections",
            "64",
        ])
        .expect("parses");
        let Command::Serve(args) = cli.into_command() else {
            panic!("expected serve");
        };
        let limits = args.settings().expect("valid flags").connections;
        assert_eq!(limits.header_timeout, Duration::from_secs(5));
        assert_eq!(limits.max_connections, 64);
        for bad in [
            ["--max-connections", "0"],
            ["--header-timeout-seconds", "0"],
        ] {
            assert!(Cli::try_parse_from(["server", bad[0], bad[1]]).is_err());
        }
    }

    #[test]
    fn answer_rules_come_from_their_flags() {
        let cli = Cli::try_parse_from([
            "server",
            "--watch-first",
            "false",
            "--undo-seconds",
            "0.5",
            "--max-answers-per-minute",
            "30",
        ])
        .expect("parses");
        let Command::Serve(args) = cli.into_command() else {
            panic!("expected serve");
        };
        let rules = args.settings().expect("valid flags").answers;
        assert!(!rules.watch_first);
        assert_eq!(rules.undo, Duration::from_millis(500));
        assert_eq!(rules.max_per_minute, Some(30));
        for bad in ["-1", "31", "x"] {
            assert!(Cli::try_parse_from(["server", "--undo-seconds", bad]).is_err());
        }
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
    fn migrate_takes_a_database_url() {
        let cli = Cli::try_parse_from([
            "server",
            "migrate",
            "--database-url",
            "postgres://rlhf@db/rlhf",
        ])
        .expect("parses");
        let Command::Migrate { database } = cli.into_command() else {
            panic!("expected migrate");
        };
        assert_eq!(database.settings().url, "postgres://rlhf@db/rlhf");
    }

    fn address(args: &[&str]) -> AddressArgs {
        let mut argv = vec!["server", "labeller", "add", "ada"];
        argv.extend_from_slice(args);
        let cli = Cli::try_parse_from(argv).expect("parses");
        let Command::Labeller {
            command: LabellerCommand::Add { address, .. },
        } = cli.into_command()
        else {
            panic!("expected labeller add");
        };
        address
    }

    #[test]
    fn the_sign_in_link_uses_the_bind_address_or_the_public_url() {
        assert_eq!(
            address(&[]).sign_in_link("lab_x"),
            "http://127.0.0.1:8080/label?token=lab_x"
        );
        assert_eq!(
            address(&["--bind", "0.0.0.0:9000"]).sign_in_link("lab_x"),
            "http://localhost:9000/label?token=lab_x"
        );
        assert_eq!(
            address(&["--bind", "[::1]:9000"]).base_url(),
            "http://[::1]:9000"
        );
        assert_eq!(
            address(&["--public-url", "https://label.example.org/"]).sign_in_link("lab_x"),
            "https://label.example.org/label?token=lab_x"
        );
        assert!(parse_public_url("label.example.org").is_err());
        assert!(parse_public_url("https://").is_err());
    }

    fn serve_args(args: &[&str]) -> ServeArgs {
        let mut argv = vec!["server", "serve"];
        argv.extend_from_slice(args);
        match Cli::try_parse_from(argv).expect("parses").into_command() {
            Command::Serve(args) => args,
            _ => panic!("expected serve"),
        }
    }

    #[test]
    fn a_chosen_admin_token_has_at_least_32_characters_and_may_come_from_a_file() {
        let long = "adm_0123456789abcdef0123456789abcdef";
        let args = serve_args(&["--admin-token", long]);
        assert_eq!(
            args.chosen_admin_token().expect("long enough").as_deref(),
            Some(long)
        );
        let err = serve_args(&["--admin-token", "adm_short-secret"])
            .chosen_admin_token()
            .expect_err("too short")
            .to_string();
        assert!(
            err.contains("--admin-token") && err.contains("at least 32"),
            "{err}"
        );
        assert!(
            !err.contains("short-secret"),
            "the token is not echoed: {err}"
        );

        let dir = std::env::temp_dir().join(format!("rlhf-config-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a folder");
        let file = dir.join("admin-token");
        std::fs::write(&file, format!("{long}\n")).expect("written");
        let path = file.to_str().expect("utf-8");
        let args = serve_args(&["--admin-token-file", path]);
        assert_eq!(
            args.chosen_admin_token().expect("read").as_deref(),
            Some(long)
        );
        std::fs::write(&file, "adm_short-secret\n").expect("written");
        let err = args
            .chosen_admin_token()
            .expect_err("too short")
            .to_string();
        assert!(
            err.contains("--admin-token-file") && !err.contains("short-secret"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).expect("cleaned up");
        let missing = serve_args(&["--admin-token-file", "/nonexistent/admin-token"]);
        assert!(missing.chosen_admin_token().is_err());
        assert!(
            serve_args(&[])
                .chosen_admin_token()
                .expect("none")
                .is_none()
        );
        assert!(
            Cli::try_parse_from(["server", "--admin-token", long, "--admin-token-file", path])
                .is_err(),
            "one or the other"
        );
    }

    #[test]
    fn lease_must_be_positive() {
        assert!(Cli::try_parse_from(["server", "serve", "--lease-seconds", "0"]).is_err());
    }
}
