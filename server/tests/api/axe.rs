//! axe-core on every page (issue 17, item 6): the labelling page with a live query, its empty
//! and finished states, and the dashboard signed out and signed in as the operator, each
//! checked against WCAG 2 A and AA in headless Chromium (the set-up of `browser.rs`).
//!
//! axe-core is the engine alone, `axe.min.js` from npm's `axe-core` package (`AXE_CORE_JS`
//! names the file; `scripts/test.sh` fetches version 4.14.1 with `npm pack`). A low-contrast
//! paragraph added at the end checks that the engine ran and reports what it should. It is injected through
//! WebDriver, which the pages' Content-Security-Policy does not govern.

use std::path::PathBuf;

use serde_json::{Value, json};

use crate::browser::{CANVASES_DRAWN, Driver, ONBOARDING_DRAWN, Session, pendulum};
use crate::helpers::{ADMIN_TOKEN, spawn_app_with};

fn axe_source() -> String {
    let path = std::env::var_os("AXE_CORE_JS")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/axe-core/4.14.1/axe.min.js")
        });
    std::fs::read_to_string(&path).unwrap_or_else(|err| {
        panic!(
            "the accessibility test needs axe-core's axe.min.js at {} ({err}): run \
             `bash scripts/test.sh`, or `npm pack axe-core@4.14.1` and unpack package/axe.min.js \
             there, or set AXE_CORE_JS",
            path.display()
        )
    })
}

/// The violations axe-core finds on the page, as "rule: n nodes (first target)".
async fn violations(session: &Session<'_>, axe: &str) -> Vec<String> {
    session.run(&format!("{axe}\nreturn true;")).await;
    let found = session
        .run_async(
            "const done = arguments[arguments.length - 1]; \
             axe.run(document, {runOnly: {type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa']}}) \
               .then((r) => done(r.violations.map((v) => v.id + ': ' + v.nodes.length + ' (' + \
                 v.nodes[0].target.join(' ') + ')')), (e) => done(['axe failed: ' + e]));",
        )
        .await;
    match found {
        Value::Array(items) => items.into_iter().map(|v| v.to_string()).collect(),
        other => vec![format!("unexpected: {other}")],
    }
}

#[tokio::test]
async fn axe_core_finds_no_violations_on_any_page() {
    let axe = axe_source();
    let app = spawn_app_with(|settings| settings.answers.onboarding = true).await;
    let ada = app.create_labeller("ada").await;
    let run = app.create_run("axe").await;
    app.add_queries(
        run,
        vec![
            json!({"client_id": "p1", "left": pendulum(20, 0.0, 0.1, 1.0),
                    "right": pendulum(20, 1.0, -0.1, -1.0)}),
        ],
    )
    .await;
    let driver = Driver::start().await;
    let mut report = Vec::new();

    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1000").await;
    session.goto(&app.url("/")).await;
    report.push(("dashboard, signed out", violations(&session, &axe).await));
    session
        .goto(&app.url(&format!("/admin?token={ADMIN_TOKEN}")))
        .await;
    session
        .wait_for(
            "the labellers' table",
            "return !document.getElementById('labellers-table').hidden",
        )
        .await;
    report.push(("dashboard, operator", violations(&session, &axe).await));
    session.goto(&app.url(&format!("/label?token={ada}"))).await;
    report.push(("sign-in confirmation", violations(&session, &axe).await));
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session.wait_for("the onboarding", ONBOARDING_DRAWN).await;
    report.push(("label, onboarding", violations(&session, &axe).await));
    session
        .run("document.getElementById('onboarding-skip').click(); return 1")
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    report.push(("label, live query", violations(&session, &axe).await));
    // Answer it: nothing else is waiting.
    let id = app.next_id(&ada).await.expect("the pair");
    assert_eq!(app.answer(&ada, id, "left").await.status(), 201);
    session.goto(&app.url("/label")).await;
    session
        .wait_for(
            "the empty state",
            "return !document.getElementById('empty').hidden",
        )
        .await;
    report.push(("label, empty", violations(&session, &axe).await));
    app.set_status(run, "finished").await;
    session.goto(&app.url("/label")).await;
    session
        .wait_for(
            "the finished state",
            "return !document.getElementById('finished').hidden",
        )
        .await;
    report.push(("label, finished", violations(&session, &axe).await));
    session.goto(&app.url("/label?token=lab_not-a-token")).await;
    report.push(("sign-in page", violations(&session, &axe).await));
    // The engine does find what it should: grey on white at 2.3:1.
    session
        .run(
            "const p = document.createElement('p'); p.textContent = 'faint'; \
             p.style.cssText = 'color: #aaa; background: #fff'; document.body.append(p); return 1",
        )
        .await;
    let control = violations(&session, &axe).await;
    assert!(
        control.iter().any(|v| v.contains("color-contrast")),
        "axe-core reports low contrast: {control:?}"
    );
    session.close().await;

    let failing: Vec<String> = report
        .iter()
        .filter(|(_, v)| !v.is_empty())
        .map(|(page, v)| format!("{page}: {}", v.join("; ")))
        .collect();
    assert!(
        failing.is_empty(),
        "axe-core violations:\n{}",
        failing.join("\n")
    );
}
