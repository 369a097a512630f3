//! The lease book's rules, one test each, on an in-memory store with the real schema.

use super::*;

const MINUTE: Duration = Duration::from_secs(60);

/// A store with the real schema, one run, `labellers` labellers and the given queries
/// (labels required, priority).
pub(crate) fn store(labellers: i64, queries: &[(i64, f64)]) -> Connection {
    let conn = Connection::open_in_memory().expect("in-memory database");
    for migration in crate::db::MIGRATOR.iter() {
        conn.execute_batch(migration.sql.as_str())
            .unwrap_or_else(|err| panic!("migration {}: {err}", migration.description));
    }
    conn.execute(
        "INSERT INTO runs (name, env, created_at) VALUES ('r', 'Pendulum-v1', 0)",
        [],
    )
    .expect("run");
    for l in 1..=labellers {
        conn.execute(
            "INSERT INTO labellers (id, name, token_hash, created_at) VALUES (?1, 'l', ?2, 0)",
            params![l, l.to_le_bytes().to_vec()],
        )
        .expect("labeller");
    }
    add(&conn, queries);
    conn
}

fn add(conn: &Connection, queries: &[(i64, f64)]) {
    for (k, priority) in queries {
        conn.execute(
            "INSERT INTO queries (run_id, client_id, labels_required, priority, created_at)
             VALUES (1, hex(randomblob(8)), ?1, ?2, 0)",
            params![k, priority],
        )
        .expect("query");
        conn.execute(
            "INSERT INTO query_clips (query_id, left_clip, right_clip)
             VALUES (last_insert_rowid(), '{}', '{}')",
            [],
        )
        .expect("clips");
    }
}

/// A check after every `check_every` preference answers (0: none); pairs shown as posted.
fn checks(check_every: u64) -> Rules {
    Rules {
        check_every,
        swap_sides: false,
    }
}

fn lease(book: &mut Book, conn: &Connection, labeller: i64, now: i64) -> Option<i64> {
    book.lease_next(conn, labeller, UnixMillis(now), MINUTE)
        .expect("lease")
        .map(|l| l.query_id)
}

fn answer(book: &mut Book, conn: &Connection, labeller: i64, query: i64) -> AnswerOutcome {
    book.answer(conn, labeller, query, Choice::Left, UnixMillis(1))
        .expect("answer")
}

#[test]
fn highest_priority_first_then_oldest() {
    let conn = store(3, &[(1, 0.0), (1, 2.0), (1, 0.0), (1, 2.0)]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(2));
    assert_eq!(lease(&mut book, &conn, 2, 0), Some(4));
    assert_eq!(lease(&mut book, &conn, 3, 0), Some(1));
    // Asking again hands back the held lease.
    assert_eq!(lease(&mut book, &conn, 1, 5), Some(2));
}

#[test]
fn k_slots_then_expiry_frees_one() {
    let conn = store(4, &[(2, 0.0)]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(1));
    assert_eq!(lease(&mut book, &conn, 2, 10), Some(1));
    assert_eq!(lease(&mut book, &conn, 3, 20), None);
    // Labeller 1's lease (0 + 60 s) expires: its slot goes to labeller 3.
    assert_eq!(lease(&mut book, &conn, 3, 60_000), Some(1));
    assert_eq!(lease(&mut book, &conn, 4, 60_001), None);
    // The late answer of labeller 1 is still accepted: the query needs two labels.
    assert_eq!(
        answer(&mut book, &conn, 1, 1),
        AnswerOutcome::Stored { complete: false }
    );
    assert_eq!(
        answer(&mut book, &conn, 3, 1),
        AnswerOutcome::Stored { complete: true }
    );
    assert_eq!(
        answer(&mut book, &conn, 2, 1),
        AnswerOutcome::AlreadyComplete
    );
    assert_eq!(lease(&mut book, &conn, 4, 60_002), None);
}

