//! The labelling page in a real browser: headless Chromium driven over WebDriver (Debian's
//! `chromium` and `chromium-driver`; plain HTTP with reqwest, no driver crate). The page loads,
//! both canvases draw, pressing → records a "right" answer in the database, and the empty state
//! appears when nothing is waiting. Screenshots go to `target/label-page.png` and
//! `target/label-page-empty.png`. The index page draws each run's live training curves from
//! the metrics the trainer pushed, says so when a run has none, picks up new points, and shows
//! an error when the server goes away (`target/index-charts.png`, `index-charts-phone.png`,
//! `index-charts-error.png`).
//!
//! The set-up (chromedriver, a session, scripts that wait, screenshots) is shared with the other
//! browser tests (`dashboard_page.rs`, `clip_aids.rs`, `axe.rs`).
//!
//! Without Chromium this test fails and says what to install; `CHROMIUM` and `CHROMEDRIVER`
//! override the binaries' paths.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::helpers::{ADMIN_TOKEN, TestApp, spawn_app, spawn_app_with};

const WAIT: Duration = Duration::from_secs(20);

fn binary(var: &str, default: &str) -> PathBuf {
    let path = std::env::var_os(var).map_or_else(|| PathBuf::from(default), PathBuf::from);
    assert!(
        path.exists(),
        "the browser test needs {} (set {var} to another path): install Debian's packages with \
         `apt-get update && apt-get install -y chromium chromium-driver`",
        path.display()
    );
    path
}

/// chromedriver on a free port, killed on drop.
pub(crate) struct Driver {
    child: Child,
    url: String,
    http: reqwest::Client,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Driver {
    pub(crate) async fn start() -> Driver {
        let chromedriver = binary("CHROMEDRIVER", "/usr/bin/chromedriver");
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let child = Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver");
        let driver = Driver {
            child,
            url: format!("http://127.0.0.1:{port}"),
            http: reqwest::Client::new(),
        };
        let started = Instant::now();
        loop {
            if let Ok(response) = driver
                .http
                .get(format!("{}/status", driver.url))
                .send()
                .await
                && response.status().is_success()
            {
                return driver;
            }
            assert!(started.elapsed() < WAIT, "chromedriver did not start");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    async fn call(&self, method: reqwest::Method, path: &str, body: Option<Value>) -> Value {
        let mut request = self.http.request(method, format!("{}{path}", self.url));
        if let Some(body) = body {
            request = request.json(&body);
        }
        let response = request.send().await.expect("WebDriver request");
        let status = response.status();
        let body: Value = response.json().await.expect("WebDriver JSON");
        assert!(status.is_success(), "WebDriver {path}: {status} {body}");
        body["value"].clone()
    }

    /// A browser with a fresh profile in `profile` and a window of `size` ("1280,1000").
    pub(crate) async fn session(&self, profile: &Path, size: &str) -> Session<'_> {
        let chromium = binary("CHROMIUM", "/usr/bin/chromium");
        let args = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
            &format!("--window-size={size}"),
            &format!("--user-data-dir={}", profile.display()),
        ];
        let value = self
            .call(
                reqwest::Method::POST,
                "/session",
                Some(json!({"capabilities": {"alwaysMatch": {
                    "browserName": "chrome",
                    "goog:chromeOptions": {"binary": chromium, "args": args},
                }}})),
            )
            .await;
        let id = value["sessionId"]
            .as_str()
            .expect("a session id")
            .to_owned();
        Session { driver: self, id }
    }
}

pub(crate) struct Session<'a> {
    driver: &'a Driver,
    id: String,
}

