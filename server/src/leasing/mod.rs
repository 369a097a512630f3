//! Handing queries to labellers and recording their answers: the store's two hot paths.
//!
//! Rules (each a test in `tests/api/queries.rs` or `tests/api/leases.rs`, and below):
//! - A query needing k labels is leased to at most k − (answers so far) labellers at once, and
//!   never to a labeller who answered it: k labels come from k different labellers.
//! - Highest priority first, then oldest.
//! - A labeller asking again while it holds a live lease gets that query back, lease renewed.
//! - A lease expires after the configured time; the slot is then free for someone else. A late
//!   answer on an expired lease is still accepted while the query needs labels.
//! - Answering is idempotent: the same answer again is `AlreadyStored`; a different one is a
//!   conflict. An answer to a complete query is refused.
//! - Only an `active` run's queries are leased (a held lease on a paused or finished run's
//!   query is not handed back either). A paused run's queries still take answers on the
//!   leases already held; a finished run's take none ([`AnswerOutcome::RunFinished`]).
//!   A run's status changes here ([`Book::set_run_status`]), in the writer's order, so an
//!   answer is either committed before the run finished or refused after.
//!
//! Who may take what is decided in memory by the [`Book`]: the open queries in lease order,
//! their labels and leases, loaded from the store at start-up. The store stays the record:
//! every lease and every label is written (one point statement each, by primary key) before
//! the book changes, and [`crate::writer`] commits a batch before anyone hears of it. A lease
//! decided by a query planner walking an index (what this module did before) cost a full
//! statement preparation on every call, since SQLite re-plans a statement whose plan looked
//! at a bound value; the book's lease is a lookup in an ordered set.
//!
//! The book is the only writer of `leases` and `labels`, and it learns of new queries by
//! reading the rows past the last id it knows at the start of every batch ([`Book::refresh`]),
//! so posting queries needs no hand-off. Anything that ever changes a query's labels or leases
//! another way (say, cancelling a query) must go through the writer, or the book goes stale.
//! The bookkeeping after a label (counts, completion number, releasing leases) is done by the
//! triggers of `migrations/20261213000002_lease_and_label_triggers.sql` in the same statement.
//!
//! Sides (`migrations/20261218000012_lease_sides.sql`): with [`Rules::swap_sides`] each new
//! lease row gets a random bit, kept for the row's life (a renewal, a reload or a late answer
//! sees the same order). A swapped lease shows the query's right clip on the left
//! ([`Lease::swapped`]); its answer, given about what was shown, is mirrored back before it is
//! stored, so the labels, counts, μ and the quality figures are all about the query as
//! posted, and a labeller's leaning to one side falls on both clips alike.
//!
//! Checks and duplicates (`migrations/20261217000009_quality_checks.sql`):
//! - A check query (a gold pair, or a deliberate repeat of a pair) never completes and is
//!   never a preference; each labeller answers it at most once, a repeat only after answering
//!   the query it repeats. After every `check_every` preference answers a labeller's next
//!   lease is a check, if one is waiting for it; 0 mixes none in.
//! - A run with a quota (`runs.quota`, `migrations/20261217000010_quota.sql`) leases none of
//!   its queries to a labeller who has given it that many answers (a lease already held is
//!   still handed back, so the pair on screen can be answered).
//! - A duplicate (a preference query posted with the pair of an open one) is never leased:
//!   when the query it duplicates completes, it completes too, with the same counts (left and
//!   right following its clips), so the pair is shown once and every post of it is answered.
//!
//! What a lease costs (issue 18, items 2 and 9):
//! - A pick does not walk the open queries a labeller has already answered again: each
//!   labeller's walk starts where its last one stopped ([`cursor`]).
//! - A renewal adds nothing to [`Book::parked`], and stale entries never outnumber the open
//!   queries by more than [`PARKED_SLACK`]: the heap is bounded by the book, not by how often
//!   or for how long leases are renewed.
//!
//! On PostgreSQL there is no book: [`postgres`] decides leases and answers by the same rules
//! in the database, so that several server replicas can share it.
//!
//! Files: `mod.rs` (the book), `cursor.rs` (where each labeller's walk starts), `tests.rs`,
//! `postgres.rs` (the same rules as SQL on PostgreSQL).

mod cursor;
pub mod postgres;

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeSet, BinaryHeap, HashMap};
use std::time::Duration;

use rusqlite::{Connection, OptionalExtension, params};
use wire::{Choice, RunStatus};

