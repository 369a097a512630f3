//! Two `server` replicas on one PostgreSQL schema behind Debian's `haproxy` (issue 21, item 3):
//! a `trainer train --server` on Pendulum-v1 and two `label-bot`s talk to the balancer's
//! address only. Once a share of the run's labels is in, one replica is killed (SIGKILL); the
//! other carries the run alone until some more are in, then the killed one is started again on
//! its port and the balancer takes it back. At the end, from the database:
//!
//! - every answer a bot was acknowledged is stored, once: each labeller's labels are what its
//!   bot counted as acknowledged (a 201, or a 200 for its retry of one already stored);
//! - no query was leased to two labellers at once: the run's queries need one label each, so
//!   two labellers holding one would give it two labels, or the second answer a 409 (which the
//!   bots count as refused) — every query has exactly its one label (a duplicate pair none of
//!   its own) and no bot was refused;
//! - the run completes with all its labels: the trainer, which asks its whole budget before
//!   PPO starts and waits for every answer, exits 0 having been given an answer to each; every
//!   query is complete and no lease is left.
//!
//! And from the balancer's statistics, that the kill was felt and the restart undone: the
//! killed replica had served answers before, the balancer saw it go down, and it served again
//! after it came back.
//!
//! The balancer's configuration ([`haproxy_config`], the one docs/SERVER.md shows) checks
//! `/readyz` every 200 ms and retries a request that could not be sent, or got nothing back,
//! on the other replica — except those that are not safe to replay (creating a run, a
//! labeller or a token).
//!
//! Needs the cluster `RLHF_TEST_POSTGRES_URL` names (`eval "$(bash
//! scripts/start_postgres.sh)"`) and `haproxy` (`apt-get install haproxy`); skipped, saying
//! so, without either, except in CI (`CI=true`), where it fails. scripts/test.sh provides both.

mod support;

use anyhow::{Context, Result, bail};
use reqwest::blocking::Client;
use sqlx::PgPool;
use std::collections::{HashMap, HashSet};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use support::{
    ADMIN, BotReport, Proc, admin_get, bin, free_port, new_labeller, run_id, wait_ready,
};

/// The trainer's budget: queries asked, each needing one label.
const BUDGET: u64 = 200;
/// The replica is killed once this many queries are complete...
const KILL_AT: u64 = 60;
/// ... and started again once this many are (and the balancer has seen it down).
const RESTART_AT: u64 = 110;

/// A prerequisite the test cannot run without: `None` after saying the test is skipped, or a
/// failure in CI (`CI=true`), which provides them.
fn required<T>(found: Option<T>, missing: &str, how: &str) -> Option<T> {
    if found.is_none() {
        if std::env::var("CI").is_ok_and(|ci| ci == "true") {
            panic!("{missing}, and CI runs this test: {how}");
        }
        eprintln!("skipped: {missing} ({how})");
    }
    found
}

/// `haproxy` on the PATH, or where Debian's package puts it (/usr/sbin, which a user's PATH
/// may not hold).
fn find_haproxy() -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain([PathBuf::from("/usr/sbin")])
        .map(|dir| dir.join("haproxy"))
        .find(|candidate| candidate.is_file())
}

/// A schema of its own on the test cluster, and the URL whose connections work in it.
struct Schema {
    admin_url: String,
    name: String,
    url: String,
}

impl Schema {
    async fn create(admin_url: &str) -> Result<Schema> {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)?
            .subsec_nanos();
        let name = format!("rlhf_e2e_{}_{nanos}", std::process::id());
        let admin = PgPool::connect(admin_url)
            .await
            .with_context(|| format!("connecting to {admin_url}"))?;
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE SCHEMA {name}")))
            .execute(&admin)
            .await?;
        admin.close().await;
        let separator = if admin_url.contains('?') { '&' } else { '?' };
        Ok(Schema {
            url: format!("{admin_url}{separator}options=-csearch_path%3D{name}"),
            admin_url: admin_url.to_owned(),
            name,
        })
    }

    async fn drop(self) -> Result<()> {
        let admin = PgPool::connect(&self.admin_url).await?;
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!(
            "DROP SCHEMA {} CASCADE",
            self.name
        )))
        .execute(&admin)
        .await?;
        admin.close().await;
        Ok(())
    }
}

