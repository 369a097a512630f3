//! The operator's metrics: `GET /metrics` (admin token) in Prometheus' text format.
//!
//! Each application owns its recorder (metrics-exporter-prometheus's, which renders the text
//! format), not the process-wide one of the `metrics` macros, so that two servers in one
//! process (the tests) do not count each other's requests. What is measured and where:
//!
//! - `rlhf_http_requests_total{route, method, status}` and
//!   `rlhf_http_request_duration_seconds{route, method}` (histogram): every response, by the
//!   route's pattern (`/api/v1/queries/{id}/answer`, never the path itself: the ids would make a
//!   series each), `unmatched` for the fallback; [`record_request`], a middleware.
//! - `rlhf_writer_batch_size` and `rlhf_writer_batch_seconds` (histograms): each batch of the
//!   writer thread ([`WriterMetrics`]); `rlhf_writer_queue_depth`: jobs waiting for it, read
//!   at the scrape.
//! - `rlhf_lease_book_open_queries`, `rlhf_lease_book_parked_entries` and
//!   `rlhf_queries{state="free"|"full"}` (open queries with a free slot, and those without),
//!   set by the writer after each batch; `rlhf_queries{state="completed"}`, counted at the scrape
//!   (an index-only count).
//! - `rlhf_wal_bytes`: the WAL file's size at the scrape.
//! - `rlhf_metric_series_reads_total{cache="hit"|"miss"}`: reads of a run's metric series,
//!   served from [`crate::series_cache`] or read from the store.

use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;
use metrics::{Counter, Gauge, Histogram, Key, Label, Metadata, Recorder};
use metrics_exporter_prometheus::{
    Matcher, PrometheusBuilder, PrometheusHandle, PrometheusRecorder,
};

use crate::series_cache::SeriesCache;
use crate::state::AppState;

/// Request latency buckets, seconds: from a lease on an idle server (~0.2 ms) to the 30-s
/// request timeout.
const LATENCY_BUCKETS: &[f64] = &[
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
];

/// Batch size buckets: powers of two up to the writer's largest batch (256).
const BATCH_BUCKETS: &[f64] = &[1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0];

fn metadata() -> Metadata<'static> {
    Metadata::new(module_path!(), metrics::Level::INFO, Some(module_path!()))
}

/// One application's recorder and the handle that renders it.
pub struct Metrics {
    recorder: PrometheusRecorder,
    handle: PrometheusHandle,
}

impl std::fmt::Debug for Metrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Metrics").finish_non_exhaustive()
    }
}

impl Metrics {
    pub fn new() -> anyhow::Result<Metrics> {
        let recorder = PrometheusBuilder::new()
            .set_buckets_for_metric(Matcher::Suffix("_seconds".to_owned()), LATENCY_BUCKETS)?
            .set_buckets_for_metric(
                Matcher::Full("rlhf_writer_batch_size".to_owned()),
                BATCH_BUCKETS,
            )?
            .build_recorder();
        let handle = recorder.handle();
        Ok(Metrics { recorder, handle })
    }

    fn counter(&self, name: &'static str, labels: Vec<Label>) -> Counter {
        self.recorder
            .register_counter(&Key::from_parts(name, labels), &metadata())
    }

    fn gauge(&self, name: &'static str, labels: Vec<Label>) -> Gauge {
        self.recorder
            .register_gauge(&Key::from_parts(name, labels), &metadata())
    }

    fn histogram(&self, name: &'static str, labels: Vec<Label>) -> Histogram {
        self.recorder
            .register_histogram(&Key::from_parts(name, labels), &metadata())
    }

    /// The handles the writer thread records into.
    pub fn writer(&self) -> WriterMetrics {
        WriterMetrics {
            batch_size: self.histogram("rlhf_writer_batch_size", vec![]),
            batch_seconds: self.histogram("rlhf_writer_batch_seconds", vec![]),
            open_queries: self.gauge("rlhf_lease_book_open_queries", vec![]),
            parked_entries: self.gauge("rlhf_lease_book_parked_entries", vec![]),
            free_queries: self.gauge("rlhf_queries", vec![Label::new("state", "free")]),
            full_queries: self.gauge("rlhf_queries", vec![Label::new("state", "full")]),
        }
    }

    /// The cache of run-metric answers, counting its reads into
    /// `rlhf_metric_series_reads_total{cache="hit"|"miss"}`.
    pub fn series_cache(&self) -> SeriesCache {
        let reads = |cache| {
            self.counter(
                "rlhf_metric_series_reads_total",
                vec![Label::new("cache", cache)],
            )
        };
        SeriesCache::new(reads("hit"), reads("miss"))
    }

    /// The text of a scrape, with what is read at the scrape set first.
    pub fn render(&self, at_scrape: Scrape) -> String {
        self.gauge("rlhf_writer_queue_depth", vec![])
            .set(at_scrape.writer_queue_depth as f64);
        self.gauge("rlhf_wal_bytes", vec![])
            .set(at_scrape.wal_bytes as f64);
        self.gauge("rlhf_queries", vec![Label::new("state", "completed")])
            .set(at_scrape.completed_queries as f64);
        self.handle.run_upkeep();
        self.handle.render()
    }
}

/// What `GET /metrics` reads when it is scraped.
#[derive(Debug, Clone, Copy)]
pub struct Scrape {
    pub writer_queue_depth: usize,
    pub wal_bytes: u64,
    pub completed_queries: i64,
}

/// The writer thread's handles (see the module doc).
#[derive(Debug, Clone)]
pub struct WriterMetrics {
    pub batch_size: Histogram,
    pub batch_seconds: Histogram,
    pub open_queries: Gauge,
    pub parked_entries: Gauge,
    pub free_queries: Gauge,
    pub full_queries: Gauge,
}

impl WriterMetrics {
    /// Handles that record nowhere (a writer without a server, in unit tests).
    pub fn none() -> WriterMetrics {
        WriterMetrics {
            batch_size: Histogram::noop(),
            batch_seconds: Histogram::noop(),
            open_queries: Gauge::noop(),
            parked_entries: Gauge::noop(),
            free_queries: Gauge::noop(),
            full_queries: Gauge::noop(),
        }
    }
}

/// Count each response by route, method and status, and time it.
pub async fn record_request(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> Response {
    let started = Instant::now();
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |path| path.as_str().to_owned());
    let method = request.method().as_str().to_owned();
    let response = next.run(request).await;
    let metrics = &state.metrics;
    metrics
        .counter(
            "rlhf_http_requests_total",
            vec![
                Label::new("route", route.clone()),
                Label::new("method", method.clone()),
                Label::new("status", response.status().as_u16().to_string()),
            ],
        )
        .increment(1);
    metrics
        .histogram(
            "rlhf_http_request_duration_seconds",
            vec![Label::new("route", route), Label::new("method", method)],
        )
        .record(started.elapsed().as_secs_f64());
    response
}