use crate::clock::UnixMillis;
use cursor::Cursors;

/// Stale entries [`Book::parked`] may hold beyond two per open query before it is rebuilt.
const PARKED_SLACK: usize = 1024;

/// The queries posted since the last look ([`Book::refresh`]).
pub(crate) const NEW_QUERIES_SQL: &str = "SELECT id, priority, labels_required, run_id,
       gold IS NOT NULL, repeat_of, duplicate_of, swapped
     FROM queries WHERE id > ?1 ORDER BY id";

/// A run's quota (read once per run, when the book first meets one of its queries).
const QUOTA_SQL: &str = "SELECT quota FROM runs WHERE id = ?1";

/// The labellers who answered a query (a repeat of it is offered to them).
const ANSWERED_BY_SQL: &str = "SELECT labeller_id FROM labels WHERE query_id = ?1";

/// A duplicate completes with the counts of the query it duplicates (just completed),
/// left and right exchanged if its clips are ([`Book::answer`]).
pub(crate) const SETTLE_DUPLICATE_SQL: &str =
    "UPDATE queries SET (n_left, n_right, n_equal, n_incomparable, completed_seq, completed_at) =
       (SELECT CASE WHEN ?3 THEN o.n_right ELSE o.n_left END,
               CASE WHEN ?3 THEN o.n_left ELSE o.n_right END,
               o.n_equal, o.n_incomparable,
               (SELECT COALESCE(MAX(completed_seq), 0) + 1 FROM queries), o.completed_at
        FROM queries o WHERE o.id = ?2)
     WHERE id = ?1";

/// Change a run's status ([`Book::set_run_status`]).
pub(crate) const RUN_STATUS_SQL: &str = "UPDATE runs SET status = ?2 WHERE id = ?1";

/// Grant or renew a lease ([`Book::lease_next`]); a renewal keeps the row's sides.
pub(crate) const LEASE_SQL: &str =
    "INSERT INTO leases (query_id, labeller_id, leased_at, expires_at, swapped)
     VALUES (?1, ?2, ?3, ?4, ?5)
     ON CONFLICT (query_id, labeller_id) DO UPDATE SET
       leased_at = excluded.leased_at, expires_at = excluded.expires_at";

/// Store a label ([`Book::answer`]); the trigger `label_counted` does the bookkeeping (the
/// one tally of choices into a query's counts).
pub(crate) const LABEL_SQL: &str =
    "INSERT INTO labels (query_id, labeller_id, choice, leased_at, answered_at, completes,
                         swapped)
     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)";

/// How the book hands out queries (the server's flags).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Rules {
    /// A check after this many preference answers of a labeller; 0: none.
    pub check_every: u64,
    /// Show each new lease's pair in a random order (`--swap-sides`); off: as posted.
    pub swap_sides: bool,
}

/// A lease just granted or renewed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lease {
    pub query_id: i64,
    pub expires_at: UnixMillis,
    /// Show the query's right clip on the left (and its left on the right).
    pub swapped: bool,
}

/// What became of an answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AnswerOutcome {
    /// Stored now (201); `complete` if it was the query's last missing label.
    Stored { complete: bool },
    /// This labeller had already given this very answer (200).
    AlreadyStored { complete: bool },
    /// This labeller had already given another answer (409), `stored` as its lease showed
    /// the pair.
    DifferentAnswer { stored: Choice },
    /// The query has all its labels (409).
    AlreadyComplete,
    /// The query was never leased to this labeller (409).
    NotLeased,
    /// No such query (404).
    UnknownQuery,
    /// The query's run is finished: nothing more is needed (409).
    RunFinished,
}

/// A query's place in the lease order: highest priority first, then oldest (lowest id).
#[derive(Debug, Clone, Copy)]
struct Rank {
    priority: f64,
    id: i64,
}

impl Ord for Rank {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .priority
            .total_cmp(&self.priority)
            .then(self.id.cmp(&other.id))
    }
}

