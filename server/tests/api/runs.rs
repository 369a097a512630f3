//! `POST /api/v1/runs` and `GET /api/v1/runs`.

use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::{ADMIN_TOKEN, error_code, query, spawn_app};

#[tokio::test]
async fn runs_are_created_and_listed_with_counts() {
    let app = spawn_app().await;
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"name": "pendulum seed 1", "env": "Pendulum-v1", "config": {"seed": 1, "lr": 3e-4}}),
        )
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let run: wire::Run = response.json().await.expect("run");
    assert_eq!(run.name, "pendulum seed 1");
    assert_eq!(run.config, Some(json!({"seed": 1, "lr": 3e-4})));
    assert_eq!(run.counts, wire::QueryCounts::default());

    app.add_queries(run.id, vec![query("a", 1), query("b", 1), query("c", 1)])
        .await;
    let labeller = app.create_labeller("ada").await;
    let leased = app.next_id(&labeller).await.expect("a query");
    assert_eq!(
        app.answer(&labeller, leased, "incomparable").await.status(),
        StatusCode::CREATED
    );
    let leased = app.next_id(&labeller).await.expect("a query");
    assert_eq!(
        app.answer(&labeller, leased, "left").await.status(),
        StatusCode::CREATED
    );
    app.next_id(&labeller).await.expect("the third");

    let runs = app.runs().await;
    assert_eq!(runs.len(), 1);
    assert_eq!(runs[0].id, run.id);
    assert_eq!(runs[0].config, run.config);
    assert_eq!(
        runs[0].counts,
        wire::QueryCounts {
            pending: 0,
            leased: 1,
            complete: 1,
            discarded: 1
        }
    );
}

#[tokio::test]
async fn a_run_needs_a_known_env_and_a_name() {
    let app = spawn_app().await;
    for (body, field) in [
        (json!({"name": "x", "env": "CartPole-v1"}), "env"),
        (json!({"name": "  ", "env": "Pendulum-v1"}), "name"),
        (
            json!({"name": "x".repeat(101), "env": "Pendulum-v1"}),
            "name",
        ),
    ] {
        let response = app.post("/api/v1/runs", Some(ADMIN_TOKEN), &body).await;
        assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
        let err: wire::ErrorBody = response.json().await.expect("error");
        assert_eq!(err.error.code, "invalid_field");
        assert!(
            err.error.message.starts_with(&format!("{field}: ")),
            "{}",
            err.error.message
        );
    }
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"env": "Pendulum-v1"}),
        )
        .await;
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error_code(response).await, "invalid_body");
    assert_eq!(app.count("runs").await, 0);
}
