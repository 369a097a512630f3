//! Building and running the application: state, router, layers, listener, shutdown.
//!
//! [`Application::build`] binds the listener before anything else, so `127.0.0.1:0` gives a
//! free port that tests read back with [`Application::port`]. [`app`] is the whole router
//! over a given state, for tests that want to call it without a socket.

use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;

use anyhow::Context;
use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{HeaderValue, Response, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::IntoResponse;
use tokio::net::TcpListener;
use tower_http::compression::CompressionLayer;
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

use crate::auth;
use crate::config::Settings;
use crate::db::{Db, Unwritable};
use crate::error::ApiError;
use crate::leasing::Rules;
use crate::prometheus::{self, Metrics};
use crate::ratecap::AnswerCap;
use crate::serve::{self, ConnectionLimits};
use crate::state::{AppState, KnownLabellers, Shared};
use crate::token::Token;
use crate::writer::Writer;
use crate::{checkpoint, openapi, routes};

/// The router with its layers, static files and fallbacks.
pub fn app(state: AppState, settings: &Settings) -> Router {
    let router = match &settings.web_dir {
        Some(dir) => routes::router().merge(routes::assets::from_dir(dir.join("static"))),
        None => routes::router().merge(routes::assets::router()),
    }
    .merge(openapi::router());
    router
        .fallback(|| async { ApiError::NotFound("route") })
        .method_not_allowed_fallback(|| async { ApiError::MethodNotAllowed })
        .layer(middleware::from_fn_with_state(
            state.clone(),
            refuse_writes_to_a_replaced_file,
        ))
        .layer(DefaultBodyLimit::max(settings.max_body_bytes))
        .layer(CompressionLayer::new())
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            settings.request_timeout,
        ))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            prometheus::record_request,
        ))
        .layer(TraceLayer::new_for_http().make_span_with(request_span))
        // Outermost, so that every response has them, a timeout's 408 included.
        .layer(SetResponseHeaderLayer::overriding(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::CONTENT_SECURITY_POLICY,
            page_csp,
        ))
        .with_state(state)
}

/// A request that may write (any method but GET, HEAD, OPTIONS, TRACE) is 503
/// `database_replaced` once the database path no longer names the file the server opened:
/// the pools would go on writing to a deleted file, lost at the next start. (The hot path's
/// writes, `GET next` included, are checked by the writer thread before each batch.)
async fn refuse_writes_to_a_replaced_file(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> axum::response::Response {
    if !request.method().is_safe()
        && let Err(replaced) = state.db.check_file()
    {
        tracing::error!(file = %state.db.describe(), "{replaced}");
        return ApiError::Unavailable(replaced).into_response();
    }
    next.run(request).await
}

/// [`routes::pages::PAGE_CSP`] for an HTML response that has no policy of its own (the
/// sign-in page's 401, a page's error): no HTML page of this server can be framed or run
/// another origin's script.
fn page_csp<B>(response: &Response<B>) -> Option<HeaderValue> {
    let content_type = response.headers().get(header::CONTENT_TYPE)?.as_bytes();
    content_type
        .starts_with(b"text/html")
        .then(|| HeaderValue::from_static(routes::pages::PAGE_CSP))
}

/// The span of one request: its method and path, never its query string, which can hold a
/// token (`/label?token=…`, `/admin?token=…`). tower-http's default span records the whole URI.
fn request_span<B>(request: &axum::http::Request<B>) -> tracing::Span {
    tracing::debug_span!(
        "request",
        method = %request.method(),
        path = request.uri().path(),
        version = ?request.version(),
    )
}

/// A bound, migrated, ready-to-run server.
#[derive(Debug)]
pub struct Application {
    listener: TcpListener,
    router: Router,
    db: Db,
    /// For the checkpointer; dropped at shutdown so that the writer thread can end.
    writer: Writer,
    writer_task: tokio::task::JoinHandle<()>,
    connections: ConnectionLimits,
    generated_admin_token: Option<Token>,
}

impl Application {
    pub async fn build(settings: Settings) -> anyhow::Result<Application> {
        let listener = TcpListener::bind(settings.bind)
            .await
            .with_context(|| format!("binding {}", settings.bind))?;
        let db = Db::connect(&settings.database).await?;
        let (admin, generated_admin_token) =
            auth::admin_token(&db, settings.admin_token.as_deref()).await?;
        let rules = Rules {
            check_every: u64::from(settings.check_every),
            swap_sides: settings.answers.swap_sides,
        };
        let metrics = Metrics::new().context("building the metrics recorder")?;
        let (writer, writer_task) = Writer::spawn(&db, rules, metrics.writer()).await?;
        // A store that cannot be written is a start-up error, not a server that answers
        // `/healthz` while every write fails.
        if let Err(err) = writer.probe(routes::READY_PATIENCE).await {
            let why = match Unwritable::find(err.as_ref()) {
                Some(unwritable) => format!("{unwritable} ({err:#})"),
                None => format!("{err:#}"),
            };
            anyhow::bail!("the database {} does not take writes: {why}", db.describe());
        }
        let state = AppState::new(Shared {
            db: db.clone(),
            writer: writer.clone(),
            admin,
            lease: settings.lease,
            known_labellers: KnownLabellers::load(&db).await?,
            answers: settings.answers,
            answer_cap: settings.answers.max_per_minute.map(AnswerCap::new),
            series: metrics.series_cache(),
            metrics,
        });
        Ok(Application {
            listener,
            router: app(state, &settings),
            db,
            writer,
            writer_task,
            connections: settings.connections,
            generated_admin_token,
        })
    }

    pub fn local_addr(&self) -> anyhow::Result<SocketAddr> {
        self.listener
            .local_addr()
            .context("reading the bound address")
    }

    pub fn port(&self) -> anyhow::Result<u16> {
        Ok(self.local_addr()?.port())
    }

    /// The admin token generated on this first start, to be shown once; `None` otherwise.
    pub fn generated_admin_token(&self) -> Option<&Token> {
        self.generated_admin_token.as_ref()
    }

    /// Serve until `shutdown` resolves, let in-flight requests finish, then close the store.
    pub async fn run_until<F>(self, shutdown: F) -> anyhow::Result<()>
    where
        F: Future<Output = ()> + Send + 'static,
    {
        // PostgreSQL checkpoints its own WAL.
        let checkpointer = self.db.reader.sqlite().map(|reader| {
            checkpoint::spawn_checkpointer(reader, Duration::from_secs(1), self.writer)
        });
        serve::serve(self.listener, self.router, self.connections, shutdown).await;
        if let Some(checkpointer) = checkpointer {
            checkpointer.abort();
            let _ = checkpointer.await;
        }
        // The router (and with it every handle to the writer) is gone: the writer finishes
        // its queue and stops.
        if tokio::time::timeout(Duration::from_secs(10), self.writer_task)
            .await
            .is_err()
        {
            tracing::warn!("the writer did not stop within 10 s");
        }
        self.db.close().await;
        Ok(())
    }
}

/// Resolves on Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(err) = tokio::signal::ctrl_c().await {
            tracing::error!(%err, "cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut sigterm) => {
                sigterm.recv().await;
            }
            Err(err) => {
                tracing::error!(%err, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = terminate => {},
    }
    tracing::info!("shutting down: finishing requests in flight");
}
