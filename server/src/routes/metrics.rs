//! A run's training metrics, so that `/` can draw its live curves (`web/static/runs.js`).
//!
//! - `POST /api/v1/runs/{run_id}/metrics` (admin): the trainer pushes [`wire::NewMetrics`],
//!   points of (step, name → value). A (run, name, step) already stored is overwritten, so a
//!   retried post creates nothing twice. → 201 [`wire::MetricsReceipt`].
//! - `GET /api/v1/runs/{run_id}/metrics?names=a,b&after=<step>` (no token, like the index
//!   page that shows it): [`wire::MetricSeries`], each series in step order, only steps after
//!   `after`, thinned evenly to at most [`wire::MAX_SERIES_POINTS`] points in SQL (a series
//!   of a million points is not read whole for an anonymous visitor), each answer kept while
//!   nothing new was posted, for at most a second ([`crate::series_cache`]).
//!
//! The points are stored by [`crate::store::metrics`].

use std::collections::BTreeMap;

use axum::body::Bytes;
use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::IntoResponse;
use axum::routing::post;
use axum::{Json, Router};
use serde::Deserialize;
use utoipa::IntoParams;
use wire::{
    ErrorBody, MAX_METRIC_NAME_CHARS, MAX_METRIC_POINTS_PER_POST, MAX_METRICS_PER_POINT,
    MAX_SERIES_POINTS, MetricSeries, MetricsReceipt, NewMetrics,
};

use crate::auth::Admin;
use crate::domain::Invalid;
use crate::domain::quoted;
use crate::error::ApiError;
use crate::extract::{ApiJson, ApiPath, ApiQuery};
use crate::state::AppState;
use crate::store;
use crate::store::metrics::MetricValue;

pub fn router() -> Router<AppState> {
    Router::new().route("/api/v1/runs/{run_id}/metrics", post(create).get(series))
}

/// Store a run's metrics. Every (step, name) of the body is stored; one already stored is
/// overwritten (the last post wins), so re-posting after a timeout is harmless.
#[utoipa::path(post, path = "/api/v1/runs/{run_id}/metrics", tag = "admin",
    params(("run_id" = i64, Path, description = "the run")),
    request_body = NewMetrics,
    responses(
        (status = 201, body = MetricsReceipt,
         description = "stored: the number of distinct (step, name) values in the body"),
        (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 413, body = ErrorBody), (status = 422, body = ErrorBody),
    ),
    security(("admin_token" = [])))]
#[tracing::instrument(skip(_admin, state, body), fields(points = body.points.len()))]
async fn create(
    _admin: Admin,
    State(state): State<AppState>,
    ApiPath(run_id): ApiPath<i64>,
    ApiJson(body): ApiJson<NewMetrics>,
) -> Result<(StatusCode, Json<MetricsReceipt>), ApiError> {
    store::runs::env(&state.db.reader, run_id)
        .await?
        .ok_or(ApiError::NotFound("run"))?;
    let values = parse_points(&body)?;
    store::metrics::upsert(&state.db.writer, run_id, &values).await?;
    state.series.posted(run_id);
    tracing::debug!(run_id, stored = values.len(), "metrics stored");
    let stored = u64::try_from(values.len()).map_err(anyhow::Error::from)?;
    Ok((StatusCode::CREATED, Json(MetricsReceipt { stored })))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SeriesParams {
    /// Comma-separated metric names, at most 64 (`charts/episodic_return,reward/spearman`);
    /// default: every metric the run has. A name without points comes back as `[]`.
    names: Option<String>,
    /// Only steps after this one; default: from the first step.
    after: Option<u64>,
}

/// A run's metrics as `[step, value]` series, for the index page's charts. No token needed.
/// A series with more than 5,000 points after `after` is thinned evenly to 5,000, keeping
/// its first and last points (so the last step is always the one to pass as `after` next).
#[utoipa::path(get, path = "/api/v1/runs/{run_id}/metrics", tag = "meta",
    params(("run_id" = i64, Path, description = "the run"), SeriesParams),
    responses(
        (status = 200, body = MetricSeries),
        (status = 400, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody),
    ))]
#[tracing::instrument(skip(state))]
async fn series(
    State(state): State<AppState>,
    ApiPath(run_id): ApiPath<i64>,
    ApiQuery(params): ApiQuery<SeriesParams>,
) -> Result<impl IntoResponse, ApiError> {
    let names = params.names.as_deref().map(parse_names).transpose()?;
    // Steps are stored as i64 (at most i64::MAX); "after" anything larger matches nothing.
    let after = params
        .after
        .map_or(-1, |after| i64::try_from(after).unwrap_or(i64::MAX));
    store::runs::env(&state.db.reader, run_id)
        .await?
        .ok_or(ApiError::NotFound("run"))?;
    // Kept while fresh, read one at a time (crate::series_cache), thinned in SQL: a long
    // series is never read whole, nor again for every visitor (issue 18, item 6).
    let key = (
        run_id,
        names
            .as_ref()
            .map(|names| names.iter().map(|name| name.0.clone()).collect()),
        after,
    );
    let json = state
        .series
        .get(key, || read_series(&state, run_id, names, after))
        .await?;
    Ok((
        [
            (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/json"),
            ),
        ],
        json,
    ))
}

