//! `POST /api/v1/runs/{run_id}/metrics` (admin) and `GET /api/v1/runs/{run_id}/metrics`
//! (no token): the trainer's live metrics for the index page's charts.

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::helpers::{ADMIN_TOKEN, Store, TestApp, error_code, spawn_app, spawn_app_on};

on_both_backends!(
    bad_posts_are_422_naming_the_field_and_write_nothing,
    re_posting_overwrites_and_creates_no_duplicates,
    posted_metrics_come_back_as_series_in_step_order,
    posting_needs_the_admin_token_and_reading_needs_none,
    an_unknown_run_is_404_and_bad_parameters_are_rejected,
    after_returns_only_later_steps,
    long_series_are_thinned_evenly_to_the_cap,
    repeated_reads_share_one_reading_and_a_post_shows_at_once,
);

const RETURN: &str = "charts/episodic_return";
const SPEARMAN: &str = "reward/spearman";

async fn post_metrics(
    app: &TestApp,
    run_id: i64,
    token: Option<&str>,
    body: &Value,
) -> reqwest::Response {
    app.post(&format!("/api/v1/runs/{run_id}/metrics"), token, body)
        .await
}

/// Post `points` as the admin and return `stored`, asserting 201.
async fn push(app: &TestApp, run_id: i64, points: Value) -> u64 {
    let response = post_metrics(app, run_id, Some(ADMIN_TOKEN), &json!({ "points": points })).await;
    assert_eq!(response.status(), StatusCode::CREATED);
    response
        .json::<wire::MetricsReceipt>()
        .await
        .expect("a receipt")
        .stored
}

/// GET the series with `query` (`names=…&after=…`), without a token.
async fn series(app: &TestApp, run_id: i64, query: &str) -> wire::MetricSeries {
    let response = app
        .get(&format!("/api/v1/runs/{run_id}/metrics?{query}"), None)
        .await;
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(response.headers()["cache-control"], "no-store");
    response.json().await.expect("series")
}

async fn stored_rows(app: &TestApp) -> i64 {
    if app.on_postgres() {
        let pool = app.pg().await;
        let n = sqlx::query_scalar("SELECT COUNT(*) FROM metrics")
            .fetch_one(&pool)
            .await
            .expect("count");
        pool.close().await;
        return n;
    }
    let pool = app.db().await;
    let n = sqlx::query_scalar("SELECT COUNT(*) FROM metrics")
        .fetch_one(&pool)
        .await
        .expect("count metrics");
    pool.close().await;
    n
}

async fn posted_metrics_come_back_as_series_in_step_order(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("metrics").await;
    let stored = push(
        &app,
        run_id,
        json!([
            {"step": 2048, "values": {RETURN: -1201.25, SPEARMAN: 0.125, "losses/value_loss": 3.5}},
            {"step": 1024, "values": {RETURN: -1400.5}},
            {"step": 3072, "values": {RETURN: -900.0, SPEARMAN: 0.1 + 0.2}},
        ]),
    )
    .await;
    assert_eq!(stored, 6);

    let got = series(
        &app,
        run_id,
        &format!("names={RETURN},{SPEARMAN},reward/pearson"),
    )
    .await;
    assert_eq!(got.series.len(), 3, "every name asked for is present");
    assert_eq!(
        got.series[RETURN],
        vec![[1024.0, -1400.5], [2048.0, -1201.25], [3072.0, -900.0]]
    );
    // Values come back bit for bit.
    assert_eq!(
        got.series[SPEARMAN],
        vec![[2048.0, 0.125], [3072.0, 0.1 + 0.2]]
    );
    assert_eq!(got.series["reward/pearson"], Vec::<[f64; 2]>::new());

    let everything = series(&app, run_id, "").await;
    let names: Vec<&str> = everything.series.keys().map(String::as_str).collect();
    assert_eq!(names, vec![RETURN, "losses/value_loss", SPEARMAN]);
    assert_eq!(everything.series["losses/value_loss"], vec![[2048.0, 3.5]]);
}

