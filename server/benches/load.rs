//! Load benchmark: a crowd of labellers against the real server on loopback.
//!
//! Starts the application on 127.0.0.1:0 with a fresh SQLite file, creates a run, N labellers
//! and enough queries, then runs N concurrent labeller tasks (reqwest, keep-alive), each
//! looping `GET /api/v1/queries/next` → `POST /api/v1/queries/{id}/answer` until the queries
//! run out or the time is up. Prints answers/s and p50/p99 latencies, then stops the server
//! and checks in the database that every answer that got a 201 is stored exactly once and
//! that no query holds more labels than it needs. Between the set-up and the crowd, the
//! set-up's WAL is checkpointed (see [`settle`]; `--no-settle` skips it).
//!
//! With `--database-url postgres://…` the store is a schema of its own in that database
//! (`load_` and random hex, made for the run and dropped after the check, so runs never see
//! each other's rows; it must be a database the URL's user may create schemas in), and
//! `--replicas N` starts N applications on it, each on its own port and runtime (threads
//! `server-1` … `server-N`), the labellers spread over them round-robin (labeller i asks
//! replica i mod N for every request): leases and answers are then decided in PostgreSQL
//! (`server/src/leasing/postgres.rs`), as behind a load balancer. The set-up, the trainer's
//! posts and the readers go to replica 1 (the readers round-robin too). SQLite is served by
//! one process (its lease book is in memory), so there `--replicas` must be 1. On
//! PostgreSQL "settled" is a `VACUUM ANALYZE` of the set-up's tables, there is no WAL file
//! to sample, and the `cpu:` lines add the cluster's processes when it runs on this machine.
//!
//! ```text
//! cargo bench -p server --bench load                       # 200 labellers, unpaced
//! cargo bench -p server --bench load -- --rate 5000        # paced to 5000 answers/s in all
//! cargo bench -p server --bench load -- --synchronous full # fsync every commit
//! cargo bench -p server --bench load -- --rate 5000 --timeline  # and p99 per second
//! cargo bench -p server --bench load -- --rate 5000 --no-settle # crowd right after set-up
//! # a backlog that needs 3 labels a query, one labeller far ahead of the others:
//! cargo bench -p server --bench load -- --queries 100000 --labels-required 3 \
//!     --fast-labellers 1 --rate 1000 --seconds 30
//! # one paced labeller while 8 anonymous connections load the public index page:
//! cargo bench -p server --bench load -- --queries 40000 --labellers 1 --rate 100 \
//!     --index-readers 8
//! # PostgreSQL (a throwaway cluster: eval "$(bash scripts/start_postgres.sh)"), two replicas:
//! cargo bench -p server --bench load -- --database-url "$RLHF_TEST_POSTGRES_URL" \
//!     --replicas 2 --rate 2000
//! ```
//!
//! With `--index-readers` or `--metrics-readers`, that many anonymous connections ask for
//! `GET /` or a run's metrics (`--metric-steps` steps of the dashboard's four series, posted
//! at set-up; each reader asks for one whole series) as fast as they are answered while the
//! crowd labels; the bench prints their requests/s and latencies beside the labellers'.
//!
//! `GET next` p99 is also printed for the first and the last 10% of the crowd phase, for the
//! `--fast-labellers` (unpaced) and for the rest: a lease pick whose cost grows with what a
//! labeller has already answered shows as a last 10% slower than the first.
//!
//! The server runs on a runtime of its own (threads named `server`, as if it were another
//! process on the same cores) and the crowd on another (`client`); at the end the bench
//! prints the CPU time each side used during the crowd phase, per answer, from
//! `/proc/self/task/*/stat`: which of the two is the bottleneck on a shared machine.
//!
//! Unpaced, each labeller sends its next request as soon as the last one returns, so by
//! Little's law the latency is (labellers in flight) / (requests/s): 200 labellers at 10,000
//! requests/s wait 20 ms each whatever the server does. The paced mode offers a fixed load
//! instead and measures the latency at that load, which is what a crowd of people (or bots
//! that think) produces.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, ensure};
use clap::{CommandFactory, Parser};
use reqwest::StatusCode;
use server::config::Settings;
use server::db::{Backend, DatabaseSettings, Synchronous, redacted};
use server::startup::Application;
use sqlx::PgPool;
use tokio::sync::{Barrier, oneshot};
use wire::{Choice, Clip, NewQueries, NewQuery};

const MIB: f64 = 1024.0 * 1024.0;
const ADMIN_TOKEN: &str = "adm_load-benchmark-admin-token-0123456789";