impl Session<'_> {
    pub(crate) async fn post(&self, path: &str, body: Value) -> Value {
        let path = format!("/session/{}{path}", self.id);
        self.driver
            .call(reqwest::Method::POST, &path, Some(body))
            .await
    }

    pub(crate) async fn goto(&self, url: &str) {
        self.post("/url", json!({ "url": url })).await;
    }

    /// Open a sign-in link (`/label?token=…`) and press its "Sign in as NAME" button, which
    /// lands on the labelling page.
    pub(crate) async fn sign_in(&self, link: &str) {
        self.goto(link).await;
        let button = self
            .post(
                "/element",
                json!({"using": "css selector", "value": "form[action='/label'] button"}),
            )
            .await;
        let id = button
            .as_object()
            .and_then(|element| element.values().next())
            .and_then(Value::as_str)
            .expect("the sign-in button");
        self.post(&format!("/element/{id}/click"), json!({})).await;
        self.wait_for(
            "a page after signing in",
            "return document.readyState === 'complete' && location.pathname === '/label' \
             && !document.querySelector('form[action=\"/label\"]')",
        )
        .await;
        let page = self
            .run("return document.querySelector('main.label') ? '' : document.body.innerText")
            .await;
        assert_eq!(page, "", "signing in did not lead to the labelling page");
    }

    pub(crate) async fn run(&self, script: &str) -> Value {
        self.post("/execute/sync", json!({"script": script, "args": []}))
            .await
    }

    /// Run an asynchronous `script`: it ends by calling `arguments[arguments.length - 1]`
    /// with its result.
    pub(crate) async fn run_async(&self, script: &str) -> Value {
        self.post("/execute/async", json!({"script": script, "args": []}))
            .await
    }

    /// Run `script` until it returns something truthy (then return that), or fail with `what`.
    pub(crate) async fn wait_for(&self, what: &str, script: &str) -> Value {
        let started = Instant::now();
        loop {
            let value = self.run(script).await;
            if !matches!(value, Value::Null | Value::Bool(false)) {
                return value;
            }
            assert!(started.elapsed() < WAIT, "timed out waiting until {what}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    pub(crate) async fn press(&self, key: &str) {
        self.post(
            "/actions",
            json!({"actions": [{"type": "key", "id": "keyboard", "actions": [
                {"type": "keyDown", "value": key}, {"type": "keyUp", "value": key},
            ]}]}),
        )
        .await;
    }

    /// Hold the → key down: a key-down, then `repeats` auto-repeat key-downs `pause` apart
    /// (what a held key sends: `KeyboardEvent.repeat` is true on those), then the key-up.
    /// Through Chromium's DevTools protocol, since WebDriver's key actions never repeat.
    async fn hold_right_arrow(&self, repeats: usize, pause: Duration) {
        let event = |kind: &str, auto_repeat: bool| {
            json!({"cmd": "Input.dispatchKeyEvent", "params": {
                "type": kind, "key": "ArrowRight", "code": "ArrowRight",
                "windowsVirtualKeyCode": 39, "nativeVirtualKeyCode": 39,
                "autoRepeat": auto_repeat,
            }})
        };
        self.post("/goog/cdp/execute", event("rawKeyDown", false))
            .await;
        for _ in 0..repeats {
            tokio::time::sleep(pause).await;
            self.post("/goog/cdp/execute", event("rawKeyDown", true))
                .await;
        }
        self.post("/goog/cdp/execute", event("keyUp", false)).await;
    }

    pub(crate) async fn screenshot(&self, path: &Path) {
        let path_in_session = format!("/session/{}/screenshot", self.id);
        let encoded = self
            .driver
            .call(reqwest::Method::GET, &path_in_session, None)
            .await;
        let png = base64_decode(encoded.as_str().expect("base64 text"));
        std::fs::write(path, png).expect("write the screenshot");
        println!("screenshot: {}", path.display());
    }

    /// Emulate a viewport of `width` × `height` CSS pixels (a phone's is narrower than
    /// headless Chromium's smallest window).
    pub(crate) async fn viewport(&self, width: u32, height: u32, mobile: bool) {
        self.post(
            "/goog/cdp/execute",
            json!({"cmd": "Emulation.setDeviceMetricsOverride",
                   "params": {"width": width, "height": height, "deviceScaleFactor": 1,
                              "mobile": mobile}}),
        )
        .await;
    }

    /// Open labeller `token`'s sign-in link and wait until the page has drawn a pair.
    pub(crate) async fn sign_in_and_wait_for_a_pair(&self, app: &TestApp, token: &str) {
        self.sign_in(&app.url(&format!("/label?token={token}")))
            .await;
        self.wait_for("both canvases have drawn", CANVASES_DRAWN)
            .await;
    }

    pub(crate) async fn close(self) {
        let path = format!("/session/{}", self.id);
        self.driver.call(reqwest::Method::DELETE, &path, None).await;
    }
}

fn base64_decode(text: &str) -> Vec<u8> {
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = Vec::with_capacity(text.len() * 3 / 4);
    let (mut bits, mut n) = (0u32, 0u32);
    for c in text
        .bytes()
        .filter(|c| !c.is_ascii_whitespace() && *c != b'=')
    {
        let v = ALPHABET.iter().position(|&a| a == c).expect("base64") as u32;
        bits = (bits << 6) | v;
        n += 6;
        if n >= 8 {
            n -= 8;
            out.push((bits >> n) as u8);
        }
    }
    out
}

/// A Pendulum-v1 clip: θ from `theta0` moving by `step` per frame, a constant torque.
pub(crate) fn pendulum(steps: usize, theta0: f64, step: f64, torque: f64) -> Value {
    let observations: Vec<[f64; 3]> = (0..=steps)
        .map(|t| {
            let theta = theta0 + step * t as f64;
            [theta.cos(), theta.sin(), step * 30.0]
        })
        .collect();
    let actions: Vec<[f64; 1]> = (0..steps).map(|_| [torque]).collect();
    json!({"env": "Pendulum-v1", "fps": 30, "observations": observations, "actions": actions})
}

/// A MountainCarContinuous-v0 clip: the car from `x0` moving by `step` per frame.
pub(crate) fn mountain_car(steps: usize, x0: f64, step: f64, force: f64) -> Value {
    let observations: Vec<[f64; 2]> = (0..=steps).map(|t| [x0 + step * t as f64, step]).collect();
    let actions: Vec<[f64; 1]> = (0..steps).map(|_| [force]).collect();
    json!({"env": "MountainCarContinuous-v0", "fps": 30, "observations": observations,
           "actions": actions})
}

/// An InvertedPendulum-v5 clip with its render rows (`mujoco_planar.js`: a head of the cart's
/// position and the pole's angle, then the model's three geoms, rail, cart and pole, each a
/// capsule `[ax, ay, bx, by, r]`: the 17 values the server checks a row has).
fn inverted_pendulum(steps: usize, phase: f64) -> Value {
    let angle = |t: usize| 0.3 * (0.1 * t as f64 + phase).sin();
    let cart = |t: usize| 0.2 * (0.05 * t as f64 + phase).sin();
    let observations: Vec<[f64; 4]> = (0..=steps).map(|t| [cart(t), angle(t), 0.0, 0.0]).collect();
    let render: Vec<[f64; 17]> = (0..=steps)
        .map(|t| {
            let (x, a) = (cart(t), angle(t));
            [
                x,
                a,
                -1.0,
                0.0,
                1.0,
                0.0,
                0.02,
                x - 0.1,
                0.0,
                x + 0.1,
                0.0,
                0.1,
                x,
                0.0,
                x + 0.6 * a.sin(),
                0.6 * a.cos(),
                0.05,
            ]
        })
        .collect();
    let actions: Vec<[f64; 1]> = (0..steps).map(|_| [0.0]).collect();
    json!({"env": "InvertedPendulum-v5", "fps": 50, "observations": observations,
           "actions": actions, "render": render})
}

pub(crate) async fn create_run(app: &TestApp, env: &str) -> i64 {
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"name": env, "env": env, "config": {}}),
        )
        .await;
    assert!(response.status().is_success(), "{}", response.status());
    response.json::<wire::Run>().await.expect("a run").id
}

