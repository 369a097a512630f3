//! `GET /api/v1/queries/next` and `POST /api/v1/queries/{id}/answer`: order, idempotency and
//! conflicts.

use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::{Store, error_code, query, spawn_app_on, spawn_app_on_with};

on_both_backends!(
    nothing_waiting_is_204,
    next_returns_the_clips_as_posted_with_a_lease,
    higher_priority_first_then_oldest,
    asking_again_returns_the_query_already_leased,
    answers_are_idempotent_and_a_change_of_mind_is_409,
    unknown_unleased_and_complete_queries_are_refused,
    bad_answer_bodies_are_refused_without_writing,
    answers_over_the_cap_are_429_with_retry_after_and_not_stored,
);

async fn nothing_waiting_is_204(store: Store) {
    let app = spawn_app_on(store).await;
    let labeller = app.create_labeller("ada").await;
    let response = app.next(&labeller).await;
    assert_eq!(response.status(), StatusCode::NO_CONTENT);
    assert!(response.bytes().await.expect("body").is_empty());
}

async fn next_returns_the_clips_as_posted_with_a_lease(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let posted = query("a", 1);
    let ids = app.add_queries(run_id, vec![posted.clone()]).await;
    let labeller = app.create_labeller("ada").await;
    let response = app.next(&labeller).await;
    assert_eq!(response.status(), StatusCode::OK);
    let next: wire::NextQuery = response.json().await.expect("the wire type");
    assert_eq!(next.query_id, ids[0]);
    assert_eq!(next.run_id, run_id);
    let left: wire::Clip = serde_json::from_value(posted["left"].clone()).expect("clip");
    assert_eq!(next.left, left);
    assert_eq!(next.right.steps(), 12);
    assert!(
        next.lease_expires_at.ends_with('Z'),
        "{}",
        next.lease_expires_at
    );
}

async fn higher_priority_first_then_oldest(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let mut queries = vec![
        query("low", 1),
        query("old", 1),
        query("high", 1),
        query("new", 1),
    ];
    queries[0]["priority"] = json!(-1.0);
    queries[2]["priority"] = json!(2.5);
    let ids = app.add_queries(run_id, queries).await;
    let labeller = app.create_labeller("ada").await;
    let mut order = vec![];
    while let Some(id) = app.next_id(&labeller).await {
        order.push(id);
        assert_eq!(
            app.answer(&labeller, id, "left").await.status(),
            StatusCode::CREATED
        );
    }
    assert_eq!(order, vec![ids[2], ids[1], ids[3], ids[0]]);
}

async fn asking_again_returns_the_query_already_leased(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    app.add_queries(run_id, vec![query("a", 1), query("b", 1)])
        .await;
    let labeller = app.create_labeller("ada").await;
    let first = app.next_id(&labeller).await;
    assert_eq!(app.next_id(&labeller).await, first);
    assert_eq!(app.count("leases").await, 1);
}

async fn answers_are_idempotent_and_a_change_of_mind_is_409(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    app.add_queries(run_id, vec![query("a", 2)]).await;
    let labeller = app.create_labeller("ada").await;
    let id = app.next_id(&labeller).await.expect("a query");
    let response = app.answer(&labeller, id, "right").await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let receipt: wire::AnswerReceipt = response.json().await.expect("receipt");
    assert_eq!(receipt.choice, wire::Choice::Right);
    assert!(!receipt.complete);
    let response = app.answer(&labeller, id, "right").await;
    assert_eq!(response.status(), StatusCode::OK);
    let response = app.answer(&labeller, id, "left").await;
    assert_eq!(response.status(), StatusCode::CONFLICT);
    assert_eq!(error_code(response).await, "different_answer");
    assert_eq!(app.count("labels").await, 1);
}

async fn unknown_unleased_and_complete_queries_are_refused(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let ids = app
        .add_queries(run_id, vec![query("a", 1), query("b", 1)])
        .await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;

    let response = app.answer(&ada, 999_999, "left").await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    assert_eq!(error_code(response).await, "not_found");

    let response = app.answer(&ada, ids[1], "left").await;
    assert_eq!(response.status(), StatusCode::CONFLICT);
    assert_eq!(error_code(response).await, "not_leased");

    let id = app.next_id(&ada).await.expect("a query");
    assert_eq!(id, ids[0]);
    let response = app.answer(&ada, id, "equal").await;
    assert_eq!(response.status(), StatusCode::CREATED);
    assert!(
        response
            .json::<wire::AnswerReceipt>()
            .await
            .expect("receipt")
            .complete
    );
    let response = app.answer(&bob, id, "left").await;
    assert_eq!(response.status(), StatusCode::CONFLICT);
    assert_eq!(error_code(response).await, "query_complete");
    // Ada's retry of her completing answer is still a plain 200.
    assert_eq!(app.answer(&ada, id, "equal").await.status(), StatusCode::OK);
    assert_eq!(app.count("labels").await, 1);
}

async fn bad_answer_bodies_are_refused_without_writing(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    app.add_queries(run_id, vec![query("a", 1)]).await;
    let labeller = app.create_labeller("ada").await;
    let id = app.next_id(&labeller).await.expect("a query");
    let path = format!("/api/v1/queries/{id}/answer");
    let response = app
        .post(&path, Some(&labeller), &json!({"choice": "up"}))
        .await;
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let response = app
        .post(&path, Some(&labeller), &json!({"choice": 1}))
        .await;
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let response = app
        .post_raw(&path, Some(&labeller), "{\"choice\":".into())
        .await;
    assert_eq!(response.status(), StatusCode::BAD_REQUEST);
    let response = app
        .post_raw(
            "/api/v1/queries/xyz/answer",
            Some(&labeller),
            r#"{"choice":"left"}"#.into(),
        )
        .await;
    assert_eq!(response.status(), StatusCode::BAD_REQUEST);
    assert_eq!(app.count("labels").await, 0);
}

async fn answers_over_the_cap_are_429_with_retry_after_and_not_stored(store: Store) {
    // 24 a minute: a burst of 2, then one every 2.5 s.
    let app = spawn_app_on_with(store, |settings| settings.answers.max_per_minute = Some(24)).await;
    let run = app.create_run("r").await;
    app.add_queries(run, vec![query("a", 1), query("b", 1), query("c", 1)])
        .await;
    let ada = app.create_labeller("ada").await;
    for _ in 0..2 {
        let id = app.next_id(&ada).await.expect("a query");
        assert_eq!(
            app.answer(&ada, id, "left").await.status(),
            StatusCode::CREATED
        );
    }
    let id = app.next_id(&ada).await.expect("the third");
    let response = app.answer(&ada, id, "left").await;
    assert_eq!(response.status(), StatusCode::TOO_MANY_REQUESTS);
    let retry_after: u64 = response
        .headers()
        .get("retry-after")
        .expect("Retry-After")
        .to_str()
        .expect("text")
        .parse()
        .expect("seconds");
    assert!((1..=3).contains(&retry_after), "{retry_after}");
    let err: wire::ErrorBody = response.json().await.expect("error");
    assert_eq!(err.error.code, "too_many_answers");
    assert!(
        err.error.message.contains("24 answers a minute"),
        "{}",
        err.error.message
    );
    assert_eq!(app.count("labels").await, 2, "the third was not stored");
    // Another labeller has a cap of their own.
    app.add_queries(run, vec![query("d", 1)]).await;
    let bob = app.create_labeller("bob").await;
    let id = app.next_id(&bob).await.expect("the fourth");
    assert_eq!(
        app.answer(&bob, id, "right").await.status(),
        StatusCode::CREATED
    );
}
