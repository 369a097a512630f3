//! Two server replicas on one PostgreSQL database (issue 21 item 2): many labellers lease and
//! answer through both at once, each request to either replica. No query is leased to more
//! labellers than it needs labels (one-label queries to exactly one), every answer is stored
//! once (a retry through the other replica is a 200), and every query completes with its
//! labels, numbered once each. And what one replica's dashboard shows includes what was just
//! done through the other (item 6).
//!
//! PostgreSQL only (a second replica on SQLite would have a lease book of its own); skipped,
//! saying so, without `RLHF_TEST_POSTGRES_URL`, failing in CI without it (`helpers`).

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::Duration;

use reqwest::StatusCode;
use serde_json::json;
use tokio::task::JoinSet;

use crate::helpers::{
    ADMIN_TOKEN, Store, TestApp, postgres_url, query, spawn_app_on, spawn_replica,
};

/// Queries posted: even ones need one label, odd ones two.
const QUERIES: usize = 60;
/// Labellers working at once.
const LABELLERS: usize = 12;

/// What one labeller did: the queries it was leased, and those it answered (201).
struct Worked {
    leased: HashSet<i64>,
    answered: Vec<i64>,
}

/// Lease and answer until nothing is left for this labeller (three 204s in a row), asking
/// replica `apps[(i + turn) % 2]` each time and retrying each stored answer through the other.
async fn label(apps: Arc<[TestApp; 2]>, token: String, first: usize) -> Worked {
    let mut worked = Worked {
        leased: HashSet::new(),
        answered: Vec::new(),
    };
    let mut turn = first;
    let mut idle = 0;
    while idle < 3 {
        let app = &apps[turn % 2];
        let other = &apps[(turn + 1) % 2];
        turn += 1;
        let Some(id) = app.next_id(&token).await else {
            idle += 1;
            tokio::time::sleep(Duration::from_millis(30)).await;
            continue;
        };
        idle = 0;
        worked.leased.insert(id);
        // Asked again through the other replica: the same lease back.
        assert_eq!(other.next_id(&token).await, Some(id), "a held lease");
        let choice = if id % 3 == 0 { "right" } else { "left" };
        let response = app.answer(&token, id, choice).await;
        assert_eq!(response.status(), StatusCode::CREATED, "answer {id}");
        worked.answered.push(id);
        let retried = other.answer(&token, id, choice).await;
        assert_eq!(retried.status(), StatusCode::OK, "retry of {id}");
    }
    worked
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_replicas_never_lease_a_slot_twice_and_store_every_answer_once() {
    if postgres_url().is_none() {
        return;
    }
    let a = spawn_app_on(Store::Postgres).await;
    let b = spawn_replica(&a).await;
    let run = a.create_run("r").await;
    let ids = b
        .add_queries(
            run,
            (0..QUERIES)
                .map(|i| query(&format!("q{i}"), if i % 2 == 0 { 1 } else { 2 }))
                .collect(),
        )
        .await;
    let required: HashMap<i64, usize> = ids
        .iter()
        .enumerate()
        .map(|(i, &id)| (id, if i % 2 == 0 { 1 } else { 2 }))
        .collect();
    let mut tokens = Vec::new();
    for i in 0..LABELLERS {
        let app = if i % 2 == 0 { &a } else { &b };
        tokens.push(app.create_labeller(&format!("l{i}")).await);
    }
    let apps = Arc::new([a, b]);
    let mut tasks = JoinSet::new();
    for (i, token) in tokens.into_iter().enumerate() {
        tasks.spawn(label(apps.clone(), token, i));
    }
    let worked = tasks.join_all().await;

    // Leases: no query went to more labellers than it needs (no lease expired: 120 s).
    let mut leased_to: HashMap<i64, usize> = HashMap::new();
    let mut answers = 0;
    for w in &worked {
        for id in &w.leased {
            *leased_to.entry(*id).or_default() += 1;
        }
        let unique: HashSet<&i64> = w.answered.iter().collect();
        assert_eq!(unique.len(), w.answered.len(), "a labeller answered twice");
        answers += w.answered.len();
    }
    for (id, n) in &leased_to {
        assert!(
            *n <= required[id],
            "query {id} leased to {n} labellers, needs {}",
            required[id]
        );
    }
    let slots: usize = required.values().sum();
    assert_eq!(answers, slots, "every slot answered once");

    // The store: one label per acknowledged answer, every query complete, numbered once.
    let [a, _b] = &*apps;
    assert_eq!(a.count("labels").await, slots as i64);
    assert_eq!(a.count("leases").await, 0);
    let pool = a.pg().await;
    let per_query: Vec<(i64, i64, i64, Option<i64>)> = sqlx::query_as(
        "SELECT q.id, q.labels_required,
                (SELECT COUNT(*) FROM labels l WHERE l.query_id = q.id), q.completed_seq
         FROM queries q",
    )
    .fetch_all(&pool)
    .await
    .expect("queries");
    pool.close().await;
    for (id, k, labels, seq) in &per_query {
        assert_eq!(labels, k, "query {id}'s labels");
        assert!(seq.is_some(), "query {id} complete");
    }
    let seqs: HashSet<Option<i64>> = per_query.iter().map(|row| row.3).collect();
    assert_eq!(seqs.len(), QUERIES, "completion numbers distinct");

    // The trainer's poll, through either replica, sees each preference once.
    for app in apps.iter() {
        let page = app.preferences(run, 0).await;
        let polled: HashSet<i64> = page.preferences.iter().map(|p| p.query_id).collect();
        assert_eq!(page.preferences.len(), QUERIES);
        assert_eq!(polled, ids.iter().copied().collect());
        let listed = app.runs().await;
        assert_eq!(listed[0].counts.complete, QUERIES as u64);
        assert_eq!(listed[0].counts.leased, 0);
    }
}

/// What replica `app` says about `run`: the run list's counts and the stats' labellers.
async fn dashboard(app: &TestApp, run: i64) -> (wire::QueryCounts, Vec<(String, u64)>) {
    let listed = app.runs().await;
    let counts = listed.iter().find(|r| r.id == run).expect("the run").counts;
    let response = app
        .get(&format!("/api/v1/runs/{run}/stats"), Some(ADMIN_TOKEN))
        .await;
    assert_eq!(response.status(), StatusCode::OK);
    let stats: wire::RunStats = response.json().await.expect("stats");
    let answers = stats
        .labellers
        .iter()
        .map(|l| (l.name.clone(), l.answers))
        .collect();
    (counts, answers)
}

/// How many points of `reward/spearman` replica `app` serves for `run`.
async fn spearman_points(app: &TestApp, run: i64) -> usize {
    let response = app
        .get(
            &format!("/api/v1/runs/{run}/metrics?names=reward/spearman"),
            None,
        )
        .await;
    assert_eq!(response.status(), StatusCode::OK);
    let series: wire::MetricSeries = response.json().await.expect("series");
    series.series.get("reward/spearman").map_or(0, Vec::len)
}

/// Item 6: the dashboard's figures served by one replica include what was just done through
/// the other — the run list and the stats are read from the store on each request, and the
/// metric series a replica keeps (`series_cache`) are at most `FRESH_FOR` (one second) old
/// for points posted through another replica.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_answer_through_one_replica_shows_on_the_others_dashboard_at_once() {
    if postgres_url().is_none() {
        return;
    }
    let a = spawn_app_on(Store::Postgres).await;
    let b = spawn_replica(&a).await;
    let run = a.create_run("fresh").await;
    a.add_queries(run, vec![query("q0", 1), query("q1", 1)])
        .await;
    let token = a.create_labeller("ann").await;
    let (before, answers) = dashboard(&b, run).await;
    assert_eq!((before.pending, before.complete), (2, 0));
    assert!(answers.iter().all(|(_, n)| *n == 0), "{answers:?}");

    let id = a.next_id(&token).await.expect("a query");
    assert_eq!(dashboard(&b, run).await.0.leased, 1, "a lease through A");
    let response = a.answer(&token, id, "left").await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let (after, answers) = dashboard(&b, run).await;
    assert_eq!((after.pending, after.leased, after.complete), (1, 0, 1));
    assert_eq!(answers, vec![("ann".to_string(), 1)]);

    // Metric points posted through A, read through B, which had kept the series: shown once
    // B's kept answer is FRESH_FOR old.
    let path = format!("/api/v1/runs/{run}/metrics");
    let point = |step: u64| json!({"points": [{"step": step, "values": {"reward/spearman": 0.5}}]});
    let posted = a.post(&path, Some(ADMIN_TOKEN), &point(1)).await;
    assert_eq!(posted.status(), StatusCode::CREATED);
    assert_eq!(spearman_points(&b, run).await, 1);
    let posted = a.post(&path, Some(ADMIN_TOKEN), &point(2)).await;
    assert_eq!(posted.status(), StatusCode::CREATED);
    tokio::time::sleep(server::series_cache::FRESH_FOR + Duration::from_millis(50)).await;
    assert_eq!(
        spearman_points(&b, run).await,
        2,
        "a point posted through A, read through B"
    );
}