/// `target/` (the parent of Cargo's per-target temp dir).
pub(crate) fn target_dir() -> PathBuf {
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
    tmp.parent().unwrap_or(tmp).to_path_buf()
}

pub(crate) async fn stored_choice(app: &TestApp, query_id: i64) -> Option<String> {
    let pool = app.db().await;
    let choice = sqlx::query_scalar("SELECT choice FROM labels WHERE query_id = ?1")
        .bind(query_id)
        .fetch_optional(&pool)
        .await
        .expect("read labels");
    pool.close().await;
    choice
}

pub(crate) const CANVASES_DRAWN: &str = r#"
const drawn = (id) => {
  const c = document.getElementById(id);
  if (!c || c.offsetParent === null) return false;
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  for (let i = 4; i < d.length; i += 4) {
    if (d[i] !== d[0] || d[i + 1] !== d[1] || d[i + 2] !== d[2] || d[i + 3] !== d[3]) return true;
  }
  return false;
};
return drawn('left') && drawn('right');
"#;

/// The onboarding is shown, the pair is not, and every example canvas has drawn.
pub(crate) const ONBOARDING_DRAWN: &str = r#"
const canvases = [...document.querySelectorAll('#examples canvas')];
const drawn = (c) => {
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  for (let i = 4; i < d.length; i += 4) {
    if (d[i] !== d[0] || d[i + 1] !== d[1] || d[i + 2] !== d[2] || d[i + 3] !== d[3]) return true;
  }
  return false;
};
return !document.getElementById('onboarding').hidden && document.getElementById('query').hidden
  && canvases.length > 0 && canvases.every(drawn) && canvases.length;
"#;

/// The answer buttons are enabled: both clips have played through once.
pub(crate) const ANSWERABLE: &str = r#"
return [...document.querySelectorAll('[data-choice]')].every((b) => !b.disabled);
"#;

const EMPTY_STATE: &str = r#"
const empty = document.getElementById('empty');
return !empty.hidden && document.getElementById('query').hidden && empty.innerText;
"#;

