//! Both roles, and the wrong role: 401 without a known token, 403 with the other role's, and
//! nothing is written either way.

use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::{ADMIN_TOKEN, error_code, query, spawn_app};

#[tokio::test]
async fn the_admin_creates_labellers_and_their_tokens_work() {
    let app = spawn_app().await;
    let response = app
        .post(
            "/api/v1/labellers",
            Some(ADMIN_TOKEN),
            &json!({"name": "ada"}),
        )
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let created: wire::CreatedLabeller = response.json().await.expect("labeller");
    assert_eq!(created.name, "ada");
    assert!(created.token.starts_with("lab_"));
    let response = app.next(&created.token).await;
    assert_eq!(response.status(), StatusCode::NO_CONTENT);
}

#[tokio::test]
async fn tokens_are_stored_hashed() {
    let app = spawn_app().await;
    let token = app.create_labeller("ada").await;
    let pool = app.db().await;
    let hashes: Vec<Vec<u8>> = sqlx::query_scalar(
        "SELECT token_hash FROM labellers UNION ALL SELECT token_hash FROM admin_token",
    )
    .fetch_all(&pool)
    .await
    .expect("hashes");
    assert_eq!(hashes.len(), 2);
    for hash in hashes {
        assert_eq!(hash.len(), 32);
        assert!(
            !hash
                .windows(8)
                .any(|w| token.as_bytes().windows(8).any(|t| t == w))
        );
    }
}

#[tokio::test]
async fn admin_endpoints_refuse_missing_wrong_and_labeller_tokens_without_writing() {
    let app = spawn_app().await;
    let labeller = app.create_labeller("ada").await;
    let run_id = app.create_run("r").await;
    let cases = [
        (None, StatusCode::UNAUTHORIZED, "unauthorized"),
        (
            Some("adm_wrong-token"),
            StatusCode::UNAUTHORIZED,
            "unauthorized",
        ),
        (Some(labeller.as_str()), StatusCode::FORBIDDEN, "forbidden"),
    ];
    for (token, status, code) in cases {
        let writes = [
            app.post("/api/v1/labellers", token, &json!({"name": "eve"}))
                .await,
            app.post(
                "/api/v1/runs",
                token,
                &json!({"name": "x", "env": "Pendulum-v1"}),
            )
            .await,
            app.post(
                &format!("/api/v1/runs/{run_id}/queries"),
                token,
                &json!({"queries": [query("q", 1)]}),
            )
            .await,
        ];
        for response in writes {
            assert_eq!(response.status(), status);
            if status == StatusCode::UNAUTHORIZED {
                assert!(response.headers().contains_key("www-authenticate"));
            }
            assert_eq!(error_code(response).await, code);
        }
        for path in [
            "/api/v1/runs".to_owned(),
            format!("/api/v1/runs/{run_id}/preferences"),
            format!("/api/v1/runs/{run_id}/stats"),
        ] {
            assert_eq!(app.get(&path, token).await.status(), status, "{path}");
        }
    }
    assert_eq!(app.count("labellers").await, 1);
    assert_eq!(app.count("runs").await, 1);
    assert_eq!(app.count("queries").await, 0);
}

#[tokio::test]
async fn labeller_endpoints_refuse_missing_wrong_and_admin_tokens_without_writing() {
    let app = spawn_app().await;
    let run_id = app.create_run("r").await;
    let ids = app.add_queries(run_id, vec![query("q", 1)]).await;
    let cases = [
        (None, StatusCode::UNAUTHORIZED),
        (Some("lab_wrong"), StatusCode::UNAUTHORIZED),
        (Some(ADMIN_TOKEN), StatusCode::FORBIDDEN),
    ];
    for (token, status) in cases {
        assert_eq!(
            app.get("/api/v1/queries/next", token).await.status(),
            status
        );
        let response = app
            .post(
                &format!("/api/v1/queries/{}/answer", ids[0]),
                token,
                &json!({"choice": "left"}),
            )
            .await;
        assert_eq!(response.status(), status);
    }
    assert_eq!(app.count("leases").await, 0);
    assert_eq!(app.count("labels").await, 0);
}

#[tokio::test]
async fn a_given_admin_token_replaces_the_stored_one() {
    let app = spawn_app().await;
    let (dir, mut settings) = app.stop().await;
    settings.admin_token = Some("adm_a-brand-new-admin-token-0123456789".to_owned());
    let app = crate::helpers::restart_with(dir, settings).await;
    assert_eq!(
        app.get("/api/v1/runs", Some(ADMIN_TOKEN)).await.status(),
        StatusCode::UNAUTHORIZED
    );
    assert_eq!(
        app.get(
            "/api/v1/runs",
            Some("adm_a-brand-new-admin-token-0123456789")
        )
        .await
        .status(),
        StatusCode::OK
    );
}
