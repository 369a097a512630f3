//! `GET /api/v1/runs/{run_id}/export` (issue 17, item 8): the run's complete queries as
//! streamed JSON Lines, with clips, μ and every label's labeller and times.

use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::{
    ADMIN_TOKEN, Store, TestApp, clip, clip_marked, error_code, query, spawn_app_on,
};

on_both_backends!(
    the_export_has_every_complete_query_with_its_clips_mu_and_labels,
    an_excluded_labeller_is_listed_but_not_counted,
    a_run_of_many_queries_streams_in_many_chunks,
    only_the_admin_exports_a_run_that_exists,
);

/// The export of `run`, its response headers checked, as parsed lines.
async fn export(app: &TestApp, run: i64) -> Vec<wire::ExportedPreference> {
    let response = app
        .get(&format!("/api/v1/runs/{run}/export"), Some(ADMIN_TOKEN))
        .await;
    assert_eq!(response.status(), StatusCode::OK);
    let headers = response.headers().clone();
    assert_eq!(headers["content-type"], "application/x-ndjson");
    assert_eq!(
        headers["content-disposition"],
        format!("attachment; filename=\"run-{run}.jsonl\"").as_str()
    );
    // Streamed, not one buffer: no length known up front.
    assert!(headers.get("content-length").is_none());
    assert_eq!(headers["transfer-encoding"], "chunked");
    let text = response.text().await.expect("a body");
    assert!(text.is_empty() || text.ends_with('\n'));
    text.lines()
        .map(|line| serde_json::from_str(line).expect("a line is one ExportedPreference"))
        .collect()
}

async fn labeller_ids(app: &TestApp) -> std::collections::HashMap<String, i64> {
    let list: wire::LabellerList = app
        .get("/api/v1/labellers", Some(ADMIN_TOKEN))
        .await
        .json()
        .await
        .expect("labellers");
    list.labellers.into_iter().map(|l| (l.name, l.id)).collect()
}

async fn the_export_has_every_complete_query_with_its_clips_mu_and_labels(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    let a = query("a", 2);
    // `a` again under another client_id with its clips swapped: a duplicate, answered with a.
    let dup = json!({"client_id": "a-dup", "left": a["right"], "right": a["left"]});
    let gold = json!({"client_id": "gold", "left": clip_marked(8, 2.0), "right": clip(8),
                      "gold": "right"});
    app.add_queries(
        run,
        vec![a.clone(), dup, query("b", 1), query("open", 2), gold],
    )
    .await;
    let ada = app.create_labeller("ada").await;
    let bob = app.create_labeller("bob").await;
    let ids = labeller_ids(&app).await;
    // ada: a left, b right, open equal; bob: a equal. Whatever else is leased goes unanswered.
    let mut answered = 0;
    for (token, plan) in [
        (&ada, &["left", "right", "equal"][..]),
        (&bob, &["equal"][..]),
    ] {
        for choice in plan {
            let id = app.next_id(token).await.expect("a query");
            let response = app.answer(token, id, choice).await;
            assert_eq!(response.status(), StatusCode::CREATED);
            answered += 1;
        }
    }
    assert_eq!(answered, 4);

    let lines = export(&app, run).await;
    let page = app.preferences(run, 0).await;
    let got: Vec<(&str, Option<[f64; 2]>)> =
        lines.iter().map(|l| (l.client_id.as_str(), l.mu)).collect();
    let want: Vec<(&str, Option<[f64; 2]>)> = page
        .preferences
        .iter()
        .map(|p| (p.client_id.as_str(), p.mu))
        .collect();
    assert_eq!(got, want, "the same set, order and μ as the preferences");
    assert_eq!(
        got.iter().map(|(c, _)| *c).collect::<Vec<_>>(),
        ["b", "a", "a-dup"],
        "complete ones only, in completion order; no gold, no open query"
    );

    let b = &lines[0];
    assert_eq!(
        b.left,
        serde_json::from_value(query("b", 1)["left"].clone()).unwrap()
    );
    assert_eq!(b.labels.len(), 1);
    assert_eq!(b.labels[0].labeller_id, ids["ada"]);
    assert_eq!(b.labels[0].choice, wire::Choice::Right);

    let a_line = &lines[1];
    assert_eq!(
        a_line.left,
        serde_json::from_value(a["left"].clone()).unwrap()
    );
    assert_eq!(
        a_line.right,
        serde_json::from_value(a["right"].clone()).unwrap()
    );
    assert_eq!(a_line.labels_required, 2);
    assert_eq!(a_line.mu, Some([0.75, 0.25]));
    let who: Vec<(i64, wire::Choice)> = a_line
        .labels
        .iter()
        .map(|l| (l.labeller_id, l.choice))
        .collect();
    assert_eq!(
        who,
        [
            (ids["ada"], wire::Choice::Left),
            (ids["bob"], wire::Choice::Equal)
        ]
    );
    for label in &a_line.labels {
        assert!(label.answer_seconds >= 0.0 && label.answer_seconds < 60.0);
        assert!(instant(&label.leased_at) <= instant(&label.answered_at));
        assert!(!label.excluded);
    }
    // Compared as instants: RFC 3339 strings do not sort when one has no fraction of a
    // second ("…:05Z" after "…:05.3Z").
    assert!(instant(&a_line.created_at) <= instant(&a_line.completed_at));
    // The duplicate's clips are the other way round, and so are its labels.
    let d = &lines[2];
    assert_eq!(d.left, a_line.right);
    let dup_choices: Vec<wire::Choice> = d.labels.iter().map(|l| l.choice).collect();
    assert_eq!(dup_choices, [wire::Choice::Right, wire::Choice::Equal]);
    assert_eq!(d.mu, Some([0.25, 0.75]));
}

