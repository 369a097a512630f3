//! Labeller quality (issue 17, item 4): gold pairs and deliberate repeats mixed in and measured,
//! agreement between labellers (Krippendorff's α), excluding a labeller's answers from μ, and
//! duplicate pairs that are shown once.

use std::collections::HashMap;

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::helpers::{
    ADMIN_TOKEN, TestApp, clip, clip_marked, error_code, query, spawn_app, spawn_app_with,
};

async fn labellers(app: &TestApp) -> HashMap<String, wire::Labeller> {
    let response = app.get("/api/v1/labellers", Some(ADMIN_TOKEN)).await;
    assert_eq!(response.status(), StatusCode::OK);
    let list: wire::LabellerList = response.json().await.expect("list");
    list.labellers
        .into_iter()
        .map(|l| (l.name.clone(), l))
        .collect()
}

async fn patch_labeller(app: &TestApp, id: i64, body: &Value) -> reqwest::Response {
    app.client
        .patch(app.url(&format!("/api/v1/labellers/{id}")))
        .bearer_auth(ADMIN_TOKEN)
        .json(body)
        .send()
        .await
        .expect("request sent")
}

async fn stats(app: &TestApp, run: i64) -> wire::RunStats {
    let response = app
        .get(&format!("/api/v1/runs/{run}/stats"), Some(ADMIN_TOKEN))
        .await;
    assert_eq!(response.status(), StatusCode::OK);
    response.json().await.expect("stats")
}

/// `query(client_id)`'s pair the other way round, as a repeat of it.
fn repeat_swapped(client_id: &str, of: &Value) -> Value {
    json!({"client_id": client_id, "left": of["right"], "right": of["left"], "repeat_of": of["client_id"]})
}

#[tokio::test]
async fn gold_pairs_and_repeats_are_mixed_in_and_measure_each_labeller() {
    let app = spawn_app_with(|settings| settings.check_every = 1).await;
    let run = app.create_run("r").await;
    let (a, b, c) = (query("a", 2), query("b", 2), query("c", 2));
    let ids = app.add_queries(run, vec![a.clone(), b, c]).await;
    let gold = json!({"client_id": "gold-1", "left": clip_marked(8, 2.0), "right": clip(8),
                      "gold": "right"});
    let checks = app
        .add_queries(run, vec![gold, repeat_swapped("a-again", &a)])
        .await;
    let name: HashMap<i64, &str> = ids
        .iter()
        .chain(&checks)
        .copied()
        .zip(["a", "b", "c", "gold", "repeat"])
        .collect();
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;

    // Ada is right on gold and consistent (she said left on a; the repeat shows a swapped);
    // Bob is neither. They agree on a and c, not on b.
    let choose = |who: &str, what: &str| match (who, what) {
        (_, "a") => "left",
        ("ada", "b") | ("ada", "gold") | ("ada", "repeat") => "right",
        (_, "b") | (_, "gold") | (_, "repeat") => "left",
        _ => "equal",
    };
    let mut order: HashMap<&str, Vec<&str>> = HashMap::new();
    for (who, token) in [("ada", &ada), ("bob", &bob)] {
        while let Some(id) = app.next_id(token).await {
            order.entry(who).or_default().push(name[&id]);
            let response = app.answer(token, id, choose(who, name[&id])).await;
            assert_eq!(
                response.status(),
                StatusCode::CREATED,
                "{who} on {}",
                name[&id]
            );
        }
    }
    // One check after every preference answer, while one is waiting for the labeller.
    assert_eq!(order["ada"], ["a", "gold", "b", "repeat", "c"]);
    assert_eq!(order["bob"], ["a", "gold", "b", "repeat", "c"]);

    let figures = labellers(&app).await;
    let (ada, bob) = (&figures["ada"], &figures["bob"]);
    assert_eq!(
        (ada.answers, ada.gold_answers, ada.repeat_answers),
        (5, 1, 1)
    );
    assert_eq!(
        (ada.gold_accuracy, ada.self_consistency),
        (Some(1.0), Some(1.0))
    );
    assert_eq!(
        (bob.gold_accuracy, bob.self_consistency),
        (Some(0.0), Some(0.0))
    );
    assert_eq!(ada.agreement_pairs, 3);
    assert!((ada.agreement.expect("pairs") - 2.0 / 3.0).abs() < 1e-12);

    // The checks are no preferences and not among the run's queries.
    let page = app.preferences(run, 0).await;
    let got: Vec<&str> = page
        .preferences
        .iter()
        .map(|p| p.client_id.as_str())
        .collect();
    assert_eq!(got, ["a", "b", "c"]);
    let stats = stats(&app, run).await;
    assert_eq!(stats.counts.complete, 3);
    assert_eq!(stats.counts.pending, 0);
    // α over a [2 left], b [1 left, 1 right], c [2 equal]: 1 − 5 · 2 / 22.
    assert_eq!((stats.agreement.queries, stats.agreement.labels), (3, 6));
    let alpha = stats.agreement.alpha.expect("defined");
    assert!((alpha - (1.0 - 10.0 / 22.0)).abs() < 1e-12, "α = {alpha}");
}