impl PartialOrd for Rank {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl PartialEq for Rank {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Rank {}

/// A row of `leases`: live while `expires_at` is in the future, kept after that until the
/// labeller answers or the query completes.
#[derive(Debug, Clone, Copy)]
struct HeldLease {
    labeller: i64,
    leased_at: i64,
    expires_at: i64,
    /// The pair is shown with its clips exchanged ([`Lease::swapped`]).
    swapped: bool,
}

/// What an open query is for.
#[derive(Debug)]
enum Kind {
    /// A preference; `duplicates` (id, swapped) complete with it.
    Preference { duplicates: Vec<(i64, bool)> },
    /// A check with a known answer.
    Gold,
    /// A check offered only to `eligible`: the labellers who answered the query it repeats.
    Repeat { eligible: Vec<i64> },
}

impl Kind {
    fn is_check(&self) -> bool {
        !matches!(self, Kind::Preference { .. })
    }
}

/// A row of `queries` as the book reads it.
struct QueryRow {
    id: i64,
    priority: f64,
    labels_required: i64,
    run: i64,
    gold: bool,
    repeat_of: Option<i64>,
    duplicate_of: Option<i64>,
    swapped: bool,
}

impl QueryRow {
    fn read(row: &rusqlite::Row<'_>) -> rusqlite::Result<QueryRow> {
        Ok(QueryRow {
            id: row.get(0)?,
            priority: row.get(1)?,
            labels_required: row.get(2)?,
            run: row.get(3)?,
            gold: row.get(4)?,
            repeat_of: row.get(5)?,
            duplicate_of: row.get(6)?,
            swapped: row.get(7)?,
        })
    }
}

/// An open (not yet complete) query as the book sees it.
#[derive(Debug)]
struct OpenQuery {
    rank: Rank,
    kind: Kind,
    run: i64,
    labels_required: i64,
    /// Labellers who answered it, in order; its label count is their number.
    answered_by: Vec<i64>,
    leases: Vec<HeldLease>,
    /// `None` while it has a free slot (it is in [`Book::free`]); else the time of its entry
    /// in [`Book::parked`], when its first live lease was to expire as it was parked.
    parked_until: Option<i64>,
}

impl OpenQuery {
    fn lease_of(&self, labeller: i64) -> Option<&HeldLease> {
        self.leases.iter().find(|l| l.labeller == labeller)
    }

    /// Slots nobody holds at `now`: k minus labels minus live leases.
    fn free_slots(&self, now: i64) -> i64 {
        let live = self.leases.iter().filter(|l| l.expires_at > now).count();
        self.labels_required - self.answered_by.len() as i64 - live as i64
    }
}

/// The open queries, their labels and leases, in lease order (see the module doc).
#[derive(Debug, Default)]
pub struct Book {
    open: HashMap<i64, OpenQuery>,
    /// Open queries with a free slot, in lease order.
    free: BTreeSet<Rank>,
    /// Open queries without one, by when to look at them again: the time their first live
    /// lease expired when they were parked (a renewal since moves the expiry later, and the
    /// query is parked again when its entry comes up). Entries whose time no longer matches
    /// the query's `parked_until` are stale and skipped; [`Book::compact_parked`] bounds them.
    parked: BinaryHeap<Reverse<(i64, i64)>>,
    /// The queries each labeller holds a lease row on.
    held: HashMap<i64, Vec<i64>>,
    /// The highest query id read from the store.
    last_id: i64,
    /// The runs that are not `active` (a run not here is).
    inactive: HashMap<i64, RunStatus>,
    /// Open check queries of active runs, in lease order.
    checks: BTreeSet<Rank>,
    /// The open repeats of each query.
    repeats_of: HashMap<i64, Vec<i64>>,
    /// Preference answers of each labeller since its last check answer.
    since_check: HashMap<i64, u64>,
    /// A check after this many preference answers, and whether sides are drawn per lease.
    rules: Rules,
    /// Each run's quota of answers per labeller, for the runs met so far.
    quotas: HashMap<i64, Option<u64>>,
    /// Answers of each (labeller, run), for the runs with a quota.
    answered_in: HashMap<(i64, i64), u64>,
    /// Where each labeller's next walk through `free` starts.
    cursors: Cursors,
    /// Queries looked at by the picks from `free` so far: a pick's cost, for the tests.
    examined: u64,
}

/// Whether a labeller may take an open query now ([`Book::open_to`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Open {
    Yes,
    /// Not now: no free slot.
    NotNow,
    /// Not while the query is open: answered by the labeller, or its run's quota reached.
    Never,
}

/// How big the book is: for `/metrics`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BookSize {
    /// Open queries (not yet completed).
    pub open: usize,
    /// Open queries with a free slot.
    pub free: usize,
    /// Entries in the heap of parked queries, stale ones included.
    pub parked: usize,
}

impl Book {
    pub fn size(&self) -> BookSize {
        BookSize {
            open: self.open.len(),
            free: self.free.len(),
            parked: self.parked.len(),
        }
    }