async fn an_excluded_labeller_is_listed_but_not_counted(store: Store) {
    let app = spawn_app_on(store).await;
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
    let bob_id = labeller_ids(&app).await["bob"];
    let response = app
        .client
        .patch(app.url(&format!("/api/v1/labellers/{bob_id}")))
        .bearer_auth(ADMIN_TOKEN)
        .json(&json!({"exclude_answers": true}))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::OK);

    let lines = export(&app, run).await;
    assert_eq!(lines.len(), 1);
    assert_eq!(lines[0].mu, Some([1.0, 0.0]));
    assert_eq!(lines[0].mu, app.preferences(run, 0).await.preferences[0].mu);
    assert_eq!((lines[0].counts.left, lines[0].counts.right), (1, 0));
    let excluded: Vec<(i64, bool)> = lines[0]
        .labels
        .iter()
        .map(|l| (l.labeller_id, l.excluded))
        .collect();
    assert!(excluded.contains(&(bob_id, true)) && excluded.len() == 2);
}

async fn a_run_of_many_queries_streams_in_many_chunks(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    let n = 40;
    // Long clips: each line is several kilobytes.
    let queries = (0..n)
        .map(|i| {
            json!({"client_id": format!("q{i}"), "left": clip_marked(200, f64::from(i)),
                   "right": clip(200)})
        })
        .collect();
    app.add_queries(run, queries).await;
    let ada = app.create_labeller("ada").await;
    for _ in 0..n {
        let id = app.next_id(&ada).await.expect("a query");
        assert_eq!(
            app.answer(&ada, id, "left").await.status(),
            StatusCode::CREATED
        );
    }
    let mut response = app
        .get(&format!("/api/v1/runs/{run}/export"), Some(ADMIN_TOKEN))
        .await;
    assert_eq!(response.status(), StatusCode::OK);
    let (mut chunks, mut body) = (0, Vec::new());
    while let Some(chunk) = response.chunk().await.expect("a chunk") {
        chunks += 1;
        body.extend_from_slice(&chunk);
    }
    let text = String::from_utf8(body).expect("UTF-8");
    assert_eq!(text.lines().count(), n as usize);
    assert!(chunks > 1, "the body arrived in {chunks} chunk(s)");
}

async fn only_the_admin_exports_a_run_that_exists(store: Store) {
    let app = spawn_app_on(store).await;
    let run = app.create_run("r").await;
    let ada = app.create_labeller("ada").await;
    let path = format!("/api/v1/runs/{run}/export");
    assert_eq!(
        app.get(&path, None).await.status(),
        StatusCode::UNAUTHORIZED
    );
    assert_eq!(
        app.get(&path, Some(&ada)).await.status(),
        StatusCode::FORBIDDEN
    );
    let response = app.get("/api/v1/runs/999/export", Some(ADMIN_TOKEN)).await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    assert_eq!(error_code(response).await, "not_found");
    let response = app.get("/api/v1/runs/abc/export", Some(ADMIN_TOKEN)).await;
    assert!(response.status().is_client_error());
    assert!(!error_code(response).await.is_empty());
    // A run with nothing complete exports an empty body.
    assert!(export(&app, run).await.is_empty());
    let doc: serde_json::Value = app
        .get("/api/v1/openapi.json", None)
        .await
        .json()
        .await
        .expect("the OpenAPI document");
    let op = &doc["paths"]["/api/v1/runs/{run_id}/export"]["get"];
    assert!(
        op["responses"]["200"]["content"]["application/x-ndjson"].is_object(),
        "{op}"
    );
    assert!(doc["components"]["schemas"]["ExportedPreference"].is_object());
}

/// An RFC 3339 timestamp of the API as an instant.
fn instant(s: &str) -> time::OffsetDateTime {
    time::OffsetDateTime::parse(s, &time::format_description::well_known::Rfc3339)
        .unwrap_or_else(|e| panic!("{s:?} is not RFC 3339: {e}"))
}
