//! Leases: expiry and re-lease, k labels from k different labellers, never a query twice to
//! the same labeller.

use std::time::Duration;

use reqwest::StatusCode;

use crate::helpers::{Store, error_code, query, spawn_app_on, spawn_app_on_with};

on_both_backends!(
    an_expired_lease_goes_to_the_next_labeller,
    a_late_answer_is_accepted_while_the_query_still_needs_it,
    a_labeller_may_take_its_expired_query_again,
    k_labels_come_from_k_different_labellers,
    a_labeller_never_gets_a_query_it_answered,
);

async fn an_expired_lease_goes_to_the_next_labeller(store: Store) {
    let app = spawn_app_on_with(store, |s| s.lease = Duration::from_secs(1)).await;
    let run_id = app.create_run("r").await;
    let ids = app.add_queries(run_id, vec![query("a", 1)]).await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;
    assert_eq!(app.next_id(&ada).await, Some(ids[0]));
    assert_eq!(app.next_id(&bob).await, None, "leased to ada");
    tokio::time::sleep(Duration::from_millis(1200)).await;
    assert_eq!(app.next_id(&bob).await, Some(ids[0]), "ada's lease expired");
    assert_eq!(
        app.answer(&bob, ids[0], "left").await.status(),
        StatusCode::CREATED
    );
    // Ada's answer comes too late: the query is complete.
    let response = app.answer(&ada, ids[0], "right").await;
    assert_eq!(response.status(), StatusCode::CONFLICT);
    assert_eq!(error_code(response).await, "query_complete");
}

async fn a_late_answer_is_accepted_while_the_query_still_needs_it(store: Store) {
    let app = spawn_app_on_with(store, |s| s.lease = Duration::from_secs(1)).await;
    let run_id = app.create_run("r").await;
    let ids = app.add_queries(run_id, vec![query("a", 1)]).await;
    let ada = app.create_labeller("ada").await;
    assert_eq!(app.next_id(&ada).await, Some(ids[0]));
    tokio::time::sleep(Duration::from_millis(1200)).await;
    assert_eq!(
        app.answer(&ada, ids[0], "left").await.status(),
        StatusCode::CREATED
    );
}

async fn a_labeller_may_take_its_expired_query_again(store: Store) {
    let app = spawn_app_on_with(store, |s| s.lease = Duration::from_secs(1)).await;
    let run_id = app.create_run("r").await;
    let ids = app.add_queries(run_id, vec![query("a", 1)]).await;
    let ada = app.create_labeller("ada").await;
    assert_eq!(app.next_id(&ada).await, Some(ids[0]));
    tokio::time::sleep(Duration::from_millis(1200)).await;
    assert_eq!(app.next_id(&ada).await, Some(ids[0]));
    assert_eq!(app.count("leases").await, 1);
}

async fn k_labels_come_from_k_different_labellers(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let ids = app.add_queries(run_id, vec![query("a", 3)]).await;
    let mut tokens = vec![];
    for name in ["ada", "bob", "cy", "dee"] {
        tokens.push(app.create_labeller(name).await);
    }
    // Three labellers hold it at once; the fourth gets nothing.
    for token in &tokens[..3] {
        assert_eq!(app.next_id(token).await, Some(ids[0]));
    }
    assert_eq!(app.next_id(&tokens[3]).await, None);
    // Ada answers: she never gets it again, and no slot frees for dee.
    assert_eq!(
        app.answer(&tokens[0], ids[0], "left").await.status(),
        StatusCode::CREATED
    );
    assert_eq!(app.next_id(&tokens[0]).await, None);
    assert_eq!(app.next_id(&tokens[3]).await, None);
    for token in &tokens[1..3] {
        assert_eq!(
            app.answer(token, ids[0], "left").await.status(),
            StatusCode::CREATED
        );
    }
    assert_eq!(app.count("labels").await, 3);
    assert_eq!(app.count("leases").await, 0);
}

async fn a_labeller_never_gets_a_query_it_answered(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let ids = app
        .add_queries(run_id, vec![query("a", 2), query("b", 2)])
        .await;
    let ada = app.create_labeller("ada").await;
    let mut seen = vec![];
    while let Some(id) = app.next_id(&ada).await {
        assert!(!seen.contains(&id));
        seen.push(id);
        assert_eq!(
            app.answer(&ada, id, "right").await.status(),
            StatusCode::CREATED
        );
    }
    assert_eq!(seen, ids);
    let bob = app.create_labeller("bob").await;
    assert_eq!(app.next_id(&bob).await, Some(ids[0]));
}