#[test]
fn answers_are_checked_against_leases_and_labels() {
    let conn = store(2, &[(2, 0.0)]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    assert_eq!(answer(&mut book, &conn, 1, 1), AnswerOutcome::NotLeased);
    assert_eq!(answer(&mut book, &conn, 1, 9), AnswerOutcome::UnknownQuery);
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(1));
    assert_eq!(
        answer(&mut book, &conn, 1, 1),
        AnswerOutcome::Stored { complete: false }
    );
    assert_eq!(
        answer(&mut book, &conn, 1, 1),
        AnswerOutcome::AlreadyStored { complete: false }
    );
    assert_eq!(
        book.answer(&conn, 1, 1, Choice::Right, UnixMillis(2))
            .expect("answer"),
        AnswerOutcome::DifferentAnswer {
            stored: Choice::Left
        }
    );
    // Labeller 1 answered it: never leased to it again.
    assert_eq!(lease(&mut book, &conn, 1, 1), None);
}

#[test]
fn a_reloaded_book_matches_the_one_that_wrote_the_store() {
    let conn = store(3, &[(2, 0.0), (1, 0.0), (3, 1.0)]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(3));
    answer(&mut book, &conn, 1, 3);
    assert_eq!(lease(&mut book, &conn, 2, 0), Some(3));
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(1));
    let mut reloaded = Book::load(&conn, UnixMillis(1), checks(0)).expect("reload");
    for book in [&mut book, &mut reloaded] {
        assert_eq!(lease(book, &conn, 1, 1), Some(1), "held lease handed back");
        assert_eq!(lease(book, &conn, 3, 1), Some(3), "the third slot of 3");
    }
}

#[test]
fn only_an_active_runs_queries_are_leased() {
    let conn = store(2, &[(1, 0.0), (1, 0.0)]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(1));
    let set = |book: &mut Book, status| {
        book.set_run_status(&conn, 1, status, UnixMillis(1))
            .expect("status")
    };
    assert!(set(&mut book, RunStatus::Paused));
    assert!(
        !book
            .set_run_status(&conn, 9, RunStatus::Paused, UnixMillis(1))
            .expect("status")
    );
    assert_eq!(lease(&mut book, &conn, 2, 1), None, "paused");
    assert_eq!(
        lease(&mut book, &conn, 1, 1),
        None,
        "a held lease is not handed back"
    );
    // A reloaded book reads the status from the store.
    let mut reloaded = Book::load(&conn, UnixMillis(1), checks(0)).expect("reload");
    assert_eq!(lease(&mut reloaded, &conn, 2, 1), None);
    assert_eq!(
        answer(&mut book, &conn, 1, 1),
        AnswerOutcome::Stored { complete: true },
        "an answer on a held lease is taken while paused"
    );
    assert!(set(&mut book, RunStatus::Active));
    assert_eq!(lease(&mut book, &conn, 2, 2), Some(2));
    assert!(set(&mut book, RunStatus::Finished));
    assert_eq!(answer(&mut book, &conn, 2, 2), AnswerOutcome::RunFinished);
    assert_eq!(lease(&mut book, &conn, 1, 2), None);
}

/// Add a query of run 1 with `columns` (SQL) set to `values` beside the usual ones.
fn add_kind(conn: &Connection, columns: &str, values: &str) -> i64 {
    conn.execute(
        &format!(
            "INSERT INTO queries (run_id, client_id, labels_required, priority, created_at,
                                  {columns})
             VALUES (1, hex(randomblob(8)), 1, 0, 0, {values})"
        ),
        [],
    )
    .expect("query");
    let id = conn.last_insert_rowid();
    conn.execute(
        "INSERT INTO query_clips (query_id, left_clip, right_clip) VALUES (?1, '{}', '{}')",
        [id],
    )
    .expect("clips");
    id
}