    /// Read the open queries with their labels and leases from the store, to hand them
    /// out by `rules`.
    pub fn load(conn: &Connection, now: UnixMillis, rules: Rules) -> rusqlite::Result<Book> {
        let mut book = Book {
            rules,
            ..Book::default()
        };
        let mut runs = conn.prepare("SELECT id, status FROM runs WHERE status != 'active'")?;
        let mut rows = runs.query([])?;
        while let Some(row) = rows.next()? {
            let status: String = row.get(1)?;
            let status = RunStatus::parse(&status).ok_or_else(|| {
                rusqlite::Error::FromSqlConversionFailure(
                    1,
                    rusqlite::types::Type::Text,
                    format!("unknown run status {status:?}").into(),
                )
            })?;
            book.inactive.insert(row.get(0)?, status);
        }
        let mut open = conn.prepare(
            "SELECT id, priority, labels_required, run_id,
                    gold IS NOT NULL, repeat_of, duplicate_of, swapped
             FROM queries WHERE completed_seq IS NULL ORDER BY id",
        )?;
        let rows: Vec<QueryRow> = open
            .query_map([], QueryRow::read)?
            .collect::<rusqlite::Result<_>>()?;
        for row in rows {
            book.take_in(conn, row)?;
        }
        let mut quotas = conn.prepare("SELECT id, quota FROM runs")?;
        let mut rows = quotas.query([])?;
        while let Some(row) = rows.next()? {
            let quota: Option<i64> = row.get(1)?;
            book.quotas
                .insert(row.get(0)?, quota.and_then(|q| u64::try_from(q).ok()));
        }
        drop(rows);
        let mut answered = conn.prepare(
            "SELECT l.labeller_id, q.run_id, COUNT(*) FROM labels l
             JOIN queries q ON q.id = l.query_id
             WHERE q.run_id IN (SELECT id FROM runs WHERE quota IS NOT NULL)
             GROUP BY l.labeller_id, q.run_id",
        )?;
        let mut rows = answered.query([])?;
        while let Some(row) = rows.next()? {
            let n: i64 = row.get(2)?;
            book.answered_in
                .insert((row.get(0)?, row.get(1)?), u64::try_from(n).unwrap_or(0));
        }
        drop(rows);
        // Preference answers since each labeller's last check answer.
        let mut since = conn.prepare(
            "SELECT l.labeller_id, COUNT(*) FROM labels l JOIN queries q ON q.id = l.query_id
             WHERE q.gold IS NULL AND q.repeat_of IS NULL
               AND l.answered_at > COALESCE((
                 SELECT MAX(c.answered_at) FROM labels c JOIN queries k ON k.id = c.query_id
                 WHERE c.labeller_id = l.labeller_id
                   AND (k.gold IS NOT NULL OR k.repeat_of IS NOT NULL)), -1)
             GROUP BY l.labeller_id",
        )?;
        let mut rows = since.query([])?;
        while let Some(row) = rows.next()? {
            let since: i64 = row.get(1)?;
            book.since_check
                .insert(row.get(0)?, u64::try_from(since).unwrap_or(0));
        }
        drop(rows);
        book.last_id = conn.query_row("SELECT COALESCE(MAX(id), 0) FROM queries", [], |row| {
            row.get(0)
        })?;
        let mut labels = conn.prepare(
            "SELECT l.query_id, l.labeller_id FROM labels l
             JOIN queries q ON q.id = l.query_id WHERE q.completed_seq IS NULL",
        )?;
        let mut rows = labels.query([])?;
        while let Some(row) = rows.next()? {
            if let Some(query) = book.open.get_mut(&row.get(0)?) {
                query.answered_by.push(row.get(1)?);
            }
        }
        let mut leases = conn.prepare(
            "SELECT s.query_id, s.labeller_id, s.leased_at, s.expires_at, s.swapped FROM leases s
             JOIN queries q ON q.id = s.query_id WHERE q.completed_seq IS NULL",
        )?;
        let mut rows = leases.query([])?;
        while let Some(row) = rows.next()? {
            let query_id: i64 = row.get(0)?;
            let lease = HeldLease {
                labeller: row.get(1)?,
                leased_at: row.get(2)?,
                expires_at: row.get(3)?,
                swapped: row.get(4)?,
            };
            if let Some(query) = book.open.get_mut(&query_id) {
                query.leases.push(lease);
                book.held.entry(lease.labeller).or_default().push(query_id);
            }
        }
        let ids: Vec<i64> = book.open.keys().copied().collect();
        for id in ids {
            book.place(id, now.0);
        }
        Ok(book)
    }

