//! The cheap path for a run's metric series (`GET /api/v1/runs/{run_id}/metrics`), which
//! anyone may read (issue 18, item 6).
//!
//! Thinning a long series in SQL still reads every row after `after` (about 50 ms of a core
//! for 50,000 points), and a page that opens asks for the whole series, so visitors reloading
//! the dashboard, or anyone asking on purpose, each made the server read the whole series
//! again, on the reader connections that the labellers' `GET next` needs for their clips.
//! Here each answer's JSON is kept, by run, names and `after`, while it is current:
//!
//! - **fresh**: nothing was posted to the run through this server since it was read, and it is
//!   at most [`FRESH_FOR`] old (the bound for points posted through another process sharing
//!   the store); a post bumps the run's version ([`SeriesCache::posted`]), so the trainer's
//!   newest points show on the next read;
//! - **one reading at a time**: a read that misses waits for any other reading under way and
//!   looks again before it reads, so visitors asking for the same series at once share one
//!   reading, and the store's readers never give more than one connection to these reads;
//! - **bounded**: at most [`MAX_ENTRIES`] answers are kept; past it the stale ones go, and if
//!   that is not enough, all of them.
//!
//! `rlhf_metric_series_reads_total{cache="hit"|"miss"}` (`GET /metrics`) counts the reads.

use std::collections::HashMap;
use std::future::Future;
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

use axum::body::Bytes;
use metrics::Counter;

/// How long a kept answer may be served, however little was posted.
pub const FRESH_FOR: Duration = Duration::from_secs(1);

/// How many answers are kept at most.
pub const MAX_ENTRIES: usize = 256;

/// What a read asks for: the run, the names (none: all of the run's) and `after`.
pub type Key = (i64, Option<Vec<String>>, i64);

#[derive(Debug)]
struct Entry {
    version: u64,
    read_at: Instant,
    json: Bytes,
}

#[derive(Debug, Default)]
struct Book {
    /// Posts through this server, by run.
    versions: HashMap<i64, u64>,
    entries: HashMap<Key, Entry>,
}

impl Book {
    fn version(&self, run_id: i64) -> u64 {
        self.versions.get(&run_id).copied().unwrap_or(0)
    }

    fn fresh(&self, key: &Key, now: Instant) -> Option<Bytes> {
        let entry = self.entries.get(key)?;
        (entry.version == self.version(key.0) && now.duration_since(entry.read_at) <= FRESH_FOR)
            .then(|| entry.json.clone())
    }

    fn keep(&mut self, key: Key, entry: Entry, now: Instant) {
        if self.entries.len() >= MAX_ENTRIES && !self.entries.contains_key(&key) {
            let versions = &self.versions;
            self.entries.retain(|(run_id, _, _), kept| {
                kept.version == versions.get(run_id).copied().unwrap_or(0)
                    && now.duration_since(kept.read_at) <= FRESH_FOR
            });
            if self.entries.len() >= MAX_ENTRIES {
                self.entries.clear();
            }
        }
        self.entries.insert(key, entry);
    }
}

/// The kept answers (see the module doc).
#[derive(Debug)]
pub struct SeriesCache {
    book: Mutex<Book>,
    reading: tokio::sync::Mutex<()>,
    hits: Counter,
    misses: Counter,
}

impl SeriesCache {
    /// An empty cache counting its reads into `hits` and `misses`.
    pub fn new(hits: Counter, misses: Counter) -> SeriesCache {
        SeriesCache {
            book: Mutex::new(Book::default()),
            reading: tokio::sync::Mutex::new(()),
            hits,
            misses,
        }
    }

    /// Points were posted to `run_id`: what was kept of it is stale.
    pub fn posted(&self, run_id: i64) {
        let mut book = self.book.lock().unwrap_or_else(PoisonError::into_inner);
        *book.versions.entry(run_id).or_insert(0) += 1;
    }

