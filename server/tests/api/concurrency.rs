//! Many labellers at once: no query is ever leased to two of them when it needs one label,
//! nor to more than k when it needs k.

use std::collections::HashSet;

use reqwest::StatusCode;
use tokio::task::JoinSet;

use crate::helpers::{Store, TestApp, query, spawn_app_on};

on_both_backends!(
    multi_thread:
    concurrent_labellers_are_never_leased_the_same_query,
    concurrent_labellers_fill_k_slots_and_no_more,
);

async fn labellers(app: &TestApp, n: usize) -> Vec<String> {
    let mut tokens = vec![];
    for i in 0..n {
        tokens.push(app.create_labeller(&format!("l{i}")).await);
    }
    tokens
}

/// Every labeller asks for its next query at the same moment; returns (token, leased id).
async fn everyone_asks(app: &TestApp, tokens: &[String]) -> Vec<(String, Option<i64>)> {
    let mut tasks = JoinSet::new();
    for token in tokens {
        let client = app.client.clone();
        let url = app.url("/api/v1/queries/next");
        let token = token.clone();
        tasks.spawn(async move {
            let response = client
                .get(url)
                .bearer_auth(&token)
                .send()
                .await
                .expect("sent");
            let leased = match response.status() {
                StatusCode::OK => Some(
                    response
                        .json::<wire::NextQuery>()
                        .await
                        .expect("query")
                        .query_id,
                ),
                StatusCode::NO_CONTENT => None,
                other => panic!("unexpected {other}"),
            };
            (token, leased)
        });
    }
    tasks.join_all().await
}

async fn concurrent_labellers_are_never_leased_the_same_query(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let ids = app
        .add_queries(
            run_id,
            (0..40).map(|i| query(&format!("q{i}"), 1)).collect(),
        )
        .await;
    let tokens = labellers(&app, 50).await;
    let leased: Vec<i64> = everyone_asks(&app, &tokens)
        .await
        .into_iter()
        .filter_map(|(_, id)| id)
        .collect();
    assert_eq!(leased.len(), 40, "40 queries for 50 labellers");
    let distinct: HashSet<i64> = leased.iter().copied().collect();
    assert_eq!(distinct.len(), 40, "a query was leased twice: {leased:?}");
    assert_eq!(distinct, ids.into_iter().collect());
}

async fn concurrent_labellers_fill_k_slots_and_no_more(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    app.add_queries(
        run_id,
        (0..10).map(|i| query(&format!("q{i}"), 3)).collect(),
    )
    .await;
    let tokens = labellers(&app, 40).await;
    let leased: Vec<i64> = everyone_asks(&app, &tokens)
        .await
        .into_iter()
        .filter_map(|(_, id)| id)
        .collect();
    assert_eq!(leased.len(), 30);
    for id in leased.iter().copied().collect::<HashSet<_>>() {
        assert_eq!(leased.iter().filter(|&&x| x == id).count(), 3, "query {id}");
    }
    // Answer them all concurrently, then each query is complete with three labels.
    let mut tasks = JoinSet::new();
    for (token, id) in everyone_asks(&app, &tokens).await {
        let Some(id) = id else { continue };
        let client = app.client.clone();
        let url = app.url(&format!("/api/v1/queries/{id}/answer"));
        tasks.spawn(async move {
            let body = serde_json::json!({"choice": "left"});
            let response = client.post(url).bearer_auth(token).json(&body).send().await;
            let response = response.expect("sent");
            (response.status(), response.text().await.expect("body"))
        });
    }
    let statuses = tasks.join_all().await;
    assert!(
        statuses.iter().all(|(s, _)| *s == StatusCode::CREATED),
        "{statuses:?}"
    );
    let page = app.preferences(run_id, 0).await;
    assert_eq!(page.preferences.len(), 10);
    assert!(page.preferences.iter().all(|p| p.counts.left == 3));
}