#[tokio::test]
async fn the_page_draws_both_clips_and_the_right_arrow_answers_right() {
    let app = spawn_app().await;
    let token = app.create_labeller("browser").await;
    let run_id = app.create_run("browser").await;
    let ids = app
        .add_queries(
            run_id,
            vec![json!({
                "client_id": "b1",
                "left": pendulum(60, 0.3, 0.05, 1.5),
                "right": pendulum(45, 3.0, -0.04, -0.8),
            })],
        )
        .await;

    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1000").await;
    session
        .sign_in(&app.url(&format!("/label?token={token}")))
        .await;
    let location = session
        .run("return location.pathname + location.search")
        .await;
    assert_eq!(location, "/label", "the sign-in redirects to the clean URL");
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    let instruction = session
        .run("return document.getElementById('instruction').textContent")
        .await;
    assert_eq!(
        instruction,
        "Prefer the clip where the pendulum is held upright with less effort."
    );
    session
        .screenshot(&target_dir().join("label-page.png"))
        .await;

    session
        .wait_for("both clips have played through once", ANSWERABLE)
        .await;
    session.press("\u{E014}").await; // ArrowRight
    let started = Instant::now();
    loop {
        if let Some(choice) = stored_choice(&app, ids[0]).await {
            assert_eq!(choice, "right");
            break;
        }
        assert!(started.elapsed() < WAIT, "no answer was recorded");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    let empty = session
        .wait_for("the empty state is shown", EMPTY_STATE)
        .await;
    assert!(
        empty
            .as_str()
            .is_some_and(|text| text.contains("No query is waiting")),
        "{empty}"
    );
    let answered = session
        .run("return document.getElementById('answered').textContent")
        .await;
    assert_eq!(answered, "1");
    let error_hidden = session
        .run("return document.getElementById('error').hidden")
        .await;
    assert_eq!(error_hidden, true, "no error is shown");
    session
        .screenshot(&target_dir().join("label-page-empty.png"))
        .await;
    session.close().await;
}

/// Both clips side by side and whole within the viewport.
const SIDE_BY_SIDE: &str = r#"
const l = document.getElementById('left').getBoundingClientRect();
const r = document.getElementById('right').getBoundingClientRect();
return r.left >= l.right && r.right <= window.innerWidth && l.top >= 0
  && Math.max(l.bottom, r.bottom) <= window.innerHeight;
"#;

#[tokio::test]
async fn at_phone_width_the_clips_stack_and_other_envs_are_drawn() {
    let app = spawn_app().await;
    let token = app.create_labeller("phone").await;
    let car = create_run(&app, "MountainCarContinuous-v0").await;
    let car_ids = app
        .add_queries(
            car,
            vec![
                json!({"client_id": "c1", "left": mountain_car(40, -0.5, 0.02, 0.8),
                        "right": mountain_car(40, -0.6, -0.01, -0.5), "priority": 1}),
            ],
        )
        .await;
    let other = create_run(&app, "InvertedPendulum-v5").await;
    app.add_queries(
        other,
        vec![
            json!({"client_id": "t1", "left": inverted_pendulum(80, 0.0),
                    "right": inverted_pendulum(80, 1.0)}),
        ],
    )
    .await;

    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "400,1400").await;
    session
        .sign_in(&app.url(&format!("/label?token={token}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    assert_eq!(
        session.run(SIDE_BY_SIDE).await,
        true,
        "both clips are seen at once"
    );
    let instruction = session
        .run("return document.getElementById('instruction').textContent")
        .await;
    assert_eq!(
        instruction,
        "Prefer the clip where the car gets closer to the flag on the right hill."
    );
    session
        .screenshot(&target_dir().join("label-page-phone-car.png"))
        .await;

    session
        .wait_for("both clips have played through once", ANSWERABLE)
        .await;
    session.press("\u{E012}").await; // ArrowLeft
    session
        .wait_for(
            "the next (MuJoCo) query is shown",
            // A MuJoCo clip from its render rows, with its task's instruction.
            "return document.getElementById('instruction').textContent.includes('pole stays upright')",
        )
        .await;
    assert_eq!(
        stored_choice(&app, car_ids[0]).await.as_deref(),
        Some("left")
    );
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    session
        .screenshot(&target_dir().join("label-page-phone-mujoco.png"))
        .await;
    session.close().await;
}

#[tokio::test]
async fn an_answer_the_server_refuses_is_shown_and_the_page_moves_on() {
    let app = spawn_app_with(|settings| settings.lease = Duration::from_secs(1)).await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;
    let run_id = app.create_run("errors").await;
    let ids = app
        .add_queries(
            run_id,
            vec![
                json!({"client_id": "e1", "left": pendulum(20, 0.0, 0.05, 1.0),
                        "right": pendulum(20, 1.0, 0.05, -1.0)}),
            ],
        )
        .await;

    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1000").await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    // Ada's lease runs out; Bob takes the pair and completes it.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(app.next_id(&bob).await, Some(ids[0]));
    assert_eq!(app.answer(&bob, ids[0], "left").await.status(), 201);

    session
        .wait_for("both clips have played through once", ANSWERABLE)
        .await;
    session.press("\u{E014}").await; // ArrowRight, too late
    let error = session
        .wait_for(
            "the error is shown",
            "const e = document.getElementById('error'); return !e.hidden && e.textContent",
        )
        .await;
    let error = error.as_str().expect("text");
    assert!(
        error.contains("409") && error.contains("query_complete"),
        "{error}"
    );
    session
        .wait_for("the empty state is shown", EMPTY_STATE)
        .await;
    assert_eq!(app.count("labels").await, 1, "only Bob's answer is stored");
    assert_eq!(stored_choice(&app, ids[0]).await.as_deref(), Some("left"));
    session
        .screenshot(&target_dir().join("label-page-error.png"))
        .await;
    session.close().await;
}

const FINISHED_STATE: &str = r#"
const f = document.getElementById('finished');
return !f.hidden && document.getElementById('query').hidden
  && document.getElementById('empty').hidden && document.getElementById('error').hidden
  && f.innerText;
"#;

#[tokio::test]
async fn when_the_run_finishes_the_page_says_so_and_thanks_the_labeller() {
    let app = spawn_app().await;
    let ada = app.create_labeller("ada").await;
    let run_id = app.create_run("finishing").await;
    let ids = app
        .add_queries(
            run_id,
            vec![
                json!({"client_id": "f1", "left": pendulum(20, 0.0, 0.05, 1.0),
                        "right": pendulum(20, 1.0, 0.05, -1.0)}),
            ],
        )
        .await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1000").await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;

    // The trainer finishes the run while the pair is on screen: the answer is refused, and
    // the page says the run is over instead of showing an error.
    session
        .wait_for("both clips have played through once", ANSWERABLE)
        .await;
    app.set_status(run_id, "finished").await;
    session.press("\u{E012}").await; // ArrowLeft
    let text = session
        .wait_for("the finished state is shown", FINISHED_STATE)
        .await;
    assert!(
        text.as_str()
            .expect("text")
            .contains("This run is finished — thank you"),
        "{text}"
    );
    assert_eq!(stored_choice(&app, ids[0]).await, None);
    session
        .screenshot(&target_dir().join("label-page-finished.png"))
        .await;

    // Opened afresh (next is 410), the page says the same.
    session.goto(&app.url("/label")).await;
    session
        .wait_for("the finished state is shown on load", FINISHED_STATE)
        .await;
    session.close().await;
}

/// Three Pendulum pairs of `steps` steps for `run_id`.
fn three_pairs(steps: usize) -> Vec<Value> {
    (0..3)
        .map(|i| {
            json!({"client_id": format!("p{i}"),
                   "left": pendulum(steps, 0.1 * i as f64, 0.05, 1.0),
                   "right": pendulum(steps, 1.0, -0.05, -1.0)})
        })
        .collect()
}

/// How many labels are stored.
async fn labels(app: &TestApp) -> i64 {
    app.count("labels").await
}

/// A pair is shown and no answer is pending on it.
const SHOWN_QUERY: &str = "return !document.getElementById('query').hidden \
    && document.getElementById('recorded').hidden";

#[tokio::test]
async fn holding_a_key_answers_one_pair_not_one_per_repeat() {
    let app = spawn_app_with(|settings| settings.answers.watch_first = false).await;
    let ada = app.create_labeller("ada").await;
    let run_id = app.create_run("held keys").await;
    let ids = app.add_queries(run_id, three_pairs(20)).await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1000").await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;

    // → held for 1.2 s: the first key-down answers, the three repeats (each 400 ms later,
    // when the next pair is long on screen) do not.
    session
        .hold_right_arrow(3, Duration::from_millis(400))
        .await;
    let started = Instant::now();
    while labels(&app).await < 1 {
        assert!(started.elapsed() < WAIT, "no answer was recorded");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    session
        .wait_for("the next pair is shown", SHOWN_QUERY)
        .await;
    assert_eq!(labels(&app).await, 1, "one held key, one answer");
    assert_eq!(stored_choice(&app, ids[0]).await.as_deref(), Some("right"));
    assert_eq!(stored_choice(&app, ids[1]).await, None);

    // Two separate presses are two answers.
    session.press("\u{E012}").await;
    while labels(&app).await < 2 {
        assert!(
            started.elapsed() < WAIT,
            "the second press was not recorded"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(stored_choice(&app, ids[1]).await.as_deref(), Some("left"));
    session.close().await;
}

#[tokio::test]
async fn no_answer_is_taken_before_both_clips_have_played_through() {
    let app = spawn_app().await;
    let ada = app.create_labeller("ada").await;
    let run_id = app.create_run("watch first").await;
    let ids = app.add_queries(run_id, three_pairs(45)).await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1000").await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    // Paused at once (space), the 1.5-s clips cannot have played through: ← does nothing.
    session.press(" ").await;
    let paused = session
        .run("return document.getElementById('play').textContent")
        .await;
    assert_eq!(paused, "Play");
    session.press("\u{E012}").await; // ArrowLeft
    let hint = session
        .run(
            "return !document.getElementById('watch-hint').hidden \
             && document.querySelector('[data-choice]').disabled \
             && document.getElementById('recorded').hidden",
        )
        .await;
    assert_eq!(hint, true, "the hint shows and the buttons are disabled");
    session
        .screenshot(&target_dir().join("label-page-watch-first.png"))
        .await;
    // Played through (space again), the same key answers.
    session.press(" ").await;
    session
        .wait_for("both clips have played through once", ANSWERABLE)
        .await;
    assert_eq!(labels(&app).await, 0, "nothing was sent before");
    session.press("\u{E012}").await;
    let started = Instant::now();
    while stored_choice(&app, ids[0]).await.is_none() {
        assert!(started.elapsed() < WAIT, "no answer was recorded");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(stored_choice(&app, ids[0]).await.as_deref(), Some("left"));
    session.close().await;
}

#[tokio::test]
async fn an_answer_can_be_undone_within_its_window() {
    let app = spawn_app_with(|settings| {
        settings.answers.watch_first = false;
        // Long enough that the undo below always lands inside it.
        settings.answers.undo = Duration::from_secs(5);
    })
    .await;
    let ada = app.create_labeller("ada").await;
    let run_id = app.create_run("undo").await;
    let ids = app.add_queries(run_id, three_pairs(20)).await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1000").await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;

    session.press("\u{E012}").await; // ArrowLeft
    let recorded = session
        .wait_for(
            "the answer is shown as recorded, with an undo",
            "const r = document.getElementById('recorded'); \
             return !r.hidden && !document.getElementById('undo').hidden && r.innerText",
        )
        .await;
    assert!(
        recorded
            .as_str()
            .expect("text")
            .contains("Recorded: Left is better."),
        "{recorded}"
    );
    session
        .screenshot(&target_dir().join("label-page-undo.png"))
        .await;
    session.press("\u{E003}").await; // Backspace: undo
    let undone = session
        .run(
            "return document.getElementById('recorded').hidden \
             && !document.querySelector('[data-choice]').disabled",
        )
        .await;
    assert_eq!(undone, true, "undone: the buttons take an answer again");

    session.press("\u{E014}").await; // ArrowRight, the answer meant
    let started = Instant::now();
    while stored_choice(&app, ids[0]).await.is_none() {
        assert!(started.elapsed() < WAIT, "no answer was recorded");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(stored_choice(&app, ids[0]).await.as_deref(), Some("right"));
    assert_eq!(labels(&app).await, 1, "the undone answer was never sent");
    session.close().await;
}

/// Pixels of a chart canvas in a curve's colour (grid, axes and text are grey).
pub(crate) fn curve_pixels(canvas_id: &str) -> String {
    format!(
        r#"
const c = document.getElementById({canvas_id:?});
if (!c || c.offsetParent === null || c.width === 0) return 0;
const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
let n = 0;
for (let i = 0; i < d.length; i += 4) {{
  if (Math.max(d[i], d[i + 1], d[i + 2]) - Math.min(d[i], d[i + 1], d[i + 2]) > 80) n++;
}}
return n;
"#
    )
}

/// Whether a chart canvas shows its curves (more than a few pixels of their colours).
pub(crate) fn curves_drawn(canvas_id: &str) -> String {
    curve_pixels(canvas_id).replace("return n;", "return n > 100;")
}

/// Training-like metrics for steps `from..to` (every 2048 env steps): a rising return and
/// correlations that climb towards 0.7.
pub(crate) fn training_metrics(from: u32, to: u32) -> Value {
    let points: Vec<Value> = (from..to)
        .map(|i| {
            let t = f64::from(i) / 60.0;
            let wiggle = (f64::from(i) * 1.7).sin();
            json!({"step": u64::from(i) * 2048, "values": {
                "charts/episodic_return": -1400.0 + 1200.0 * (1.0 - (-3.0 * t).exp()) + 40.0 * wiggle,
                "reward/spearman": 0.72 * (1.0 - (-4.0 * t).exp()) + 0.03 * wiggle,
                "reward/pearson": 0.65 * (1.0 - (-3.5 * t).exp()) - 0.03 * wiggle,
            }})
        })
        .collect();
    json!({ "points": points })
}

#[tokio::test]
async fn the_index_draws_each_runs_live_curves() {
    let app = spawn_app().await;
    let run_id = app.create_run("pendulum rlhf seed 1").await;
    let quiet = app.create_run("not started").await;
    let metrics = format!("/api/v1/runs/{run_id}/metrics");
    let response = app
        .post(&metrics, Some(ADMIN_TOKEN), &training_metrics(0, 50))
        .await;
    assert_eq!(response.status(), 201);

    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1200").await;
    session.goto(&app.url("/")).await;
    let return_chart = format!("chart-{run_id}-return");
    let correlation_chart = format!("chart-{run_id}-correlation");
    for chart in [&return_chart, &correlation_chart] {
        session
            .wait_for(&format!("{chart} draws its curves"), &curves_drawn(chart))
            .await;
    }
    let status = session
        .wait_for(
            "the quiet run says it has no metrics",
            &format!(
                "const s = document.querySelector('#run-{quiet} [data-part=status]'); \
                 return s.textContent.startsWith('No metrics yet') && s.textContent"
            ),
        )
        .await;
    assert!(
        status.as_str().is_some_and(|s| s.contains("checks again")),
        "{status}"
    );
    let hidden = session
        .run(&format!(
            "return document.querySelector('#run-{quiet} [data-part=charts]').hidden"
        ))
        .await;
    assert_eq!(hidden, true, "a run without metrics shows no empty charts");
    let latest = session
        .run(&format!(
            "return document.querySelector('#run-{run_id} [data-part=status]').textContent"
        ))
        .await;
    assert!(
        latest
            .as_str()
            .is_some_and(|s| s.starts_with("Latest, at step 100,352: training return")),
        "{latest}"
    );
    let errors_hidden = session
        .run("return [...document.querySelectorAll('[data-part=error]')].every(e => e.hidden)")
        .await;
    assert_eq!(errors_hidden, true, "no error is shown");
    session
        .screenshot(&target_dir().join("index-charts.png"))
        .await;

    // New points reach the page by the next refresh, without a reload.
    let response = app
        .post(&metrics, Some(ADMIN_TOKEN), &training_metrics(50, 80))
        .await;
    assert_eq!(response.status(), 201);
    session
        .wait_for(
            "the new points are drawn",
            &format!("return document.getElementById('{return_chart}').dataset.points === '80'"),
        )
        .await;
    session.close().await;

    // At phone width the charts stack and fit.
    let phone = tempfile::tempdir().expect("profile dir");
    let session = driver.session(phone.path(), "400,1400").await;
    session.goto(&app.url("/")).await;
    session
        .wait_for(
            "the correlation chart draws at phone width",
            &curves_drawn(&correlation_chart),
        )
        .await;
    let fits = session
        .run(&format!(
            "const a = document.getElementById('{return_chart}').getBoundingClientRect(); \
             const b = document.getElementById('{correlation_chart}').getBoundingClientRect(); \
             return b.top >= a.bottom && a.right <= window.innerWidth"
        ))
        .await;
    assert_eq!(fits, true, "the charts stack within the screen");
    session
        .screenshot(&target_dir().join("index-charts-phone.png"))
        .await;

    // The server goes away: the page says so and keeps the curves.
    app.stop().await;
    let error = session
        .wait_for(
            "the error is shown",
            &format!(
                "const e = document.querySelector('#run-{run_id} [data-part=error]'); \
                 return !e.hidden && e.textContent"
            ),
        )
        .await;
    assert!(
        error
            .as_str()
            .is_some_and(|e| e.starts_with("Cannot load this run's metrics")),
        "{error}"
    );
    assert!(
        session.run(&curve_pixels(&return_chart)).await.as_u64() > Some(100),
        "the curves stay"
    );
    session
        .screenshot(&target_dir().join("index-charts-error.png"))
        .await;
    session.close().await;
}

/// The page's progress line ("Answered 1 of 2").
const PROGRESS: &str = "return document.getElementById('progress').textContent.trim()";

const DONE_STATE: &str = r#"
const done = document.getElementById('done');
return !done.hidden && document.getElementById('query').hidden
  && document.getElementById('completion-code').textContent;
"#;

#[tokio::test]
async fn the_page_counts_answers_against_the_quota_and_then_shows_the_completion_code() {
    let app = spawn_app_with(|settings| settings.answers.watch_first = false).await;
    let ada = app.create_labeller("ada").await;
    let run_id =
        crate::progress::create_run_with(&app, json!({"quota": 2, "completion_code": "PRLF-7Q2X"}))
            .await;
    app.add_queries(run_id, three_pairs(20)).await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1000").await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    session
        .wait_for(
            "the progress names the quota",
            "return document.getElementById('progress').textContent.includes('0 of 2')",
        )
        .await;

    session.press("\u{E012}").await; // ArrowLeft
    session
        .wait_for(
            "one answer is counted",
            "return document.getElementById('progress').textContent.includes('1 of 2')",
        )
        .await;
    assert_eq!(labels(&app).await, 1);
    session
        .wait_for("the next pair is shown", SHOWN_QUERY)
        .await;
    session.press("\u{E014}").await; // ArrowRight
    let code = session
        .wait_for("the completion code is shown", DONE_STATE)
        .await;
    assert_eq!(code.as_str(), Some("PRLF-7Q2X"));
    assert_eq!(
        session.run(PROGRESS).await.as_str(),
        Some("Answered 2 of 2")
    );
    assert_eq!(labels(&app).await, 2, "the third pair was not leased");
    session
        .screenshot(&target_dir().join("label-page-done.png"))
        .await;
    session.close().await;

    // On a phone, on a fresh load, the code is shown at once.
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "390,844").await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session
        .wait_for("the completion code is shown on load", DONE_STATE)
        .await;
    session
        .screenshot(&target_dir().join("label-page-done-phone.png"))
        .await;
    session.close().await;
}

/// Every answer button is within the viewport.
const ANSWERS_ON_SCREEN: &str = r#"
return [...document.querySelectorAll('[data-choice]')].every((b) => {
  const r = b.getBoundingClientRect();
  return r.top >= 0 && r.bottom <= window.innerHeight && r.width > 0;
});
"#;

#[tokio::test]
async fn on_a_phone_both_clips_and_the_answers_are_on_screen_and_a_new_pair_starts_at_the_top() {
    let app = spawn_app_with(|settings| settings.answers.watch_first = false).await;
    let ada = app.create_labeller("ada").await;
    let run_id = app.create_run("phone").await;
    app.add_queries(run_id, three_pairs(20)).await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "390,844").await;
    // Headless Chromium's window is at least 500 px wide: the phone's viewport is emulated.
    session
        .post(
            "/goog/cdp/execute",
            json!({"cmd": "Emulation.setDeviceMetricsOverride",
                   "params": {"width": 390, "height": 844, "deviceScaleFactor": 1, "mobile": true}}),
        )
        .await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
    assert_eq!(session.run("return window.innerWidth").await, 390);
    assert_eq!(session.run(SIDE_BY_SIDE).await, true, "both clips at once");
    assert_eq!(session.run(ANSWERS_ON_SCREEN).await, true, "the answers");
    session
        .screenshot(&target_dir().join("label-page-phone.png"))
        .await;

    // Scrolled down (the sticky answer bar stays on screen), an answer by tap: the next
    // pair starts at the top.
    session
        .run("window.scrollTo(0, document.body.scrollHeight); return window.scrollY")
        .await;
    assert_eq!(session.run(ANSWERS_ON_SCREEN).await, true, "the bar sticks");
    session
        .run("document.querySelector('[data-choice=\"right\"]').click(); return true")
        .await;
    let started = Instant::now();
    while labels(&app).await < 1 {
        assert!(started.elapsed() < WAIT, "the tap was not recorded");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    session
        .wait_for("the next pair is shown", SHOWN_QUERY)
        .await;
    assert_eq!(session.run("return window.scrollY").await, 0);

    // On a touch screen the key hints are gone.
    assert_eq!(
        session
            .run("return getComputedStyle(document.querySelector('.key-hints')).display")
            .await,
        "block"
    );
    session
        .post(
            "/goog/cdp/execute",
            json!({"cmd": "Emulation.setTouchEmulationEnabled",
                   "params": {"enabled": true, "maxTouchPoints": 1}}),
        )
        .await;
    session
        .wait_for(
            "the key hints are hidden",
            "return getComputedStyle(document.querySelector('.key-hints')).display === 'none' \
             && getComputedStyle(document.querySelector('kbd')).display === 'none'",
        )
        .await;
    session
        .screenshot(&target_dir().join("label-page-phone-touch.png"))
        .await;
    session.close().await;
}

/// The lowest WCAG contrast ratio of a visible `.meta` text against the page's background
/// (the `Canvas` colour, read from a probe), over every such element.
pub(crate) const LOWEST_META_CONTRAST: &str = r#"
const rgb = (text) => {
  const n = text.match(/[\d.]+/g).map(Number);
  // "color(srgb r g b)" has channels in 0..1, "rgb(r, g, b)" in 0..255.
  return text.startsWith('color(') ? n.slice(0, 3).map((v) => v * 255) : n.slice(0, 3);
};
const luminance = (c) => {
  const [r, g, b] = c.map((v) => {
    v /= 255;
    return v <= 0.04045 ? v / 12.92 : Math.pow((v + 0.055) / 1.055, 2.4);
  });
  return 0.2126 * r + 0.7152 * g + 0.0722 * b;
};
const probe = document.createElement('div');
probe.style.background = 'Canvas';
document.body.append(probe);
const background = luminance(rgb(getComputedStyle(probe).backgroundColor));
probe.remove();
const ratios = [...document.querySelectorAll('.meta')]
  .filter((e) => e.offsetParent !== null && e.textContent.trim())
  .map((e) => {
    const l = luminance(rgb(getComputedStyle(e).color));
    return (Math.max(l, background) + 0.05) / (Math.min(l, background) + 0.05);
  });
return ratios.length ? Math.min(...ratios) : 0;
"#;

#[tokio::test]
async fn grey_text_has_at_least_aa_contrast_in_light_and_dark() {
    let app = spawn_app().await;
    let ada = app.create_labeller("ada").await;
    let run_id = app.create_run("contrast").await;
    app.add_queries(run_id, three_pairs(20)).await;
    let driver = Driver::start().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let session = driver.session(profile.path(), "1280,1000").await;
    session
        .sign_in(&app.url(&format!("/label?token={ada}")))
        .await;
    session
        .wait_for("both canvases have drawn", CANVASES_DRAWN)
        .await;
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
        if scheme == "dark" {
            session
                .screenshot(&target_dir().join("label-page-dark.png"))
                .await;
        }
    }
    session.close().await;
}

/// Where the left canvas and the answer buttons are, as one string.
const LAYOUT: &str = r#"
const top = (e) => Math.round(e.getBoundingClientRect().top);
return [document.getElementById('left'), ...document.querySelectorAll('[data-choice]')]
  .map(top).join(',');
"#;

#[tokio::test]
async fn the_error_banner_does_not_move_the_clips_or_the_answers() {
    let driver = Driver::start().await;
    for size in ["1280,1000", "390,844"] {
        let app = spawn_app_with(|settings| settings.answers.watch_first = false).await;
        let ada = app.create_labeller("ada").await;
        let run_id = app.create_run("banner").await;
        app.add_queries(run_id, three_pairs(20)).await;
        let profile = tempfile::tempdir().expect("profile dir");
        let session = driver.session(profile.path(), size).await;
        session
            .sign_in(&app.url(&format!("/label?token={ada}")))
            .await;
        session
            .wait_for("both canvases have drawn", CANVASES_DRAWN)
            .await;
        let before = session.run(LAYOUT).await;
        // The server goes away; the answer cannot be sent and the page says so, the pair
        // staying on screen.
        app.stop().await;
        session.press("\u{E012}").await; // ArrowLeft
        session
            .wait_for(
                "the error is shown",
                "const e = document.getElementById('error'); \
                 return !e.hidden && e.textContent.includes('Cannot send the answer')",
            )
            .await;
        assert_eq!(
            session.run(LAYOUT).await,
            before,
            "{size}: the layout moved"
        );
        if size == "390,844" {
            session
                .screenshot(&target_dir().join("label-page-error-phone.png"))
                .await;
        }
        session.close().await;
    }
}
