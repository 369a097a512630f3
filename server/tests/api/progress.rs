//! A run's quota per labeller and its completion code (issue 17, item 5):
//! `GET /api/v1/progress` and leasing that stops at the quota.

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::helpers::{ADMIN_TOKEN, Store, TestApp, query, spawn_app_on};

on_both_backends!(
    a_labeller_at_the_quota_gets_no_more_pairs_and_sees_the_completion_code,
    a_run_without_a_quota_counts_answers_and_bad_quotas_are_refused,
);

/// A Pendulum run with `extra` fields in its body; its id.
pub async fn create_run_with(app: &TestApp, extra: Value) -> i64 {
    let mut body = json!({"name": "study", "env": "Pendulum-v1"});
    for (k, v) in extra.as_object().expect("an object") {
        body[k] = v.clone();
    }
    let response = app.post("/api/v1/runs", Some(ADMIN_TOKEN), &body).await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let run: wire::Run = response.json().await.expect("a run");
    run.id
}

async fn progress(app: &TestApp, token: &str) -> Vec<wire::RunProgress> {
    let response = app.get("/api/v1/progress", Some(token)).await;
    assert_eq!(response.status(), StatusCode::OK);
    response
        .json::<wire::Progress>()
        .await
        .expect("progress")
        .runs
}

async fn a_labeller_at_the_quota_gets_no_more_pairs_and_sees_the_completion_code(store: Store) {
    let app = spawn_app_on(store).await;
    let run = create_run_with(&app, json!({"quota": 2, "completion_code": "C0DE-7Q"})).await;
    let queries = (0..4).map(|i| query(&format!("q{i}"), 2)).collect();
    app.add_queries(run, queries).await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;

    let before = progress(&app, &ada).await;
    assert_eq!(before.len(), 1);
    assert_eq!(
        (
            before[0].answered,
            before[0].quota,
            before[0].completion_code.as_deref()
        ),
        (0, Some(2), None)
    );
    for _ in 0..2 {
        let id = app.next_id(&ada).await.expect("a pair");
        assert_eq!(
            app.answer(&ada, id, "left").await.status(),
            StatusCode::CREATED
        );
    }
    assert_eq!(app.next_id(&ada).await, None, "the quota is reached");
    let done = progress(&app, &ada).await;
    assert_eq!(
        (done[0].answered, done[0].completion_code.as_deref()),
        (2, Some("C0DE-7Q"))
    );
    // Others still get pairs; the code is not theirs yet.
    assert!(app.next_id(&bob).await.is_some());
    assert_eq!(progress(&app, &bob).await[0].completion_code, None);
    // The quota holds across a restart (the book counts it from the store).
    let app = app.restart().await;
    assert_eq!(app.next_id(&ada).await, None);
    // The admin sees the run's quota and code.
    let runs = app.runs().await;
    assert_eq!(
        (runs[0].quota, runs[0].completion_code.as_deref()),
        (Some(2), Some("C0DE-7Q"))
    );
    // Once the run is finished the labeller still sees its code.
    app.set_status(run, "finished").await;
    let finished = progress(&app, &ada).await;
    assert_eq!(finished[0].completion_code.as_deref(), Some("C0DE-7Q"));
    assert_eq!(finished[0].status, wire::RunStatus::Finished);
}

async fn a_run_without_a_quota_counts_answers_and_bad_quotas_are_refused(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    app.add_queries(run, vec![query("a", 1), query("b", 1)])
        .await;
    let ada = app.create_labeller("ada").await;
    for _ in 0..2 {
        let id = app.next_id(&ada).await.expect("a pair");
        assert_eq!(
            app.answer(&ada, id, "right").await.status(),
            StatusCode::CREATED
        );
    }
    let runs = progress(&app, &ada).await;
    assert_eq!((runs[0].answered, runs[0].quota), (2, None));
    assert_eq!(
        app.get("/api/v1/progress", Some(ADMIN_TOKEN))
            .await
            .status(),
        StatusCode::FORBIDDEN
    );
    assert_eq!(
        app.get("/api/v1/progress", None).await.status(),
        StatusCode::UNAUTHORIZED
    );

    for (extra, field) in [
        (json!({"quota": 0}), "quota"),
        (json!({"quota": 100_001}), "quota"),
        (json!({"completion_code": "C"}), "completion_code"),
        (
            json!({"quota": 3, "completion_code": " "}),
            "completion_code",
        ),
    ] {
        let mut body = json!({"name": "bad", "env": "Pendulum-v1"});
        for (k, v) in extra.as_object().expect("object") {
            body[k] = v.clone();
        }
        let response = app.post("/api/v1/runs", Some(ADMIN_TOKEN), &body).await;
        assert_eq!(
            response.status(),
            StatusCode::UNPROCESSABLE_ENTITY,
            "{body}"
        );
        let error: wire::ErrorBody = response.json().await.expect("error");
        assert!(
            error.error.message.starts_with(field),
            "{}",
            error.error.message
        );
        assert_eq!(error.error.code, "invalid_field");
    }
    assert_eq!(app.runs().await.len(), 1, "nothing was created");
}