/// The balancer: a frontend on `port` with `replicas` behind it (servers `r0`, `r1`), and its
/// statistics as CSV at `http://127.0.0.1:{stats}/stats;csv`.
fn haproxy_config(port: u16, stats: u16, replicas: [u16; 2]) -> String {
    let [r0, r1] = replicas;
    format!(
        "\
global
    maxconn 256

defaults
    mode http
    timeout connect 500ms
    timeout client 30s
    timeout server 30s
    timeout check 1s
    # A request that could not be sent, or got no response at all, is sent again, each time to
    # the other replica: the API's writes are idempotent (an answer, a query by client_id,
    # a metric by step) but for those excepted below.
    retries 3
    option redispatch 1
    retry-on conn-failure empty-response

frontend labelling
    bind 127.0.0.1:{port}
    default_backend replicas

backend replicas
    balance roundrobin
    option httpchk
    http-check send meth GET uri /readyz
    http-check expect status 200
    # Not replayed once sent: a second run, labeller or token would be made.
    http-request disable-l7-retry if METH_POST {{ path /api/v1/runs /api/v1/labellers }}
    http-request disable-l7-retry if METH_POST {{ path_end /token }}
    default-server check inter 200ms fall 2 rise 2
    server r0 127.0.0.1:{r0}
    server r1 127.0.0.1:{r1}

listen stats
    bind 127.0.0.1:{stats}
    stats enable
    stats uri /stats
"
    )
}

/// haproxy's statistics: each row (`proxy/server`) as its columns by name.
struct BalancerStats(HashMap<String, HashMap<String, String>>);

impl BalancerStats {
    fn read(client: &Client, stats_url: &str) -> Result<BalancerStats> {
        let text = client.get(stats_url).send()?.error_for_status()?.text()?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines
            .next()
            .and_then(|h| h.strip_prefix("# "))
            .context("haproxy's CSV header")?
            .split(',')
            .collect();
        let mut rows = HashMap::new();
        for line in lines.filter(|l| !l.is_empty()) {
            let row: HashMap<String, String> = header
                .iter()
                .zip(line.split(','))
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect();
            rows.insert(format!("{}/{}", row["pxname"], row["svname"]), row);
        }
        Ok(BalancerStats(rows))
    }

    fn text(&self, row: &str, column: &str) -> &str {
        self.0
            .get(row)
            .and_then(|r| r.get(column))
            .map_or("", String::as_str)
    }

    fn count(&self, row: &str, column: &str) -> u64 {
        self.text(row, column).parse().unwrap_or(0)
    }

    /// A replica's answered requests (2xx responses it sent through the balancer).
    fn served(&self, server: &str) -> u64 {
        self.count(&format!("replicas/{server}"), "hrsp_2xx")
    }

    fn is_up(&self, server: &str) -> bool {
        self.text(&format!("replicas/{server}"), "status")
            .starts_with("UP")
    }
}

