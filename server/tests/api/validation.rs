//! Bodies we refuse: malformed JSON (400), wrong types and impossible numbers (422, naming the
//! field), invalid clips (422), bodies that are not JSON (415) or too large (413).

use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::{ADMIN_TOKEN, clip, error_code, query, spawn_app, spawn_app_with};

/// The error message of a 422, asserting the status and code.
async fn unprocessable(response: reqwest::Response, code: &str) -> String {
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let err: wire::ErrorBody = response.json().await.expect("our error shape");
    assert_eq!(err.error.code, code, "{}", err.error.message);
    err.error.message
}

#[tokio::test]
async fn malformed_json_is_400_in_our_shape() {
    let app = spawn_app().await;
    let run_id = app.create_run("r").await;
    let path = format!("/api/v1/runs/{run_id}/queries");
    for body in [
        r#"{"queries": ["#,
        "not json",
        r#"{"queries": []} trailing"#,
        "",
    ] {
        let response = app.post_raw(&path, Some(ADMIN_TOKEN), body.into()).await;
        assert_eq!(response.status(), StatusCode::BAD_REQUEST, "{body}");
        assert_eq!(error_code(response).await, "bad_request");
    }
    assert_eq!(app.count("queries").await, 0);
}

#[tokio::test]
async fn nan_and_infinity_never_get_in() {
    let app = spawn_app().await;
    let run_id = app.create_run("r").await;
    let path = format!("/api/v1/runs/{run_id}/queries");
    let mut q = query("a", 1);
    q["left"]["observations"][0][2] = json!(0.123456789);
    let good = serde_json::to_string(&json!({ "queries": [q] })).expect("json");
    assert_eq!(good.matches("0.123456789").count(), 1);
    // JSON has no NaN or Infinity literals: such a body is not JSON at all.
    for literal in ["NaN", "Infinity", "-Infinity"] {
        let body = good.replacen("0.123456789", literal, 1);
        let response = app.post_raw(&path, Some(ADMIN_TOKEN), body).await;
        assert_eq!(response.status(), StatusCode::BAD_REQUEST, "{literal}");
    }
    // 1e999 is valid JSON but no f64: a value we cannot accept, named by its field.
    let body = good.replacen("0.123456789", "1e999", 1);
    let message = unprocessable(
        app.post_raw(&path, Some(ADMIN_TOKEN), body).await,
        "invalid_body",
    )
    .await;
    assert!(
        message.starts_with("queries[0].left.observations[0][2]"),
        "{message}"
    );
    let body = good.replacen("\"fps\":30", "\"fps\":-1e400", 1);
    assert_ne!(body, good);
    unprocessable(
        app.post_raw(&path, Some(ADMIN_TOKEN), body).await,
        "invalid_body",
    )
    .await;
    assert_eq!(app.count("queries").await, 0);
}

#[tokio::test]
async fn wrong_types_are_422_naming_the_field() {
    let app = spawn_app().await;
    let run_id = app.create_run("r").await;
    let mut q = query("a", 1);
    q["right"]["fps"] = json!("thirty");
    let message = unprocessable(app.post_queries(run_id, vec![q]).await, "invalid_body").await;
    assert!(
        message.starts_with("queries[0].right.fps: invalid type"),
        "{message}"
    );
    let mut q = query("a", 1);
    q["left"]["actions"] = json!([[0.1], "x"]);
    let message = unprocessable(app.post_queries(run_id, vec![q]).await, "invalid_body").await;
    assert!(
        message.starts_with("queries[0].left.actions[1]"),
        "{message}"
    );
    let mut q = query("a", 1);
    q.as_object_mut().expect("object").remove("left");
    let message = unprocessable(app.post_queries(run_id, vec![q]).await, "invalid_body").await;
    assert!(message.contains("missing field `left`"), "{message}");
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"name": 7, "env": "Pendulum-v1"}),
        )
        .await;
    let message = unprocessable(response, "invalid_body").await;
    assert!(message.starts_with("name: "), "{message}");
    assert_eq!(app.count("queries").await, 0);
}