async fn re_posting_overwrites_and_creates_no_duplicates(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("retry").await;
    let points = json!([
        {"step": 0, "values": {RETURN: -10.0, SPEARMAN: 0.5}},
        {"step": 100, "values": {RETURN: -5.0}},
    ]);
    assert_eq!(push(&app, run_id, points.clone()).await, 3);
    assert_eq!(
        push(&app, run_id, points).await,
        3,
        "a retry stores the same values"
    );
    assert_eq!(stored_rows(&app).await, 3);

    // A new value for a stored (step, name) replaces it; within one post the last one wins.
    let stored = push(
        &app,
        run_id,
        json!([
            {"step": 100, "values": {RETURN: -4.0}},
            {"step": 100, "values": {RETURN: -3.0}},
        ]),
    )
    .await;
    assert_eq!(stored, 1);
    assert_eq!(stored_rows(&app).await, 3);
    let got = series(&app, run_id, &format!("names={RETURN}")).await;
    assert_eq!(got.series[RETURN], vec![[0.0, -10.0], [100.0, -3.0]]);
}

async fn posting_needs_the_admin_token_and_reading_needs_none(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("auth").await;
    let labeller = app.create_labeller("ada").await;
    let body = json!({"points": [{"step": 1, "values": {RETURN: 1.0}}]});
    for (token, status, code) in [
        (None, StatusCode::UNAUTHORIZED, "unauthorized"),
        (
            Some("adm_not-the-admin-token-at-all"),
            StatusCode::UNAUTHORIZED,
            "unauthorized",
        ),
        (Some(labeller.as_str()), StatusCode::FORBIDDEN, "forbidden"),
    ] {
        let response = post_metrics(&app, run_id, token, &body).await;
        assert_eq!(response.status(), status, "{token:?}");
        assert_eq!(error_code(response).await, code);
    }
    assert_eq!(stored_rows(&app).await, 0, "nothing was written");
    let got = series(&app, run_id, "").await;
    assert!(got.series.is_empty());
}

async fn bad_posts_are_422_naming_the_field_and_write_nothing(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("validation").await;
    let point = |name: &str| json!({"step": 1, "values": {name: 1.0}});
    let many_values: serde_json::Map<String, Value> =
        (0..65).map(|i| (format!("m{i}"), json!(1.0))).collect();
    let too_many_points: Vec<Value> = (0..10_001)
        .map(|i| json!({"step": i, "values": {"x": 1.0}}))
        .collect();
    let cases = [
        (
            json!({"points": [point("has space")]}),
            r#"points[0].values["has space"]: "#,
        ),
        (json!({"points": [point("")]}), r#"points[0].values[""]: "#),
        (
            json!({"points": [point(&"x".repeat(65))]}),
            "points[0].values[",
        ),
        (
            json!({"points": [point("ok"), point("ünï")]}),
            r#"points[1].values["ünï"]: "#,
        ),
        (json!({"points": []}), "points: "),
        (json!({"points": too_many_points}), "points: "),
        (
            json!({"points": [{"step": 1, "values": {}}]}),
            "points[0].values: ",
        ),
        (
            json!({"points": [{"step": 1, "values": many_values}]}),
            "points[0].values: ",
        ),
        (
            json!({"points": [{"step": u64::MAX, "values": {"x": 1.0}}]}),
            "points[0].step: ",
        ),
    ];
    for (body, prefix) in cases {
        let response = post_metrics(&app, run_id, Some(ADMIN_TOKEN), &body).await;
        assert_eq!(
            response.status(),
            StatusCode::UNPROCESSABLE_ENTITY,
            "{prefix}"
        );
        let err: wire::ErrorBody = response.json().await.expect("our error shape");
        assert_eq!(err.error.code, "invalid_field");
        assert!(
            err.error.message.starts_with(prefix),
            "{}",
            err.error.message
        );
    }
    // Wrong shapes and numbers no f64 holds are the JSON extractor's 422s.
    for raw in [
        r#"{"points": [{"step": -1, "values": {"x": 1}}]}"#,
        r#"{"points": [{"step": 1, "values": {"x": 1e999}}]}"#,
        r#"{"points": [{"step": 1, "values": {"x": "high"}}]}"#,
        r#"{"points": [{"values": {"x": 1}}]}"#,
    ] {
        let response = app
            .post_raw(
                &format!("/api/v1/runs/{run_id}/metrics"),
                Some(ADMIN_TOKEN),
                raw.into(),
            )
            .await;
        assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY, "{raw}");
        let err: wire::ErrorBody = response.json().await.expect("our error shape");
        assert_eq!(err.error.code, "invalid_body");
        assert!(
            err.error.message.starts_with("points[0]"),
            "{}",
            err.error.message
        );
    }
    // NaN is not JSON.
    let response = app
        .post_raw(
            &format!("/api/v1/runs/{run_id}/metrics"),
            Some(ADMIN_TOKEN),
            r#"{"points": [{"step": 1, "values": {"x": NaN}}]}"#.into(),
        )
        .await;
    assert_eq!(response.status(), StatusCode::BAD_REQUEST);
    assert_eq!(stored_rows(&app).await, 0);
}

