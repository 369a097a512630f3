//! `GET /api/v1/runs/{run_id}/preferences` (k-label aggregation into μ, the cursor) and
//! `GET /api/v1/runs/{run_id}/stats`.

use reqwest::StatusCode;

use crate::helpers::{ADMIN_TOKEN, Store, query, spawn_app_on};

on_both_backends!(
    k_labels_aggregate_into_mu_once_complete,
    the_cursor_returns_each_completion_once,
    preference_parameters_and_unknown_runs,
    stats_count_queries_and_each_labellers_work,
);

async fn k_labels_aggregate_into_mu_once_complete(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let ids = app
        .add_queries(
            run_id,
            vec![query("mixed", 3), query("skipped", 2), query("one", 1)],
        )
        .await;
    let tokens = [
        app.create_labeller("ada").await,
        app.create_labeller("bob").await,
        app.create_labeller("cy").await,
    ];
    let plan: [(usize, &[&str]); 3] = [
        (0, &["left", "equal", "incomparable"]),
        (1, &["incomparable", "incomparable"]),
        (2, &["right"]),
    ];
    for (q, choices) in plan {
        for (i, (token, choice)) in tokens.iter().zip(choices.iter()).enumerate() {
            // Each labeller takes queries in order; lease the one we mean to answer.
            let leased = app.next_id(token).await.expect("a query");
            assert_eq!(leased, ids[q]);
            assert_eq!(
                app.answer(token, leased, choice).await.status(),
                StatusCode::CREATED
            );
            if i + 1 < choices.len() {
                let page = app.preferences(run_id, 0).await;
                assert!(
                    page.preferences.iter().all(|p| p.query_id != leased),
                    "incomplete"
                );
            }
        }
    }
    let page = app.preferences(run_id, 0).await;
    assert_eq!(page.preferences.len(), 3);
    let by_client = |c: &str| page.preferences.iter().find(|p| p.client_id == c).expect(c);
    let mixed = by_client("mixed");
    assert_eq!(mixed.mu, Some([0.75, 0.25]));
    assert_eq!(
        mixed.counts,
        wire::Counts {
            left: 1,
            right: 0,
            equal: 1,
            incomparable: 1
        }
    );
    assert_eq!(by_client("skipped").mu, None);
    assert_eq!(by_client("one").mu, Some([0.0, 1.0]));
    // Completion order.
    let order: Vec<i64> = page.preferences.iter().map(|p| p.query_id).collect();
    assert_eq!(order, ids);
}

async fn the_cursor_returns_each_completion_once(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let queries = (0..5).map(|i| query(&format!("q{i}"), 1)).collect();
    app.add_queries(run_id, queries).await;
    let ada = app.create_labeller("ada").await;
    let answer_one = async || {
        let id = app.next_id(&ada).await.expect("a query");
        assert_eq!(
            app.answer(&ada, id, "left").await.status(),
            StatusCode::CREATED
        );
    };
    answer_one().await;
    answer_one().await;
    answer_one().await;

    let path = |after: i64| format!("/api/v1/runs/{run_id}/preferences?after={after}&limit=2");
    let page: wire::PreferencesPage = app
        .get(&path(0), Some(ADMIN_TOKEN))
        .await
        .json()
        .await
        .expect("page");
    assert_eq!(page.preferences.len(), 2);
    let page2: wire::PreferencesPage = app
        .get(&path(page.next_cursor), Some(ADMIN_TOKEN))
        .await
        .json()
        .await
        .expect("page");
    assert_eq!(page2.preferences.len(), 1);
    let empty = app.preferences(run_id, page2.next_cursor).await;
    assert!(empty.preferences.is_empty());
    assert_eq!(empty.next_cursor, page2.next_cursor);

    answer_one().await;
    let fresh = app.preferences(run_id, page2.next_cursor).await;
    assert_eq!(fresh.preferences.len(), 1);
    let all: Vec<String> = [page.preferences, page2.preferences, fresh.preferences]
        .concat()
        .into_iter()
        .map(|p| p.client_id)
        .collect();
    assert_eq!(all, ["q0", "q1", "q2", "q3"]);
}

async fn preference_parameters_and_unknown_runs(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    let get = |path: String| app.get_owned(path);
    assert_eq!(
        get("/api/v1/runs/999/preferences".into()).await,
        StatusCode::NOT_FOUND
    );
    assert_eq!(
        get("/api/v1/runs/999/stats".into()).await,
        StatusCode::NOT_FOUND
    );
    assert_eq!(
        get(format!("/api/v1/runs/{run_id}/preferences?limit=0")).await,
        StatusCode::UNPROCESSABLE_ENTITY
    );
    assert_eq!(
        get(format!("/api/v1/runs/{run_id}/preferences?after=abc")).await,
        StatusCode::BAD_REQUEST
    );
}

async fn stats_count_queries_and_each_labellers_work(store: Store) {
    let app = spawn_app_on(store).await;
    let run_id = app.create_run("r").await;
    app.add_queries(run_id, vec![query("a", 3), query("b", 1), query("c", 1)])
        .await;
    let tokens = [
        app.create_labeller("ada").await,
        app.create_labeller("bob").await,
        app.create_labeller("cy").await,
    ];
    for (token, choice) in tokens.iter().zip(["left", "left", "right"]) {
        let id = app.next_id(token).await.expect("query a");
        assert_eq!(
            app.answer(token, id, choice).await.status(),
            StatusCode::CREATED
        );
    }
    let id = app.next_id(&tokens[0]).await.expect("query b");
    assert_eq!(
        app.answer(&tokens[0], id, "equal").await.status(),
        StatusCode::CREATED
    );
    app.next_id(&tokens[1]).await.expect("query c, leased");

    let response = app
        .get(&format!("/api/v1/runs/{run_id}/stats"), Some(ADMIN_TOKEN))
        .await;
    assert_eq!(response.status(), StatusCode::OK);
    let stats: wire::RunStats = response.json().await.expect("stats");
    assert_eq!(
        stats.counts,
        wire::QueryCounts {
            pending: 0,
            leased: 1,
            complete: 2,
            discarded: 0
        }
    );
    assert_eq!(stats.labellers.len(), 3);
    let ada = &stats.labellers[0];
    assert_eq!((ada.name.as_str(), ada.answers), ("ada", 2));
    assert_eq!(ada.agreement, Some(1.0));
    assert_eq!(ada.agreement_queries, 1);
    assert!(ada.median_answer_seconds.expect("timed") >= 0.0);
    assert_eq!(stats.labellers[2].agreement, Some(0.0));
}