#[tokio::test]
async fn invalid_clips_are_422_naming_the_field() {
    let app = spawn_app().await;
    let run_id = app.create_run("r").await;
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(Edit, &str)> = vec![
        (
            Box::new(|q| q["left"]["env"] = json!("CartPole-v1")),
            "queries[0].left.env",
        ),
        (
            Box::new(|q| q["left"]["env"] = json!("Hopper-v5")),
            "queries[0].left.env",
        ),
        (
            Box::new(|q| q["right"]["fps"] = json!(0)),
            "queries[0].right.fps",
        ),
        (
            Box::new(|q| q["left"]["actions"] = json!([])),
            "queries[0].left.actions",
        ),
        (
            Box::new(|q| q["left"] = clip(1001)),
            "queries[0].left.actions",
        ),
        (
            Box::new(|q| q["left"]["observations"][3] = json!([1.0, 2.0])),
            "queries[0].left.observations[3]",
        ),
        (
            Box::new(|q| q["right"]["observations"] = json!([[0.0]])),
            "queries[0].right.observations",
        ),
        (
            Box::new(|q| q["left"]["render"] = json!([[0.0]])),
            "queries[0].left.render",
        ),
    ];
    for (edit, field) in cases {
        let mut q = query("a", 1);
        edit(&mut q);
        let message = unprocessable(app.post_queries(run_id, vec![q]).await, "invalid_clip").await;
        assert!(
            message.starts_with(&format!("{field}: ")),
            "{field}: {message}"
        );
    }
    // The largest clip is fine.
    let mut q = query("a", 1);
    q["left"] = clip(1000);
    assert_eq!(
        app.post_queries(run_id, vec![q]).await.status(),
        StatusCode::CREATED
    );
}

#[tokio::test]
async fn bodies_over_the_limit_are_413() {
    let app = spawn_app_with(|s| s.max_body_bytes = 64 * 1024).await;
    let run_id = app.create_run("r").await;
    let queries: Vec<_> = (0..60).map(|i| query(&format!("q{i}"), 1)).collect();
    let body = json!({"queries": queries});
    assert!(serde_json::to_vec(&body).expect("json").len() > 64 * 1024);
    let response = app
        .post(
            &format!("/api/v1/runs/{run_id}/queries"),
            Some(ADMIN_TOKEN),
            &body,
        )
        .await;
    assert_eq!(response.status(), StatusCode::PAYLOAD_TOO_LARGE);
    assert_eq!(error_code(response).await, "payload_too_large");
    assert_eq!(app.count("queries").await, 0);
}

#[tokio::test]
async fn the_default_limit_is_four_mebibytes() {
    let app = spawn_app().await;
    let run_id = app.create_run("r").await;
    let body = format!(
        r#"{{"queries": [], "padding": "{}"}}"#,
        "x".repeat(4 * 1024 * 1024)
    );
    let response = app
        .post_raw(
            &format!("/api/v1/runs/{run_id}/queries"),
            Some(ADMIN_TOKEN),
            body,
        )
        .await;
    assert_eq!(response.status(), StatusCode::PAYLOAD_TOO_LARGE);
}

#[tokio::test]
async fn a_body_that_is_not_declared_json_is_415() {
    let app = spawn_app().await;
    let response = app
        .client
        .post(app.url("/api/v1/runs"))
        .bearer_auth(ADMIN_TOKEN)
        .header("content-type", "text/plain")
        .body(r#"{"name": "x", "env": "Pendulum-v1"}"#)
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::UNSUPPORTED_MEDIA_TYPE);
    assert_eq!(error_code(response).await, "unsupported_media_type");
}

#[tokio::test]
async fn rows_wider_than_the_envs_and_absurd_frame_rates_are_422_naming_the_field() {
    let app = spawn_app().await;
    let run_id = app.create_run("r").await;
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(Edit, &str, &str)> = vec![
        (
            // Consistent rows of 100,000 numbers, where Pendulum has 3: stored and served
            // whole before.
            Box::new(|q| {
                q["left"] = json!({"env": "Pendulum-v1", "fps": 30,
                    "observations": vec![vec![0.5; 100_000]; 2], "actions": [[0.0]]});
            }),
            "queries[0].left.observations[0]",
            "has 100000 values, but each row of a Pendulum-v1 clip's observations has 3",
        ),
        (
            Box::new(|q| q["right"]["actions"] = json!(vec![vec![0.5; 2]; 12])),
            "queries[0].right.actions[0]",
            "has 2 values, but each row of a Pendulum-v1 clip's actions has 1",
        ),
        (
            Box::new(|q| q["left"]["render"] = json!(vec![vec![0.5; 1000]; 11])),
            "queries[0].left.render",
            "Pendulum-v1 clips have no render rows",
        ),
        (
            // The page showed "/ Infinity s".
            Box::new(|q| q["right"]["fps"] = json!(1e-320)),
            "queries[0].right.fps",
            "must be a number of frames per second from 1 to 240",
        ),
        (
            Box::new(|q| q["left"]["fps"] = json!(0.5)),
            "queries[0].left.fps",
            "must be a number of frames per second from 1 to 240",
        ),
        (
            Box::new(|q| q["left"]["fps"] = json!(1000)),
            "queries[0].left.fps",
            "must be a number of frames per second from 1 to 240",
        ),
    ];
    for (edit, field, reason) in cases {
        let mut q = query("a", 1);
        edit(&mut q);
        let message = unprocessable(app.post_queries(run_id, vec![q]).await, "invalid_clip").await;
        assert!(
            message.starts_with(&format!("{field}: {reason}")),
            "{message}"
        );
    }
    assert_eq!(app.count("queries").await, 0, "nothing stored");
    // The ends of the range are fine.
    let mut q = query("a", 1);
    q["left"]["fps"] = json!(1);
    q["right"]["fps"] = json!(240);
    assert_eq!(
        app.post_queries(run_id, vec![q]).await.status(),
        StatusCode::CREATED
    );

    // A MuJoCo task's render rows have its layout's width (Hopper: 4 + 4 geoms × 5).
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"name": "hopper", "env": "Hopper-v5"}),
        )
        .await;
    let hopper_run = response.json::<wire::Run>().await.expect("a run").id;
    let hopper = |render_width: usize| {
        json!({"env": "Hopper-v5", "fps": 125,
            "observations": vec![vec![0.0; 11]; 4], "actions": vec![vec![0.0; 3]; 3],
            "render": vec![vec![0.0; render_width]; 4]})
    };
    let response = app
        .post_queries(
            hopper_run,
            vec![json!({"client_id": "h", "left": hopper(24), "right": hopper(100_000)})],
        )
        .await;
    let message = unprocessable(response, "invalid_clip").await;
    assert!(
        message.starts_with(
            "queries[0].right.render[0]: has 100000 values, but each row of a Hopper-v5 \
             clip's render has 24"
        ),
        "{message}"
    );
    let response = app
        .post_queries(
            hopper_run,
            vec![json!({"client_id": "h", "left": hopper(24), "right": hopper(24)})],
        )
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
}

