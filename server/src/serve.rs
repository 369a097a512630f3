//! Accepting and holding HTTP/1 connections: a bounded number, each closed when it is slow to
//! send a request head or sits idle, and all of them drained on shutdown.
//!
//! `axum::serve` offers none of these knobs (its hyper connection has no timer, so hyper's
//! header-read timeout never runs), so the loop is written here around the crates it wraps:
//! hyper's HTTP/1 connection builder with a tokio timer and `header_read_timeout`, and
//! hyper-util's `GracefulShutdown`. What is ours is only the accept loop and a semaphore of
//! connection slots.
//!
//! hyper starts the header-read timer whenever the connection waits for a request head: right
//! after the accept and again after each response. So one limit closes a silent socket, one that
//! trickles its head a byte at a time, and an idle keep-alive connection.

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;

/// How the server holds its connections (`--header-timeout-seconds`, `--max-connections`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionLimits {
    /// A connection that has not sent a whole request head this long after it opened, or
    /// after its last response, is closed.
    pub header_timeout: Duration,
    /// At most this many connections at once; beyond, new ones wait in the listen backlog
    /// until one closes.
    pub max_connections: usize,
}

impl Default for ConnectionLimits {
    /// The flags' defaults.
    fn default() -> Self {
        ConnectionLimits {
            header_timeout: Duration::from_secs(30),
            max_connections: 512,
        }
    }
}

/// Serve `router` on `listener` until `shutdown` resolves, then stop accepting, let the
/// requests in flight finish and close every connection.
pub async fn serve<F>(listener: TcpListener, router: Router, limits: ConnectionLimits, shutdown: F)
where
    F: Future<Output = ()> + Send + 'static,
{
    let mut http = http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout);
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    let graceful = GracefulShutdown::new();
    tokio::pin!(shutdown);
    loop {
        let slot = tokio::select! {
            slot = slots.clone().acquire_owned() => slot.expect("the semaphore is never closed"),
            () = &mut shutdown => break,
        };
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                Err(err) => {
                    accept_failed(err).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let connection = http.serve_connection(
            TokioIo::new(stream),
            TowerToHyperService::new(router.clone()),
        );
        let connection = graceful.watch(connection);
        tokio::spawn(async move {
            if let Err(err) = connection.await {
                // A client that went away, or one closed by the header timeout.
                tracing::debug!(%err, "connection closed");
            }
            drop(slot);
        });
    }
    drop(listener);
    graceful.shutdown().await;
}

/// A failed accept: the peer's trouble is skipped; anything else (out of file descriptors)
/// is logged and retried after a pause, as `axum::serve` does, rather than spinning.
async fn accept_failed(err: std::io::Error) {
    use std::io::ErrorKind;
    if matches!(
        err.kind(),
        ErrorKind::ConnectionRefused | ErrorKind::ConnectionAborted | ErrorKind::ConnectionReset
    ) {
        return;
    }
    tracing::error!(%err, "accepting a connection failed; retrying in 1 s");
    tokio::time::sleep(Duration::from_secs(1)).await;
}