#[test]
fn a_check_comes_after_every_n_preference_answers_once_per_labeller() {
    let conn = store(2, &[(1, 0.0); 6]);
    let gold = add_kind(&conn, "gold", "'left'");
    let mut book = Book::load(&conn, UnixMillis(0), checks(2)).expect("load");
    // Answered one millisecond apart, as a reloaded book orders them by time.
    let mut t = 0;
    let mut answer_next = |book: &mut Book, labeller| {
        t += 1;
        let id = lease(book, &conn, labeller, t)?;
        let outcome = book
            .answer(&conn, labeller, id, Choice::Left, UnixMillis(t))
            .expect("answer");
        assert_eq!(
            outcome,
            AnswerOutcome::Stored {
                complete: id != gold
            }
        );
        Some(id)
    };
    let served: Vec<_> = (0..5).map(|_| answer_next(&mut book, 1)).collect();
    assert_eq!(
        served,
        [Some(1), Some(2), Some(gold), Some(3), Some(4)],
        "the gold pair after two answers, once"
    );
    // A gold pair never completes: labeller 2 gets it too, after its own two answers.
    let served: Vec<_> = (0..3).map(|_| answer_next(&mut book, 2)).collect();
    assert_eq!(served, [Some(5), Some(6), Some(gold)]);
    // Reloaded: labeller 1 has answered two preferences since its check, labeller 2 none.
    let mut reloaded = Book::load(&conn, UnixMillis(100), checks(2)).expect("reload");
    let gold2 = add_kind(&conn, "gold", "'right'");
    reloaded.refresh(&conn, UnixMillis(100)).expect("refresh");
    assert_eq!(lease(&mut reloaded, &conn, 1, 100), Some(gold2));
    assert_eq!(
        lease(&mut reloaded, &conn, 2, 100),
        None,
        "not due: nothing waiting"
    );
    // With check_every 0 no check is ever leased (labeller 1's lease on gold2 expired).
    let later = 100 + 61_000;
    let mut none = Book::load(&conn, UnixMillis(later), checks(0)).expect("load");
    assert_eq!(lease(&mut none, &conn, 1, later), None);
    assert_eq!(lease(&mut reloaded, &conn, 1, later), Some(gold2));
}

#[test]
fn a_repeat_goes_only_to_those_who_answered_its_query() {
    let conn = store(2, &[(2, 0.0), (1, 0.0), (1, 0.0)]);
    let repeat = add_kind(&conn, "repeat_of, swapped", "1, 1");
    let mut book = Book::load(&conn, UnixMillis(0), checks(1)).expect("load");
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(1));
    answer(&mut book, &conn, 1, 1);
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(repeat));
    answer(&mut book, &conn, 1, repeat);
    // Labeller 2 has not answered query 1 yet: no repeat for it after query 1's slot…
    assert_eq!(lease(&mut book, &conn, 2, 0), Some(1));
    answer(&mut book, &conn, 2, 1);
    // …but once it has, the repeat is its check.
    assert_eq!(lease(&mut book, &conn, 2, 0), Some(repeat));
    assert_eq!(
        answer(&mut book, &conn, 2, repeat),
        AnswerOutcome::Stored { complete: false }
    );
    let (done,): (Option<i64>,) = conn
        .query_row(
            "SELECT completed_seq FROM queries WHERE id = ?1",
            [repeat],
            |r| Ok((r.get(0)?,)),
        )
        .expect("row");
    assert_eq!(done, None, "a check is never a preference");
}

#[test]
fn a_duplicate_is_never_leased_and_completes_with_its_query() {
    let conn = store(1, &[(1, 0.0)]);
    let dup = add_kind(&conn, "duplicate_of, swapped", "1, 1");
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    let later = add_kind(&conn, "duplicate_of", "1");
    book.refresh(&conn, UnixMillis(0)).expect("refresh");
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(1));
    assert_eq!(
        answer(&mut book, &conn, 1, 1),
        AnswerOutcome::Stored { complete: true }
    );
    assert_eq!(
        lease(&mut book, &conn, 1, 0),
        None,
        "the duplicates are not served"
    );
    let counts = |id: i64| -> (i64, i64, Option<i64>) {
        conn.query_row(
            "SELECT n_left, n_right, completed_seq FROM queries WHERE id = ?1",
            [id],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
        )
        .expect("row")
    };
    assert_eq!(counts(1), (1, 0, Some(1)));
    assert_eq!(
        counts(dup),
        (0, 1, Some(2)),
        "swapped: left there is right here"
    );
    assert_eq!(counts(later), (1, 0, Some(3)));
}