    /// Take in the queries posted since the last look. Ids only grow (rows are never deleted)
    /// and a new query has no labels or leases yet: only the writer adds those.
    pub fn refresh(&mut self, conn: &Connection, now: UnixMillis) -> rusqlite::Result<()> {
        let mut new = conn.prepare_cached(NEW_QUERIES_SQL)?;
        let rows: Vec<QueryRow> = new
            .query_map([self.last_id], QueryRow::read)?
            .collect::<rusqlite::Result<_>>()?;
        drop(new);
        for row in rows {
            self.last_id = row.id;
            self.take_in(conn, row)?;
        }
        self.unpark(now.0);
        Ok(())
    }

    /// Take in an open query read from the store (with no leases yet).
    fn take_in(&mut self, conn: &Connection, row: QueryRow) -> rusqlite::Result<()> {
        if let std::collections::hash_map::Entry::Vacant(entry) = self.quotas.entry(row.run) {
            let quota: Option<i64> = conn
                .prepare_cached(QUOTA_SQL)?
                .query_row([row.run], |r| r.get(0))?;
            entry.insert(quota.and_then(|q| u64::try_from(q).ok()));
        }
        if let Some(original) = row.duplicate_of {
            match self.open.get_mut(&original) {
                Some(OpenQuery {
                    kind: Kind::Preference { duplicates },
                    ..
                }) => duplicates.push((row.id, row.swapped)),
                // Posting makes a duplicate only of an open query, and the writer's batches
                // and posts take turns, so this is not expected; settle it all the same.
                _ => {
                    conn.prepare_cached(SETTLE_DUPLICATE_SQL)?.execute(params![
                        row.id,
                        original,
                        row.swapped
                    ])?;
                }
            }
            return Ok(());
        }
        let kind = if row.gold {
            Kind::Gold
        } else if let Some(original) = row.repeat_of {
            let eligible = conn
                .prepare_cached(ANSWERED_BY_SQL)?
                .query_map([original], |r| r.get(0))?
                .collect::<rusqlite::Result<Vec<i64>>>()?;
            self.repeats_of.entry(original).or_default().push(row.id);
            Kind::Repeat { eligible }
        } else {
            Kind::Preference {
                duplicates: Vec::new(),
            }
        };
        let rank = Rank {
            // −0.0 and 0.0 are one priority to SQLite; `total_cmp` would split them.
            priority: row.priority + 0.0,
            id: row.id,
        };
        let check = kind.is_check();
        self.open.insert(
            row.id,
            OpenQuery {
                rank,
                kind,
                run: row.run,
                labels_required: row.labels_required,
                answered_by: Vec::new(),
                leases: Vec::new(),
                parked_until: None,
            },
        );
        if !self.inactive.contains_key(&row.run) {
            if check {
                self.checks.insert(rank);
            } else {
                self.enter_free(rank);
            }
        }
        Ok(())
    }

    /// Set run `run`'s status in the store and the book; `false` if there is no such run.
    /// Its open queries leave the lease order unless it is `active` (and come back when it is
    /// again); the leases held on them stay in the store, unrenewed.
    pub fn set_run_status(
        &mut self,
        conn: &Connection,
        run: i64,
        status: RunStatus,
        now: UnixMillis,
    ) -> rusqlite::Result<bool> {
        let changed = conn
            .prepare_cached(RUN_STATUS_SQL)?
            .execute(params![run, status.as_str()])?;
        if changed == 0 {
            return Ok(false);
        }
        match status {
            RunStatus::Active => self.inactive.remove(&run),
            other => self.inactive.insert(run, other),
        };
        let ids: Vec<i64> = self
            .open
            .values()
            .filter(|q| q.run == run)
            .map(|q| q.rank.id)
            .collect();
        for id in ids {
            self.place(id, now.0);
        }
        Ok(true)
    }

    fn run_active(&self, run: i64) -> bool {
        !self.inactive.contains_key(&run)
    }

