//! The labelling page's sign-in and its cookie: `/label?token=…` asks "Sign in as NAME?",
//! and its form's `POST /label` (from our own origin only) sets an HttpOnly, SameSite=Strict
//! cookie and redirects; the cookie authenticates the labeller API only from our own page
//! (the CSRF check); bearer requests are unaffected.

use reqwest::StatusCode;
use reqwest::header::{COOKIE, LOCATION, SET_COOKIE};
use serde_json::json;

use crate::helpers::{TestApp, error_code, query, spawn_app};

fn no_redirects() -> reqwest::Client {
    reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .expect("client")
}

/// `POST /label` with the sign-in form's body and `headers`, as a browser sends the form.
async fn post_sign_in_form(
    app: &TestApp,
    token: &str,
    headers: &[(&str, &str)],
) -> reqwest::Response {
    let mut request = no_redirects()
        .post(app.url("/label"))
        .header("content-type", "application/x-www-form-urlencoded")
        .body(format!("token={token}"));
    for (name, value) in headers {
        request = request.header(*name, *value);
    }
    request.send().await.expect("sent")
}

/// Sign in with the link and its form and return the `Cookie` header value the browser
/// would send.
async fn sign_in(app: &TestApp, token: &str) -> String {
    let response = no_redirects()
        .get(app.url(&format!("/label?token={token}")))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::OK);
    assert!(!response.headers().contains_key(SET_COOKIE));
    let origin = app.address.clone();
    let response = post_sign_in_form(app, token, &[("origin", &origin)]).await;
    assert_eq!(response.status(), StatusCode::SEE_OTHER);
    assert_eq!(response.headers()[LOCATION], "/label");
    let set_cookie = response.headers()[SET_COOKIE].to_str().expect("ascii");
    for attribute in ["HttpOnly", "SameSite=Strict", "Path=/"] {
        assert!(set_cookie.contains(attribute), "{set_cookie}");
    }
    set_cookie.split(';').next().expect("name=value").to_owned()
}

/// Following someone's sign-in link signs nobody in by itself (login CSRF): it asks "Sign in
/// as NAME?", and only the page's own form, posted from this origin, sets the cookie. A form
/// posted from another site, or by a browser that does not say where from, is 403.
#[tokio::test]
async fn the_sign_in_link_asks_first_and_only_our_own_form_signs_in() {
    let app = spawn_app().await;
    let token = app.create_labeller("ada <b>").await;
    let response = no_redirects()
        .get(app.url(&format!("/label?token={token}")))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::OK);
    assert!(!response.headers().contains_key(SET_COOKIE));
    assert_eq!(response.headers()["cache-control"], "no-store");
    assert_eq!(response.headers()["referrer-policy"], "same-origin");
    let csp = response.headers()["content-security-policy"]
        .to_str()
        .expect("ascii")
        .to_owned();
    assert!(csp.contains("form-action 'self'"), "{csp}");
    assert!(csp.contains("frame-ancestors 'none'"), "{csp}");
    let html = response.text().await.expect("html");
    assert!(html.contains("Sign in as ada &#60;b&#62;?"), "{html}");
    assert!(
        html.contains(r#"<form method="post" action="/label">"#),
        "{html}"
    );

    let origin = app.address.clone();
    let refused: [&[(&str, &str)]; 5] = [
        &[("origin", "http://evil.example")],
        &[("origin", "null")],
        &[("origin", &origin), ("sec-fetch-site", "cross-site")],
        &[("sec-fetch-site", "same-site")],
        &[],
    ];
    for headers in refused {
        let response = post_sign_in_form(&app, &token, headers).await;
        assert_eq!(response.status(), StatusCode::FORBIDDEN, "{headers:?}");
        assert!(!response.headers().contains_key(SET_COOKIE), "{headers:?}");
        assert_eq!(error_code(response).await, "cross_site_request");
    }
    let response = post_sign_in_form(&app, "lab_not-a-token", &[("origin", &origin)]).await;
    assert_eq!(response.status(), StatusCode::UNAUTHORIZED);
    assert!(!response.headers().contains_key(SET_COOKIE));

    let same_origin = [
        ("origin", origin.as_str()),
        ("sec-fetch-site", "same-origin"),
    ];
    let response = post_sign_in_form(&app, &token, &same_origin).await;
    assert_eq!(response.status(), StatusCode::SEE_OTHER);
    let set_cookie = response.headers()[SET_COOKIE].to_str().expect("ascii");
    assert!(
        set_cookie.starts_with(&format!("rlhf_labeller={token};")),
        "{set_cookie}"
    );
}

