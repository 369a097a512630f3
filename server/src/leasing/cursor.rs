//! Where each labeller's walk through the lease order starts: a lease pick whose cost does
//! not grow with the open queries the labeller has already answered (issue 18, item 2).
//!
//! The first query a labeller may take is the first in [`Book::free`](super::Book) that it has
//! not answered and whose run's quota it has not reached. Both reasons to pass a query over
//! hold for as long as the query is open, so a labeller's next walk can start where its last
//! one stopped instead of passing the same queries over again (a labeller who answered 20,000
//! queries that still wait for others' labels walked all of them on every `GET next`). Only a
//! query that entered the free set behind the cursor since can be missed; each such query is
//! remembered for the labellers it went in behind ([`Cursors::entered`]), and the pick is the
//! first of those and of the walk's. A labeller with more than [`MAX_PENDING`] of them
//! (one who stopped asking while queries kept coming back) loses its cursor and walks from
//! the start next time, which is what every walk did before: the memory stays bounded.

use std::collections::{BTreeSet, HashMap};
use std::ops::Bound;

use super::Rank;

/// Queries remembered for one labeller before its cursor is dropped.
pub(super) const MAX_PENDING: usize = 64;

/// One labeller's place in the lease order.
#[derive(Debug)]
struct Cursor {
    /// Every free query ranked before this one is closed to the labeller for good, except…
    at: Rank,
    /// …these, which entered the free set behind the cursor since (some may have left it).
    pending: BTreeSet<Rank>,
}

/// The labellers' cursors, and who to tell when a query enters the free set.
#[derive(Debug, Default)]
pub(super) struct Cursors {
    of: HashMap<i64, Cursor>,
    /// (cursor, labeller) for every labeller with a cursor, in lease order.
    by_rank: BTreeSet<(Rank, i64)>,
}

impl Cursors {
    /// Where `labeller`'s walk starts: `None` for the start of the lease order.
    pub(super) fn start(&self, labeller: i64) -> Option<Rank> {
        self.of.get(&labeller).map(|c| c.at)
    }

    /// The queries that entered the free set behind `labeller`'s cursor, in lease order.
    pub(super) fn pending(&self, labeller: i64) -> impl Iterator<Item = Rank> + '_ {
        self.of
            .get(&labeller)
            .into_iter()
            .flat_map(|c| c.pending.iter().copied())
    }

    /// Forget a remembered query (it left the free set, or is closed to the labeller).
    pub(super) fn drop_pending(&mut self, labeller: i64, rank: Rank) {
        if let Some(cursor) = self.of.get_mut(&labeller) {
            cursor.pending.remove(&rank);
        }
    }

    /// `labeller`'s walk stopped at `at`: every free query before it is closed to it for good.
    pub(super) fn advance(&mut self, labeller: i64, at: Rank) {
        match self.of.get_mut(&labeller) {
            Some(cursor) => {
                if cursor.at != at {
                    self.by_rank.remove(&(cursor.at, labeller));
                    self.by_rank.insert((at, labeller));
                    cursor.at = at;
                }
            }
            None => {
                self.of.insert(
                    labeller,
                    Cursor {
                        at,
                        pending: BTreeSet::new(),
                    },
                );
                self.by_rank.insert((at, labeller));
            }
        }
    }

    /// `rank` entered the free set: remember it for every labeller whose cursor is past it.
    pub(super) fn entered(&mut self, rank: Rank) {
        let behind: Vec<i64> = self
            .by_rank
            .range((Bound::Excluded((rank, i64::MAX)), Bound::Unbounded))
            .map(|&(_, labeller)| labeller)
            .collect();
        for labeller in behind {
            let Some(cursor) = self.of.get_mut(&labeller) else {
                continue;
            };
            cursor.pending.insert(rank);
            if cursor.pending.len() > MAX_PENDING {
                self.by_rank.remove(&(cursor.at, labeller));
                self.of.remove(&labeller);
            }
        }
    }

    /// Cursors held (for the tests).
    #[cfg(test)]
    pub(super) fn len(&self) -> usize {
        self.of.len()
    }
}
