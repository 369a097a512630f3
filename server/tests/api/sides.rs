//! Left/right order per lease (issue 17, item 3): the server shows each lease's pair in an
//! order of its own, and stores the answer about the pair as posted, so a labeller who leans
//! to one side leans to both clips alike and μ is what the labeller meant.

use std::collections::HashMap;

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::helpers::{ADMIN_TOKEN, Store, TestApp, clip_marked, spawn_app_on_with};

on_both_backends!(
    each_lease_shows_its_own_order_and_the_answer_is_stored_about_the_posted_pair,
    a_labeller_who_judges_the_clips_gives_the_posted_preference_in_either_order,
    gold_pairs_and_repeats_score_what_the_labeller_saw,
);

/// The app with the default sides: a random order per lease.
async fn spawn_swapping(store: Store, check_every: u32) -> TestApp {
    spawn_app_on_with(store, |settings| {
        settings.answers.swap_sides = true;
        settings.check_every = check_every;
    })
    .await
}

/// The mark a clip carries (its angular velocity, `clip_marked`).
fn mark(clip: &wire::Clip) -> f64 {
    clip.observations[0][2]
}

/// Pair `i`: a clip marked `10 + i` (the better one, to a labeller who judges the clips)
/// and one marked `i / 100`, the better one on the left when `better_left`.
fn pair(client_id: &str, i: usize, better_left: bool) -> Value {
    let (better, worse) = (
        clip_marked(10, 10.0 + i as f64),
        clip_marked(12, i as f64 / 100.0),
    );
    let (left, right) = if better_left {
        (better, worse)
    } else {
        (worse, better)
    };
    json!({"client_id": client_id, "left": left, "right": right})
}

/// Lease the next pair to `token`: the query, and whether it is shown swapped (its shown
/// left clip is the posted right one, told apart by their marks).
async fn next_shown(
    app: &TestApp,
    token: &str,
    posted: &HashMap<i64, Value>,
) -> Option<(wire::NextQuery, bool)> {
    let response = app.next(token).await;
    if response.status() == StatusCode::NO_CONTENT {
        return None;
    }
    assert_eq!(response.status(), StatusCode::OK);
    let shown: wire::NextQuery = response.json().await.expect("a query");
    let query = &posted[&shown.query_id];
    let posted_left: wire::Clip = serde_json::from_value(query["left"].clone()).expect("clip");
    let posted_right: wire::Clip = serde_json::from_value(query["right"].clone()).expect("clip");
    let swapped = if (shown.left == posted_left) && (shown.right == posted_right) {
        false
    } else {
        assert_eq!(
            (&shown.left, &shown.right),
            (&posted_right, &posted_left),
            "the pair, exchanged"
        );
        true
    };
    Some((shown, swapped))
}

async fn post(app: &TestApp, run: i64, queries: Vec<Value>) -> HashMap<i64, Value> {
    let ids = app.add_queries(run, queries.clone()).await;
    ids.into_iter().zip(queries).collect()
}

async fn each_lease_shows_its_own_order_and_the_answer_is_stored_about_the_posted_pair(
    store: Store,
) {
    let app = spawn_swapping(store, 0).await;
    let run = app.create_run("sides").await;
    let posted = post(
        &app,
        run,
        (0..48).map(|i| pair(&format!("p{i}"), i, true)).collect(),
    )
    .await;
    let ada = app.create_labeller("ada").await;

    // Ada always presses ←, whatever is shown: her answer is the posted right clip whenever
    // the right clip was shown on the left.
    let mut swapped_of = HashMap::new();
    while let Some((shown, swapped)) = next_shown(&app, &ada, &posted).await {
        // Asking again renews the lease with the same order.
        let (again, still) = next_shown(&app, &ada, &posted).await.expect("held");
        assert_eq!((again.query_id, still), (shown.query_id, swapped));
        let response = app.answer(&ada, shown.query_id, "left").await;
        assert_eq!(response.status(), StatusCode::CREATED);
        let receipt: wire::AnswerReceipt = response.json().await.expect("receipt");
        assert_eq!(
            receipt.choice,
            wire::Choice::Left,
            "the receipt says what was sent"
        );
        // A retry is the same answer; the other side is a change, named as she saw it.
        assert_eq!(
            app.answer(&ada, shown.query_id, "left").await.status(),
            StatusCode::OK
        );
        let changed = app.answer(&ada, shown.query_id, "right").await;
        assert_eq!(changed.status(), StatusCode::CONFLICT);
        let body: wire::ErrorBody = changed.json().await.expect("error");
        assert_eq!(body.error.code, "different_answer");
        assert!(
            body.error.message.contains("\"left\""),
            "{}",
            body.error.message
        );
        swapped_of.insert(shown.query_id, swapped);
    }
    assert_eq!(swapped_of.len(), 48);
    let swapped = swapped_of.values().filter(|s| **s).count();
    assert!(
        0 < swapped && swapped < 48,
        "both orders occur: {swapped} of 48 swapped"
    );

    let page = app.preferences(run, 0).await;
    assert_eq!(page.preferences.len(), 48);
    for preference in &page.preferences {
        let expected = if swapped_of[&preference.query_id] {
            [0.0, 1.0]
        } else {
            [1.0, 0.0]
        };
        assert_eq!(preference.mu, Some(expected), "{}", preference.client_id);
    }
    // The export says how each label's pair was shown, its choice about the posted pair.
    let export = app
        .get(&format!("/api/v1/runs/{run}/export"), Some(ADMIN_TOKEN))
        .await
        .text()
        .await
        .expect("export");
    for line in export.lines() {
        let exported: wire::ExportedPreference = serde_json::from_str(line).expect("a line");
        let swapped = swapped_of[&exported.query_id];
        assert_eq!(exported.labels[0].shown_swapped, swapped);
        let expected = if swapped {
            wire::Choice::Right
        } else {
            wire::Choice::Left
        };
        assert_eq!(exported.labels[0].choice, expected);
    }
    // The store keeps the order each label was given in, and its choice about the posted pair.
    let sql = "SELECT query_id, choice, swapped FROM labels ORDER BY query_id";
    let rows: Vec<(i64, String, bool)> = if app.on_postgres() {
        let pool = app.pg().await;
        sqlx::query_as(sql).fetch_all(&pool).await.expect("labels")
    } else {
        let pool = app.db().await;
        sqlx::query_as(sql).fetch_all(&pool).await.expect("labels")
    };
    for (query, choice, label_swapped) in rows {
        assert_eq!(label_swapped, swapped_of[&query]);
        assert_eq!(choice, if label_swapped { "right" } else { "left" });
    }
}