#[test]
fn new_queries_are_seen_at_the_next_refresh() {
    let conn = store(1, &[]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    assert_eq!(lease(&mut book, &conn, 1, 0), None);
    add(&conn, &[(1, -0.0), (1, 0.0)]);
    book.refresh(&conn, UnixMillis(0)).expect("refresh");
    assert_eq!(
        lease(&mut book, &conn, 1, 0),
        Some(1),
        "−0.0 is 0.0: oldest first"
    );
}

/// The pick of the lease order before cursors: the first free query from the start that
/// `labeller` has not answered and whose run's quota it has not reached.
fn first_free_from_the_start(book: &Book, labeller: i64, now: i64) -> Option<i64> {
    book.free
        .iter()
        .map(|rank| &book.open[&rank.id])
        .find(|q| {
            q.free_slots(now) > 0
                && !q.answered_by.contains(&labeller)
                && !book.at_quota(labeller, q.run)
        })
        .map(|q| q.rank.id)
}

#[test]
fn a_pick_does_not_walk_again_what_the_labeller_answered() {
    // One labeller alone through 2,000 queries needing 2 labels: each stays open behind it.
    let conn = store(2, &[(2, 0.0); 2000]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    let mut slowest = 0;
    for id in 1..=2000 {
        let before = book.examined;
        assert_eq!(lease(&mut book, &conn, 1, 0), Some(id));
        slowest = slowest.max(book.examined - before);
        answer(&mut book, &conn, 1, id);
    }
    // Walking from the start looked at `id` queries for the id-th pick (2,001,000 in all).
    assert!(slowest <= 2, "a pick looked at {slowest} queries");
    assert!(book.examined <= 2 * 2000, "{} looked at", book.examined);
    assert_eq!(lease(&mut book, &conn, 1, 0), None, "answered them all");
    assert_eq!(
        lease(&mut book, &conn, 2, 0),
        Some(1),
        "the oldest for the other"
    );
}

/// A small seeded generator for the randomised test (xorshift64*).
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 33) % n
    }
}

