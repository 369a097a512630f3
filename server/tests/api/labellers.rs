//! `GET /api/v1/labellers`, `PATCH /api/v1/labellers/{id}` (disable) and
//! `POST /api/v1/labellers/{id}/token` (rotate).

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::helpers::{ADMIN_TOKEN, Store, TestApp, error_code, query, spawn_app_on};

on_both_backends!(
    the_admin_lists_labellers_with_their_answers,
    a_disabled_labellers_token_stops_working_at_once_and_after_a_restart,
    a_rotated_token_replaces_the_old_one,
    unknown_labellers_and_bad_bodies_are_refused,
);

async fn patch(app: &TestApp, id: i64, token: Option<&str>, body: &Value) -> reqwest::Response {
    let mut req = reqwest::Client::new()
        .patch(app.url(&format!("/api/v1/labellers/{id}")))
        .json(body);
    if let Some(token) = token {
        req = req.bearer_auth(token);
    }
    req.send().await.expect("request sent")
}

async fn list(app: &TestApp) -> Vec<wire::Labeller> {
    let response = app.get("/api/v1/labellers", Some(ADMIN_TOKEN)).await;
    assert_eq!(response.status(), StatusCode::OK);
    response
        .json::<wire::LabellerList>()
        .await
        .expect("list")
        .labellers
}

async fn the_admin_lists_labellers_with_their_answers(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    app.add_queries(run, vec![query("a", 1)]).await;
    let ada = app.create_labeller("ada").await;
    app.create_labeller("bob").await;
    let id = app.next_id(&ada).await.expect("a query");
    assert_eq!(
        app.answer(&ada, id, "left").await.status(),
        StatusCode::CREATED
    );

    let labellers = list(&app).await;
    assert_eq!(labellers.len(), 2);
    assert_eq!(
        (labellers[0].name.as_str(), labellers[0].answers),
        ("ada", 1)
    );
    assert!(labellers[0].median_answer_seconds.is_some_and(|s| s >= 0.0));
    assert!(!labellers[0].disabled);
    assert_eq!(
        (labellers[1].name.as_str(), labellers[1].answers),
        ("bob", 0)
    );
    assert_eq!(labellers[1].median_answer_seconds, None);

    let response = app.get("/api/v1/labellers", Some(&ada)).await;
    assert_eq!(response.status(), StatusCode::FORBIDDEN);
    let response = app.get("/api/v1/labellers", None).await;
    assert_eq!(response.status(), StatusCode::UNAUTHORIZED);
}

async fn a_disabled_labellers_token_stops_working_at_once_and_after_a_restart(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    app.add_queries(run, vec![query("a", 1), query("b", 1)])
        .await;
    let ada = app.create_labeller("ada").await;
    let ada_id = list(&app).await[0].id;
    // Known to the server (its token is cached from here on).
    assert!(app.next_id(&ada).await.is_some());

    let response = patch(&app, ada_id, Some(ADMIN_TOKEN), &json!({"disabled": true})).await;
    assert_eq!(response.status(), StatusCode::OK);
    let ada_now: wire::Labeller = response.json().await.expect("labeller");
    assert!(ada_now.disabled);
    assert_eq!(app.next(&ada).await.status(), StatusCode::UNAUTHORIZED);
    assert_eq!(
        app.answer(&ada, 1, "left").await.status(),
        StatusCode::UNAUTHORIZED
    );
    assert_eq!(app.count("labels").await, 0);

    let app = app.restart().await;
    assert_eq!(app.next(&ada).await.status(), StatusCode::UNAUTHORIZED);
    assert!(list(&app).await[0].disabled);

    // Enabled again, the same token works.
    let response = patch(&app, ada_id, Some(ADMIN_TOKEN), &json!({"disabled": false})).await;
    assert_eq!(response.status(), StatusCode::OK);
    assert!(app.next_id(&ada).await.is_some());
}

async fn a_rotated_token_replaces_the_old_one(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    app.add_queries(run, vec![query("a", 1)]).await;
    let old = app.create_labeller("ada").await;
    let id = list(&app).await[0].id;
    assert!(app.next_id(&old).await.is_some());

    let response = app
        .post(
            &format!("/api/v1/labellers/{id}/token"),
            Some(ADMIN_TOKEN),
            &json!({}),
        )
        .await;
    assert_eq!(response.status(), StatusCode::OK);
    let created: wire::CreatedLabeller = response.json().await.expect("token");
    assert_eq!((created.id, created.name.as_str()), (id, "ada"));
    assert_ne!(created.token, old);
    assert_eq!(app.next(&old).await.status(), StatusCode::UNAUTHORIZED);
    // The same labeller: its lease is handed back under the new token.
    assert!(app.next_id(&created.token).await.is_some());
}

async fn unknown_labellers_and_bad_bodies_are_refused(store: Store) {
    let app = spawn_app_on(store).await;
    let ada = app.create_labeller("ada").await;
    let id = list(&app).await[0].id;
    let response = patch(&app, id + 1, Some(ADMIN_TOKEN), &json!({"disabled": true})).await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    assert_eq!(error_code(response).await, "not_found");
    let response = app
        .post(
            &format!("/api/v1/labellers/{}/token", id + 1),
            Some(ADMIN_TOKEN),
            &json!({}),
        )
        .await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    for bad in [
        json!({"disabled": "yes"}),
        json!({}),
        json!({"disabled": true, "x": 1}),
    ] {
        let response = patch(&app, id, Some(ADMIN_TOKEN), &bad).await;
        assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY, "{bad}");
        assert_eq!(error_code(response).await, "invalid_body");
    }
    let response = patch(&app, id, Some(&ada), &json!({"disabled": true})).await;
    assert_eq!(response.status(), StatusCode::FORBIDDEN);
    assert!(!list(&app).await[0].disabled);
}