    /// The answer for `key`: the kept one while it is fresh, else `read`'s, kept. An error of
    /// `read` is returned and nothing is kept.
    pub async fn get<E, F, Fut>(&self, key: Key, read: F) -> Result<Bytes, E>
    where
        F: FnOnce() -> Fut,
        Fut: Future<Output = Result<Bytes, E>>,
    {
        if let Some(json) = self.lookup(&key) {
            self.hits.increment(1);
            return Ok(json);
        }
        let _reading = self.reading.lock().await;
        // Another reading may have kept it while this one waited.
        if let Some(json) = self.lookup(&key) {
            self.hits.increment(1);
            return Ok(json);
        }
        self.misses.increment(1);
        // The version before the reading: a post while it reads leaves the answer stale.
        let version = self.lock().version(key.0);
        let read_at = Instant::now();
        let json = read().await?;
        let entry = Entry {
            version,
            read_at,
            json: json.clone(),
        };
        self.lock().keep(key, entry, Instant::now());
        Ok(json)
    }

    fn lookup(&self, key: &Key) -> Option<Bytes> {
        self.lock().fresh(key, Instant::now())
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Book> {
        self.book.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// How many answers are kept (for the tests).
    pub fn len(&self) -> usize {
        self.lock().entries.len()
    }

    /// Whether nothing is kept.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn cache() -> SeriesCache {
        SeriesCache::new(Counter::noop(), Counter::noop())
    }

    async fn get(cache: &SeriesCache, key: Key, reads: &AtomicUsize, json: &str) -> Bytes {
        let json = Bytes::from(json.to_owned());
        cache
            .get(key, || async {
                reads.fetch_add(1, Ordering::SeqCst);
                Ok::<_, ()>(json)
            })
            .await
            .expect("read")
    }

    #[tokio::test]
    async fn a_fresh_answer_is_served_again_and_a_post_makes_it_stale() {
        let cache = cache();
        let reads = AtomicUsize::new(0);
        let key = (1, None, -1);
        assert_eq!(get(&cache, key.clone(), &reads, "a").await, "a");
        assert_eq!(get(&cache, key.clone(), &reads, "b").await, "a");
        assert_eq!(reads.load(Ordering::SeqCst), 1);
        // Another run's post changes nothing here; this run's does.
        cache.posted(2);
        assert_eq!(get(&cache, key.clone(), &reads, "b").await, "a");
        cache.posted(1);
        assert_eq!(get(&cache, key.clone(), &reads, "b").await, "b");
        // Other names or another `after` are other answers.
        assert_eq!(
            get(&cache, (1, Some(vec!["x".into()]), -1), &reads, "c").await,
            "c"
        );
        assert_eq!(get(&cache, (1, None, 5), &reads, "d").await, "d");
        assert_eq!(reads.load(Ordering::SeqCst), 4);
    }

    #[tokio::test]
    async fn an_answer_is_fresh_for_a_second_only() {
        let cache = cache();
        let reads = AtomicUsize::new(0);
        let key = (1, None, -1);
        get(&cache, key.clone(), &reads, "a").await;
        std::thread::sleep(FRESH_FOR + Duration::from_millis(50));
        assert_eq!(get(&cache, key, &reads, "b").await, "b");
        assert_eq!(reads.load(Ordering::SeqCst), 2);
    }

    #[tokio::test]
    async fn readers_asking_at_once_share_one_reading() {
        let cache = Arc::new(cache());
        let reads = Arc::new(AtomicUsize::new(0));
        let tasks: Vec<_> = (0..16)
            .map(|_| {
                let (cache, reads) = (cache.clone(), reads.clone());
                tokio::spawn(async move {
                    cache
                        .get((1, None, -1), || async {
                            reads.fetch_add(1, Ordering::SeqCst);
                            tokio::time::sleep(Duration::from_millis(20)).await;
                            Ok::<_, ()>(Bytes::from_static(b"x"))
                        })
                        .await
                })
            })
            .collect();
        for task in tasks {
            assert_eq!(task.await.expect("task").expect("read"), "x");
        }
        assert_eq!(reads.load(Ordering::SeqCst), 1);
    }

    #[tokio::test]
    async fn a_failed_reading_keeps_nothing() {
        let cache = cache();
        let failed = cache
            .get((1, None, -1), || async { Err::<Bytes, _>("no") })
            .await;
        assert_eq!(failed, Err("no"));
        assert!(cache.is_empty());
    }

    #[tokio::test]
    async fn the_book_is_bounded() {
        let cache = cache();
        let reads = AtomicUsize::new(0);
        for after in 0..(3 * MAX_ENTRIES as i64) {
            get(&cache, (1, None, after), &reads, "a").await;
            assert!(cache.len() <= MAX_ENTRIES);
        }
    }
}
