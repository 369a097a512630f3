//! The labelling service's wire format, defined once and shared by the server, the trainer's
//! HTTP client and the label bot.
//!
//! A trainer posts pairs of [`Clip`]s as [`NewQueries`]; a labeller fetches a [`NextQuery`] and
//! posts an [`Answer`] (a [`Choice`]); the trainer polls a [`PreferencesPage`] whose entries
//! carry μ, aggregated from the labels by [`Counts::mu`] with the seed's table (§2.2.1).
//!
//! Modules:
//! - [`envs`]: the environments, registered once ([`envs::ENVS`]: id, renderer, instruction).
//! - [`clip`]: the [`Clip`] and its validation ([`Clip::validate`], [`KNOWN_ENVS`]).
//! - [`preference`]: [`Choice`], [`Counts`] and the μ table.
//! - [`api`]: every request and response body of `/api/v1` (including the trainer's metrics,
//!   [`NewMetrics`] and [`MetricSeries`]), and the [`ErrorBody`].
//!
//! The crate depends on serde and serde_json only; the `openapi` feature (used by the server)
//! adds `utoipa::ToSchema` derives.

pub mod api;
pub mod clip;
pub mod envs;
pub mod preference;

pub use api::{
    Agreement, Answer, AnswerReceipt, CreatedLabeller, ErrorBody, ErrorDetail, ExportedLabel,
    ExportedPreference, Labeller, LabellerList, LabellerStats, LabellerUpdate, MAX_LABELS_REQUIRED,
    MAX_METRIC_NAME_CHARS, MAX_METRIC_POINTS_PER_POST, MAX_METRICS_PER_POINT, MAX_SERIES_POINTS,
    MetricPoint, MetricSeries, MetricsReceipt, NewLabeller, NewMetrics, NewQueries, NewQuery,
    NewRun, NextQuery, Preference, PreferencesPage, Progress, QueryCounts, QueryIds, Run, RunList,
    RunProgress, RunStats, RunStatus, RunUpdate,
};
pub use clip::{Clip, ClipError, KNOWN_ENVS, MAX_FPS, MAX_STEPS, MIN_FPS, is_known_env};
pub use preference::{Choice, Counts};