#[test]
fn the_cursor_pick_is_the_pick_from_the_start() {
    // Leases, answers, expiries, new queries of any priority, pauses: every lease is the one
    // the walk from the start would have chosen.
    let labellers = 6;
    let conn = store(labellers, &[]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    let mut rng = Rng(0x5eed_0018);
    let mut now = 0;
    let mut paused = false;
    let mut compared = 0;
    for _ in 0..4000 {
        match rng.below(20) {
            0 => {
                let n = 1 + rng.below(30) as usize;
                let queries: Vec<(i64, f64)> = (0..n)
                    .map(|_| (1 + rng.below(3) as i64, rng.below(3) as f64))
                    .collect();
                add(&conn, &queries);
                book.refresh(&conn, UnixMillis(now)).expect("refresh");
            }
            1 => now += rng.below(40_000) as i64,
            2 => {
                paused = !paused;
                let status = if paused {
                    RunStatus::Paused
                } else {
                    RunStatus::Active
                };
                book.set_run_status(&conn, 1, status, UnixMillis(now))
                    .expect("status");
            }
            3..=10 => {
                let labeller = 1 + rng.below(labellers as u64) as i64;
                book.unpark(now);
                let expected = book
                    .held_live(labeller, now)
                    .or_else(|| book.due_check(labeller))
                    .or_else(|| first_free_from_the_start(&book, labeller, now));
                assert_eq!(lease(&mut book, &conn, labeller, now), expected);
                compared += 1;
            }
            _ => {
                let labeller = 1 + rng.below(labellers as u64) as i64;
                let held = book
                    .held
                    .get(&labeller)
                    .and_then(|held| held.first().copied());
                if let Some(query) = held {
                    book.answer(&conn, labeller, query, Choice::Left, UnixMillis(now))
                        .expect("answer");
                }
            }
        }
        now += 1;
    }
    assert!(compared > 1000);
}

#[test]
fn a_labeller_who_stops_asking_loses_its_cursor_not_its_queries() {
    let conn = store(2, &[(1, 0.0)]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(1));
    answer(&mut book, &conn, 1, 1);
    assert_eq!(book.cursors.len(), 1);
    // More higher-priority queries than a cursor remembers, all behind labeller 1's.
    add(&conn, &[(1, 5.0); cursor::MAX_PENDING + 1]);
    book.refresh(&conn, UnixMillis(0)).expect("refresh");
    assert_eq!(book.cursors.len(), 0, "dropped");
    assert_eq!(lease(&mut book, &conn, 1, 0), Some(2), "the first of them");
}

#[test]
fn a_renewal_adds_nothing_to_the_parked_heap() {
    let conn = store(2, &[(1, 0.0)]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    for t in 0..10_000 {
        assert_eq!(lease(&mut book, &conn, 1, t), Some(1), "renewed");
    }
    assert_eq!(book.parked.len(), 1);
    // The lease runs until 9,999 + 60,000: not free when the first lease would have expired…
    assert_eq!(lease(&mut book, &conn, 2, 60_000), None);
    assert_eq!(lease(&mut book, &conn, 2, 69_998), None);
    // …and free once the last renewal has.
    assert_eq!(lease(&mut book, &conn, 2, 69_999), Some(1));
    assert_eq!(book.parked.len(), 1, "parked by labeller 2's lease");
}

#[test]
fn stale_parked_entries_are_bounded_by_the_book() {
    // Each query parked by its lease and closed by its answer long before the lease's end.
    let n = 3 * PARKED_SLACK;
    let conn = store(1, &vec![(1, 0.0); n]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    for id in 1..=n as i64 {
        assert_eq!(lease(&mut book, &conn, 1, id), Some(id));
        answer(&mut book, &conn, 1, id);
        assert!(book.parked.len() <= 2 * book.open.len() + PARKED_SLACK);
    }
    assert!(
        book.parked.len() <= PARKED_SLACK + 1,
        "{}",
        book.parked.len()
    );
}

#[test]
fn a_lease_keeps_its_sides_and_its_answer_is_stored_about_the_posted_pair() {
    let conn = store(1, &vec![(1, 0.0); 64]);
    let rules = Rules {
        check_every: 0,
        swap_sides: true,
    };
    let mut book = Book::load(&conn, UnixMillis(0), rules).expect("load");
    let (mut seen, mut asked) = ([0; 2], Vec::new());
    for t in 0..64 {
        let first = book
            .lease_next(&conn, 1, UnixMillis(t), MINUTE)
            .expect("lease")
            .expect("a query");
        // Renewed, after a reload, after the lease expired: the same sides.
        let renewed = book
            .lease_next(&conn, 1, UnixMillis(t), MINUTE)
            .expect("renew");
        let mut reloaded = Book::load(&conn, UnixMillis(t), rules).expect("reload");
        let again = reloaded
            .lease_next(&conn, 1, UnixMillis(t + 120_000), MINUTE)
            .expect("lease");
        assert_eq!(renewed.map(|l| l.swapped), Some(first.swapped));
        assert_eq!(again.map(|l| l.swapped), Some(first.swapped));
        seen[usize::from(first.swapped)] += 1;
        // "Left" about what was shown: the posted right clip when swapped.
        let outcome = book
            .answer(&conn, 1, first.query_id, Choice::Left, UnixMillis(t))
            .expect("answer");
        assert_eq!(outcome, AnswerOutcome::Stored { complete: true });
        asked.push((first.query_id, first.swapped));
    }
    assert!(seen[0] > 0 && seen[1] > 0, "both orders: {seen:?}");
    for (query, swapped) in asked {
        let (stored, n_left, n_right, label_swapped): (String, i64, i64, bool) = conn
            .query_row(
                "SELECT l.choice, q.n_left, q.n_right, l.swapped FROM labels l
                 JOIN queries q ON q.id = l.query_id WHERE l.query_id = ?1",
                [query],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
            )
            .expect("label");
        let expected = if swapped { "right" } else { "left" };
        assert_eq!(stored, expected, "query {query}");
        assert_eq!((n_left, n_right), if swapped { (0, 1) } else { (1, 0) });
        assert_eq!(label_swapped, swapped);
        // A retry is judged as the labeller saw the pair.
        let retry = book
            .answer(&conn, 1, query, Choice::Left, UnixMillis(99))
            .expect("retry");
        assert_eq!(retry, AnswerOutcome::AlreadyStored { complete: true });
        let changed = book
            .answer(&conn, 1, query, Choice::Right, UnixMillis(99))
            .expect("changed");
        assert_eq!(
            changed,
            AnswerOutcome::DifferentAnswer {
                stored: Choice::Left
            }
        );
    }
}

#[test]
fn without_swap_sides_every_pair_is_shown_as_posted() {
    let conn = store(1, &vec![(1, 0.0); 32]);
    let mut book = Book::load(&conn, UnixMillis(0), checks(0)).expect("load");
    for t in 0..32 {
        let lease = book
            .lease_next(&conn, 1, UnixMillis(t), MINUTE)
            .expect("lease")
            .expect("a query");
        assert!(!lease.swapped);
        answer(&mut book, &conn, 1, lease.query_id);
    }
}