    /// Lease the next query to `labeller`, or `None` when nothing is waiting for it. The
    /// lease row is written to `conn` first; the book changes only if that succeeded.
    pub fn lease_next(
        &mut self,
        conn: &Connection,
        labeller: i64,
        now: UnixMillis,
        lease: Duration,
    ) -> rusqlite::Result<Option<Lease>> {
        self.unpark(now.0);
        let Some(query_id) = self
            .held_live(labeller, now.0)
            .or_else(|| self.due_check(labeller))
            .or_else(|| self.first_free(labeller, now.0))
        else {
            return Ok(None);
        };
        let expires_at = now.plus(lease);
        let query = &self.open[&query_id];
        // Renewing a live lease keeps when it started (the label records how long it took).
        let held = query.lease_of(labeller);
        let leased_at = match held {
            Some(held) if held.expires_at > now.0 => held.leased_at,
            _ => now.0,
        };
        // The row keeps its sides while it lives: the pair on screen is the pair answered.
        let swapped = match held {
            Some(held) => held.swapped,
            None => self.rules.swap_sides && coin()?,
        };
        conn.prepare_cached(LEASE_SQL)?.execute(params![
            query_id,
            labeller,
            leased_at,
            expires_at.0,
            swapped
        ])?;

        let held = HeldLease {
            labeller,
            leased_at,
            expires_at: expires_at.0,
            swapped,
        };
        let query = self.open.get_mut(&query_id).expect("chosen from the book");
        match query.leases.iter_mut().find(|l| l.labeller == labeller) {
            Some(existing) => *existing = held,
            None => {
                query.leases.push(held);
                self.held.entry(labeller).or_default().push(query_id);
            }
        }
        self.place(query_id, now.0);
        Ok(Some(Lease {
            query_id,
            expires_at,
            swapped,
        }))
    }

    /// Record `choice` by `labeller` for `query_id` (the caller commits): a choice about the
    /// pair as its lease showed it, stored about the pair as posted.
    pub fn answer(
        &mut self,
        conn: &Connection,
        labeller: i64,
        query_id: i64,
        choice: Choice,
        now: UnixMillis,
    ) -> rusqlite::Result<AnswerOutcome> {
        let Some(query) = self.open.get(&query_id) else {
            return refusal(conn, labeller, query_id, choice);
        };
        if query.answered_by.contains(&labeller) {
            return refusal(conn, labeller, query_id, choice);
        }
        if self.inactive.get(&query.run) == Some(&RunStatus::Finished) {
            return Ok(AnswerOutcome::RunFinished);
        }
        let Some(lease) = query.lease_of(labeller).copied() else {
            return Ok(AnswerOutcome::NotLeased);
        };
        let check = query.kind.is_check();
        let completes = !check && query.answered_by.len() as i64 + 1 >= query.labels_required;
        let stored = if lease.swapped {
            choice.mirrored()
        } else {
            choice
        };
        // The trigger `label_counted` counts it, numbers the completion of the last label
        // and deletes the lease rows it releases.
        conn.prepare_cached(LABEL_SQL)?.execute(params![
            query_id,
            labeller,
            stored.as_str(),
            lease.leased_at,
            now.0,
            completes,
            lease.swapped
        ])?;

        let run = self.open[&query_id].run;
        if self.quotas.get(&run).copied().flatten().is_some() {
            *self.answered_in.entry((labeller, run)).or_default() += 1;
        }
        if check {
            self.since_check.insert(labeller, 0);
        } else {
            *self.since_check.entry(labeller).or_default() += 1;
            for repeat in self.repeats_of.get(&query_id).into_iter().flatten() {
                if let Some(OpenQuery {
                    kind: Kind::Repeat { eligible },
                    ..
                }) = self.open.get_mut(repeat)
                {
                    eligible.push(labeller);
                }
            }
        }
        if completes {
            if let Some(OpenQuery {
                kind: Kind::Preference { duplicates },
                ..
            }) = self.open.get(&query_id)
            {
                let mut settle = conn.prepare_cached(SETTLE_DUPLICATE_SQL)?;
                for &(duplicate, swapped) in duplicates {
                    settle.execute(params![duplicate, query_id, swapped])?;
                }
            }
            self.close(query_id);
        } else {
            let query = self.open.get_mut(&query_id).expect("looked up above");
            query.answered_by.push(labeller);
            query.leases.retain(|l| l.labeller != labeller);
            self.release(labeller, query_id);
            self.place(query_id, now.0);
        }
        Ok(AnswerOutcome::Stored {
            complete: completes,
        })
    }

