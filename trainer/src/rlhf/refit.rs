//! Publishing the reward model, and refitting it inline or on its own thread (paper §2: "the
//! reward predictor is trained asynchronously"; seed Figure 1).
//!
//! The policy's envs read r̂ through a [`Snapshot`]: an `Arc` of the latest published model
//! behind a lock that is only held to clone or swap that `Arc`, plus a version counter the
//! wrappers poll (one atomic load per env step) so they re-read only when a new model appears.
//! No lock is ever held across an env step or a training step.
//!
//! - [`Refit::Sync`] (`--sync-reward`): updates run inline when the loop asks for them, so a
//!   run is a pure function of its seed.
//! - [`Refit::Async`] (the default): a thread owns the [`RewardLearner`]; the loop sends it new
//!   pairs and "n updates are due"; it trains while PPO collects and publishes after each
//!   update. A slow learner makes the policy see an older model, never a blocked env, and at
//!   most `max_lag` updates older: past that, [`Refit::update`] waits for the thread, and
//!   while it waits the thread trains the ensemble's members in parallel on the idle core.
//!   The fit before PPO starts ([`Refit::pretrain`]) is parallel too.

use super::fit::{FitStats, RewardLearner};
use super::reward_model::{Pair, RewardModel};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, RwLock};
use std::thread::JoinHandle;

/// A published model and the learner's statistics at the time.
#[derive(Clone, Debug)]
pub struct Published {
    pub model: RewardModel,
    pub stats: FitStats,
    pub version: u64,
}

/// The latest published model, shared by the learner and every reward wrapper.
#[derive(Debug)]
pub struct Snapshot {
    current: RwLock<Arc<Published>>,
    version: AtomicU64,
    /// Set while the loop waits for the learner: its core is idle, so the learner trains the
    /// members in parallel ([`RewardLearner::update_parallel`], the same result) until it
    /// has caught up.
    policy_waiting: AtomicBool,
}

impl Snapshot {
    pub fn new(model: RewardModel) -> Arc<Self> {
        Arc::new(Self {
            current: RwLock::new(Arc::new(Published {
                model,
                stats: FitStats::default(),
                version: 0,
            })),
            version: AtomicU64::new(0),
            policy_waiting: AtomicBool::new(false),
        })
    }

    /// The version of the latest model: a cheap check before [`Snapshot::load`].
    pub fn version(&self) -> u64 {
        self.version.load(Ordering::Acquire)
    }

    /// The latest model (an `Arc` clone under a momentary read lock).
    pub fn load(&self) -> Arc<Published> {
        self.current.read().expect("snapshot lock poisoned").clone()
    }

    /// Publishes a copy of the learner's model.
    pub fn publish(&self, learner: &RewardLearner) {
        let version = self.version() + 1;
        let p = Arc::new(Published {
            model: learner.model.clone(),
            stats: learner.stats,
            version,
        });
        *self.current.write().expect("snapshot lock poisoned") = p;
        self.version.store(version, Ordering::Release);
    }
}

/// What the loop tells the training thread.
pub enum Msg {
    Add(Vec<Pair>),
    Update(usize),
    /// Updates with the members trained in parallel, done before anything else is read.
    Pretrain(usize),
    Stop,
}

/// Where the reward model is trained.
pub enum Refit {
    Sync {
        learner: Box<RewardLearner>,
        snapshot: Arc<Snapshot>,
    },
    Async {
        tx: Sender<Msg>,
        handle: Option<JoinHandle<RewardLearner>>,
        snapshot: Arc<Snapshot>,
        /// Updates asked so far (the thread publishes once per update done).
        asked: u64,
        /// At most this many asked updates may be undone when [`Refit::update`] returns.
        max_lag: u64,
    },
}

/// How often [`Refit::update`] looks whether the thread has caught up.
const LAG_POLL: std::time::Duration = std::time::Duration::from_micros(200);

impl Refit {
    /// Publishes the learner's initial model and, unless `sync`, starts the training thread,
    /// which may fall at most `max_lag` updates behind the updates asked.
    pub fn start(learner: RewardLearner, sync: bool, max_lag: usize) -> Self {
        let snapshot = Snapshot::new(learner.model.clone());
        if sync {
            return Refit::Sync {
                learner: Box::new(learner),
                snapshot,
            };
        }
        let (tx, rx) = channel();
        let snap = snapshot.clone();
        let handle = std::thread::Builder::new()
            .name("reward-refit".into())
            .spawn(move || refit_thread(learner, rx, snap))
            .expect("spawning the reward-model thread");
        Refit::Async {
            tx,
            handle: Some(handle),
            snapshot,
            asked: 0,
            max_lag: max_lag as u64,
        }
    }