#[tokio::test]
async fn a_mujoco_clip_without_render_rows_is_422_naming_the_env() {
    let app = spawn_app().await;
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"name": "hopper", "env": "Hopper-v5"}),
        )
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let run_id = response.json::<wire::Run>().await.expect("a run").id;
    let hopper = |render: bool| {
        let mut clip = json!({"env": "Hopper-v5", "fps": 125,
            "observations": vec![vec![0.0; 11]; 4], "actions": vec![vec![0.0; 3]; 3]});
        if render {
            clip["render"] = json!(vec![vec![0.0; 24]; 4]);
        }
        clip
    };
    let response = app
        .post_queries(
            run_id,
            vec![json!({"client_id": "h1", "left": hopper(true), "right": hopper(false)})],
        )
        .await;
    let message = unprocessable(response, "invalid_clip").await;
    assert!(
        message.starts_with("queries[0].right.render: is required for Hopper-v5"),
        "{message}"
    );
    assert_eq!(app.count("queries").await, 0, "nothing stored");
    let response = app
        .post_queries(
            run_id,
            vec![json!({"client_id": "h1", "left": hopper(true), "right": hopper(true)})],
        )
        .await;
    assert!(response.status().is_success(), "{}", response.status());
}

#[tokio::test]
async fn names_with_invisible_format_characters_are_422_and_long_values_are_not_echoed() {
    let app = spawn_app().await;
    // A right-to-left override makes "exe.jpg" of "gpj.exe"; a zero-width space makes two
    // names that look the same; a byte-order mark inside a run name.
    for (path, body) in [
        ("/api/v1/labellers", json!({"name": "ada\u{202E}gpj.exe"})),
        ("/api/v1/labellers", json!({"name": "a\u{200B}da"})),
        (
            "/api/v1/runs",
            json!({"name": "run\u{FEFF}1", "env": "Pendulum-v1"}),
        ),
    ] {
        let message = unprocessable(
            app.post(path, Some(ADMIN_TOKEN), &body).await,
            "invalid_field",
        )
        .await;
        assert!(
            message.starts_with("name: must not contain invisible format characters (U+"),
            "{message}"
        );
    }
    let run_id = app.create_run("r").await;
    let mut q = query("a", 1);
    q["client_id"] = json!("a\u{2066}b");
    let message = unprocessable(app.post_queries(run_id, vec![q]).await, "invalid_field").await;
    assert!(message.contains("U+2066"), "{message}");
    assert_eq!(app.count("labellers").await, 0);
    // Ordinary names in any script still pass.
    app.create_labeller("Zoë 李 علي").await;

    // A 1 MB env id is refused without being echoed back whole.
    let env = "x".repeat(1 << 20);
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"name": "big", "env": env}),
        )
        .await;
    let message = unprocessable(response, "invalid_field").await;
    assert!(
        message.starts_with("env: unknown environment id \"xxx"),
        "{message}"
    );
    assert!(message.len() < 400, "{} bytes echoed", message.len());
}
