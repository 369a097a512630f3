//! What the labelling page records and announces, in headless Chromium (the set-up is
//! browser.rs's): with the server's left/right order per lease on, the key pressed is
//! recorded as the clip shown on that side (issue 17, item 3); each recorded answer is
//! announced by a live region that screen readers follow (item 6).

use std::time::{Duration, Instant};

use serde_json::json;

use crate::browser::{ANSWERABLE, Driver, pendulum, stored_choice};
use crate::helpers::{TestApp, spawn_app, spawn_app_with};

const WAIT: Duration = Duration::from_secs(20);

/// The pair on screen: the one lease without a label yet, and whether it shows the query's
/// clips exchanged.
async fn pair_on_screen(app: &TestApp) -> (i64, bool) {
    let pool = app.db().await;
    let row = sqlx::query_as(
        "SELECT query_id, swapped FROM leases s
         WHERE NOT EXISTS (SELECT 1 FROM labels l WHERE l.query_id = s.query_id)",
    )
    .fetch_one(&pool)
    .await
    .expect("one open lease");
    pool.close().await;
    row
}

/// `query_id`'s stored label, once it is there.
async fn wait_for_label(app: &TestApp, query_id: i64) -> String {
    let started = Instant::now();
    loop {
        if let Some(choice) = stored_choice(app, query_id).await {
            return choice;
        }
        assert!(
            started.elapsed() < WAIT,
            "no answer was recorded for {query_id}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test]
async fn a_key_records_the_clip_shown_on_its_side_in_either_order() {
    let app = spawn_app_with(|settings| settings.answers.swap_sides = true).await;
    let token = app.create_labeller("ada").await;
    let run = app.create_run("sides").await;
    let pairs = (0..20)
        .map(|i| {
            let theta = 0.1 * f64::from(i);
            json!({"client_id": format!("s{i}"), "left": pendulum(12, theta, 0.02, 1.0),
                   "right": pendulum(10, 3.0 - theta, -0.03, -1.0)})
        })
        .collect();
    app.add_queries(run, pairs).await;

    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,800").await;
    session.sign_in_and_wait_for_a_pair(&app, &token).await;
    // ← and → by turns, until both orders have been on screen (each is one in two).
    let mut seen = [0; 2];
    for (i, (key, pressed)) in [("\u{E012}", "left"), ("\u{E014}", "right")]
        .into_iter()
        .cycle()
        .take(20)
        .enumerate()
    {
        session
            .wait_for("both clips have played through once", ANSWERABLE)
            .await;
        let (query, swapped) = pair_on_screen(&app).await;
        session.press(key).await;
        let stored = wait_for_label(&app, query).await;
        let expected = match (pressed, swapped) {
            ("left", false) | ("right", true) => "left",
            _ => "right",
        };
        assert_eq!(
            stored, expected,
            "pair {i}: {pressed} pressed, swapped {swapped}"
        );
        seen[usize::from(swapped)] += 1;
        if seen[0] > 0 && seen[1] > 0 && i >= 3 {
            break;
        }
    }
    assert!(
        seen[0] > 0 && seen[1] > 0,
        "both orders on screen: {seen:?}"
    );
    session.close().await;
}

/// Log every text a live region of the page (`aria-live` or `role="status"`) takes while it
/// is rendered, into `window.announced`.
const LISTEN: &str = r#"
window.announced = [];
const regions = [...document.querySelectorAll('[aria-live], [role="status"]')];
const observer = new MutationObserver(() => {
  for (const r of regions) {
    const text = r.textContent.trim();
    if (text && text !== r.previous && r.getClientRects().length > 0) {
      window.announced.push(r.id + ': ' + text);
    }
    r.previous = text;
  }
});
regions.forEach((r) => observer.observe(r, {childList: true, subtree: true, characterData: true}));
return regions.length;
"#;

#[tokio::test]
async fn each_recorded_answer_is_announced_by_a_live_region_in_the_page() {
    let app = spawn_app().await;
    let token = app.create_labeller("ada").await;
    let run = app.create_run("announced").await;
    let pairs = (0..3)
        .map(|i| {
            json!({"client_id": format!("a{i}"), "left": pendulum(12, 0.1 * f64::from(i), 0.02, 1.0),
                   "right": pendulum(10, 3.0, -0.03, -1.0)})
        })
        .collect();
    let ids = app.add_queries(run, pairs).await;

    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,800").await;
    session.sign_in_and_wait_for_a_pair(&app, &token).await;
    // Before any answer the region is in Chromium's accessibility tree, polite.
    let tree = session
        .post(
            "/goog/cdp/execute",
            json!({"cmd": "Accessibility.getFullAXTree", "params": {}}),
        )
        .await;
    let live = tree["nodes"]
        .as_array()
        .expect("nodes")
        .iter()
        .filter(|n| n["ignored"] == false && n["role"]["value"] == "status")
        .filter(|n| {
            n["properties"].as_array().is_some_and(|p| {
                p.iter()
                    .any(|p| p["name"] == "live" && p["value"]["value"] == "polite")
            })
        })
        .count();
    assert!(live >= 1, "no polite live region in the accessibility tree");
    session.run(LISTEN).await;

    // ←, ← again (the same words must be said again), then →.
    for (key, query) in [
        ("\u{E012}", ids[0]),
        ("\u{E012}", ids[1]),
        ("\u{E014}", ids[2]),
    ] {
        session
            .wait_for("both clips have played through once", ANSWERABLE)
            .await;
        session.press(key).await;
        wait_for_label(&app, query).await;
    }
    let announced = session
        .wait_for(
            "three announcements",
            "const a = window.announced.filter((t) => t.startsWith('announcer: ')); \
             return a.length >= 3 && a",
        )
        .await;
    let announced: Vec<String> = serde_json::from_value(announced).expect("texts");
    assert_eq!(
        announced,
        [
            "announcer: Recorded: Left is better.",
            "announcer: Recorded: Left is better.",
            "announcer: Recorded: Right is better.",
        ]
    );
    session.close().await;
}
