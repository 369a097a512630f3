//! The operator's dashboard in headless Chromium (issue 17, item 7), with the set-up of
//! `browser.rs`: signed in by `/admin?token=…`, the index shows each run's status and progress
//! against its budget in numbers (updated as answers arrive), the evaluation return beside the
//! training return, the labels over time, and the labellers' table; it fits a 1280×800 screen
//! and a 390×844 phone, and a visitor who is not the operator sees none of the operator's
//! figures. Screenshots: `target/dashboard.png`, `dashboard-operator.png` (scrolled to the labels
//! over time and the labellers), `dashboard-phone.png`, `dashboard-phone-labellers.png`.

use serde_json::{Value, json};

use crate::browser::{Driver, LOWEST_META_CONTRAST, curves_drawn, target_dir, training_metrics};
use crate::helpers::{ADMIN_TOKEN, TestApp, query, spawn_app};

/// Evaluations every 10 PPO batches of [`training_metrics`]: a return that climbs to −200.
fn eval_metrics(to: u32) -> Value {
    let points: Vec<Value> = (0..to)
        .step_by(10)
        .map(|i| {
            let t = f64::from(i) / 60.0;
            json!({"step": u64::from(i) * 2048, "values": {
                "eval/mean_return": -1300.0 + 1100.0 * (1.0 - (-3.0 * t).exp()),
            }})
        })
        .collect();
    json!({ "points": points })
}

/// Pixels of a canvas near `rgb` (a curve's colour).
fn pixels_of(canvas_id: &str, rgb: [u8; 3]) -> String {
    let [r, g, b] = rgb;
    format!(
        r#"
const c = document.getElementById({canvas_id:?});
if (!c || c.offsetParent === null || c.width === 0) return 0;
const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
let n = 0;
for (let i = 0; i < d.length; i += 4) {{
  if (Math.abs(d[i] - {r}) + Math.abs(d[i + 1] - {g}) + Math.abs(d[i + 2] - {b}) < 40) n++;
}}
return n;
"#
    )
}

/// A run with a budget of 20, four one-label queries, three answered by two labellers, and a
/// trainer's metrics; its id, and the token of a labeller with a query left to answer.
async fn a_run_under_way(app: &TestApp) -> (i64, String) {
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"name": "pendulum human seed 1", "env": "Pendulum-v1", "budget": 20}),
        )
        .await;
    assert_eq!(response.status(), 201);
    let run = response.json::<wire::Run>().await.expect("a run").id;
    let queries = (0..4).map(|i| query(&format!("q{i}"), 1)).collect();
    app.add_queries(run, queries).await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob <b>").await;
    for token in [&ada, &ada, &bob] {
        let id = app.next_id(token).await.expect("a query");
        assert_eq!(app.answer(token, id, "left").await.status(), 201);
    }
    let metrics = format!("/api/v1/runs/{run}/metrics");
    for body in [training_metrics(0, 60), eval_metrics(60)] {
        let response = app.post(&metrics, Some(ADMIN_TOKEN), &body).await;
        assert_eq!(response.status(), 201);
    }
    (run, bob)
}

const LABELLER_ROWS: &str = r#"
const t = document.getElementById('labellers-table');
if (t.hidden) return false;
return [...t.tBodies[0].rows].map((r) => [...r.cells].map((c) => c.textContent));
"#;

/// Nothing wider than the viewport.
const FITS: &str = "return document.documentElement.scrollWidth <= window.innerWidth";

