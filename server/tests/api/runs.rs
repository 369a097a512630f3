//! `POST /api/v1/runs` and `GET /api/v1/runs`.

use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::{ADMIN_TOKEN, Store, error_code, query, spawn_app_on, spawn_app_on_with};

on_both_backends!(
    counts_follow_answers_expiries_duplicates_and_checks,
    runs_are_created_and_listed_with_counts,
    a_run_needs_a_known_env_and_a_name,
    a_paused_run_leases_nothing_and_takes_the_answers_already_leased,
    a_finished_run_leases_nothing_and_refuses_answers_and_queries,
    a_run_status_is_set_by_the_admin_only_and_must_be_known,
);

async fn runs_are_created_and_listed_with_counts(store: Store) {
    let app = spawn_app_on(store).await;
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

async fn a_run_needs_a_known_env_and_a_name(store: Store) {
    let app = spawn_app_on(store).await;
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

async fn a_paused_run_leases_nothing_and_takes_the_answers_already_leased(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    let ids = app
        .add_queries(run, vec![query("a", 1), query("b", 1), query("c", 1)])
        .await;
    let (ada, bob) = (
        app.create_labeller("ada").await,
        app.create_labeller("bob").await,
    );
    let held = app.next_id(&ada).await.expect("a query");
    assert_eq!(held, ids[0]);

    let paused = app.set_status(run, "paused").await;
    assert_eq!(paused.status, wire::RunStatus::Paused);
    assert_eq!(app.runs().await[0].status, wire::RunStatus::Paused);
    // Nothing is leased, not even ada's held lease back; the run is not over: 204, not 410.
    assert_eq!(app.next(&bob).await.status(), StatusCode::NO_CONTENT);
    assert_eq!(app.next(&ada).await.status(), StatusCode::NO_CONTENT);
    // Queries may still be posted while paused.
    app.add_queries(run, vec![query("d", 1)]).await;
    assert_eq!(app.next(&bob).await.status(), StatusCode::NO_CONTENT);
    // The answer on the lease ada already held is taken.
    assert_eq!(
        app.answer(&ada, held, "left").await.status(),
        StatusCode::CREATED
    );
    assert_eq!(app.preferences(run, 0).await.preferences.len(), 1);

    // Active again: leasing resumes in the same order.
    assert_eq!(
        app.set_status(run, "active").await.status,
        wire::RunStatus::Active
    );
    assert_eq!(app.next_id(&bob).await, Some(ids[1]));
}

async fn a_finished_run_leases_nothing_and_refuses_answers_and_queries(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    let ids = app
        .add_queries(run, vec![query("a", 2), query("b", 1)])
        .await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;
    assert_eq!(app.next_id(&ada).await, Some(ids[0]));
    assert_eq!(app.next_id(&bob).await, Some(ids[0]));
    assert_eq!(
        app.answer(&bob, ids[0], "right").await.status(),
        StatusCode::CREATED
    );

    let finished = app.set_status(run, "finished").await;
    assert_eq!(finished.status, wire::RunStatus::Finished);
    // Every run is finished: the labeller hears that the labelling is over (410), with a
    // body that says so.
    let response = app.next(&bob).await;
    assert_eq!(response.status(), StatusCode::GONE);
    assert_eq!(error_code(response).await, "run_finished");
    // The answer on a lease held when the run finished is refused, and nothing is written.
    let response = app.answer(&ada, ids[0], "left").await;
    assert_eq!(response.status(), StatusCode::CONFLICT);
    assert_eq!(error_code(response).await, "run_finished");
    assert_eq!(app.count("labels").await, 1);
    // bob's stored answer is still his (the same answer again is 200, not refused).
    assert_eq!(
        app.answer(&bob, ids[0], "right").await.status(),
        StatusCode::OK
    );
    let response = app.post_queries(run, vec![query("c", 1)]).await;
    assert_eq!(response.status(), StatusCode::CONFLICT);
    assert_eq!(error_code(response).await, "run_finished");
    assert_eq!(app.count("queries").await, 2);

    // The status is in the store: a restarted server leases nothing either.
    let app = app.restart().await;
    assert_eq!(app.next(&ada).await.status(), StatusCode::GONE);
    assert_eq!(app.runs().await[0].status, wire::RunStatus::Finished);

    // Another run still active: a lull (204), not the end.
    let other = app.create_run("s").await;
    assert_eq!(app.next(&ada).await.status(), StatusCode::NO_CONTENT);
    app.add_queries(other, vec![query("a", 1)]).await;
    assert!(app.next_id(&ada).await.is_some());
}

async fn a_run_status_is_set_by_the_admin_only_and_must_be_known(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    let ada = app.create_labeller("ada").await;
    let body = json!({"status": "paused"});
    assert_eq!(
        app.patch_run(run, None, &body).await.status(),
        StatusCode::UNAUTHORIZED
    );
    assert_eq!(
        app.patch_run(run, Some(&ada), &body).await.status(),
        StatusCode::FORBIDDEN
    );
    let response = app.patch_run(run + 1, Some(ADMIN_TOKEN), &body).await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    assert_eq!(error_code(response).await, "not_found");
    for bad in [
        json!({"status": "done"}),
        json!({}),
        json!({"status": "paused", "name": "x"}),
    ] {
        let response = app.patch_run(run, Some(ADMIN_TOKEN), &bad).await;
        assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY, "{bad}");
        let err: wire::ErrorBody = response.json().await.expect("error");
        assert_eq!(err.error.code, "invalid_body");
        assert!(
            err.error.message.contains("status") || err.error.message.contains("name"),
            "{}",
            err.error.message
        );
    }
    assert_eq!(app.runs().await[0].status, wire::RunStatus::Active);
}

/// Each run's counts as the old aggregate over every query computed them (issue 18, item 6:
/// the server now keeps them as they change instead).
async fn recount(app: &crate::helpers::TestApp) -> Vec<(i64, wire::QueryCounts)> {
    let now = server::clock::UnixMillis::now().0;
    let rows: Vec<(i64, i64, i64, i64, i64)> = if app.on_postgres() {
        let pool = app.pg().await;
        sqlx::query_as(
            "SELECT r.id, COUNT(q.id),
               COUNT(q.id) FILTER (WHERE q.completed_seq IS NOT NULL
                                     AND q.n_left + q.n_right + q.n_equal > 0),
               COUNT(q.id) FILTER (WHERE q.completed_seq IS NOT NULL
                                     AND q.n_left + q.n_right + q.n_equal = 0),
               COUNT(q.id) FILTER (WHERE q.completed_seq IS NULL AND EXISTS (
                 SELECT 1 FROM leases s WHERE s.query_id = q.id AND s.expires_at > $1))
             FROM runs r
             LEFT JOIN queries q ON q.run_id = r.id AND q.gold IS NULL AND q.repeat_of IS NULL
             GROUP BY r.id ORDER BY r.id",
        )
        .bind(now)
        .fetch_all(&pool)
        .await
        .expect("recount")
    } else {
        sqlx::query_as(
            "SELECT r.id, COUNT(q.id),
           COALESCE(SUM(q.completed_seq IS NOT NULL AND q.n_left + q.n_right + q.n_equal > 0), 0),
           COALESCE(SUM(q.completed_seq IS NOT NULL AND q.n_left + q.n_right + q.n_equal = 0), 0),
           COALESCE(SUM(q.completed_seq IS NULL AND EXISTS (
             SELECT 1 FROM leases s WHERE s.query_id = q.id AND s.expires_at > ?1)), 0)
         FROM runs r
         LEFT JOIN queries q ON q.run_id = r.id AND q.gold IS NULL AND q.repeat_of IS NULL
         GROUP BY r.id ORDER BY r.id",
        )
        .bind(now)
        .fetch_all(&app.db().await)
        .await
        .expect("recount")
    };
    let n = |x: i64| u64::try_from(x).expect("a count");
    rows.into_iter()
        .map(|(id, total, complete, discarded, leased)| {
            let counts = wire::QueryCounts {
                pending: n(total - complete - discarded - leased),
                leased: n(leased),
                complete: n(complete),
                discarded: n(discarded),
            };
            (id, counts)
        })
        .collect()
}

async fn counts_follow_answers_expiries_duplicates_and_checks(store: Store) {
    let app = spawn_app_on_with(store, |s| s.lease = std::time::Duration::from_secs(1)).await;
    let run = app.create_run("counted").await;
    let other = app.create_run("other").await;
    let a = query("a", 2);
    let gold = json!({"client_id": "gold", "left": crate::helpers::clip_marked(8, 2.0),
                      "right": crate::helpers::clip(8), "gold": "right"});
    let ids = app
        .add_queries(
            run,
            vec![a.clone(), query("b", 1), query("c", 1), query("d", 1), gold],
        )
        .await;
    // The pair of `a` again, while `a` is open: a duplicate, never leased, completed with `a`.
    let dup = json!({"client_id": "a-again", "left": a["left"], "right": a["right"],
                     "labels_required": 2});
    app.add_queries(run, vec![dup]).await;
    app.add_queries(other, vec![query("x", 1)]).await;
    let (ada, bob) = (
        app.create_labeller("ada").await,
        app.create_labeller("bob").await,
    );
    let counts = |runs: Vec<wire::Run>| -> Vec<(i64, wire::QueryCounts)> {
        runs.into_iter().map(|r| (r.id, r.counts)).collect()
    };
    let c = |pending, leased, complete, discarded| wire::QueryCounts {
        pending,
        leased,
        complete,
        discarded,
    };
    assert_eq!(
        counts(app.runs().await),
        vec![(run, c(5, 0, 0, 0)), (other, c(1, 0, 0, 0))]
    );

    // Ada answers a (one of its two labels) and b (incomparable only: discarded), takes c.
    assert_eq!(app.next_id(&ada).await, Some(ids[0]));
    assert_eq!(
        app.answer(&ada, ids[0], "left").await.status(),
        StatusCode::CREATED
    );
    assert_eq!(app.next_id(&ada).await, Some(ids[1]));
    assert_eq!(
        app.answer(&ada, ids[1], "incomparable").await.status(),
        StatusCode::CREATED
    );
    assert_eq!(app.next_id(&ada).await, Some(ids[2]));
    assert_eq!(
        counts(app.runs().await),
        vec![(run, c(3, 1, 0, 1)), (other, c(1, 0, 0, 0))]
    );
    // Bob completes a, and with it its duplicate; takes d.
    assert_eq!(app.next_id(&bob).await, Some(ids[0]));
    assert_eq!(
        app.answer(&bob, ids[0], "right").await.status(),
        StatusCode::CREATED
    );
    assert_eq!(app.next_id(&bob).await, Some(ids[3]));
    assert_eq!(
        counts(app.runs().await),
        vec![(run, c(0, 2, 2, 1)), (other, c(1, 0, 0, 0))]
    );
    assert_eq!(counts(app.runs().await), recount(&app).await);

    // Both leases expire; Ada takes c again; Bob's d is pending again.
    tokio::time::sleep(std::time::Duration::from_millis(1100)).await;
    assert_eq!(
        counts(app.runs().await),
        vec![(run, c(2, 0, 2, 1)), (other, c(1, 0, 0, 0))]
    );
    assert_eq!(app.next_id(&ada).await, Some(ids[2]));
    let now = vec![(run, c(1, 1, 2, 1)), (other, c(1, 0, 0, 0))];
    assert_eq!(counts(app.runs().await), now);
    assert_eq!(counts(app.runs().await), recount(&app).await);
    // The public index shows the same figures.
    let page = app.get("/", None).await.text().await.expect("the page");
    assert!(page.contains("<dt>Posted</dt><dd>5</dd>"), "{page}");
    assert!(page.contains("<dt>Discarded</dt><dd>1</dd>"), "{page}");

    // The counts are the store's: a restart reads them back.
    let app = app.restart().await;
    let runs = app.runs().await;
    assert_eq!((runs[0].counts.complete, runs[0].counts.discarded), (2, 1));
    assert_eq!(counts(runs), recount(&app).await);
}