#[tokio::test]
async fn a_repeat_must_name_an_earlier_query_and_carry_its_clips() {
    let app = spawn_app().await;
    let run = app.create_run("r").await;
    let a = query("a", 1);
    app.add_queries(run, vec![a.clone()]).await;

    let unknown = json!({"client_id": "x", "left": a["left"], "right": a["right"],
                         "repeat_of": "nope"});
    let other = json!({"client_id": "x", "left": clip(3), "right": a["right"], "repeat_of": "a"});
    let both = json!({"client_id": "x", "left": a["left"], "right": a["right"],
                      "repeat_of": "a", "gold": "left"});
    for (body, says) in [
        (unknown, "no preference query \"nope\""),
        (other, "the two clips of \"a\""),
        (both, "not both"),
    ] {
        let response = app.post_queries(run, vec![query("fine", 1), body]).await;
        assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
        let error: wire::ErrorBody = response.json().await.expect("error");
        assert!(
            error.error.message.starts_with("queries[1].repeat_of: ")
                && error.error.message.contains(says),
            "{}",
            error.error.message
        );
    }
    // Nothing of the refused posts was stored.
    assert_eq!(app.count("queries").await, 1);
}

#[tokio::test]
async fn a_duplicate_pair_is_shown_once_and_answers_every_post_of_it() {
    let app = spawn_app().await;
    let run = app.create_run("r").await;
    let a = query("a", 1);
    // The same pair again under another client_id, the clips swapped, and once more as is.
    let dup = json!({"client_id": "a-dup", "left": a["right"], "right": a["left"]});
    let same = json!({"client_id": "a-same", "left": a["left"], "right": a["right"]});
    app.add_queries(run, vec![a.clone(), dup]).await;
    app.add_queries(run, vec![same]).await;
    let ada = app.create_labeller("ada").await;

    let id = app.next_id(&ada).await.expect("a query");
    assert_eq!(
        app.answer(&ada, id, "left").await.status(),
        StatusCode::CREATED
    );
    assert_eq!(app.next_id(&ada).await, None, "the pair is not shown again");

    let page = app.preferences(run, 0).await;
    let got: Vec<(&str, Option<[f64; 2]>)> = page
        .preferences
        .iter()
        .map(|p| (p.client_id.as_str(), p.mu))
        .collect();
    assert_eq!(
        got,
        [
            ("a", Some([1.0, 0.0])),
            ("a-dup", Some([0.0, 1.0])),
            ("a-same", Some([1.0, 0.0]))
        ]
    );
    // Posted after its first one completed, the pair is asked again.
    let late = json!({"client_id": "a-late", "left": a["left"], "right": a["right"]});
    app.add_queries(run, vec![late]).await;
    assert!(app.next_id(&ada).await.is_some());
}

#[tokio::test]
async fn an_excluded_labellers_answers_leave_mu_and_agreement() {
    let app = spawn_app().await;
    let run = app.create_run("r").await;
    app.add_queries(run, vec![query("a", 2)]).await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;
    for (token, choice) in [(&ada, "left"), (&bob, "right")] {
        let id = app.next_id(token).await.expect("a query");
        assert_eq!(
            app.answer(token, id, choice).await.status(),
            StatusCode::CREATED
        );
    }
    assert_eq!(
        app.preferences(run, 0).await.preferences[0].mu,
        Some([0.5, 0.5])
    );
    assert!(stats(&app, run).await.agreement.alpha.is_some());

    let bob_id = labellers(&app).await["bob"].id;
    let response = patch_labeller(&app, bob_id, &json!({})).await;
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error_code(response).await, "invalid_body");
    let response = patch_labeller(&app, bob_id, &json!({"exclude_answers": true})).await;
    assert_eq!(response.status(), StatusCode::OK);
    let bob_now: wire::Labeller = response.json().await.expect("labeller");
    assert!(bob_now.answers_excluded && !bob_now.disabled);

    let pref = &app.preferences(run, 0).await.preferences[0];
    assert_eq!(pref.mu, Some([1.0, 0.0]));
    assert_eq!((pref.counts.left, pref.counts.right), (1, 0));
    let agreement = stats(&app, run).await.agreement;
    assert_eq!((agreement.alpha, agreement.queries), (None, 0));
    // Counted again, the answers are back; the token worked throughout.
    let response = patch_labeller(&app, bob_id, &json!({"exclude_answers": false})).await;
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(
        app.preferences(run, 0).await.preferences[0].mu,
        Some([0.5, 0.5])
    );
    assert_eq!(app.next(&bob).await.status(), StatusCode::NO_CONTENT);
}