#[tokio::test]
async fn the_operator_sees_status_budget_curves_labels_and_labellers_on_desktop_and_phone() {
    let app = spawn_app().await;
    let (run, bob) = a_run_under_way(&app).await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,800").await;
    session
        .post(
            "/goog/cdp/execute",
            json!({"cmd": "Emulation.setDeviceMetricsOverride",
                   "params": {"width": 1280, "height": 800, "deviceScaleFactor": 1, "mobile": false}}),
        )
        .await;
    session
        .goto(&app.url(&format!("/admin?token={ADMIN_TOKEN}")))
        .await;
    let return_chart = format!("chart-{run}-return");
    let labels_chart = format!("chart-{run}-labels");
    for chart in [&return_chart, &labels_chart] {
        session
            .wait_for(&format!("{chart} draws"), &curves_drawn(chart))
            .await;
    }
    // The evaluation curve (violet) beside the training return (blue).
    session
        .wait_for(
            "the evaluation return is drawn",
            &pixels_of(&return_chart, [124, 58, 237]).replace("return n;", "return n > 50;"),
        )
        .await;
    let rows = session
        .wait_for("the labellers' table", LABELLER_ROWS)
        .await;
    assert_eq!(
        rows,
        json!([
            ["1", "ada", "active", "2", rows[0][4], "—", "—", "—"],
            ["2", "bob <b>", "active", "1", rows[1][4], "—", "—", "—"],
        ]),
        "names as text, figures per labeller"
    );
    let progress = format!("#run-{run} [data-part=progress]");
    let text = session
        .run(&format!(
            "return document.querySelector('{progress}').textContent"
        ))
        .await;
    assert_eq!(text, "3 of 20 queries labelled (15%), the run's budget");
    let agreement = session
        .run(&format!(
            "return document.querySelector('#run-{run} [data-part=agreement]').textContent"
        ))
        .await;
    assert!(
        agreement
            .as_str()
            .is_some_and(|a| a.contains("not yet measurable")),
        "{agreement}"
    );
    assert_eq!(session.run(FITS).await, true, "fits 1280 px");
    for scheme in ["light", "dark"] {
        session
            .post(
                "/goog/cdp/execute",
                json!({"cmd": "Emulation.setEmulatedMedia", "params": {
                    "features": [{"name": "prefers-color-scheme", "value": scheme}]}}),
            )
            .await;
        let ratio = session.run(LOWEST_META_CONTRAST).await;
        let ratio = ratio.as_f64().expect("a number");
        assert!(ratio >= 4.5, "{scheme}: grey text at {ratio:.2}:1");
    }
    session
        .post(
            "/goog/cdp/execute",
            json!({"cmd": "Emulation.setEmulatedMedia", "params": {
                "features": [{"name": "prefers-color-scheme", "value": "light"}]}}),
        )
        .await;
    session
        .screenshot(&target_dir().join("dashboard.png"))
        .await;
    session
        .run(&format!(
            "document.querySelector('#run-{run} [data-part=operator]').scrollIntoView(); return 1"
        ))
        .await;
    session
        .screenshot(&target_dir().join("dashboard-operator.png"))
        .await;

    // An answer and a pause reach the page by the next refresh, without a reload.
    let id = app.next_id(&bob).await.expect("a query");
    assert_eq!(app.answer(&bob, id, "right").await.status(), 201);
    app.set_status(run, "paused").await;
    session
        .wait_for(
            "the new answer and the status are shown",
            &format!(
                "return document.querySelector('{progress}').textContent.startsWith('4 of 20') \
                 && document.querySelector('#run-{run} [data-part=run-status]').textContent \
                    === 'paused'"
            ),
        )
        .await;
    session.close().await;

    // A phone: everything in one column, the table as labelled rows, nothing wider.
    let phone = tempfile::tempdir().expect("profile dir");
    let session = driver.session(phone.path(), "390,844").await;
    session
        .post(
            "/goog/cdp/execute",
            json!({"cmd": "Emulation.setDeviceMetricsOverride",
                   "params": {"width": 390, "height": 844, "deviceScaleFactor": 1, "mobile": true}}),
        )
        .await;
    session
        .goto(&app.url(&format!("/admin?token={ADMIN_TOKEN}")))
        .await;
    session
        .wait_for(
            "the labels chart draws on a phone",
            &curves_drawn(&labels_chart),
        )
        .await;
    session
        .wait_for("the labellers' table", LABELLER_ROWS)
        .await;
    assert_eq!(session.run("return window.innerWidth").await, 390);
    assert_eq!(session.run(FITS).await, true, "fits 390 px");
    let stacked = session
        .run(
            "const c = document.querySelector('#labellers-table td'); \
             return getComputedStyle(c).display === 'flex' \
                && getComputedStyle(c, '::before').content.includes('#')",
        )
        .await;
    assert_eq!(stacked, true, "each cell says its column");
    session
        .screenshot(&target_dir().join("dashboard-phone.png"))
        .await;
    session
        .run("document.getElementById('labellers').scrollIntoView(); return 1")
        .await;
    session
        .screenshot(&target_dir().join("dashboard-phone-labellers.png"))
        .await;
    session.close().await;
}

#[tokio::test]
async fn a_visitor_who_is_not_the_operator_sees_no_operator_figures() {
    let app = spawn_app().await;
    let (run, _) = a_run_under_way(&app).await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,800").await;
    session.goto(&app.url("/")).await;
    session
        .wait_for(
            "the training curves draw",
            &curves_drawn(&format!("chart-{run}-return")),
        )
        .await;
    let hidden = session
        .run(&format!(
            "return document.getElementById('labellers-table').hidden \
             && document.querySelector('#run-{run} [data-part=operator]').hidden \
             && document.getElementById('labellers-status').textContent.includes('/admin?token=')"
        ))
        .await;
    assert_eq!(hidden, true);
    // The server-rendered numbers are there for everyone.
    let text = session
        .run(&format!(
            "return document.querySelector('#run-{run} [data-part=progress]').textContent"
        ))
        .await;
    assert_eq!(text, "3 of 20 queries labelled (15%), the run's budget");
    session.close().await;
}
