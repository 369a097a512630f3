//! Health, the OpenAPI document, the index page and static files.

use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::{ADMIN_TOKEN, spawn_app, spawn_app_with};

#[tokio::test]
async fn health_is_ok() {
    let app = spawn_app().await;
    let response = app.get("/healthz", None).await;
    assert_eq!(response.status(), StatusCode::OK);
}

#[tokio::test]
async fn the_openapi_document_describes_the_api() {
    let app = spawn_app().await;
    let response = app.get("/api/v1/openapi.json", None).await;
    assert_eq!(response.status(), StatusCode::OK);
    let doc: serde_json::Value = response.json().await.expect("JSON");
    for path in [
        "/api/v1/labellers",
        "/api/v1/runs",
        "/api/v1/runs/{run_id}/queries",
        "/api/v1/queries/next",
        "/api/v1/queries/{id}/answer",
        "/api/v1/runs/{run_id}/preferences",
        "/api/v1/runs/{run_id}/stats",
        "/readyz",
    ] {
        assert!(doc["paths"][path].is_object(), "missing {path}");
    }
    for schema in [
        "Clip",
        "NewQueries",
        "NextQuery",
        "PreferencesPage",
        "ErrorBody",
    ] {
        assert!(
            doc["components"]["schemas"][schema].is_object(),
            "missing {schema}"
        );
    }
    assert!(doc["components"]["securitySchemes"]["labeller_token"].is_object());
}

/// What tools need of the document (issue 19; `scripts/check_openapi.sh` runs the tools):
/// every response described, unique operation ids, the statuses the extractors give, and the
/// limits the server checks. A method a path does not have is 405 with `Allow`.
#[tokio::test]
async fn the_openapi_document_is_complete_enough_for_tools() {
    let app = spawn_app().await;
    let doc: serde_json::Value = app
        .get("/api/v1/openapi.json", None)
        .await
        .json()
        .await
        .expect("JSON");
    let mut ids = std::collections::BTreeSet::new();
    for (path, item) in doc["paths"].as_object().expect("paths") {
        for (method, op) in item.as_object().expect("operations") {
            let id = op["operationId"].as_str().expect("an operationId");
            assert!(ids.insert(id.to_owned()), "{id} twice");
            for (status, response) in op["responses"].as_object().expect("responses") {
                let described = response["description"]
                    .as_str()
                    .is_some_and(|d| !d.is_empty());
                assert!(described, "{method} {path} {status} has no description");
            }
            if op.get("requestBody").is_some() {
                for status in ["400", "413", "415", "422"] {
                    assert!(
                        op["responses"][status].is_object(),
                        "{method} {path} lacks {status}"
                    );
                }
            }
        }
    }
    let schemas = &doc["components"]["schemas"];
    assert_eq!(schemas["Clip"]["properties"]["actions"]["maxItems"], 1000);
    assert_eq!(
        schemas["Clip"]["properties"]["env"]["enum"][0],
        "Pendulum-v1"
    );
    assert_eq!(
        schemas["NewQuery"]["properties"]["labels_required"]["maximum"],
        9
    );
    let name = schemas["NewRun"]["properties"]["name"]["pattern"]
        .as_str()
        .expect("a pattern");
    assert!(
        name.contains("{0,98}") && name.contains("\\u202E"),
        "{name}"
    );

    let response = reqwest::Client::new()
        .request(reqwest::Method::TRACE, app.url("/api/v1/runs"))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::METHOD_NOT_ALLOWED);
    assert_eq!(response.headers()["allow"], "POST,GET,HEAD");
    let body: serde_json::Value = response.json().await.expect("JSON");
    assert_eq!(body["error"]["code"], "method_not_allowed");
}

#[tokio::test]
async fn the_index_lists_runs_escaped() {
    let app = spawn_app().await;
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"name": "<script>alert(1)</script>", "env": "Pendulum-v1"}),
        )
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let response = app.get("/", None).await;
    assert_eq!(response.status(), StatusCode::OK);
    assert!(
        response.headers()["content-type"]
            .to_str()
            .expect("ascii")
            .starts_with("text/html")
    );
    let html = response.text().await.expect("text");
    assert!(!html.contains("<script>alert"), "{html}");
    assert!(html.contains("script&#62;alert(1)"), "{html}");
    assert!(html.contains("Pendulum-v1"));
}

#[tokio::test]
async fn static_files_are_served() {
    let app = spawn_app().await;
    let response = app.get("/static/style.css", None).await;
    assert_eq!(response.status(), StatusCode::OK);
    let response = app.get("/static/nope.css", None).await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn static_files_carry_an_etag_and_a_match_is_304() {
    let app = spawn_app().await;
    let response = app.get("/static/label.js", None).await;
    assert_eq!(response.status(), StatusCode::OK);
    let etag = response.headers()["etag"].clone();
    let again = app
        .client
        .get(format!("{}/static/label.js", app.address))
        .header("if-none-match", etag)
        .send()
        .await
        .expect("sent");
    assert_eq!(again.status(), StatusCode::NOT_MODIFIED);
}

#[tokio::test]
async fn web_dir_serves_a_folder_instead_of_the_built_in_files() {
    let web = tempfile::tempdir().expect("temp dir");
    std::fs::create_dir(web.path().join("static")).expect("static/");
    std::fs::write(web.path().join("static/style.css"), "body { color: red }").expect("write");
    let dir = web.path().to_owned();
    let app = spawn_app_with(move |settings| settings.web_dir = Some(dir)).await;
    let response = app.get("/static/style.css", None).await;
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(response.text().await.expect("text"), "body { color: red }");
    let response = app.get("/static/label.js", None).await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn unknown_routes_are_404_in_our_shape() {
    let app = spawn_app().await;
    let response = app.get("/api/v1/nothing", Some(ADMIN_TOKEN)).await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    assert_eq!(crate::helpers::error_code(response).await, "not_found");
}
