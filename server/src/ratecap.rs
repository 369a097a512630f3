//! The per-labeller answer cap (`--max-answers-per-minute`): a token bucket per labeller,
//! holding a twelfth of a minute's answers (at least one) and refilled at the cap's rate, so
//! a labeller can answer a few pairs quickly but not keep it up. An answer beyond it is 429
//! with `Retry-After` ([`crate::error::ApiError::TooManyAnswers`]); the labelling page keeps
//! the answer and sends it again then.

use std::collections::HashMap;
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

/// The buckets of every labeller who answered since start-up.
#[derive(Debug)]
pub struct AnswerCap {
    per_minute: u32,
    buckets: Mutex<HashMap<i64, Bucket>>,
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    tokens: f64,
    at: Instant,
}

impl AnswerCap {
    pub fn new(per_minute: u32) -> AnswerCap {
        AnswerCap {
            per_minute: per_minute.max(1),
            buckets: Mutex::new(HashMap::new()),
        }
    }

    pub fn per_minute(&self) -> u32 {
        self.per_minute
    }

    /// Answers a labeller may give in a burst.
    fn capacity(&self) -> f64 {
        f64::from(self.per_minute.div_ceil(12).max(1))
    }

    /// Take one answer's token for `labeller` at `now`: `Ok` if there was one, else how long
    /// until there is.
    pub fn take(&self, labeller: i64, now: Instant) -> Result<(), Duration> {
        let rate = f64::from(self.per_minute) / 60.0; // tokens per second
        let capacity = self.capacity();
        let mut buckets = self.buckets.lock().unwrap_or_else(PoisonError::into_inner);
        let bucket = buckets.entry(labeller).or_insert(Bucket {
            tokens: capacity,
            at: now,
        });
        let elapsed = now.saturating_duration_since(bucket.at).as_secs_f64();
        bucket.tokens = (bucket.tokens + elapsed * rate).min(capacity);
        bucket.at = now;
        if bucket.tokens >= 1.0 {
            bucket.tokens -= 1.0;
            Ok(())
        } else {
            Err(Duration::from_secs_f64((1.0 - bucket.tokens) / rate))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_burst_then_the_rate() {
        let cap = AnswerCap::new(24); // a burst of 2, then one every 2.5 s
        let t0 = Instant::now();
        assert_eq!(cap.take(1, t0), Ok(()));
        assert_eq!(cap.take(1, t0), Ok(()));
        let wait = cap.take(1, t0).expect_err("the third is over the cap");
        assert!((wait.as_secs_f64() - 2.5).abs() < 1e-9, "{wait:?}");
        // Another labeller has a bucket of their own.
        assert_eq!(cap.take(2, t0), Ok(()));
        // 2.5 s later one more token has come back, and only one.
        let t1 = t0 + Duration::from_millis(2500);
        assert_eq!(cap.take(1, t1), Ok(()));
        assert!(cap.take(1, t1).is_err());
        // A long pause refills no more than the burst.
        let t2 = t1 + Duration::from_secs(3600);
        assert_eq!(cap.take(1, t2), Ok(()));
        assert_eq!(cap.take(1, t2), Ok(()));
        assert!(cap.take(1, t2).is_err());
    }

    #[test]
    fn a_small_cap_still_allows_one_answer() {
        let cap = AnswerCap::new(1);
        let t0 = Instant::now();
        assert_eq!(cap.take(1, t0), Ok(()));
        let wait = cap.take(1, t0).expect_err("over");
        assert!((wait.as_secs_f64() - 60.0).abs() < 1e-9, "{wait:?}");
    }
}