/// The series `names` (all of the run's: `None`) after `after`, thinned, as JSON.
async fn read_series(
    state: &AppState,
    run_id: i64,
    names: Option<Vec<MetricName>>,
    after: i64,
) -> Result<Bytes, ApiError> {
    let max = i64::try_from(MAX_SERIES_POINTS).map_err(anyhow::Error::from)?;
    let mut series: BTreeMap<String, Vec<[f64; 2]>> = BTreeMap::new();
    match names {
        Some(names) => {
            for name in names {
                let rows =
                    store::metrics::series(&state.db.reader, run_id, name.as_str(), after, max)
                        .await?;
                let points = rows.into_iter().map(point).collect();
                series.insert(name.0, points);
            }
        }
        None => {
            let rows = store::metrics::all_series(&state.db.reader, run_id, after, max).await?;
            for (name, step, value) in rows {
                series.entry(name).or_default().push(point((step, value)));
            }
        }
    }
    let json = serde_json::to_vec(&MetricSeries { series }).map_err(anyhow::Error::from)?;
    Ok(Bytes::from(json))
}

/// A stored row as a `[step, value]` pair. Steps up to 2⁵³ are exact in an f64.
#[allow(clippy::cast_precision_loss)]
fn point((step, value): (i64, f64)) -> [f64; 2] {
    [step as f64, value]
}

/// A metric's name: 1–64 characters of `A–Z a–z 0–9 _ / . -` (`charts/episodic_return`).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct MetricName(String);

impl MetricName {
    fn parse(field: impl FnOnce() -> String, raw: &str) -> Result<Self, Invalid> {
        let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '/' | '.' | '-');
        if raw.is_empty() || raw.len() > MAX_METRIC_NAME_CHARS || !raw.chars().all(allowed) {
            return Err(invalid(
                field(),
                format!(
                    "a metric name must be 1 to {MAX_METRIC_NAME_CHARS} characters of \
                     A-Z a-z 0-9 _ / . -"
                ),
            ));
        }
        Ok(MetricName(raw.to_owned()))
    }

    fn as_str(&self) -> &str {
        &self.0
    }
}

fn invalid(field: String, reason: impl Into<String>) -> Invalid {
    Invalid {
        code: "invalid_field",
        field,
        reason: reason.into(),
    }
}

/// Check a post and flatten it into the distinct (name, step) values it stores, in key
/// order; of two values for the same (name, step) in one post the later one is kept.
fn parse_points(body: &NewMetrics) -> Result<Vec<MetricValue<'_>>, Invalid> {
    if body.points.is_empty() || body.points.len() > MAX_METRIC_POINTS_PER_POST {
        return Err(invalid(
            "points".into(),
            format!("must hold 1 to {MAX_METRIC_POINTS_PER_POST} points"),
        ));
    }
    let mut values: BTreeMap<(&str, i64), f64> = BTreeMap::new();
    for (i, point) in body.points.iter().enumerate() {
        let step = i64::try_from(point.step)
            .map_err(|_| invalid(format!("points[{i}].step"), "must be at most 2^63 - 1"))?;
        if point.values.is_empty() || point.values.len() > MAX_METRICS_PER_POINT {
            return Err(invalid(
                format!("points[{i}].values"),
                format!("must hold 1 to {MAX_METRICS_PER_POINT} metrics"),
            ));
        }
        for (name, &value) in &point.values {
            let field = || format!("points[{i}].values[{}]", quoted(name));
            MetricName::parse(field, name)?;
            if !value.is_finite() {
                return Err(invalid(field(), "must be a finite number"));
            }
            values.insert((name.as_str(), step), value);
        }
    }
    Ok(values
        .into_iter()
        .map(|((name, step), value)| MetricValue { name, step, value })
        .collect())
}

/// The `names` parameter: 1–64 distinct metric names separated by commas.
fn parse_names(raw: &str) -> Result<Vec<MetricName>, Invalid> {
    let mut names = raw
        .split(',')
        .map(|name| MetricName::parse(|| format!("names[{}]", quoted(name)), name))
        .collect::<Result<Vec<_>, _>>()?;
    names.sort();
    names.dedup();
    if names.len() > MAX_METRICS_PER_POINT {
        return Err(invalid(
            "names".into(),
            format!("must list at most {MAX_METRICS_PER_POINT} metrics"),
        ));
    }
    Ok(names)
}