async fn an_unknown_run_is_404_and_bad_parameters_are_rejected(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("known").await;
    let body = json!({"points": [{"step": 1, "values": {"x": 1.0}}]});
    let response = post_metrics(&app, run_id + 1, Some(ADMIN_TOKEN), &body).await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    assert_eq!(error_code(response).await, "not_found");
    let response = app
        .get(&format!("/api/v1/runs/{}/metrics", run_id + 1), None)
        .await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    assert_eq!(stored_rows(&app).await, 0);

    let path = |query: &str| format!("/api/v1/runs/{run_id}/metrics?{query}");
    for (query, status) in [
        ("names=", StatusCode::UNPROCESSABLE_ENTITY),
        ("names=a,,b", StatusCode::UNPROCESSABLE_ENTITY),
        ("names=bad%20name", StatusCode::UNPROCESSABLE_ENTITY),
        ("after=-1", StatusCode::BAD_REQUEST),
        ("after=soon", StatusCode::BAD_REQUEST),
    ] {
        let response = app.get(&path(query), None).await;
        assert_eq!(response.status(), status, "{query}");
    }
    let many: Vec<String> = (0..65).map(|i| format!("m{i}")).collect();
    let response = app
        .get(&path(&format!("names={}", many.join(","))), None)
        .await;
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let err: wire::ErrorBody = response.json().await.expect("our error shape");
    assert!(
        err.error.message.starts_with("names: "),
        "{}",
        err.error.message
    );
}

async fn after_returns_only_later_steps(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("after").await;
    let points: Vec<Value> = (0..=10)
        .map(|i| json!({"step": i * 10, "values": {RETURN: f64::from(i)}}))
        .collect();
    push(&app, run_id, json!(points)).await;

    let steps =
        |s: wire::MetricSeries| -> Vec<f64> { s.series[RETURN].iter().map(|p| p[0]).collect() };
    let all = series(&app, run_id, &format!("names={RETURN}")).await;
    assert_eq!(steps(all).len(), 11, "without after, step 0 is included");
    let later = series(&app, run_id, &format!("names={RETURN}&after=40")).await;
    assert_eq!(steps(later), vec![50.0, 60.0, 70.0, 80.0, 90.0, 100.0]);
    let none = series(&app, run_id, &format!("names={RETURN}&after=100")).await;
    assert_eq!(none.series[RETURN], Vec::<[f64; 2]>::new());
    let huge = series(&app, run_id, &format!("names={RETURN}&after={}", u64::MAX)).await;
    assert_eq!(huge.series[RETURN], Vec::<[f64; 2]>::new());
    // Without names, a series with nothing after `after` is left out.
    let everything = series(&app, run_id, "after=100").await;
    assert!(everything.series.is_empty());
}