#[derive(Debug, Parser)]
#[command(
    name = "load",
    about = "Load benchmark of the labelling server (loopback only)"
)]
struct Args {
    /// Concurrent labeller tasks, each with its own token and connection.
    #[arg(long, default_value_t = 200)]
    labellers: usize,
    /// Queries posted before the crowd starts (each answered at most once).
    #[arg(long, default_value_t = 80_000)]
    queries: usize,
    /// The crowd stops after this many seconds even if queries remain.
    #[arg(long, default_value_t = 10)]
    seconds: u64,
    /// Total answers per second to offer, spread over the labellers; 0 = as fast as possible.
    #[arg(long, default_value_t = 0.0)]
    rate: f64,
    /// Labels each query needs (from that many different labellers).
    #[arg(long, default_value_t = 1)]
    labels_required: u8,
    /// The first this many labellers ignore `--rate` and go as fast as they can: with fewer
    /// of them than `--labels-required`, the queries they answered wait for the slower rest,
    /// so each one's answered-but-open queries pile up in the lease order.
    #[arg(long, default_value_t = 0)]
    fast_labellers: usize,
    /// Steps per clip (Pendulum-v1: 3 observation values, 1 action value per step).
    #[arg(long, default_value_t = 25)]
    steps: usize,
    #[arg(long, value_enum, default_value = "normal")]
    synchronous: Synchronous,
    /// Worker threads of the server's runtime.
    #[arg(long, default_value_t = 2)]
    server_threads: usize,
    /// Parse only `query_id` of each leased query (the clips are skipped, not decoded): how
    /// much of the crowd's CPU goes to decoding ~150 numbers per clip.
    #[arg(long)]
    skip_clips: bool,
    /// While the crowd labels, post 100 more queries every this many ms (0 = never), as a
    /// trainer would, and report how long each post took: those writes take turns with the
    /// writer thread for SQLite's lock.
    #[arg(long, default_value_t = 0)]
    post_every_ms: u64,
    /// Worker threads of the crowd's runtime.
    #[arg(long, default_value_t = 2)]
    client_threads: usize,
    /// Also print answers and `GET next` p99 for every second of the crowd phase: whether the
    /// tail is spread out or comes from a few stalls (start-up, checkpoints, other processes).
    #[arg(long)]
    timeline: bool,
    /// Start the crowd right after the set-up, with its WAL (~650 MB of posted clips for
    /// 80,000 queries) still to be copied by the server's checkpointer.
    #[arg(long)]
    no_settle: bool,
    /// Anonymous connections asking for the index page `GET /` as fast as they are answered
    /// while the crowd labels (the public page with every run's counts).
    #[arg(long, default_value_t = 0)]
    index_readers: usize,
    /// Anonymous connections asking for a whole metric series of the run as fast as they are
    /// answered while the crowd labels (what the index page's script loads first).
    #[arg(long, default_value_t = 0)]
    metrics_readers: usize,
    /// Steps of the index page's four metrics posted for the run at set-up.
    #[arg(long, default_value_t = 0)]
    metric_steps: u64,
    /// Serve from a fresh schema in this PostgreSQL database (`postgres://…`) instead of a
    /// fresh SQLite file; the schema is dropped after the check.
    #[arg(long)]
    database_url: Option<String>,
    /// Server applications on the one store, each on its own port and runtime; labeller i
    /// talks to replica i mod N. More than one needs `--database-url postgres://…`.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    replicas: u16,
    /// Keep the run's PostgreSQL schema after the check (to look at its plans, say).
    #[arg(long)]
    keep_schema: bool,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

/// One labeller task's record.
#[derive(Default)]
struct TaskLog {
    labeller_id: i64,
    /// (query id, choice) of every 201.
    accepted: Vec<(i64, Choice)>,
    next_latency: Vec<Duration>,
    answer_latency: Vec<Duration>,
    /// When each `GET next` was sent, since the crowd started (for `--timeline`).
    next_sent: Vec<Duration>,
    errors: usize,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let postgres = match args.database_url.as_deref().map(Backend::parse) {
        None => None,
        Some(Ok(Backend::Postgres(url))) => Some(url),
        Some(_) => Args::command()
            .error(
                clap::error::ErrorKind::ValueValidation,
                "--database-url: give a postgres://… URL (without it the store is a fresh \
                 SQLite file)",
            )
            .exit(),
    };
    if postgres.is_none() && args.replicas > 1 {
        Args::command()
            .error(
                clap::error::ErrorKind::ArgumentConflict,
                format!(
                    "--replicas {}: SQLite is served by one process (its lease book is in \
                     memory); more replicas need --database-url postgres://…",
                    args.replicas
                ),
            )
            .exit();
    }
    // The server binary's logging, to a sink: its spans cost what they cost in production.
    server::telemetry::init(server::telemetry::SERVER_FILTER, std::io::sink, false);
    let servers = (1..=args.replicas)
        .map(|i| {
            tokio::runtime::Builder::new_multi_thread()
                .worker_threads(args.server_threads)
                .thread_name(if args.replicas == 1 {
                    "server".to_owned()
                } else {
                    format!("server-{i}")
                })
                .enable_all()
                .build()
                .with_context(|| format!("building replica {i}'s runtime"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let client = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(args.client_threads)
        .thread_name("client")
        .enable_all()
        .build()
        .context("building the crowd's runtime")?;
    let handles = servers.iter().map(|rt| rt.handle().clone()).collect();
    client.block_on(async {
        let store = match postgres {
            Some(url) => Store::postgres(&url).await?,
            None => Store::sqlite()?,
        };
        let keep = args.keep_schema;
        let outcome = run(args, &store, handles).await;
        store.clean_up(outcome.is_ok() && !keep).await;
        outcome
    })
}

/// The bench's store: a SQLite file in a temporary folder, or a schema of its own in a
/// PostgreSQL database.
enum Store {
    Sqlite {
        dir: tempfile::TempDir,
        url: String,
    },
    Postgres {
        /// The database's URL, as given.
        admin_url: String,
        schema: String,
        /// `admin_url` with `options=-csearch_path=SCHEMA`: the server's connections work in it.
        url: String,
    },
}

impl Store {
    fn sqlite() -> anyhow::Result<Store> {
        let dir = tempfile::tempdir()?;
        let url = format!("sqlite://{}", dir.path().join("load.db").display());
        Ok(Store::Sqlite { dir, url })
    }

    /// A new schema `load_…` in the database `admin_url` names.
    async fn postgres(admin_url: &str) -> anyhow::Result<Store> {
        ensure!(
            !admin_url.contains("options="),
            "--database-url: the bench sets the connections' options itself (a search_path \
             to its schema); give the URL without options="
        );
        let schema = format!(
            "load_{:016x}",
            getrandom::u64().map_err(anyhow::Error::msg)?
        );
        let admin = PgPool::connect(admin_url)
            .await
            .with_context(|| format!("connecting to {}", redacted(admin_url)))?;
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE SCHEMA {schema}")))
            .execute(&admin)
            .await
            .context("creating the run's schema")?;
        admin.close().await;
        let separator = if admin_url.contains('?') { '&' } else { '?' };
        let url = format!("{admin_url}{separator}options=-csearch_path%3D{schema}");
        Ok(Store::Postgres {
            admin_url: admin_url.to_owned(),
            schema,
            url,
        })
    }

    /// The URL the server opens.
    fn url(&self) -> &str {
        match self {
            Store::Sqlite { url, .. } | Store::Postgres { url, .. } => url,
        }
    }

    /// The SQLite file, if this is one.
    fn sqlite_file(&self) -> Option<std::path::PathBuf> {
        match self {
            Store::Sqlite { dir, .. } => Some(dir.path().join("load.db")),
            Store::Postgres { .. } => None,
        }
    }

    /// Drop a PostgreSQL run's schema, or (`drop` false: after a failed run, or with
    /// `--keep-schema`) say that it was kept. A SQLite file's temporary folder goes when the
    /// store drops.
    async fn clean_up(&self, drop: bool) {
        let Store::Postgres {
            admin_url, schema, ..
        } = self
        else {
            return;
        };
        if !drop {
            println!("the run's PostgreSQL schema {schema} is kept");
            return;
        }
        let dropped = async {
            let admin = PgPool::connect(admin_url).await?;
            sqlx::raw_sql(sqlx::AssertSqlSafe(format!("DROP SCHEMA {schema} CASCADE")))
                .execute(&admin)
                .await?;
            admin.close().await;
            anyhow::Ok(())
        };
        if let Err(err) = dropped.await {
            println!("could not drop the run's PostgreSQL schema {schema}: {err:#}");
        }
    }
}

async fn run(
    args: Args,
    store: &Store,
    server_runtimes: Vec<tokio::runtime::Handle>,
) -> anyhow::Result<()> {
    let settings = Settings {
        bind: "127.0.0.1:0".parse()?,
        database: DatabaseSettings {
            url: store.url().to_owned(),
            synchronous: args.synchronous,
            readers: 4,
        },
        lease: Duration::from_secs(120),
        admin_token: Some(ADMIN_TOKEN.to_owned()),
        max_body_bytes: 4 * 1024 * 1024,
        web_dir: None,
        request_timeout: Duration::from_secs(30),
        check_every: 10,
        connections: server::serve::ConnectionLimits::default(),
        answers: server::config::AnswerRules::default(),
    };
    // One after the other: the first migrates the store, the others find it migrated.
    let mut bases = Vec::with_capacity(server_runtimes.len());
    let mut servers = Vec::with_capacity(server_runtimes.len());
    for runtime in &server_runtimes {
        let app = runtime
            .spawn(Application::build(settings.clone()))
            .await??;
        bases.push(format!("http://127.0.0.1:{}", app.port()?));
        let (stop, stopped) = oneshot::channel::<()>();
        let served = runtime.spawn(app.run_until(async {
            let _ = stopped.await;
        }));
        servers.push((stop, served));
    }
    let base = bases[0].clone();

    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(args.labellers + 8)
        .build()?;
    let (run_id, labellers) = set_up(&client, &base, &args).await?;
    post_metrics(&client, &base, run_id, args.metric_steps).await?;
    let settled = if args.no_settle {
        None
    } else {
        Some(settle(store).await?)
    };

    println!(
        "load: {} labellers, {} queries of 2×{} steps, {} s at most, {}, {}",
        args.labellers,
        args.queries,
        args.steps,
        args.seconds,
        if args.rate > 0.0 {
            format!("paced at {} answers/s", args.rate)
        } else {
            "unpaced".to_owned()
        },
        match store {
            Store::Sqlite { .. } => format!("synchronous={:?}", args.synchronous),
            Store::Postgres { schema, .. } => format!(
                "PostgreSQL (schema {schema}), {} replica{}",
                bases.len(),
                if bases.len() == 1 { "" } else { "s" }
            ),
        }
    );
    match (settled, store) {
        (Some(took), Store::Sqlite { .. }) => {
            println!("settled: the set-up's WAL checkpointed in {took:.2?} before the crowd starts")
        }
        (Some(took), Store::Postgres { .. }) => {
            println!("settled: the set-up's tables vacuumed and analysed in {took:.2?}")
        }
        (None, Store::Sqlite { .. }) => {
            println!("not settled: the crowd starts with the set-up's WAL uncopied")
        }
        (None, Store::Postgres { .. }) => {
            println!("not settled: the crowd starts before the set-up's tables are analysed")
        }
    }
    let postgres = match store {
        Store::Postgres { url, .. } => PostgresCpu::find(url).await,
        Store::Sqlite { .. } => None,
    };
    let barrier = Arc::new(Barrier::new(labellers.len() + 1));
    let deadline_after = Duration::from_secs(args.seconds);
    let interval =
        (args.rate > 0.0).then(|| Duration::from_secs_f64(args.labellers as f64 / args.rate));
    let skip_clips = args.skip_clips;
    let mut tasks = tokio::task::JoinSet::new();
    let fast: HashSet<i64> = labellers
        .iter()
        .take(args.fast_labellers)
        .map(|&(id, _)| id)
        .collect();
    for (i, (labeller_id, token)) in labellers.into_iter().enumerate() {
        let interval = if i < args.fast_labellers {
            None
        } else {
            interval
        };
        let client = client.clone();
        let base = bases[i % bases.len()].clone();
        let barrier = barrier.clone();
        tasks.spawn(async move {
            barrier.wait().await;
            label(
                client,
                base,
                labeller_id,
                token,
                deadline_after,
                interval,
                skip_clips,
            )
            .await
        });
    }
    let poster = (args.post_every_ms > 0).then(|| {
        let (client, base, steps) = (client.clone(), base.clone(), args.steps);
        let every = Duration::from_millis(args.post_every_ms);
        tokio::spawn(async move { post_while_labelling(client, base, run_id, steps, every).await })
    });
    // The WAL file's size during the crowd phase, sampled every 100 ms: the largest per second.
    let wal = store
        .sqlite_file()
        .map(|file| file.with_file_name("load.db-wal"));
    let wal_sizes = Arc::new(std::sync::Mutex::new(Vec::<u64>::new()));
    let wal_sampler = tokio::spawn({
        let sizes = wal_sizes.clone();
        async move {
            let started = Instant::now();
            let Some(wal) = wal else { return };
            loop {
                if let Ok(meta) = tokio::fs::metadata(&wal).await {
                    let second = started.elapsed().as_secs() as usize;
                    let mut sizes = sizes.lock().unwrap_or_else(|e| e.into_inner());
                    if sizes.len() <= second {
                        sizes.resize(second + 1, 0);
                    }
                    sizes[second] = sizes[second].max(meta.len());
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    });
    // Anonymous readers of the public pages, until the crowd is done.
    let readers_stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut readers = tokio::task::JoinSet::new();
    let metrics_paths = METRIC_NAMES
        .iter()
        .map(|name| format!("/api/v1/runs/{run_id}/metrics?names={name}"));
    let reader_paths = std::iter::repeat_n(("GET /", "/".to_owned()), args.index_readers).chain(
        metrics_paths
            .cycle()
            .take(args.metrics_readers)
            .map(|path| ("GET metrics", path)),
    );
    for (i, (what, path)) in reader_paths.enumerate() {
        let url = format!("{}{path}", bases[i % bases.len()]);
        let (client, stop) = (client.clone(), readers_stop.clone());
        readers.spawn(async move { (what, read_until(client, url, stop).await) });
    }
    barrier.wait().await;
    let cpu_before = cpu_by_thread();
    let postgres_before = postgres.as_ref().and_then(PostgresCpu::seconds);
    let started = Instant::now();
    let logs = tasks.join_all().await;
    let elapsed = started.elapsed();
    readers_stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let readers = readers.join_all().await;
    if let Some(poster) = poster {
        poster.abort();
        if let Ok(Err(err)) = poster.await.map_err(|_| ()) {
            println!("posting during the crowd failed: {err:#}");
        }
    }
    let cpu = cpu_by_thread().since(&cpu_before);
    let postgres_cpu = postgres
        .as_ref()
        .and_then(PostgresCpu::seconds)
        .zip(postgres_before)
        .map(|(after, before)| after - before);
    wal_sampler.abort();

    for (stop, served) in servers {
        let _ = stop.send(());
        served.await??;
    }
    report(&logs, elapsed);
    report_readers(&readers, elapsed);
    first_and_last_tenth(&logs, elapsed, &fast);
    let wal_sizes = wal_sizes.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let wal_sizes = store.sqlite_file().map(|_| wal_sizes);
    if let Some(sizes) = &wal_sizes {
        println!(
            "WAL: at most {:.1} MiB during the crowd phase",
            sizes.iter().copied().max().unwrap_or(0) as f64 / MIB
        );
    }
    if args.timeline {
        timeline(&logs, wal_sizes.as_deref());
    }
    cpu.report(
        logs.iter().map(|l| l.accepted.len()).sum(),
        elapsed,
        postgres_cpu,
    );
    verify(store, &logs).await
}

/// CPU seconds (user + system) of this process's threads, by thread name.
#[derive(Debug, Default)]
struct CpuByThread(HashMap<String, f64>);

/// Linux's USER_HZ: the unit of `utime` and `stime` in `/proc/*/stat`.
const CLOCK_TICKS_PER_SECOND: f64 = 100.0;

fn cpu_by_thread() -> CpuByThread {
    let mut cpu = CpuByThread::default();
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return cpu;
    };
    for task in tasks.flatten() {
        let Ok(stat) = std::fs::read_to_string(task.path().join("stat")) else {
            continue;
        };
        // `pid (comm) state ...`: the name may hold spaces, so split at the last ')'.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = stat[open + 1..close].to_owned();
        let fields: Vec<&str> = stat[close + 1..].split_whitespace().collect();
        // Fields 14 and 15 of stat (utime, stime) are 11 and 12 after the state (field 3).
        let ticks: f64 = [11, 12]
            .iter()
            .filter_map(|&i| fields.get(i)?.parse::<f64>().ok())
            .sum();
        *cpu.0.entry(name).or_default() += ticks / CLOCK_TICKS_PER_SECOND;
    }
    cpu
}

impl CpuByThread {
    fn since(&self, before: &CpuByThread) -> CpuByThread {
        CpuByThread(
            self.0
                .iter()
                .map(|(name, s)| (name.clone(), s - before.0.get(name).copied().unwrap_or(0.0)))
                .collect(),
        )
    }

    /// The threads grouped: the crowd (`client` and the main thread), the server's HTTP
    /// (`server`, or `server-1` … of the replicas), its writer thread and sqlx's connection
    /// threads; then the PostgreSQL cluster's processes, if measured.
    fn report(&self, answers: usize, elapsed: Duration, postgres: Option<f64>) {
        let group = |name: &str| match name {
            n if n.starts_with("server") => "server http",
            "rlhf-writer" => "server writer",
            n if n.starts_with("sqlx-sqlite") => "server sqlx",
            _ => "client",
        };
        let mut groups: Vec<(&str, f64)> = Vec::new();
        for (name, s) in &self.0 {
            let g = group(name);
            match groups.iter_mut().find(|(n, _)| *n == g) {
                Some((_, total)) => *total += s,
                None => groups.push((g, *s)),
            }
        }
        groups.sort_by(|a, b| a.0.cmp(b.0));
        let total: f64 = groups.iter().map(|(_, s)| s).sum();
        let per_answer = |s: f64| s / answers.max(1) as f64 * 1e6;
        println!(
            "cpu: {total:.2} s of this process in {:.2} s wall ({:.0} µs per answer; {:.2} cores busy)",
            elapsed.as_secs_f64(),
            per_answer(total),
            total / elapsed.as_secs_f64()
        );
        for (g, s) in groups {
            println!("  {g:<14} {s:6.2} s  {:6.0} µs per answer", per_answer(s));
        }
        if let Some(s) = postgres {
            println!(
                "  {:<14} {s:6.2} s  {:6.0} µs per answer (its processes, beside this one; {:.2} cores busy)",
                "postgres",
                per_answer(s),
                s / elapsed.as_secs_f64()
            );
        }
    }
}

/// The PostgreSQL cluster's processes, when it runs on this machine: its postmaster, found as
/// the parent of one of our connections' backends, and the postmaster's children.
struct PostgresCpu {
    postmaster: u32,
}

impl PostgresCpu {
    /// `None` if the backend's process is not to be seen here (another host, another
    /// namespace).
    async fn find(url: &str) -> Option<PostgresCpu> {
        let pool = PgPool::connect(url).await.ok()?;
        let backend: i32 = sqlx::query_scalar("SELECT pg_backend_pid()")
            .fetch_one(&pool)
            .await
            .ok()?;
        // Read while the backend lives: it exits as its connection closes.
        let stat = proc_stat(&format!("/proc/{backend}/stat"));
        pool.close().await;
        let (comm, fields) = stat?;
        // `postgres`, or `postmaster` on some builds; another host's pid names anything.
        if !comm.starts_with("postgres") && !comm.starts_with("postmaster") {
            return None;
        }
        // Field 4 of stat, the parent's pid, is the first after the state.
        let postmaster = fields.get(1)?.parse().ok()?;
        Some(PostgresCpu { postmaster })
    }

    /// CPU seconds (user + system) of the postmaster, its live children and those it has
    /// reaped (a backend that ends moves its time to the postmaster's `cutime`, `cstime`).
    fn seconds(&self) -> Option<f64> {
        let ticks = |fields: &[String], at: &[usize]| -> f64 {
            at.iter()
                .filter_map(|&i| fields.get(i)?.parse::<f64>().ok())
                .sum()
        };
        let (_, own) = proc_stat(&format!("/proc/{}/stat", self.postmaster))?;
        // utime, stime, cutime, cstime: fields 14–17, 11–14 after the state.
        let mut total = ticks(&own, &[11, 12, 13, 14]);
        let parent = self.postmaster.to_string();
        for process in std::fs::read_dir("/proc").ok()?.flatten() {
            let Some((_, fields)) = proc_stat(&process.path().join("stat").to_string_lossy())
            else {
                continue;
            };
            if fields.get(1) == Some(&parent) {
                total += ticks(&fields, &[11, 12]);
            }
        }
        Some(total / CLOCK_TICKS_PER_SECOND)
    }
}

/// A `/proc/…/stat` file's name (comm) and its fields after it, the state first.
fn proc_stat(path: &str) -> Option<(String, Vec<String>)> {
    let stat = std::fs::read_to_string(path).ok()?;
    // `pid (comm) state ...`: the name may hold spaces, so split at the last ')'.
    let (open, close) = (stat.find('(')?, stat.rfind(')')?);
    let fields = stat[close + 1..]
        .split_whitespace()
        .map(str::to_owned)
        .collect();
    Some((stat[open + 1..close].to_owned(), fields))
}

/// Settle the set-up: SQLite's WAL checkpointed and truncated ([`checkpoint_wal`]); on
/// PostgreSQL, the tables the set-up filled vacuumed and analysed, as autovacuum would soon
/// after a trainer's first large post. Not `labels` and `leases`, still empty: analysed
/// empty, the planner would take them for one page for good (autovacuum analyses a table
/// only after rows change), and the hot path's cached plans would scan them whole as they
/// grow; never analysed, it reckons with at least ten pages and reads their indexes.
async fn settle(store: &Store) -> anyhow::Result<Duration> {
    match store {
        Store::Sqlite { dir, .. } => checkpoint_wal(dir.path().join("load.db")).await,
        Store::Postgres { url, .. } => {
            let started = Instant::now();
            let pool = PgPool::connect(url).await?;
            sqlx::raw_sql("VACUUM ANALYZE queries, query_clips, runs, run_counts, labellers")
                .execute(&pool)
                .await
                .context("vacuuming the set-up's tables")?;
            pool.close().await;
            Ok(started.elapsed())
        }
    }
}

/// Checkpoint the set-up's WAL and truncate it, so that the crowd starts on a settled store.
///
/// Posting 80,000 queries writes ~650 MB of clips into the WAL in a few seconds. Left alone,
/// the server's background pass copies them into the database during the crowd's first
/// seconds, and those seconds measure that copy (p99 up to 30 ms), not labelling; a server
/// whose trainer posts a few hundred queries at a time never has that much to copy at once
/// (`--post-every-ms` measures labelling while a trainer posts). Truncating also makes
/// "WAL: at most" the crowd phase's own high-water mark.
async fn checkpoint_wal(db_file: std::path::PathBuf) -> anyhow::Result<Duration> {
    tokio::task::spawn_blocking(move || -> anyhow::Result<Duration> {
        let started = Instant::now();
        let conn = rusqlite::Connection::open(&db_file)?;
        conn.busy_timeout(Duration::from_secs(30))?;
        loop {
            let (busy, log, copied): (i64, i64, i64) =
                conn.query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |row| {
                    Ok((row.get(0)?, row.get(1)?, row.get(2)?))
                })?;
            if busy == 0 && log == copied {
                return Ok(started.elapsed());
            }
            ensure!(
                started.elapsed() < Duration::from_secs(60),
                "the set-up's WAL did not checkpoint within 60 s ({copied} of {log} frames)"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    })
    .await?
}

/// A run, the labellers (id, token) and the queries; returns the run's id and the labellers.
async fn set_up(
    client: &reqwest::Client,
    base: &str,
    args: &Args,
) -> anyhow::Result<(i64, Vec<(i64, String)>)> {
    let run: wire::Run = client
        .post(format!("{base}/api/v1/runs"))
        .bearer_auth(ADMIN_TOKEN)
        .json(&wire::NewRun {
            name: "load".into(),
            env: "Pendulum-v1".into(),
            config: None,
            quota: None,
            completion_code: None,
            budget: None,
        })
        .send()
        .await?
        .error_for_status()?
        .json()
        .await?;
    let mut labellers = Vec::with_capacity(args.labellers);
    for i in 0..args.labellers {
        let created: wire::CreatedLabeller = client
            .post(format!("{base}/api/v1/labellers"))
            .bearer_auth(ADMIN_TOKEN)
            .json(&wire::NewLabeller {
                name: format!("bot {i}"),
            })
            .send()
            .await?
            .error_for_status()?
            .json()
            .await?;
        labellers.push((created.id, created.token));
    }
    let setup = Instant::now();
    for batch_start in (0..args.queries).step_by(500) {
        let queries = (batch_start..(batch_start + 500).min(args.queries))
            .map(|i| NewQuery {
                client_id: format!("pair-{i}"),
                left: clip(args.steps, i as f64),
                right: clip(args.steps, i as f64 + 0.5),
                labels_required: Some(args.labels_required),
                priority: None,
                gold: None,
                repeat_of: None,
            })
            .collect();
        client
            .post(format!("{base}/api/v1/runs/{}/queries", run.id))
            .bearer_auth(ADMIN_TOKEN)
            .json(&NewQueries { queries })
            .send()
            .await?
            .error_for_status()?;
    }
    println!(
        "set-up: {} queries posted in {:.1} s",
        args.queries,
        setup.elapsed().as_secs_f64()
    );
    Ok((run.id, labellers))
}

/// Post 100 new queries every `every` until aborted, printing the slowest post so far.
async fn post_while_labelling(
    client: reqwest::Client,
    base: String,
    run_id: i64,
    steps: usize,
    every: Duration,
) -> anyhow::Result<()> {
    let mut ticks = tokio::time::interval(every);
    let mut slowest = Duration::ZERO;
    for batch in 0.. {
        ticks.tick().await;
        let queries = (0..100)
            .map(|i| NewQuery {
                client_id: format!("live-{batch}-{i}"),
                left: clip(steps, i as f64),
                right: clip(steps, i as f64 + 0.5),
                labels_required: None,
                priority: None,
                gold: None,
                repeat_of: None,
            })
            .collect();
        let t0 = Instant::now();
        client
            .post(format!("{base}/api/v1/runs/{run_id}/queries"))
            .bearer_auth(ADMIN_TOKEN)
            .json(&NewQueries { queries })
            .send()
            .await?
            .error_for_status()?;
        let took = t0.elapsed();
        if took > slowest {
            slowest = took;
            println!(
                "posting: batch {batch} of 100 queries took {:.1} ms (slowest so far)",
                took.as_secs_f64() * 1e3
            );
        }
    }
    Ok(())
}

/// The metrics the index page draws (`web/static/runs.js`).
const METRIC_NAMES: [&str; 4] = [
    "charts/episodic_return",
    "eval/mean_return",
    "reward/spearman",
    "reward/pearson",
];

/// Post `steps` steps of [`METRIC_NAMES`] for run `run_id`, 2,500 steps a post.
async fn post_metrics(
    client: &reqwest::Client,
    base: &str,
    run_id: i64,
    steps: u64,
) -> anyhow::Result<()> {
    if steps == 0 {
        return Ok(());
    }
    let started = Instant::now();
    for first in (0..steps).step_by(2_500) {
        let points = (first..(first + 2_500).min(steps))
            .map(|step| wire::MetricPoint {
                step: step * 2048,
                values: METRIC_NAMES
                    .iter()
                    .enumerate()
                    .map(|(i, name)| ((*name).to_owned(), (step as f64 * 1e-3 + i as f64).sin()))
                    .collect(),
            })
            .collect();
        client
            .post(format!("{base}/api/v1/runs/{run_id}/metrics"))
            .bearer_auth(ADMIN_TOKEN)
            .json(&wire::NewMetrics { points })
            .send()
            .await?
            .error_for_status()?;
    }
    println!(
        "set-up: {steps} steps of {} metrics posted in {:.1} s",
        METRIC_NAMES.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// What one anonymous reader saw: the latency of each 200, and the other outcomes.
#[derive(Default)]
struct ReaderLog {
    latency: Vec<Duration>,
    errors: usize,
}

/// `GET url` without a token, each request as soon as the last one's body has arrived,
/// until `stop` is set.
async fn read_until(
    client: reqwest::Client,
    url: String,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> ReaderLog {
    let mut log = ReaderLog::default();
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let t0 = Instant::now();
        match client.get(&url).send().await {
            Ok(response) if response.status() == StatusCode::OK => {
                if response.bytes().await.is_ok() {
                    log.latency.push(t0.elapsed());
                } else {
                    log.errors += 1;
                }
            }
            _ => log.errors += 1,
        }
    }
    log
}

/// Requests/s and latencies of the anonymous readers, by what they asked for.
fn report_readers(readers: &[(&str, ReaderLog)], elapsed: Duration) {
    let mut kinds: Vec<&str> = readers.iter().map(|(what, _)| *what).collect();
    kinds.sort_unstable();
    kinds.dedup();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    for kind in kinds {
        let logs: Vec<&ReaderLog> = readers
            .iter()
            .filter(|(what, _)| *what == kind)
            .map(|(_, log)| log)
            .collect();
        let mut all: Vec<Duration> = logs
            .iter()
            .flat_map(|l| l.latency.iter().copied())
            .collect();
        all.sort_unstable();
        let errors: usize = logs.iter().map(|l| l.errors).sum();
        println!(
            "{kind:<12} n={:<7} {:.0} req/s over {} anonymous connections  p50={:.2} ms  \
             p99={:.2} ms  max={:.2} ms ({errors} errors)",
            all.len(),
            all.len() as f64 / elapsed.as_secs_f64(),
            logs.len(),
            ms(percentile(&all, 50.0)),
            ms(percentile(&all, 99.0)),
            ms(all.last().copied().unwrap_or_default()),
        );
    }
}

/// A Pendulum-v1 clip with realistic (full-precision) numbers.
fn clip(steps: usize, phase: f64) -> Clip {
    Clip {
        env: "Pendulum-v1".into(),
        fps: 30.0,
        observations: (0..=steps)
            .map(|t| {
                let theta = phase + 0.1 * t as f64;
                vec![theta.cos(), theta.sin(), 0.37 * (theta * 1.3).sin()]
            })
            .collect(),
        actions: (0..steps)
            .map(|t| vec![2.0 * (phase + 0.2 * t as f64).sin()])
            .collect(),
        render: None,
    }
}

/// One labeller: next → answer until no query is left or the time is up.
async fn label(
    client: reqwest::Client,
    base: String,
    labeller_id: i64,
    token: String,
    run_for: Duration,
    interval: Option<Duration>,
    skip_clips: bool,
) -> TaskLog {
    let mut log = TaskLog {
        labeller_id,
        ..TaskLog::default()
    };
    let started = Instant::now();
    let deadline = tokio::time::Instant::now() + run_for;
    let mut ticker = interval.map(|every| {
        // Spread the labellers' first ticks over one interval.
        let offset = every.mul_f64((labeller_id % 97) as f64 / 97.0);
        let mut ticker = tokio::time::interval_at(tokio::time::Instant::now() + offset, every);
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        ticker
    });
    let next_url = format!("{base}/api/v1/queries/next");
    let choices = Choice::ALL;
    while tokio::time::Instant::now() < deadline {
        if let Some(ticker) = ticker.as_mut() {
            ticker.tick().await;
        }
        let t0 = Instant::now();
        let Ok(response) = client.get(&next_url).bearer_auth(&token).send().await else {
            log.errors += 1;
            continue;
        };
        if response.status() == StatusCode::NO_CONTENT {
            break;
        }
        let query_id = if skip_clips {
            response.json::<QueryIdOnly>().await.map(|q| q.query_id)
        } else {
            response.json::<wire::NextQuery>().await.map(|q| q.query_id)
        };
        let Ok(query_id) = query_id else {
            log.errors += 1;
            continue;
        };
        log.next_latency.push(t0.elapsed());
        log.next_sent.push(t0 - started);
        let choice = choices[(query_id as usize) % choices.len()];
        let t1 = Instant::now();
        let sent = client
            .post(format!("{base}/api/v1/queries/{}/answer", query_id))
            .bearer_auth(&token)
            .json(&wire::Answer { choice })
            .send()
            .await;
        match sent {
            Ok(response) if response.status() == StatusCode::CREATED => {
                // The answer counts once its body has arrived, as a client would see it.
                if response.bytes().await.is_ok() {
                    log.answer_latency.push(t1.elapsed());
                    log.accepted.push((query_id, choice));
                } else {
                    log.errors += 1;
                }
            }
            _ => log.errors += 1,
        }
    }
    log
}

/// A leased query of which only the id is decoded (`--skip-clips`).
#[derive(serde::Deserialize)]
struct QueryIdOnly {
    query_id: i64,
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    if sorted.is_empty() {
        return Duration::ZERO;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn report(logs: &[TaskLog], elapsed: Duration) {
    let answers: usize = logs.iter().map(|l| l.accepted.len()).sum();
    let errors: usize = logs.iter().map(|l| l.errors).sum();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "answers: {answers} in {:.2} s = {:.0} answers/s ({errors} errors)",
        elapsed.as_secs_f64(),
        answers as f64 / elapsed.as_secs_f64()
    );
    for (name, pick) in [
        (
            "GET next",
            (|l: &TaskLog| &l.next_latency) as fn(&TaskLog) -> &Vec<Duration>,
        ),
        ("POST answer", |l: &TaskLog| &l.answer_latency),
    ] {
        let mut all: Vec<Duration> = logs.iter().flat_map(|l| pick(l).iter().copied()).collect();
        all.sort_unstable();
        println!(
            "{name:<12} n={:<7} p50={:.2} ms  p99={:.2} ms  max={:.2} ms",
            all.len(),
            ms(percentile(&all, 50.0)),
            ms(percentile(&all, 99.0)),
            ms(all.last().copied().unwrap_or_default()),
        );
    }
}

/// `GET next` p99 in the first and the last 10% of the crowd phase (by when it was sent), for
/// the `fast` labellers and for the others.
fn first_and_last_tenth(logs: &[TaskLog], elapsed: Duration, fast: &HashSet<i64>) {
    let tenth = elapsed / 10;
    let (quick, paced): (Vec<&TaskLog>, Vec<&TaskLog>) =
        logs.iter().partition(|l| fast.contains(&l.labeller_id));
    for (name, group) in [("fast", quick), ("paced", paced)] {
        if group.is_empty() {
            continue;
        }
        let window = |keep: &dyn Fn(Duration) -> bool| {
            let mut latencies: Vec<Duration> = group
                .iter()
                .flat_map(|l| l.next_sent.iter().zip(&l.next_latency))
                .filter(|(sent, _)| keep(**sent))
                .map(|(_, latency)| *latency)
                .collect();
            latencies.sort_unstable();
            latencies
        };
        let first = window(&|sent| sent < tenth);
        let last = window(&|sent| sent >= elapsed - tenth);
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        println!(
            "GET next ({name}, {} labellers): first 10% n={} p50={:.2} p99={:.2} ms, \
             last 10% n={} p50={:.2} p99={:.2} ms",
            group.len(),
            first.len(),
            ms(percentile(&first, 50.0)),
            ms(percentile(&first, 99.0)),
            last.len(),
            ms(percentile(&last, 50.0)),
            ms(percentile(&last, 99.0)),
        );
    }
}

/// Per second of the crowd phase: how many `GET next` were sent and their p99 (and the WAL's
/// size, on SQLite).
fn timeline(logs: &[TaskLog], wal_sizes: Option<&[u64]>) {
    let mut by_second: Vec<Vec<Duration>> = Vec::new();
    for log in logs {
        for (sent, latency) in log.next_sent.iter().zip(&log.next_latency) {
            let second = sent.as_secs() as usize;
            if by_second.len() <= second {
                by_second.resize_with(second + 1, Vec::new);
            }
            by_second[second].push(*latency);
        }
    }
    for (second, mut latencies) in by_second.into_iter().enumerate() {
        latencies.sort_unstable();
        let wal = wal_sizes.map_or(String::new(), |sizes| {
            format!(
                ", WAL ≤ {:.0} MiB",
                sizes.get(second).copied().unwrap_or(0) as f64 / MIB
            )
        });
        println!(
            "  second {second:>3}: {:>6} GET next, p99 {:.2} ms, max {:.2} ms{wal}",
            latencies.len(),
            percentile(&latencies, 99.0).as_secs_f64() * 1e3,
            latencies.last().copied().unwrap_or_default().as_secs_f64() * 1e3,
        );
    }
}

/// Every label's (query, labeller, choice as posted, swapped).
const LABELS_SQL: &str = "SELECT query_id, labeller_id, choice, swapped FROM labels";

/// Queries whose counts disagree with their labels.
const MISCOUNTED_SQL: &str =
    "SELECT COUNT(*) FROM queries q WHERE n_left + n_right + n_equal + n_incomparable
       != (SELECT COUNT(*) FROM labels l WHERE l.query_id = q.id)";

/// Queries holding more labels than they need (a slot handed out twice).
const OVERFULL_SQL: &str = "SELECT COUNT(*) FROM queries q
     WHERE (SELECT COUNT(*) FROM labels l WHERE l.query_id = q.id) > q.labels_required";

/// What [`verify`] reads from the store.
struct Stored {
    labels: Vec<(i64, i64, String, bool)>,
    miscounted: i64,
    overfull: i64,
}

async fn read_stored(store: &Store) -> anyhow::Result<Stored> {
    match store {
        Store::Sqlite { url, .. } => {
            let pool = sqlx::SqlitePool::connect(url).await?;
            let stored = Stored {
                labels: sqlx::query_as(LABELS_SQL).fetch_all(&pool).await?,
                miscounted: sqlx::query_scalar(MISCOUNTED_SQL).fetch_one(&pool).await?,
                overfull: sqlx::query_scalar(OVERFULL_SQL).fetch_one(&pool).await?,
            };
            pool.close().await;
            Ok(stored)
        }
        Store::Postgres { url, .. } => {
            let pool = PgPool::connect(url).await?;
            let stored = Stored {
                labels: sqlx::query_as(LABELS_SQL).fetch_all(&pool).await?,
                miscounted: sqlx::query_scalar(MISCOUNTED_SQL).fetch_one(&pool).await?,
                overfull: sqlx::query_scalar(OVERFULL_SQL).fetch_one(&pool).await?,
            };
            pool.close().await;
            Ok(stored)
        }
    }
}

/// Every accepted answer is in `labels` exactly once, with its choice (as the labeller was
/// shown the pair: `--swap-sides` stores a swapped lease's "left" as "right"), and nothing
/// else is; every query's counts are its labels', and no query holds more labels than it
/// needs.
async fn verify(store: &Store, logs: &[TaskLog]) -> anyhow::Result<()> {
    let Stored {
        labels,
        miscounted,
        overfull,
    } = read_stored(store).await?;
    let mut stored: HashMap<(i64, i64), String> = HashMap::with_capacity(labels.len());
    for (query_id, labeller_id, choice, swapped) in labels {
        let choice = match Choice::parse(&choice) {
            Some(seen) if swapped => seen.mirrored().as_str().to_owned(),
            _ => choice,
        };
        ensure!(
            stored.insert((query_id, labeller_id), choice).is_none(),
            "label ({query_id}, {labeller_id}) stored twice"
        );
    }
    let mut accepted = 0usize;
    for log in logs {
        for (query_id, choice) in &log.accepted {
            accepted += 1;
            let found = stored.get(&(*query_id, log.labeller_id));
            ensure!(
                found.map(String::as_str) == Some(choice.as_str()),
                "accepted answer ({query_id}, {}, {}) is stored as {found:?}",
                log.labeller_id,
                choice.as_str()
            );
        }
    }
    ensure!(
        stored.len() == accepted,
        "{} labels stored but {accepted} answers accepted",
        stored.len()
    );
    ensure!(
        miscounted == 0,
        "{miscounted} queries' counts disagree with their labels"
    );
    ensure!(
        overfull == 0,
        "{overfull} queries hold more labels than they need"
    );
    println!(
        "verified: {accepted} accepted answers, each stored exactly once; no query over its \
         labels"
    );
    Ok(())
}
