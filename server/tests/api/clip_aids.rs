//! What helps a person judge a clip (issue 17, item 3 in part), in headless Chromium with the
//! set-up of `browser.rs`: each clip's own progress bar along the bottom of its canvas (the
//! shorter clip's is full while it holds its last frame), and MountainCar's start (a tick and a
//! ghost of the car), its goal flag and the trail the car has covered; Pendulum's ghost of the
//! starting rod and the trail of its tip; and what "Equally good" and "Can't tell" mean, shown
//! under the buttons and tied to them. Screenshots: `target/label-car.png` (1280×800) and
//! `target/label-car-phone.png` (390×844).

use serde_json::json;

use crate::browser::{CANVASES_DRAWN, Driver, create_run, mountain_car, pendulum, target_dir};
use crate::helpers::spawn_app;

/// The share of the bottom row of pixels of each canvas in the bar's blue, [left, right].
const BARS: &str = r#"
return ['left', 'right'].map((id) => {
  const c = document.getElementById(id);
  const d = c.getContext('2d').getImageData(0, c.height - 2, c.width, 1).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (Math.abs(d[i] - 26) + Math.abs(d[i + 1] - 115) + Math.abs(d[i + 2] - 232) < 30) n++;
  }
  return n / c.width;
});
"#;

/// Draws frame `t` of `clip` with the page's own renderer on a 400×300 canvas and returns
/// the colour [r, g, b] at each of `points` (canvas pixels).
fn pixels_after_drawing(env: &str, clip: &serde_json::Value, t: usize, points: &str) -> String {
    format!(
        r#"
const c = document.createElement('canvas');
c.width = 400; c.height = 300;
const ctx = c.getContext('2d');
window.RLHF_RENDERERS[{env:?}](ctx, {clip}, {t}, 400, 300);
return {points}.map(([x, y]) => Array.from(ctx.getImageData(x, y, 1, 1).data.slice(0, 3)));
"#
    )
}

#[tokio::test]
async fn each_clip_has_its_own_progress_bar_and_the_car_its_start_goal_and_trail() {
    let app = spawn_app().await;
    let token = app.create_labeller("ada").await;
    let car = create_run(&app, "MountainCarContinuous-v0").await;
    // 3 s on the left, 1.5 s on the right (30 fps).
    app.add_queries(
        car,
        vec![
            json!({"client_id": "c1", "left": mountain_car(90, -0.6, 0.004, 0.8),
                    "right": mountain_car(45, -0.4, -0.003, -0.5)}),
        ],
    )
    .await;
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
        .sign_in(&app.url(&format!("/label?token={token}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    // Between 1.5 s and 3 s: the right clip's bar is full, the left one's part way.
    let bars = session
        .wait_for(
            "the short clip's bar is full and the long one's part way",
            &BARS.replace(
                "return ['left'",
                "const b = (() => { return ['left'",
            )
            .replace(
                "return n / c.width;\n});\n",
                "return n / c.width;\n}); })();\nreturn b[1] > 0.97 && b[0] > 0.5 && b[0] < 0.95 && b;\n",
            ),
        )
        .await;
    println!("progress bars (left, right): {bars}");
    // "Equally good" and "Can't tell" are explained on the page, each tied to its button.
    let help = session
        .run(
            "return ['equal', 'incomparable'].map((c) => { \
               const b = document.querySelector(`[data-choice=${c}]`); \
               const d = document.getElementById(b.getAttribute('aria-describedby')); \
               return d.offsetParent !== null && d.textContent.replace(/\\s+/g, ' ').trim(); })",
        )
        .await;
    let help = help.as_array().expect("two texts");
    assert!(
        help[0]
            .as_str()
            .is_some_and(|t| t.contains("half to each clip")),
        "{help:?}"
    );
    assert!(
        help[1].as_str().is_some_and(|t| t.contains("left out")),
        "{help:?}"
    );
    session
        .screenshot(&target_dir().join("label-car.png"))
        .await;

    // The renderer on its own: a car that went from −0.6 to −0.24 over 90 frames.
    let clip = mountain_car(90, -0.6, 0.004, 0.8);
    // Canvas coordinates of the renderer's hill for 400×300 (margin 20).
    let sx = |v: f64| 20.0 + (v + 1.2) / 1.8 * 360.0;
    let sy = |v: f64| 300.0 - 20.0 - ((3.0 * v).sin() + 1.2) / 2.4 * (300.0 - 40.0 - 30.0);
    let at = |v: f64, dy: f64| format!("[{:.0}, {:.0}]", sx(v), sy(v) + dy);
    // Inside the ghost car at the start, on the trail half way, on the hill ahead of the car.
    let points = format!(
        "[{}, {}, {}]",
        at(-0.6, -14.0),
        at(-0.42, 0.0),
        at(0.2, 0.0)
    );
    let late = session
        .run(&pixels_after_drawing(
            "MountainCarContinuous-v0",
            &clip,
            90,
            &points,
        ))
        .await;
    let early = session
        .run(&pixels_after_drawing(
            "MountainCarContinuous-v0",
            &clip,
            0,
            &points,
        ))
        .await;
    let rgb = |v: &serde_json::Value, i: usize| -> [i64; 3] {
        let p = &v[i];
        [0, 1, 2].map(|k| p[k].as_i64().expect("a channel"))
    };
    let bluish = |c: [i64; 3]| c[2] > c[0] + 20 && c[2] > c[1] - 5;
    assert!(bluish(rgb(&late, 0)), "a ghost car at the start: {late}");
    assert!(
        bluish(rgb(&late, 1)),
        "the trail covers the way so far: {late}"
    );
    assert!(
        !bluish(rgb(&early, 1)),
        "no trail ahead of the car at the start: {early}"
    );
    assert!(
        !bluish(rgb(&late, 2)),
        "no trail where the car has not been: {late}"
    );

    // Pendulum: the starting rod stays as a faint ghost while the rod swings away.
    let swing = pendulum(60, 0.0, 0.05, 1.0);
    let ghost = session
        .run(&pixels_after_drawing(
            "Pendulum-v1",
            &swing,
            60,
            "[[200, 100]]",
        ))
        .await;
    let [r, g, b] = rgb(&ghost, 0);
    assert!(
        r > g + 10 && r > b + 10 && g > 150,
        "a faint red ghost rod upright: {ghost}"
    );
    session.close().await;

    let phone = tempfile::tempdir().expect("profile dir");
    let session = driver.session(phone.path(), "390,844").await;
    session
        .post(
            "/goog/cdp/execute",
            json!({"cmd": "Emulation.setDeviceMetricsOverride",
                   "params": {"width": 390, "height": 844, "deviceScaleFactor": 2, "mobile": true}}),
        )
        .await;
    session
        .sign_in(&app.url(&format!("/label?token={token}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    tokio::time::sleep(std::time::Duration::from_millis(2000)).await;
    session
        .screenshot(&target_dir().join("label-car-phone.png"))
        .await;
    session.close().await;
}
