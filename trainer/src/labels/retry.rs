//! The one retry policy towards the labelling server: while it is unavailable (not reached,
//! timed out, a 5xx), wait 0.1 s, then twice as long each time up to 5 s, and start again from
//! 0.1 s after a call that got through. [`Backoff`] is the schedule; [`with_retry`] applies it
//! to one call. The label-bot and the server worker keep one [`Backoff`] across their rounds
//! (the worker waits on a condition variable, so that a stop request cuts the wait short).
//!
//! Hand-written rather than a crate: the policy is two constants and a doubling, and what the
//! callers need is the next wait (they wait in their own way), not a retry loop.

use super::client::CallError;
use anyhow::{Result, bail};
use reqwest::StatusCode;
use std::time::Duration;

/// The first wait after a failed call.
pub const FIRST_BACKOFF: Duration = Duration::from_millis(100);
/// The longest wait between two attempts.
pub const MAX_BACKOFF: Duration = Duration::from_secs(5);

/// Exponential backoff: 0.1 s, 0.2 s, 0.4 s, … capped at 5 s.
#[derive(Clone, Debug)]
pub struct Backoff {
    next: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            next: FIRST_BACKOFF,
        }
    }
}

impl Backoff {
    /// How long to wait before the next attempt; the wait after it doubles (up to the cap).
    pub fn wait(&mut self) -> Duration {
        let wait = self.next;
        self.next = (wait * 2).min(MAX_BACKOFF);
        wait
    }

    /// A call got through: the next failure waits [`FIRST_BACKOFF`] again.
    pub fn reset(&mut self) {
        self.next = FIRST_BACKOFF;
    }
}

/// Calls `f` until it does not fail with [`CallError::Unavailable`], sleeping as [`Backoff`]
/// says and logging what it waits for. Any other error is returned naming `what`;
/// `--admin-token` is named when the token was refused.
pub fn with_retry<T>(what: &str, mut f: impl FnMut() -> Result<T, CallError>) -> Result<T> {
    let mut backoff = Backoff::default();
    let mut attempts = 0;
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(CallError::Unavailable(why)) => {
                attempts += 1;
                let wait = backoff.wait();
                if attempts == 1 || attempts % 5 == 0 {
                    tracing::warn!(%why, attempts, retry_in = ?wait, "waiting for the labelling server: {what}");
                }
                std::thread::sleep(wait);
            }
            Err(CallError::Refused { status, body, .. })
                if status == StatusCode::UNAUTHORIZED || status == StatusCode::FORBIDDEN =>
            {
                bail!("--admin-token: the server refused it while {what} ({status}): {body}")
            }
            Err(e) => bail!("{what}: the server {e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_waits_double_up_to_the_cap_and_start_over_after_a_success() {
        let mut b = Backoff::default();
        let waits: Vec<u128> = (0..8).map(|_| b.wait().as_millis()).collect();
        assert_eq!(waits, [100, 200, 400, 800, 1600, 3200, 5000, 5000]);
        b.reset();
        assert_eq!(b.wait(), FIRST_BACKOFF);
    }
}