    /// The open query `labeller` holds a live lease on, the one expiring first.
    fn held_live(&self, labeller: i64, now: i64) -> Option<i64> {
        self.held
            .get(&labeller)?
            .iter()
            .filter_map(|id| {
                let query = self.open.get(id)?;
                let lease = query.lease_of(labeller)?;
                (lease.expires_at > now && self.run_active(query.run))
                    .then_some((lease.expires_at, *id))
            })
            .min()
            .map(|(_, id)| id)
    }

    /// The first check waiting for `labeller`, if it is due one: it has given `check_every`
    /// preference answers since its last check.
    fn due_check(&self, labeller: i64) -> Option<i64> {
        let since = self.since_check.get(&labeller).copied().unwrap_or(0);
        if self.rules.check_every == 0 || since < self.rules.check_every {
            return None;
        }
        self.checks
            .iter()
            .map(|rank| &self.open[&rank.id])
            .find(|q| {
                !q.answered_by.contains(&labeller)
                    && !self.at_quota(labeller, q.run)
                    && match &q.kind {
                        Kind::Gold => true,
                        Kind::Repeat { eligible } => eligible.contains(&labeller),
                        Kind::Preference { .. } => false,
                    }
            })
            .map(|q| q.rank.id)
    }

    /// The first query in lease order with a free slot that `labeller` has not answered, in
    /// its run's quota: the first of those that entered `free` behind its cursor and of its
    /// walk from the cursor ([`cursor`]). The walk moves the cursor to where it stopped.
    fn first_free(&mut self, labeller: i64, now: i64) -> Option<i64> {
        let mut examined = 0;
        let mut behind = None;
        let mut forget = Vec::new();
        for rank in self.cursors.pending(labeller) {
            examined += 1;
            if !self.free.contains(&rank) {
                forget.push(rank);
                continue;
            }
            match self.open_to(rank.id, labeller, now) {
                Open::Yes => {
                    behind = Some(rank);
                    break;
                }
                Open::NotNow => {}
                Open::Never => forget.push(rank),
            }
        }
        for rank in forget {
            self.cursors.drop_pending(labeller, rank);
        }
        let walk = match self.cursors.start(labeller) {
            Some(at) => self.free.range(at..),
            None => self.free.range(..),
        };
        let (mut found, mut not_now, mut last) = (None, None, None);
        for &rank in walk {
            examined += 1;
            last = Some(rank);
            match self.open_to(rank.id, labeller, now) {
                Open::Yes => {
                    found = Some(rank);
                    break;
                }
                Open::NotNow => {
                    not_now.get_or_insert(rank);
                }
                Open::Never => {}
            }
        }
        // Every free query the walk passed over before this one is closed to it for good.
        if let Some(at) = not_now.or(found).or(last) {
            self.cursors.advance(labeller, at);
        }
        self.examined += examined;
        behind.or(found).map(|rank| rank.id)
    }

    /// Whether `labeller` may take open query `query_id` at `now`.
    fn open_to(&self, query_id: i64, labeller: i64, now: i64) -> Open {
        let query = &self.open[&query_id];
        if query.answered_by.contains(&labeller) || self.at_quota(labeller, query.run) {
            Open::Never
        } else if query.free_slots(now) > 0 {
            Open::Yes
        } else {
            Open::NotNow
        }
    }

    /// `rank` has a free slot: into `free`, and the cursors that passed it hear of it.
    fn enter_free(&mut self, rank: Rank) {
        if self.free.insert(rank) {
            self.cursors.entered(rank);
        }
    }

    /// Whether `labeller` has given run `run` the answers its quota asks for.
    fn at_quota(&self, labeller: i64, run: i64) -> bool {
        match self.quotas.get(&run).copied().flatten() {
            None => false,
            Some(quota) => self.answered_in.get(&(labeller, run)).copied().unwrap_or(0) >= quota,
        }
    }

    /// Put `query_id` in `free` if it has a free slot at `now`, else park it until its first
    /// live lease expires; neither while its run is not active.
    fn place(&mut self, query_id: i64, now: i64) {
        let Some(query) = self.open.get_mut(&query_id) else {
            return;
        };
        if self.inactive.contains_key(&query.run) {
            query.parked_until = None;
            self.free.remove(&query.rank);
            self.checks.remove(&query.rank);
            return;
        }
        if query.kind.is_check() {
            // Every labeller answers a check once: it has no slots to run out of.
            self.checks.insert(query.rank);
            return;
        }
        if query.free_slots(now) > 0 {
            query.parked_until = None;
            let rank = query.rank;
            self.enter_free(rank);
            return;
        }
        self.free.remove(&query.rank);
        let until = query
            .leases
            .iter()
            .map(|l| l.expires_at)
            .filter(|&t| t > now)
            .min()
            // No live lease and no free slot: k labels, which `close` would have removed.
            .unwrap_or(now);
        match query.parked_until {
            // Its entry comes up before `until` (a renewal moved the first expiry later) and
            // parks it again then: a renewal adds no entry to the heap (each one used to, a
            // stale entry per renewal for as long as the lease is held). Or it is this entry.
            Some(entry) if entry == until || (now < entry && entry <= until) => {}
            _ => {
                query.parked_until = Some(until);
                self.parked.push(Reverse((until, query_id)));
                self.compact_parked();
            }
        }
    }

