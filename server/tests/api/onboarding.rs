//! Onboarding (issue 17, item 5): before a labeller's first pair the labelling page shows the
//! task's instruction and two worked example pairs, skippable, once per labeller (the server
//! remembers it: `POST /api/v1/onboarding`, `onboarded` in `GET /api/v1/progress`).

use std::time::Duration;

use reqwest::StatusCode;
use serde_json::json;

use crate::browser::{
    CANVASES_DRAWN, Driver, ONBOARDING_DRAWN, mountain_car, pendulum, stored_choice, target_dir,
};
use crate::helpers::{ADMIN_TOKEN, TestApp, spawn_app, spawn_app_with};

async fn onboarded(app: &TestApp, token: &str) -> bool {
    let response = app.get("/api/v1/progress", Some(token)).await;
    assert_eq!(response.status(), StatusCode::OK);
    let progress: wire::Progress = response.json().await.expect("progress");
    progress.onboarded
}

#[tokio::test]
async fn the_server_remembers_each_labellers_onboarding_across_a_restart() {
    let app = spawn_app().await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;
    assert!(!onboarded(&app, &ada).await);
    let done = |token: &str| {
        app.client
            .post(app.url("/api/v1/onboarding"))
            .bearer_auth(token.to_owned())
            .send()
    };
    assert_eq!(
        done(&ada).await.expect("sent").status(),
        StatusCode::NO_CONTENT
    );
    assert_eq!(
        done(&ada).await.expect("sent").status(),
        StatusCode::NO_CONTENT,
        "again"
    );
    assert_eq!(
        done(ADMIN_TOKEN).await.expect("sent").status(),
        StatusCode::FORBIDDEN
    );
    assert_eq!(
        app.client
            .post(app.url("/api/v1/onboarding"))
            .send()
            .await
            .expect("sent")
            .status(),
        StatusCode::UNAUTHORIZED
    );
    assert!(onboarded(&app, &ada).await);
    assert!(!onboarded(&app, &bob).await, "only the caller");
    let app = app.restart().await;
    assert!(onboarded(&app, &ada).await);
    assert!(!onboarded(&app, &bob).await);
}

/// The onboarding's worked examples: how many, and their captions.
const EXAMPLES: &str = r#"
return [...document.querySelectorAll('#examples figcaption')].map((c) => c.textContent);
"#;

#[tokio::test]
async fn a_new_labeller_sees_the_task_and_two_worked_examples_first_and_only_once() {
    let app = spawn_app_with(|settings| settings.answers.onboarding = true).await;
    let ada = app.create_labeller("ada").await;
    let car = crate::browser::create_run(&app, "MountainCarContinuous-v0").await;
    let ids = app
        .add_queries(
            car,
            vec![
                json!({"client_id": "c1", "left": mountain_car(30, -0.5, 0.003, 0.8),
                        "right": mountain_car(30, -0.45, -0.002, -0.4)}),
            ],
        )
        .await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,800").await;
    session.viewport(1280, 800, false).await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    let drawn = session
        .wait_for("the onboarding's examples", ONBOARDING_DRAWN)
        .await;
    assert_eq!(drawn, 4, "two example pairs");
    let task = session
        .run("return document.getElementById('onboarding-task').textContent")
        .await;
    assert!(task.as_str().is_some_and(|t| t.contains("flag")), "{task}");
    let captions = session.run(EXAMPLES).await;
    let captions: Vec<String> = serde_json::from_value(captions).expect("captions");
    assert_eq!(captions.len(), 2);
    assert!(
        captions[0].starts_with("Example 1: Left is better."),
        "{captions:?}"
    );
    assert!(
        captions[1].starts_with("Example 2: Right is better."),
        "{captions:?}"
    );
    session
        .screenshot(&target_dir().join("label-onboarding.png"))
        .await;
    session.viewport(390, 844, true).await;
    session
        .wait_for("the onboarding's examples", ONBOARDING_DRAWN)
        .await;
    session
        .screenshot(&target_dir().join("label-onboarding-phone.png"))
        .await;
    session.viewport(1280, 800, false).await;

    // A key does not answer the pair behind the introduction.
    session.press("\u{E012}").await; // ArrowLeft
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(stored_choice(&app, ids[0]).await, None);
    assert!(!onboarded(&app, &ada).await);

    // Starting shows the pair; the server remembers, so a reload goes straight to it.
    session
        .run("document.getElementById('onboarding-start').click(); return 1")
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    assert!(onboarded(&app, &ada).await);
    session.goto(&app.url("/label")).await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    let hidden = session
        .run("return document.getElementById('onboarding').hidden")
        .await;
    assert_eq!(hidden, true, "shown once per labeller");
    session.close().await;

    // Another labeller on a Pendulum run skips it at once.
    let bob = app.create_labeller("bob").await;
    let pendulum_run = app.create_run("pendulum").await;
    app.add_queries(
        pendulum_run,
        vec![
            json!({"client_id": "p1", "left": pendulum(20, 0.0, 0.1, 1.0),
                    "right": pendulum(20, 1.0, -0.1, -1.0)}),
        ],
    )
    .await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,800").await;
    session
        .sign_in(&app.url(&format!("/label?token={bob}")))
        .await;
    session
        .wait_for("the onboarding's examples", ONBOARDING_DRAWN)
        .await;
    let task = session
        .run("return document.getElementById('onboarding-task').textContent")
        .await;
    assert!(
        task.as_str().is_some_and(|t| t.contains("upright")),
        "{task}"
    );
    session
        .run("document.getElementById('onboarding-skip').click(); return 1")
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    assert!(onboarded(&app, &bob).await);
    session.close().await;
}
