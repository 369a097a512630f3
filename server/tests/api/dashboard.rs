//! What the index page's dashboard reads (issue 17, item 7): a run's budget, its status and
//! progress against the budget on the page, its labels over time, and the operator's sign-in
//! (`/admin?token=…`, an HttpOnly cookie that works for the admin API from our own page only).

use reqwest::StatusCode;
use reqwest::header::{COOKIE, LOCATION, SET_COOKIE};
use serde_json::json;

use crate::helpers::{ADMIN_TOKEN, TestApp, error_code, query, spawn_app};

async fn run_with_budget(app: &TestApp, budget: u32) -> wire::Run {
    let response = app
        .post(
            "/api/v1/runs",
            Some(ADMIN_TOKEN),
            &json!({"name": "budgeted", "env": "Pendulum-v1", "budget": budget}),
        )
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    response.json().await.expect("a run")
}

#[tokio::test]
async fn a_runs_budget_is_stored_listed_and_checked() {
    let app = spawn_app().await;
    let run = run_with_budget(&app, 50).await;
    assert_eq!(run.budget, Some(50));
    assert_eq!(app.runs().await[0].budget, Some(50));
    let unbudgeted = app.create_run("free").await;
    assert_eq!(app.runs().await[1].id, unbudgeted);
    assert_eq!(app.runs().await[1].budget, None);
    for bad in [json!(0), json!(10_000_001), json!("ten")] {
        let response = app
            .post(
                "/api/v1/runs",
                Some(ADMIN_TOKEN),
                &json!({"name": "x", "env": "Pendulum-v1", "budget": bad}),
            )
            .await;
        assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY, "{bad}");
        let body: wire::ErrorBody = response.json().await.expect("our error shape");
        assert!(
            body.error.message.contains("budget"),
            "{}",
            body.error.message
        );
    }
}

#[tokio::test]
async fn the_index_shows_status_and_progress_against_the_budget_in_numbers() {
    let app = spawn_app().await;
    let run = run_with_budget(&app, 8).await;
    app.add_queries(run.id, vec![query("a", 1), query("b", 1)])
        .await;
    let ada = app.create_labeller("ada").await;
    let id = app.next_id(&ada).await.expect("a query");
    assert_eq!(
        app.answer(&ada, id, "left").await.status(),
        StatusCode::CREATED
    );
    app.create_run("<script>alert(1)</script>").await;
    app.set_status(run.id, "paused").await;

    let html = app.get("/", None).await.text().await.expect("html");
    assert!(
        html.contains("1 of 8 queries labelled (12%), the run&#39;s budget")
            || html.contains("1 of 8 queries labelled (12%), the run&#x27;s budget"),
        "{html}"
    );
    assert!(html.contains(r#"max="8" value="1""#), "{html}");
    assert!(html.contains(r#"data-part="run-status">paused<"#), "{html}");
    assert!(html.contains("0 of 0 queries labelled (0%), the queries posted so far"));
    assert!(!html.contains("<script>alert(1)"), "names are escaped");
}

#[tokio::test]
async fn stats_count_the_labels_over_time() {
    let app = spawn_app().await;
    let run = app.create_run("r").await;
    app.add_queries(run, vec![query("a", 2), query("b", 1)])
        .await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;
    for token in [&ada, &ada, &bob] {
        let id = app.next_id(token).await.expect("a query");
        assert_eq!(
            app.answer(token, id, "left").await.status(),
            StatusCode::CREATED
        );
    }
    let stats: wire::RunStats = app
        .get(&format!("/api/v1/runs/{run}/stats"), Some(ADMIN_TOKEN))
        .await
        .json()
        .await
        .expect("stats");
    let counts: Vec<f64> = stats.labels_over_time.iter().map(|p| p[1]).collect();
    assert_eq!(counts, [1.0, 2.0, 3.0]);
    let times: Vec<f64> = stats.labels_over_time.iter().map(|p| p[0]).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "{times:?}");
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("after 1970")
        .as_secs_f64();
    assert!((now - times[2]).abs() < 60.0, "unix seconds: {times:?}");
}

fn no_redirects() -> reqwest::Client {
    reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .expect("client")
}

#[tokio::test]
async fn the_operator_signs_in_by_link_and_the_cookie_works_from_our_page_only() {
    let app = spawn_app().await;
    let ada = app.create_labeller("ada").await;
    let response = no_redirects()
        .get(app.url(&format!("/admin?token={ADMIN_TOKEN}")))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::SEE_OTHER);
    assert_eq!(response.headers()[LOCATION], "/");
    let set_cookie = response.headers()[SET_COOKIE].to_str().expect("ascii");
    for attribute in ["HttpOnly", "SameSite=Strict", "Path=/"] {
        assert!(set_cookie.contains(attribute), "{set_cookie}");
    }
    let cookie = set_cookie.split(';').next().expect("name=value").to_owned();
    assert_eq!(cookie, format!("rlhf_admin={ADMIN_TOKEN}"));

    let labellers = |csrf: bool, cookie: String| {
        let mut request = app
            .client
            .get(app.url("/api/v1/labellers"))
            .header(COOKIE, cookie);
        if csrf {
            request = request.header("x-requested-with", "rlhf");
        }
        request.send()
    };
    let response = labellers(true, cookie.clone()).await.expect("sent");
    assert_eq!(response.status(), StatusCode::OK);
    let list: wire::LabellerList = response.json().await.expect("labellers");
    assert_eq!(list.labellers.len(), 1);
    let response = labellers(false, cookie.clone()).await.expect("sent");
    assert_eq!(response.status(), StatusCode::FORBIDDEN);
    assert_eq!(error_code(response).await, "cross_site_request");
    // A labeller's token in the admin cookie is no admin.
    let response = labellers(true, format!("rlhf_admin={ada}"))
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::FORBIDDEN);

    for bad in [
        "/admin",
        "/admin?token=",
        "/admin?token=adm_wrong-token-0123456789",
    ] {
        let response = no_redirects().get(app.url(bad)).send().await.expect("sent");
        assert_eq!(response.status(), StatusCode::UNAUTHORIZED, "{bad}");
        assert!(!response.headers().contains_key(SET_COOKIE));
        assert_eq!(error_code(response).await, "unauthorized");
    }
    let response = no_redirects()
        .get(app.url(&format!("/admin?token={ada}")))
        .send()
        .await
        .expect("sent");
    assert_eq!(
        response.status(),
        StatusCode::UNAUTHORIZED,
        "a labeller's link is no admin's"
    );
}