async fn long_series_are_thinned_evenly_to_the_cap(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("long").await;
    let points: Vec<Value> = (0..6_000)
        .map(|i| json!({"step": i, "values": {RETURN: f64::from(i) * 0.5, SPEARMAN: 0.0}}))
        .collect();
    assert_eq!(push(&app, run_id, json!(points)).await, 12_000);

    let got = series(&app, run_id, &format!("names={RETURN},{SPEARMAN}")).await;
    for name in [RETURN, SPEARMAN] {
        let s = &got.series[name];
        assert_eq!(s.len(), wire::MAX_SERIES_POINTS, "{name}");
        assert_eq!(s[0][0], 0.0, "the first point is kept");
        assert_eq!(s[s.len() - 1][0], 5_999.0, "the last point is kept");
        assert!(
            s.windows(2)
                .all(|w| (1.0..=2.0).contains(&(w[1][0] - w[0][0])))
        );
    }
    assert!(
        got.series[RETURN].iter().all(|p| p[1] == p[0] * 0.5),
        "values stay with their steps"
    );
    // After a late step the series is short again, and whole.
    let tail = series(&app, run_id, &format!("names={RETURN}&after=5989")).await;
    let steps: Vec<f64> = tail.series[RETURN].iter().map(|p| p[0]).collect();
    assert_eq!(steps, (5_990..6_000).map(f64::from).collect::<Vec<_>>());
}

#[tokio::test]
async fn the_openapi_document_describes_both_calls() {
    let app = spawn_app().await;
    let doc: Value = app
        .get("/api/v1/openapi.json", None)
        .await
        .json()
        .await
        .expect("json");
    let path = &doc["paths"]["/api/v1/runs/{run_id}/metrics"];
    assert!(path["post"]["requestBody"].is_object(), "{path}");
    assert!(path["get"]["responses"]["200"].is_object(), "{path}");
    assert!(doc["components"]["schemas"]["MetricPoint"].is_object());
}

/// `rlhf_metric_series_reads_total{cache="…"}` in the admin's `/metrics`.
async fn series_reads(app: &TestApp, cache: &str) -> f64 {
    let text = app
        .get("/metrics", Some(ADMIN_TOKEN))
        .await
        .text()
        .await
        .expect("metrics text");
    let series = format!("rlhf_metric_series_reads_total{{cache=\"{cache}\"}} ");
    text.lines()
        .find_map(|line| line.strip_prefix(series.as_str()))
        .map_or(0.0, |value| value.parse().expect("a number"))
}

/// Visitors asking for the same series are served one reading of it while nothing new is
/// posted (issue 18, item 6: each of them read the whole series again), and a post shows on
/// the next read at once.
async fn repeated_reads_share_one_reading_and_a_post_shows_at_once(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("cached").await;
    let other = app.create_run("other").await;
    push(&app, run_id, json!([{"step": 1, "values": {RETURN: 1.0}}])).await;
    let query = format!("names={RETURN}");
    for _ in 0..20 {
        assert_eq!(
            series(&app, run_id, &query).await.series[RETURN],
            vec![[1.0, 1.0]]
        );
    }
    let (hits, misses) = (
        series_reads(&app, "hit").await,
        series_reads(&app, "miss").await,
    );
    assert_eq!(hits + misses, 20.0);
    // A reading is kept for a second: on the slowest machine a few more may be read again.
    assert!(hits >= 15.0, "{hits} hits, {misses} misses");

    // Another run's points leave this run's answer as it was; this run's show at once.
    push(&app, other, json!([{"step": 5, "values": {RETURN: 5.0}}])).await;
    push(&app, run_id, json!([{"step": 2, "values": {RETURN: 2.0}}])).await;
    assert_eq!(
        series(&app, run_id, &query).await.series[RETURN],
        vec![[1.0, 1.0], [2.0, 2.0]]
    );
    assert_eq!(
        series(&app, run_id, "").await.series[RETURN],
        vec![[1.0, 1.0], [2.0, 2.0]]
    );
    assert_eq!(
        series(&app, other, &query).await.series[RETURN],
        vec![[5.0, 5.0]]
    );
}
