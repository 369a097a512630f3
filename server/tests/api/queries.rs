//! `POST /api/v1/runs/{run_id}/queries`: storing pairs, idempotent by `client_id`.

use reqwest::StatusCode;

use crate::helpers::{Store, error_code, query, spawn_app_on};

on_both_backends!(
    queries_are_stored_and_ids_returned_in_order,
    a_retried_post_creates_nothing_twice,
    posting_to_an_unknown_run_is_404,
    an_invalid_query_anywhere_in_the_batch_stores_nothing,
);

async fn queries_are_stored_and_ids_returned_in_order(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let response = app
        .post_queries(run_id, vec![query("a", 1), query("b", 2), query("c", 3)])
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let ids = response.json::<wire::QueryIds>().await.expect("ids").ids;
    assert_eq!(ids.len(), 3);
    assert!(ids.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(app.count("queries").await, 3);
}

async fn a_retried_post_creates_nothing_twice(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let first = app
        .add_queries(run_id, vec![query("a", 1), query("b", 1)])
        .await;
    let response = app
        .post_queries(run_id, vec![query("a", 1), query("b", 1)])
        .await;
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(
        response.json::<wire::QueryIds>().await.expect("ids").ids,
        first
    );
    // A partial retry with one new query creates only that one.
    let response = app
        .post_queries(run_id, vec![query("b", 1), query("c", 1)])
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let ids = response.json::<wire::QueryIds>().await.expect("ids").ids;
    assert_eq!(ids[0], first[1]);
    assert_eq!(app.count("queries").await, 3);
    // The same client id in another run is another query.
    let other = app.create_run("other").await;
    app.add_queries(other, vec![query("a", 1)]).await;
    assert_eq!(app.count("queries").await, 4);
}

async fn posting_to_an_unknown_run_is_404(store: Store) {
    let app = spawn_app_on(store).await;
    let response = app.post_queries(999, vec![query("a", 1)]).await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    assert_eq!(error_code(response).await, "not_found");
    let response = app
        .post_raw(
            "/api/v1/runs/abc/queries",
            Some(crate::helpers::ADMIN_TOKEN),
            "{}".into(),
        )
        .await;
    assert_eq!(response.status(), StatusCode::BAD_REQUEST);
}

async fn an_invalid_query_anywhere_in_the_batch_stores_nothing(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let mut bad = query("b", 1);
    bad["labels_required"] = 10.into();
    let response = app.post_queries(run_id, vec![query("a", 1), bad]).await;
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let err: wire::ErrorBody = response.json().await.expect("error");
    assert!(
        err.error
            .message
            .starts_with("queries[1].labels_required: ")
    );
    let response = app.post_queries(run_id, vec![]).await;
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(app.count("queries").await, 0);
}