    pub fn snapshot(&self) -> &Arc<Snapshot> {
        match self {
            Refit::Sync { snapshot, .. } | Refit::Async { snapshot, .. } => snapshot,
        }
    }

    /// Hands newly labelled pairs to the learner.
    pub fn add(&mut self, pairs: Vec<Pair>) {
        if pairs.is_empty() {
            return;
        }
        match self {
            Refit::Sync { learner, .. } => learner.add(pairs),
            Refit::Async { tx, .. } => tx
                .send(Msg::Add(pairs))
                .expect("the reward-model thread stopped"),
        }
    }

    /// Asks for `n` updates: done now (sync) or queued for the thread (async). Async, it then
    /// waits while more than `max_lag` asked updates are undone, so a slow learner (a busy
    /// machine) slows the policy down instead of leaving it on a stale reward; returns the
    /// time waited.
    pub fn update(&mut self, n: usize) -> std::time::Duration {
        let start = std::time::Instant::now();
        match self {
            Refit::Sync { learner, snapshot } => {
                if n > 0 {
                    for _ in 0..n {
                        learner.update();
                    }
                    snapshot.publish(learner);
                }
                std::time::Duration::ZERO
            }
            Refit::Async {
                tx,
                snapshot,
                asked,
                max_lag,
                ..
            } => {
                if n > 0 {
                    *asked += n as u64;
                    tx.send(Msg::Update(n))
                        .expect("the reward-model thread stopped");
                }
                if asked.saturating_sub(snapshot.version()) > *max_lag {
                    snapshot.policy_waiting.store(true, Ordering::Release);
                    while asked.saturating_sub(snapshot.version()) > *max_lag {
                        std::thread::sleep(LAG_POLL);
                    }
                    snapshot.policy_waiting.store(false, Ordering::Release);
                }
                start.elapsed()
            }
        }
    }

    /// The fit before PPO starts: `n` updates, each member on a thread of its own (the policy
    /// waits for them, so both cores are free), then published. Returns when all are done.
    pub fn pretrain(&mut self, n: usize) {
        if n == 0 {
            return;
        }
        match self {
            Refit::Sync { learner, snapshot } => {
                for _ in 0..n {
                    learner.pretrain_update();
                }
                snapshot.publish(learner);
            }
            Refit::Async {
                tx,
                snapshot,
                asked,
                ..
            } => {
                *asked += n as u64;
                tx.send(Msg::Pretrain(n))
                    .expect("the reward-model thread stopped");
                while snapshot.version() < *asked {
                    std::thread::sleep(LAG_POLL);
                }
            }
        }
    }

    /// Stops the thread (dropping updates still queued) and returns the learner.
    pub fn finish(self) -> RewardLearner {
        match self {
            Refit::Sync { learner, .. } => *learner,
            Refit::Async { tx, mut handle, .. } => {
                let _ = tx.send(Msg::Stop);
                handle
                    .take()
                    .expect("joined once")
                    .join()
                    .expect("the reward-model thread panicked")
            }
        }
    }
}

fn refit_thread(
    mut learner: RewardLearner,
    rx: Receiver<Msg>,
    snapshot: Arc<Snapshot>,
) -> RewardLearner {
    let mut due = 0usize;
    loop {
        // Block for work when idle; between updates take whatever has arrived.
        let msg = if due == 0 {
            rx.recv().ok()
        } else {
            rx.try_recv().ok()
        };
        match msg {
            Some(Msg::Add(p)) => learner.add(p),
            Some(Msg::Update(n)) => due += n,
            Some(Msg::Pretrain(n)) => {
                for _ in 0..n {
                    learner.pretrain_update();
                    snapshot.publish(&learner);
                }
            }
            Some(Msg::Stop) => return learner,
            None if due == 0 => return learner, // the loop is gone
            None => {
                if snapshot.policy_waiting.load(Ordering::Acquire) {
                    learner.update_parallel();
                } else {
                    learner.update();
                }
                snapshot.publish(&learner);
                due -= 1;
            }
        }
    }
}