#[tokio::test]
async fn the_sign_in_link_sets_the_cookie_and_the_page_then_loads() {
    let app = spawn_app().await;
    let token = app.create_labeller("ada").await;
    let cookie = sign_in(&app, &token).await;
    assert_eq!(cookie, format!("rlhf_labeller={token}"));
    let origin = app.address.clone();
    let behind_tls = post_sign_in_form(
        &app,
        &token,
        &[("origin", &origin), ("x-forwarded-proto", "https")],
    )
    .await;
    let set_cookie = behind_tls.headers()[SET_COOKIE].to_str().expect("ascii");
    assert!(set_cookie.ends_with("; Secure"), "{set_cookie}");
    let response = app
        .client
        .get(app.url("/label"))
        .header(COOKIE, &cookie)
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::OK);
    let csp = response.headers()["content-security-policy"]
        .to_str()
        .expect("ascii");
    assert!(csp.contains("script-src 'self'"));
    let html = response.text().await.expect("html");
    assert!(html.contains(r#"<canvas id="left""#));
    assert!(html.contains("/static/label.js"));
    // "Equally good" and "Can't tell" say what they do, tied to their buttons.
    assert!(html.contains(r#"data-choice="equal" aria-describedby="help-equal""#));
    assert!(html.contains(r#"data-choice="incomparable" aria-describedby="help-incomparable""#));
    assert!(html.contains(r#"<dd id="help-equal">"#) && html.contains("half to each clip"));
    assert!(html.contains(r#"<dd id="help-incomparable">"#) && html.contains("left out"));
}

#[tokio::test]
async fn without_a_valid_sign_in_the_page_says_to_use_the_link() {
    let app = spawn_app().await;
    let response = app.get("/label", None).await;
    assert_eq!(response.status(), StatusCode::UNAUTHORIZED);
    let html = response.text().await.expect("html");
    assert!(html.contains("sign-in link an admin handed out"), "{html}");

    let response = no_redirects()
        .get(app.url("/label?token=lab_not-a-token"))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::UNAUTHORIZED);
    assert!(!response.headers().contains_key(SET_COOKIE));
    let html = response.text().await.expect("html");
    assert!(html.contains("This sign-in link is not valid"));

    let response = app
        .client
        .get(app.url("/label"))
        .header(COOKIE, "rlhf_labeller=lab_not-a-token")
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::UNAUTHORIZED);
}

#[tokio::test]
async fn the_cookie_authenticates_next_and_answer_from_our_page() {
    let app = spawn_app().await;
    let token = app.create_labeller("ada").await;
    let run_id = app.create_run("r").await;
    let ids = app.add_queries(run_id, vec![query("q1", 1)]).await;
    let cookie = sign_in(&app, &token).await;

    let next = app
        .client
        .get(app.url("/api/v1/queries/next"))
        .header(COOKIE, &cookie)
        .header("x-requested-with", "rlhf")
        .header("sec-fetch-site", "same-origin")
        .send()
        .await
        .expect("sent");
    assert_eq!(next.status(), StatusCode::OK);
    let next: wire::NextQuery = next.json().await.expect("a query");
    assert_eq!(next.query_id, ids[0]);

    let origin = app.address.clone();
    let answered = app
        .client
        .post(app.url(&format!("/api/v1/queries/{}/answer", ids[0])))
        .header(COOKIE, &cookie)
        .header("x-requested-with", "rlhf")
        .header("origin", origin)
        .json(&json!({"choice": "right"}))
        .send()
        .await
        .expect("sent");
    assert_eq!(answered.status(), StatusCode::CREATED);
    assert_eq!(app.count("labels").await, 1);
}

#[tokio::test]
async fn cross_site_requests_with_the_cookie_are_refused_and_write_nothing() {
    let app = spawn_app().await;
    let token = app.create_labeller("ada").await;
    let run_id = app.create_run("r").await;
    let ids = app.add_queries(run_id, vec![query("q1", 1)]).await;
    let cookie = sign_in(&app, &token).await;
    // Leased by bearer, so that only the CSRF check stands between the answer and the store.
    assert_eq!(app.next_id(&token).await, Some(ids[0]));
    let path = format!("/api/v1/queries/{}/answer", ids[0]);

    let cases: [&[(&str, &str)]; 4] = [
        // A cross-site form post: no custom header.
        &[],
        // A custom header, but from another origin.
        &[
            ("x-requested-with", "rlhf"),
            ("origin", "http://evil.example"),
        ],
        // A custom header, but the browser says cross-site.
        &[
            ("x-requested-with", "rlhf"),
            ("sec-fetch-site", "cross-site"),
        ],
        // The wrong header value.
        &[("x-requested-with", "XMLHttpRequest")],
    ];
    for headers in cases {
        let mut request = app
            .client
            .post(app.url(&path))
            .header(COOKIE, &cookie)
            .json(&json!({"choice": "left"}));
        for (name, value) in headers {
            request = request.header(*name, *value);
        }
        let response = request.send().await.expect("sent");
        assert_eq!(response.status(), StatusCode::FORBIDDEN, "{headers:?}");
        assert_eq!(error_code(response).await, "cross_site_request");
    }
    assert_eq!(app.count("labels").await, 0);

    // Leasing by cookie needs the same proof: a cross-site GET leases nothing.
    let other = app.create_labeller("bob").await;
    let other_cookie = sign_in(&app, &other).await;
    let response = app
        .client
        .get(app.url("/api/v1/queries/next"))
        .header(COOKIE, &other_cookie)
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::FORBIDDEN);
    assert_eq!(error_code(response).await, "cross_site_request");
    assert_eq!(app.count("leases").await, 1, "only the bearer lease");

    // The same request by bearer is unaffected by where it comes from.
    let response = app
        .client
        .post(app.url(&path))
        .bearer_auth(&token)
        .header("origin", "http://evil.example")
        .header("sec-fetch-site", "cross-site")
        .json(&json!({"choice": "left"}))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::CREATED);
    assert_eq!(app.count("labels").await, 1);
}

#[tokio::test]
async fn the_openapi_document_names_the_cookie() {
    let app = spawn_app().await;
    let doc: serde_json::Value = app
        .get("/api/v1/openapi.json", None)
        .await
        .json()
        .await
        .expect("json");
    let scheme = &doc["components"]["securitySchemes"]["labeller_cookie"];
    assert_eq!(scheme["type"], "apiKey");
    assert_eq!(scheme["in"], "cookie");
    assert_eq!(scheme["name"], "rlhf_labeller");
    let next = &doc["paths"]["/api/v1/queries/next"]["get"]["security"];
    assert!(next.to_string().contains("labeller_cookie"), "{next}");
}