    /// Rebuild `parked` from the open queries once its stale entries (of queries that were
    /// freed or closed before their entry came up) make it more than twice as large as the
    /// book plus [`PARKED_SLACK`]; each rebuild follows as many pushes or closes as it costs.
    /// Called after each push and each close, so the bound holds between any two calls.
    fn compact_parked(&mut self) {
        if self.parked.len() <= 2 * self.open.len() + PARKED_SLACK {
            return;
        }
        self.parked = self
            .open
            .iter()
            .filter_map(|(&id, query)| query.parked_until.map(|until| Reverse((until, id))))
            .collect();
    }

    /// Move the queries whose first lease has expired by `now` back to `free`.
    fn unpark(&mut self, now: i64) {
        while let Some(&Reverse((until, query_id))) = self.parked.peek() {
            if until > now {
                break;
            }
            self.parked.pop();
            if self
                .open
                .get(&query_id)
                .is_some_and(|q| q.parked_until == Some(until))
            {
                self.place(query_id, now);
            }
        }
    }

    /// The query has all its labels: it leaves the book with its leases.
    fn close(&mut self, query_id: i64) {
        let Some(query) = self.open.remove(&query_id) else {
            return;
        };
        self.free.remove(&query.rank);
        for lease in &query.leases {
            self.release(lease.labeller, query_id);
        }
        self.compact_parked();
    }

    fn release(&mut self, labeller: i64, query_id: i64) {
        if let Some(held) = self.held.get_mut(&labeller) {
            held.retain(|&id| id != query_id);
            if held.is_empty() {
                self.held.remove(&labeller);
            }
        }
    }
}

/// A fair coin from the operating system's generator (a new lease row's sides).
fn coin() -> rusqlite::Result<bool> {
    getrandom::u32()
        .map(|bits| bits & 1 == 1)
        .map_err(|err| rusqlite::Error::ToSqlConversionFailure(Box::new(err)))
}

/// Why an answer was not stored (the rare path: retries, conflicts, unknown ids), `choice`
/// being about the pair as the labeller's lease showed it.
fn refusal(
    conn: &Connection,
    labeller: i64,
    query_id: i64,
    choice: Choice,
) -> rusqlite::Result<AnswerOutcome> {
    let row: Option<(bool, Option<String>, bool)> = conn
        .prepare_cached(
            "SELECT q.completed_seq IS NOT NULL,
                    (SELECT choice FROM labels WHERE query_id = q.id AND labeller_id = ?2),
                    EXISTS (SELECT 1 FROM labels
                            WHERE query_id = q.id AND labeller_id = ?2 AND swapped)
             FROM queries q WHERE q.id = ?1",
        )?
        .query_row(params![query_id, labeller], |row| {
            Ok((row.get(0)?, row.get(1)?, row.get(2)?))
        })
        .optional()?;
    Ok(match row {
        None => AnswerOutcome::UnknownQuery,
        // The stored choice as that labeller saw the pair: as it answered it.
        Some((complete, Some(stored), swapped)) => match Choice::parse(&stored) {
            Some(stored) => {
                let seen = if swapped { stored.mirrored() } else { stored };
                if seen == choice {
                    AnswerOutcome::AlreadyStored { complete }
                } else {
                    AnswerOutcome::DifferentAnswer { stored: seen }
                }
            }
            None => {
                return Err(rusqlite::Error::FromSqlConversionFailure(
                    1,
                    rusqlite::types::Type::Text,
                    format!("unknown choice {stored:?} in labels").into(),
                ));
            }
        },
        Some((true, None, _)) => AnswerOutcome::AlreadyComplete,
        // Open, not answered by this labeller and no lease of it the book knows of.
        Some((false, None, _)) => AnswerOutcome::NotLeased,
    })
}

#[cfg(test)]
pub(crate) mod tests;