/// Thin `points` evenly to at most `max` (≥ 2), keeping the first and the last. The metrics'
/// statements pick the same points in SQL (`store::metrics`, tested against this).
pub(crate) fn downsample(points: &mut Vec<[f64; 2]>, max: usize) {
    let n = points.len();
    if n <= max || max < 2 {
        return;
    }
    // Pick j·(n−1)/(max−1) for j = 0 … max−1: increasing, from 0 to n−1. Each pick is at or
    // after its slot j, so the picks can be moved forward in place.
    for j in 0..max {
        points[j] = points[j * (n - 1) / (max - 1)];
    }
    points.truncate(max);
}

#[cfg(test)]
mod tests {
    use super::*;
    use wire::MetricPoint;

    fn post(points: Vec<(u64, Vec<(&str, f64)>)>) -> NewMetrics {
        NewMetrics {
            points: points
                .into_iter()
                .map(|(step, values)| MetricPoint {
                    step,
                    values: values.into_iter().map(|(n, v)| (n.to_owned(), v)).collect(),
                })
                .collect(),
        }
    }

    #[test]
    fn metric_names() {
        let field = || "f".to_owned();
        for good in [
            "charts/episodic_return",
            "reward/spearman",
            "a",
            "A-z_0.9/x",
        ] {
            assert!(MetricName::parse(field, good).is_ok(), "{good}");
        }
        for bad in ["", "has space", "é", "a,b", "x\n", &"x".repeat(65)] {
            assert!(MetricName::parse(field, bad).is_err(), "{bad:?}");
        }
        assert!(MetricName::parse(field, &"x".repeat(64)).is_ok());
    }

    #[test]
    fn a_post_flattens_into_distinct_values_in_key_order() {
        let body = post(vec![
            (2, vec![("b", 1.0), ("a", 2.0)]),
            (1, vec![("a", 3.0)]),
            (2, vec![("a", 4.0)]),
        ]);
        let values = parse_points(&body).expect("valid");
        let got: Vec<_> = values.iter().map(|v| (v.name, v.step, v.value)).collect();
        assert_eq!(got, vec![("a", 1, 3.0), ("a", 2, 4.0), ("b", 2, 1.0)]);
    }

    #[test]
    fn bad_posts_name_the_field() {
        let field = |body: NewMetrics| parse_points(&body).expect_err("invalid").field;
        assert_eq!(field(post(vec![])), "points");
        assert_eq!(field(post(vec![(1, vec![])])), "points[0].values");
        assert_eq!(
            field(post(vec![
                (1, vec![("ok", 1.0)]),
                (2, vec![("no way", 1.0)])
            ])),
            r#"points[1].values["no way"]"#
        );
        assert_eq!(
            field(post(vec![(1, vec![("x", f64::NAN)])])),
            r#"points[0].values["x"]"#
        );
        assert_eq!(
            field(post(vec![(u64::MAX, vec![("x", 1.0)])])),
            "points[0].step"
        );
        let long = "x".repeat(1000);
        let err = parse_points(&post(vec![(1, vec![(long.as_str(), 1.0)])])).expect_err("long");
        assert!(err.field.len() < 100, "{}", err.field);
    }

    #[test]
    fn names_parameter() {
        let names =
            parse_names("reward/spearman,charts/episodic_return,reward/spearman").expect("valid");
        let names: Vec<_> = names.iter().map(MetricName::as_str).collect();
        assert_eq!(names, vec!["charts/episodic_return", "reward/spearman"]);
        assert!(parse_names("").is_err());
        assert!(parse_names("a,,b").is_err());
        let many: Vec<String> = (0..65).map(|i| format!("m{i}")).collect();
        assert_eq!(parse_names(&many.join(",")).expect_err("65").field, "names");
    }

    #[test]
    fn downsampling_is_even_and_keeps_both_ends() {
        let mut points: Vec<[f64; 2]> = (0..10_001).map(|i| [f64::from(i), 0.0]).collect();
        downsample(&mut points, 5_000);
        assert_eq!(points.len(), 5_000);
        assert_eq!(points[0][0], 0.0);
        assert_eq!(points[4_999][0], 10_000.0);
        let gaps: Vec<f64> = points.windows(2).map(|w| w[1][0] - w[0][0]).collect();
        assert!(gaps.iter().all(|&g| (2.0..=3.0).contains(&g)), "{gaps:?}");
        let mut short = vec![[1.0, 1.0], [2.0, 2.0]];
        downsample(&mut short, 5_000);
        assert_eq!(short, vec![[1.0, 1.0], [2.0, 2.0]]);
    }
}