/// Polls the balancer's statistics until `ok` holds of them.
fn wait_balancer(
    client: &Client,
    stats_url: &str,
    what: &str,
    ok: impl Fn(&BalancerStats) -> bool,
) -> Result<BalancerStats> {
    let t = Instant::now();
    loop {
        let stats = BalancerStats::read(client, stats_url)?;
        if ok(&stats) {
            return Ok(stats);
        }
        if t.elapsed() > Duration::from_secs(30) {
            bail!("the balancer never saw {what}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Polls the run's stats (through the balancer) until `n` of its queries are complete.
fn wait_complete(client: &Client, url: &str, run: i64, n: u64, trainer: &mut Proc) -> Result<u64> {
    let t = Instant::now();
    loop {
        let stats: wire::RunStats = admin_get(client, &format!("{url}/api/v1/runs/{run}/stats"))?;
        let done = stats.counts.complete + stats.counts.discarded;
        if done >= n {
            return Ok(done);
        }
        if trainer.0.try_wait()?.is_some() {
            bail!("the trainer ended with {done} queries complete, before {n}");
        }
        if t.elapsed() > Duration::from_secs(180) {
            bail!("labelling stalled at {done} complete queries");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// What the store holds of the run at the end.
struct Stored {
    /// Labels by labeller id.
    labels_by_labeller: HashMap<i64, u64>,
    /// (query id, labels required, labels, complete, a duplicate) of each of the run's queries.
    queries: Vec<(i64, i64, i64, bool, bool)>,
    leases: i64,
    status: String,
}

async fn stored(url: &str, run: i64) -> Result<Stored> {
    let pool = PgPool::connect(url).await?;
    let by_labeller: Vec<(i64, i64)> = sqlx::query_as(
        "SELECT l.labeller_id, COUNT(*) FROM labels l JOIN queries q ON q.id = l.query_id
         WHERE q.run_id = $1 GROUP BY l.labeller_id",
    )
    .bind(run)
    .fetch_all(&pool)
    .await?;
    let queries = sqlx::query_as(
        "SELECT q.id, q.labels_required,
                (SELECT COUNT(*) FROM labels l WHERE l.query_id = q.id),
                q.completed_seq IS NOT NULL, q.duplicate_of IS NOT NULL
         FROM queries q WHERE q.run_id = $1 ORDER BY q.id",
    )
    .bind(run)
    .fetch_all(&pool)
    .await?;
    let leases = sqlx::query_scalar("SELECT COUNT(*) FROM leases")
        .fetch_one(&pool)
        .await?;
    let status = sqlx::query_scalar("SELECT status FROM runs WHERE id = $1")
        .bind(run)
        .fetch_one(&pool)
        .await?;
    pool.close().await;
    Ok(Stored {
        labels_by_labeller: by_labeller
            .into_iter()
            .map(|(id, n)| (id, n as u64))
            .collect(),
        queries,
        leases,
        status,
    })
}

fn start_trainer(url: &str, out: &Path) -> Result<Proc> {
    let child = Command::new(bin("trainer"))
        .args(["train", "--env", "Pendulum-v1", "--reward", "learned"])
        .args([
            "--server",
            url,
            "--admin-token",
            ADMIN,
            "--poll-seconds",
            "0.05",
        ])
        // One label per query: a query leased to two labellers at once would show (above).
        .args([
            "--labels-required",
            "1",
            "--max-queries",
            &BUDGET.to_string(),
        ])
        // Every query asked before PPO starts, which waits for all their answers: the trainer
        // polls for them through the kill and the restart, and has them all when it ends.
        .args(["--initial-queries", &BUDGET.to_string()])
        .args([
            "--initial-updates",
            "20",
            "--total-steps",
            "2048",
            "--seed",
            "3",
        ])
        .args(["--eval-every", "0", "--final-eval-episodes", "2"])
        .args(["--checkpoint-every", "0", "--out"])
        .arg(out)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()?;
    Ok(Proc(child, "trainer"))
}

#[test]
fn a_replica_killed_behind_haproxy_loses_no_answer_and_leases_no_query_twice() -> Result<()> {
    let Some(cluster) = required(
        std::env::var("RLHF_TEST_POSTGRES_URL")
            .ok()
            .filter(|u| !u.is_empty()),
        "RLHF_TEST_POSTGRES_URL is not set",
        "eval \"$(bash scripts/start_postgres.sh)\" starts a cluster for it",
    ) else {
        return Ok(());
    };
    let Some(haproxy) = required(
        find_haproxy(),
        "haproxy is not installed",
        "apt-get install haproxy; scripts/test.sh installs it",
    ) else {
        return Ok(());
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let schema = rt.block_on(Schema::create(&cluster))?;
    let dir = tempfile::tempdir()?;
    let client = Client::builder().timeout(Duration::from_secs(10)).build()?;

    // Two replicas on the one schema (each applies the migrations it lacks, under a lock).
    let ports = [free_port(), free_port()];
    let mut replicas = ports.map(|port| support::start_server(&schema.url, port, 30));
    for port in ports {
        wait_ready(&client, &format!("http://127.0.0.1:{port}"))?;
    }
    let (port, stats_port) = (free_port(), free_port());
    let config = dir.path().join("haproxy.cfg");
    std::fs::write(&config, haproxy_config(port, stats_port, ports))?;
    let _balancer = Proc(
        Command::new(&haproxy)
            .arg("-db") // in the foreground, as a child of this test
            .arg("-f")
            .arg(&config)
            .stdout(Stdio::null())
            .spawn()
            .context("starting haproxy")?,
        "haproxy",
    );
    let url = format!("http://127.0.0.1:{port}");
    let stats_url = format!("http://127.0.0.1:{stats_port}/stats;csv");
    wait_ready(&client, &url)?;
    wait_balancer(&client, &stats_url, "both replicas up", |s| {
        s.is_up("r0") && s.is_up("r1")
    })?;

    let labellers: Vec<wire::CreatedLabeller> = (1..=2)
        .map(|i| new_labeller(&client, &url, &format!("bot-{i}")))
        .collect::<Result<_>>()?;
    let mut bots: Vec<Proc> = labellers
        .iter()
        .zip(1..)
        .map(|(l, seed)| support::start_bot(&url, &l.token, seed, 10))
        .collect::<Result<_>>()?;
    let out = dir.path().join("run");
    let started = Instant::now();
    let mut trainer = start_trainer(&url, &out)?;
    let run = run_id(&out)?;

    // A share of the labels in: kill r0 in the middle of its work.
    let before_kill = wait_complete(&client, &url, run, KILL_AT, &mut trainer)?;
    let served_before = BalancerStats::read(&client, &stats_url)?.served("r0");
    replicas[0].kill()?;
    let down = wait_balancer(&client, &stats_url, "r0 down", |s| !s.is_up("r0"))?;
    // r1 alone carries the run for a while, then r0 comes back on its port.
    let alone = wait_complete(&client, &url, run, RESTART_AT, &mut trainer)?;
    replicas[0] = support::start_server(&schema.url, ports[0], 30);
    let back = wait_balancer(&client, &stats_url, "r0 up again", |s| s.is_up("r0"))?;

    let status = trainer.wait_exit(Duration::from_secs(300))?;
    let ran = started.elapsed();
    assert!(status.success(), "the trainer failed: {status}");
    let reports: Vec<BotReport> = bots.iter_mut().map(BotReport::of).collect::<Result<_>>()?;
    let end = BalancerStats::read(&client, &stats_url)?;
    let stored = rt.block_on(stored(&schema.url, run))?;
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;

    eprintln!(
        "the trainer's run {:.1?}; complete at the kill {before_kill}, at the restart {alone}; \
         {} duplicates; bots acknowledged {:?}, refused {:?}; r0 served {served_before} before \
         the kill, {} in all; r1 {}; the balancer retried {} connections, redispatched {} \
         requests, answered {} with a 5xx",
        ran,
        stored.queries.iter().filter(|q| q.4).count(),
        reports.iter().map(|r| r.answered).collect::<Vec<_>>(),
        reports.iter().map(|r| r.refused).collect::<Vec<_>>(),
        end.served("r0"),
        end.served("r1"),
        end.count("replicas/BACKEND", "wretr"),
        end.count("replicas/BACKEND", "wredis"),
        end.count("labelling/FRONTEND", "hrsp_5xx"),
    );

    // The kill was felt: r0 was serving, went down, and served again once back.
    assert!(served_before > 0, "r0 served nothing before it was killed");
    assert!(down.count("replicas/r0", "chkdown") >= 1);
    assert!(
        end.served("r0") > back.served("r0"),
        "r0 served nothing after its restart"
    );

    // Every acknowledged answer stored, once: each labeller's labels are its bot's count.
    for (labeller, report) in labellers.iter().zip(&reports) {
        assert_eq!(
            stored.labels_by_labeller.get(&labeller.id).copied(),
            Some(report.answered),
            "labels stored for {} vs answers its bot was acknowledged",
            labeller.name
        );
    }
    // A pair the trainer happened to post twice is a duplicate (docs/SERVER.md, "Accidental
    // duplicates"): it completes with its original's labels and has none of its own.
    let duplicates = stored.queries.iter().filter(|q| q.4).count() as u64;
    let acknowledged: u64 = reports.iter().map(|r| r.answered).sum();
    assert_eq!(acknowledged, BUDGET - duplicates, "answers acknowledged");

    // No query leased to two labellers at once: one label each, and no answer refused.
    for &(id, required, labels, complete, duplicate) in &stored.queries {
        let wanted = if duplicate { 0 } else { required };
        assert_eq!(
            labels, wanted,
            "query {id}: {labels} labels, {required} required (a duplicate: {duplicate})"
        );
        assert!(complete, "query {id} is not complete");
    }
    assert!(
        reports.iter().all(|r| r.refused == 0),
        "answers refused: {reports:?}"
    );

    // The run complete with all its labels: its budget asked, each answered, and used.
    assert_eq!(stored.queries.len() as u64, BUDGET, "queries on the server");
    assert_eq!(stored.leases, 0, "leases left");
    assert_eq!(stored.status, "finished");
    let queries = &summary["queries"];
    assert_eq!(queries["asked"].as_u64(), Some(BUDGET), "{summary}");
    let used =
        queries["labelled"].as_u64().unwrap_or(0) + queries["discarded"].as_u64().unwrap_or(0);
    assert_eq!(used, BUDGET, "answers the trainer received: {summary}");
    let mut ids = HashSet::new();
    for line in std::io::BufReader::new(std::fs::File::open(out.join("preferences.jsonl"))?).lines()
    {
        let rec: serde_json::Value = serde_json::from_str(&line?)?;
        assert!(ids.insert(rec["id"].as_u64().context("id")?), "{rec} twice");
    }
    assert_eq!(ids.len() as u64, BUDGET, "preferences.jsonl");

    drop(replicas);
    rt.block_on(schema.drop())?;
    Ok(())
}

/// docs/SERVER.md ("Replicas behind a balancer") shows the configuration this test runs, on
/// the ports it names.
#[test]
fn the_documented_haproxy_config_is_the_tested_one() -> Result<()> {
    let docs =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/SERVER.md"))?;
    let documented = haproxy_config(8080, 8404, [8091, 8092]);
    assert!(
        docs.contains(&format!("```\n{documented}```\n")),
        "docs/SERVER.md should show, as a block of its own:\n{documented}"
    );
    Ok(())
}
