//! What the labelling page records and announces, in headless Chromium (the set-up is
//! browser.rs's): with the server's left/right order per lease on, the key pressed is
//! recorded as the clip shown on that side (issue 17, item 3).

use std::time::{Duration, Instant};

use serde_json::json;

use crate::browser::{ANSWERABLE, Driver, pendulum, stored_choice};
use crate::helpers::{TestApp, spawn_app_with};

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