async fn a_labeller_who_judges_the_clips_gives_the_posted_preference_in_either_order(store: Store) {
    let app = spawn_swapping(store, 0).await;
    let run = app.create_run("judged").await;
    let posted = post(
        &app,
        run,
        (0..24)
            .map(|i| pair(&format!("p{i}"), i, i % 2 == 0))
            .collect(),
    )
    .await;
    let bob = app.create_labeller("bob").await;
    while let Some((shown, _)) = next_shown(&app, &bob, &posted).await {
        let better = if mark(&shown.left) > mark(&shown.right) {
            "left"
        } else {
            "right"
        };
        assert_eq!(
            app.answer(&bob, shown.query_id, better).await.status(),
            StatusCode::CREATED
        );
    }
    let page = app.preferences(run, 0).await;
    assert_eq!(page.preferences.len(), 24);
    for preference in &page.preferences {
        let i: usize = preference.client_id[1..].parse().expect("p<i>");
        let expected = if i.is_multiple_of(2) {
            [1.0, 0.0]
        } else {
            [0.0, 1.0]
        };
        assert_eq!(preference.mu, Some(expected), "{}", preference.client_id);
    }
}

async fn gold_pairs_and_repeats_score_what_the_labeller_saw(store: Store) {
    // A check after every preference answer: 24 preferences, then 12 gold pairs (the better
    // clip on either side) and 12 repeats (half of them posted with the clips exchanged).
    let app = spawn_swapping(store, 1).await;
    let run = app.create_run("checks").await;
    // Two labels each: both labellers answer every preference.
    let prefs: Vec<Value> = (0..24)
        .map(|i| {
            let mut query = pair(&format!("p{i}"), i, i % 3 == 0);
            query["labels_required"] = json!(2);
            query
        })
        .collect();
    let mut posted = post(&app, run, prefs.clone()).await;
    let mut checks = Vec::new();
    for (i, of) in prefs.iter().take(12).enumerate() {
        let better_left = i.is_multiple_of(2);
        let mut gold = pair(&format!("gold{i}"), 100 + i, better_left);
        gold["gold"] = json!(if better_left { "left" } else { "right" });
        checks.push(gold);
        let (left, right) = if better_left {
            ("left", "right")
        } else {
            ("right", "left")
        };
        checks.push(
            json!({"client_id": format!("again{i}"), "left": of[left], "right": of[right],
                           "repeat_of": of["client_id"]}),
        );
    }
    posted.extend(post(&app, run, checks).await);

    // Carol judges the clips (right on every gold pair, consistent on every repeat); Dan
    // presses ← on everything.
    let carol = app.create_labeller("carol").await;
    let dan = app.create_labeller("dan").await;
    let mut shown_swapped = [0; 2];
    // Gold pairs Dan's ← got right: those shown with the better clip on the left.
    let mut dan_right = 0;
    for token in [&carol, &dan] {
        let mut checks_answered = 0;
        while let Some((shown, swapped)) = next_shown(&app, token, &posted).await {
            let choice = if *token == carol {
                if mark(&shown.left) > mark(&shown.right) {
                    "left"
                } else {
                    "right"
                }
            } else {
                "left"
            };
            let client_id = posted[&shown.query_id]["client_id"].as_str().expect("id");
            if !client_id.starts_with('p') {
                checks_answered += 1;
                shown_swapped[usize::from(swapped)] += 1;
            }
            if *token == dan
                && client_id.starts_with("gold")
                && mark(&shown.left) > mark(&shown.right)
            {
                dan_right += 1;
            }
            assert_eq!(
                app.answer(token, shown.query_id, choice).await.status(),
                StatusCode::CREATED
            );
        }
        assert_eq!(checks_answered, 24);
    }
    assert!(
        shown_swapped[0] > 0 && shown_swapped[1] > 0,
        "checks in both orders: {shown_swapped:?}"
    );

    let response = app.get("/api/v1/labellers", Some(ADMIN_TOKEN)).await;
    let list: wire::LabellerList = response.json().await.expect("labellers");
    let carol = list
        .labellers
        .iter()
        .find(|l| l.name == "carol")
        .expect("carol");
    assert_eq!((carol.gold_answers, carol.repeat_answers), (12, 12));
    assert_eq!(
        (carol.gold_accuracy, carol.self_consistency),
        (Some(1.0), Some(1.0))
    );
    // Dan's ← is right on a gold pair exactly when the better clip was shown on the left.
    let dan = list
        .labellers
        .iter()
        .find(|l| l.name == "dan")
        .expect("dan");
    assert_eq!((dan.gold_answers, dan.repeat_answers), (12, 12));
    assert_eq!(dan.gold_accuracy, Some(f64::from(dan_right) / 12.0));
}
