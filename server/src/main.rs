//! `server`: run the labelling service, manage its labellers, or migrate its store. See
//! `docs/SERVER.md`.

use anyhow::Context;
use clap::Parser;
use server::config::{Cli, Command, LabellerCommand};
use server::db::{Db, redacted};
use server::domain::LabellerName;
use server::routes::labellers::create_labeller;
use server::startup::{Application, shutdown_signal};
use server::telemetry::LogFormat;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let command = Cli::parse().into_command();
    let log_format = match &command {
        Command::Serve(args) => args.log_format,
        Command::Labeller { .. } | Command::Migrate { .. } => LogFormat::Text,
    };
    server::telemetry::init_as(
        log_format,
        server::telemetry::SERVER_FILTER,
        std::io::stderr,
        server::telemetry::colour_stderr(),
    );
    match command {
        Command::Serve(args) => {
            // A bad flag is a usage error (status 2), reported before anything is created.
            let settings = args.settings().unwrap_or_else(|err| err.exit());
            let app = Application::build(settings).await?;
            if let Some(token) = app.generated_admin_token() {
                println!("admin token (shown once, store it now): {}", token.expose());
            }
            println!("listening on http://{}", app.local_addr()?);
            app.run_until(shutdown_signal()).await
        }
        Command::Labeller {
            command:
                LabellerCommand::Add {
                    name,
                    database,
                    address,
                },
        } => {
            let name = LabellerName::parse(&name).map_err(|err| anyhow::anyhow!("{err}"))?;
            let db = Db::connect(&database.settings()).await?;
            let (id, token) = create_labeller(&db, &name)
                .await
                .context("creating the labeller")?;
            db.close().await;
            // The token alone on stdout (`TOKEN=$(server labeller add ada)`), the rest for people.
            println!("{}", token.expose());
            eprintln!(
                "labeller {id} {:?} added; its token (above) is shown only once. Its sign-in link:\n  {}",
                name.as_str(),
                address.sign_in_link(token.expose())
            );
            Ok(())
        }
        Command::Migrate { database } => {
            let settings = database.settings();
            let migrated = server::db::migrate(&settings).await?;
            let store = format!("{} store {}", migrated.backend, redacted(&settings.url));
            if migrated.applied.is_empty() {
                println!("{store}: up to date, nothing to apply");
            }
            for migration in &migrated.applied {
                println!("applied {} {}", migration.version, migration.description);
            }
            println!("{store}: at version {}", migrated.version);
            Ok(())
        }
    }
}
