//! The RLHF loop, top to bottom (paper §2, Figure 1; seed §3.2, Figure 2). One
//! [`Rlhf::iterate`] is one PPO batch plus everything the preference pipeline does around it:
//!
//! 1. PPO collects a rollout on envs wrapped by [`RewardWrapper`] — it sees only r̂, which the
//!    loop adds over the whole rollout in one batched pass of the latest model ([`add_r_hat`],
//!    [`Ppo::iterate_relabelled`]) — and updates the policy;
//! 2. the wrappers' transitions are cut into segments ([`SegmentCollector`]), and r̂ is compared
//!    with the true r over the batch's steps (Spearman, Pearson);
//! 3. the query schedule says how many queries are due; pairs are selected from the recent
//!    segments (random or by ensemble disagreement) and sent to the [`PreferenceSource`] — at
//!    most up to `--max-pending` unanswered ones: at the bound, the loop waits for labels
//!    before the next batch instead of running ahead of a slow crowd;
//! 4. answered pairs (μ from the seed's table; incomparable discarded) go to the reward model;
//! 5. the reward-model updates due (one per `reward_updates_every` env steps, at most
//!    `--reward-tail` after the last label) run inline (`--sync-reward`) or on the refit
//!    thread, which publishes each new model to the wrappers; the loop waits for that thread
//!    when it is more than `--reward-max-lag` updates behind.
//!
//! The caller owns the outer loop (logging, evaluation, checkpoints), as with [`Ppo`].

use super::config::{QuerySelection, RlhfConfig};
use super::correlation::{pearson, spearman};
use super::fit::{FitConfig, RewardLearner};
use super::metrics::{IterationMetrics, QueryTotals};
use super::refit::{Refit, Snapshot};
use super::reward_model::{Pair, RewardModel};
use super::schedule::QuerySchedule;
use super::segment::{Segment, SegmentCollector, Transition};
use super::select::{PairIndex, coverage_pairs, disagreement_pairs, entropy_pairs, random_pairs};
use super::wrapper::{Explore, RewardWrapper};
use crate::env::{Env, VecEnv, make};
use crate::labels::source::{Answered, PreferenceSource, Query};
use crate::ppo::{Ppo, PpoConfig};
use anyhow::Result;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

/// Offsets of the run's seed for each generator, so every one is seeded from it and none
/// shares a stream with another.
pub mod seeds {
    pub const REWARD_INIT: u64 = 0x5EED_0001;
    pub const REWARD_FIT: u64 = 0x5EED_0002;
    pub const QUERIES: u64 = 0x5EED_0003;
    pub const TEACHER: u64 = 0x5EED_0004;
    pub const RANDOM_POLICY: u64 = 0x5EED_0005;
}

/// The RLHF loop's state: PPO on wrapped envs, the preference pipeline, the reward learner.
pub struct Rlhf {
    pub cfg: RlhfConfig,
    pub ppo: Ppo,
    pub envs: VecEnv,
    env_id: String,
    fps: f64,
    transitions: Receiver<Transition>,
    collector: SegmentCollector,
    /// The most recent segments, the pool queries are drawn from.
    pool: VecDeque<Segment>,
    schedule: QuerySchedule,
    source: Box<dyn PreferenceSource>,
    refit: Option<Refit>,
    rng: ChaCha8Rng,
    pub queries: QueryTotals,
    reward_updates_asked: usize,
    /// Reward-model updates asked since the last labelled answer arrived (for --reward-tail).
    updates_since_label: usize,
    /// With `--query-selection coverage`: every pair asked so far, as the concatenated input
    /// rows of its two segments (the k-center greedy's centres).
    asked_points: Vec<Vec<f32>>,
    /// Per env copy: the running true and predicted returns of the current episode.
    episode_true: Vec<f64>,
    episode_pred: Vec<f64>,
    predict_nanos: Arc<AtomicU64>,
    /// With `--explore-coef`: RUNE's bonus, added with r̂ over each rollout.
    explore: Option<Explore>,
    /// Steps each env copy has taken (the bonus's schedule counts them).
    copy_steps: usize,
    /// r̂ of the last rollout's steps in `(T, N)` order, the order its transitions arrive in.
    rollout_predictions: Vec<f64>,
    on_wait: Option<OnWait>,
}

/// What the policy is paid besides r̂: RUNE's bonus (`--explore-coef`) and the bonus for
/// every step taken (`--alive-bonus`).
#[derive(Clone, Copy, Debug, Default)]
pub struct Bonuses {
    pub explore: Option<Explore>,
    pub alive: f64,
}

/// Adds r̂ to the rewards of a rollout's rows `(T, N)` of `obs` and `actions`, each row in one
/// batched pass, plus RUNE's bonus β·std where `bonuses.explore` is on, β taken at each row's
/// step of its env copy (`first_step` + t), plus `bonuses.alive` on every row. Returns r̂ of
/// each row.
pub fn add_r_hat(
    model: &RewardModel,
    bonuses: Bonuses,
    first_step: usize,
    num_envs: usize,
    obs: &[f32],
    actions: &[f32],
    rewards: &mut [f64],
) -> Vec<f64> {
    let (r_hat, std) = model.predict_rows_with_std(obs, actions);
    for (k, reward) in rewards.iter_mut().enumerate() {
        let beta = bonuses
            .explore
            .map_or(0.0, |e| e.beta(first_step + k / num_envs));
        *reward += r_hat[k] + beta * std[k] + bonuses.alive;
    }
    r_hat
}

/// The random policy's segments before PPO starts are given up on when no env copy has
/// completed one in this many segment lengths of steps: the initial queries are asked about
/// the segments there are, or the run stops if there are fewer than two.
const STALLED_SEGMENTS: usize = 200;

/// Where the loop says what it is waiting for.
type OnWait = Box<dyn FnMut(&str) + Send>;

/// How often the loop says what it waits for.
const WAIT_REPORT_EVERY: Duration = Duration::from_secs(2);
/// How often the loop looks for answers while it waits.
const WAIT_POLL: Duration = Duration::from_millis(50);

impl Rlhf {
    /// Wraps `num_envs` copies of `env_id`, builds PPO, the reward model and its learner,
    /// everything seeded from `seed`.
    pub fn new(
        cfg: RlhfConfig,
        ppo_cfg: PpoConfig,
        env_id: &str,
        seed: u64,
        total_steps: usize,
        source: Box<dyn PreferenceSource>,
    ) -> Result<Self> {
        cfg.validate().map_err(anyhow::Error::msg)?;
        let spec = crate::env::spec(env_id)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ seeds::REWARD_INIT);
        let model = RewardModel::new(
            spec.obs_dim,
            spec.act_dim,
            cfg.reward_hidden,
            cfg.ensemble,
            &mut rng,
        );
        let learner = RewardLearner::new(
            model,
            FitConfig::from_config(&cfg),
            seed ^ seeds::REWARD_FIT,
        );
        Self::with_learner(cfg, ppo_cfg, env_id, seed, total_steps, source, learner)
    }

    /// As [`Rlhf::new`] with a given learner (e.g. one restored from a run folder).
    pub fn with_learner(
        cfg: RlhfConfig,
        ppo_cfg: PpoConfig,
        env_id: &str,
        seed: u64,
        total_steps: usize,
        source: Box<dyn PreferenceSource>,
        learner: RewardLearner,
    ) -> Result<Self> {
        let spec = crate::env::spec(env_id)?;
        let refit = Refit::start(learner, cfg.sync_reward, cfg.reward_max_lag);
        let (tx, transitions) = channel();
        let predict_nanos = Arc::new(AtomicU64::new(0));
        let envs = (0..ppo_cfg.num_envs)
            .map(|i| -> Result<Box<dyn Env>> {
                let wrapper = RewardWrapper::new(
                    make(env_id)?,
                    i,
                    refit.snapshot().clone(),
                    tx.clone(),
                    predict_nanos.clone(),
                );
                let wrapper = wrapper.deferred();
                let wrapper = if cfg.absorbing_reward {
                    wrapper.with_absorbing_reward(ppo_cfg.gamma, spec.max_episode_steps)
                } else {
                    wrapper
                };
                Ok(Box::new(if cfg.never_terminate {
                    wrapper.never_terminating()
                } else {
                    wrapper
                }))
            })
            .collect::<Result<Vec<_>>>()?;
        // RUNE's bonus ends where the queries do (counted in each copy's steps).
        let explore_until = if cfg.query_until > 0.0 {
            (cfg.query_until * total_steps as f64) as usize
        } else {
            total_steps
        } / ppo_cfg.num_envs.max(1);
        let explore = (cfg.explore_coef > 0.0).then_some(Explore {
            coef: cfg.explore_coef,
            until: explore_until,
        });
        let mut envs = VecEnv::from_envs(envs);
        envs.reset(seed);
        let ppo = Ppo::new(
            ppo_cfg.clone(),
            spec.id,
            spec.obs_dim,
            spec.act_dim,
            seed,
            total_steps,
        );
        Ok(Self {
            collector: SegmentCollector::new(
                ppo_cfg.num_envs,
                cfg.segment_len,
                spec.obs_dim,
                spec.act_dim,
                cfg.terminated_segments,
            ),
            pool: VecDeque::new(),
            schedule: QuerySchedule::from_config(&cfg, total_steps),
            source,
            refit: Some(refit),
            rng: ChaCha8Rng::seed_from_u64(seed ^ seeds::QUERIES),
            queries: QueryTotals::default(),
            reward_updates_asked: 0,
            updates_since_label: 0,
            asked_points: Vec::new(),
            episode_true: vec![0.0; ppo_cfg.num_envs],
            episode_pred: vec![0.0; ppo_cfg.num_envs],
            predict_nanos,
            explore,
            copy_steps: 0,
            rollout_predictions: Vec::new(),
            on_wait: None,
            env_id: spec.id.to_string(),
            fps: spec.fps,
            transitions,
            cfg,
            ppo,
            envs,
        })
    }

    fn refit(&mut self) -> &mut Refit {
        self.refit
            .as_mut()
            .expect("the learner is only taken by finish")
    }

    /// The shared snapshot of the latest reward model.
    pub fn snapshot(&self) -> &Arc<Snapshot> {
        self.refit
            .as_ref()
            .expect("the learner is only taken by finish")
            .snapshot()
    }

    /// Where the loop says what it is waiting for (default: the log, every 2 s).
    pub fn set_on_wait(&mut self, f: impl FnMut(&str) + Send + 'static) {
        self.on_wait = Some(Box::new(f));
    }

    /// Queries asked and not yet answered.
    pub fn pending(&self) -> usize {
        self.source.pending()
    }

    /// What the preference source is waiting for, if anything.
    pub fn source_status(&self) -> Option<String> {
        self.source.status()
    }

    /// Continues counting from a restored run: PPO's counters and the queries already asked.
    pub fn restore_counters(&mut self, global_step: usize, update: usize, queries: QueryTotals) {
        self.ppo.global_step = global_step;
        self.ppo.update = update;
        self.queries = queries;
        self.reward_updates_asked = global_step / self.cfg.reward_updates_every;
    }

    /// Before PPO starts: segments of a uniformly random policy, `initial_queries` about them,
    /// and [`RlhfConfig::initial_updates`] reward-model updates on the answers. Returns them.
    pub fn initial_queries(&mut self) -> Result<Vec<Answered>> {
        let n = self.cfg.initial().saturating_sub(self.queries.asked);
        if n == 0 {
            return Ok(Vec::new());
        }
        let spec = self.envs.spec().clone();
        let mut rng = ChaCha8Rng::seed_from_u64(self.ppo.global_step as u64 ^ seeds::RANDOM_POLICY);
        let wanted = (2 * n).min(self.cfg.query_pool).max(2);
        let mut action = vec![0.0f32; self.envs.num_envs() * spec.act_dim];
        // The step of each env copy at which the pool last grew: a random policy whose every
        // episode ends before --segment-len steps completes no segment, and would loop forever.
        let (mut grew_at, mut pool_len) = (self.copy_steps, self.pool.len());
        while self.pool.len() < wanted {
            if self.pool.len() > pool_len {
                (grew_at, pool_len) = (self.copy_steps, self.pool.len());
            }
            let stalled = self.copy_steps - grew_at;
            if stalled > STALLED_SEGMENTS * self.cfg.segment_len && self.pool.len() >= 2 {
                // Rare long episodes gave some segments: ask about those (pairs share segments).
                tracing::warn!(
                    "the random policy on {} completed {} of the {wanted} segments wanted (no \
                     new one in {} steps); asking the {n} initial queries about those",
                    spec.id,
                    self.pool.len(),
                    stalled * self.envs.num_envs()
                );
                break;
            }
            if stalled > STALLED_SEGMENTS * self.cfg.segment_len {
                anyhow::bail!(
                    "no complete segment in {} steps of the random policy on {}: its episodes \
                     end before --segment-len {} steps ({} of the {wanted} segments wanted so \
                     far); use a shorter --segment-len, or --terminated-segments pad to keep \
                     the segments a termination cuts short",
                    stalled * self.envs.num_envs(),
                    spec.id,
                    self.cfg.segment_len,
                    self.pool.len()
                );
            }
            for (j, a) in action.iter_mut().enumerate() {
                let d = j % spec.act_dim;
                *a = rng.random_range(spec.action_low[d]..=spec.action_high[d]);
            }
            self.envs.step(&action);
            self.copy_steps += 1;
            let (mut corr_r, mut corr_t) = (Vec::new(), Vec::new());
            self.drain(&mut corr_r, &mut corr_t, &mut Vec::new(), &mut Vec::new());
        }
        self.ask(n)?;
        // The reward model is pretrained on these before PPO starts: wait for all of them.
        let (answers, _) = self.wait_for_labels(1, "the initial queries")?;
        let updates = self.cfg.initial_updates(self.queries.labelled);
        self.refit().pretrain(updates);
        Ok(answers)
    }

    /// Receives answers until fewer than `bound` queries are unanswered; says what it waits
    /// for (`what`) every [`WAIT_REPORT_EVERY`]. Returns the answers and the time waited.
    fn wait_for_labels(&mut self, bound: usize, what: &str) -> Result<(Vec<Answered>, Duration)> {
        let start = Instant::now();
        let mut answers = Vec::new();
        let mut reported: Option<Instant> = None;
        loop {
            answers.extend(self.receive()?);
            let pending = self.source.pending();
            if pending < bound {
                return Ok((answers, start.elapsed()));
            }
            if reported.is_none_or(|t| t.elapsed() >= WAIT_REPORT_EVERY) {
                reported = Some(Instant::now());
                let mut msg = format!(
                    "waiting for labels: {pending} queries unanswered ({what}), {} received so far",
                    self.queries.labelled + self.queries.discarded
                );
                if let Some(s) = self.source.status() {
                    msg.push_str("; ");
                    msg.push_str(&s);
                }
                match &mut self.on_wait {
                    Some(f) => f(&msg),
                    None => tracing::info!("{msg}"),
                }
            }
            std::thread::sleep(WAIT_POLL);
        }
    }

    /// One PPO batch and the preference pipeline around it.
    pub fn iterate(&mut self) -> Result<IterationMetrics> {
        // 0. At the pending bound, wait for labels instead of running ahead of the labellers.
        let (mut answers, time_waiting) = match self.cfg.max_pending {
            0 => (Vec::new(), Duration::ZERO),
            bound if self.source.pending() >= bound => {
                self.wait_for_labels(bound, &format!("--max-pending {bound}"))?
            }
            _ => (Vec::new(), Duration::ZERO),
        };
        let nanos_before = self.predict_nanos.load(Ordering::Relaxed);
        // 1. PPO on r̂, which is added over the whole rollout at once: one batched forward
        //    pass of the latest model (and RUNE's bonus on the members' spread).
        let model = self.snapshot().load();
        let bonuses = Bonuses {
            explore: self.explore,
            alive: self.cfg.alive_bonus,
        };
        let (first_step, n) = (self.copy_steps, self.envs.num_envs());
        let (predict_nanos, predictions) = (&self.predict_nanos, &mut self.rollout_predictions);
        let ppo = self.ppo.iterate_relabelled(
            &mut self.envs,
            Some(&mut |obs, actions, rewards| {
                let t = Instant::now();
                *predictions =
                    add_r_hat(&model.model, bonuses, first_step, n, obs, actions, rewards);
                predict_nanos.fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
            }),
        );
        self.copy_steps += self.ppo.cfg.num_steps;
        let start = Instant::now();
        let mut m = IterationMetrics {
            ppo,
            ..Default::default()
        };

        // 2. Segments, episode returns and the r̂-vs-r correlation over the batch's steps.
        let (mut pred, mut truth) = (Vec::new(), Vec::new());
        self.drain(
            &mut pred,
            &mut truth,
            &mut m.true_returns,
            &mut m.predicted_returns,
        );
        m.spearman = spearman(&pred, &truth);
        m.pearson = pearson(&pred, &truth);

        // 3. Queries due by the schedule, 4. answers into the preference set.
        let mut due = self
            .schedule
            .due(self.ppo.global_step)
            .saturating_sub(self.queries.asked);
        if self.cfg.max_pending > 0 {
            // Those over the bound stay due: the schedule asks them once labels arrive.
            due = due.min(self.cfg.max_pending.saturating_sub(self.source.pending()));
        }
        if due > 0 && self.pool.len() >= 2 {
            self.ask(due)?;
        }
        answers.extend(self.receive()?);
        m.answers = answers;
        m.time_waiting = time_waiting;

        // 5. Reward-model updates due: one per --reward-updates-every steps, but no more than
        //    --reward-tail after the last new label (then r̂ stays fixed until labels arrive).
        if m.answers.iter().any(|a| a.mu().is_some()) {
            self.updates_since_label = 0;
        }
        let target = self.ppo.global_step / self.cfg.reward_updates_every;
        let mut n = target.saturating_sub(self.reward_updates_asked);
        self.reward_updates_asked = target;
        if self.cfg.reward_tail > 0 {
            n = n.min(
                self.cfg
                    .reward_tail
                    .saturating_sub(self.updates_since_label),
            );
        }
        self.updates_since_label += n;
        m.time_reward_wait = self.refit().update(n);

        let p = self.snapshot().load();
        m.model_version = p.version;
        m.fit = p.stats;
        m.queries = self.queries;
        m.pending = self.source.pending();
        m.time_predict =
            Duration::from_nanos(self.predict_nanos.load(Ordering::Relaxed) - nanos_before);
        m.time_rlhf = start.elapsed();
        Ok(m)
    }

    /// Takes every transition the wrappers sent: into segments, episode sums and the
    /// correlation inputs.
    fn drain(
        &mut self,
        pred: &mut Vec<f64>,
        truth: &mut Vec<f64>,
        true_returns: &mut Vec<f64>,
        pred_returns: &mut Vec<f64>,
    ) {
        let predictions = std::mem::take(&mut self.rollout_predictions);
        let mut model = None;
        let mut arrived = 0;
        while let Ok(mut tr) = self.transitions.try_recv() {
            // The wrappers leave r̂ to the rollout's batch; steps outside a rollout (the random
            // policy's before the first queries) are predicted one by one.
            if tr.predicted_reward.is_nan() {
                tr.predicted_reward = match predictions.get(arrived) {
                    Some(&p) => p,
                    None => model
                        .get_or_insert_with(|| self.snapshot().load())
                        .model
                        .predict(&tr.obs, &tr.action),
                };
            }
            arrived += 1;
            pred.push(tr.predicted_reward);
            truth.push(tr.true_reward);
            let i = tr.env_index;
            self.episode_true[i] += tr.true_reward;
            self.episode_pred[i] += tr.predicted_reward;
            if tr.done {
                true_returns.push(std::mem::take(&mut self.episode_true[i]));
                pred_returns.push(std::mem::take(&mut self.episode_pred[i]));
            }
            if let Some(seg) = self.collector.push(&tr) {
                self.pool.push_back(seg);
                if self.pool.len() > self.cfg.query_pool {
                    self.pool.pop_front();
                }
            }
        }
    }

    /// Selects `n` pairs from the pool and asks the source about them.
    fn ask(&mut self, n: usize) -> Result<()> {
        let pairs: Vec<PairIndex> = match self.cfg.selection() {
            QuerySelection::Disagreement => {
                let features: Vec<Vec<f32>> = self.pool.iter().map(Segment::features).collect();
                let model = self.snapshot().load();
                disagreement_pairs(
                    &features,
                    n,
                    self.cfg.candidates_per_query,
                    &model.model,
                    &mut self.rng,
                )
            }
            QuerySelection::Entropy => {
                let features: Vec<Vec<f32>> = self.pool.iter().map(Segment::features).collect();
                let model = self.snapshot().load();
                entropy_pairs(
                    &features,
                    n,
                    self.cfg.candidates_per_query,
                    &model.model,
                    &mut self.rng,
                )
            }
            QuerySelection::Coverage => {
                let features: Vec<Vec<f32>> = self.pool.iter().map(Segment::features).collect();
                let in_dim = self.pool[0].obs_dim + self.pool[0].act_dim;
                let picked = coverage_pairs(
                    &features,
                    &self.asked_points,
                    in_dim,
                    n,
                    self.cfg.candidates_per_query,
                    &mut self.rng,
                );
                self.asked_points.extend(
                    picked
                        .iter()
                        .map(|p| [features[p.left].clone(), features[p.right].clone()].concat()),
                );
                picked
            }
            QuerySelection::Random => random_pairs(self.pool.len(), n, &mut self.rng),
        };
        let queries = pairs
            .into_iter()
            .map(|p| {
                self.queries.asked += 1;
                Query {
                    id: self.queries.asked as u64,
                    left: self.pool[p.left].to_clip(&self.env_id, self.fps),
                    right: self.pool[p.right].to_clip(&self.env_id, self.fps),
                }
            })
            .collect();
        self.source.ask(queries)
    }

    /// Collects answers: μ from the seed's table into the learner; incomparable discarded.
    fn receive(&mut self) -> Result<Vec<Answered>> {
        let answers = self.source.poll()?;
        let pairs = self.pairs_from(&answers);
        self.refit().add(pairs);
        Ok(answers)
    }

    /// The training pairs of answers, counting labelled and discarded ones.
    pub fn pairs_from(&mut self, answers: &[Answered]) -> Vec<Pair> {
        let mut pairs = Vec::new();
        for a in answers {
            match Pair::from_answer(&a.query.left, &a.query.right, a.counts) {
                Some(pair) => {
                    self.queries.labelled += 1;
                    pairs.push(pair);
                }
                None => self.queries.discarded += 1,
            }
        }
        pairs
    }

    /// Stops the refit thread and returns the learner (for the final checkpoint).
    pub fn finish(&mut self) -> RewardLearner {
        self.refit.take().expect("finish is called once").finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A three-member model of 3-d observations and 1-d actions, and a rollout of `rows`
    /// random rows for it: (model, obs, actions).
    fn model_and_rollout(seed: u64, rows: usize) -> (RewardModel, Vec<f32>, Vec<f32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let model = RewardModel::new(3, 1, 16, 3, &mut rng);
        let obs = (0..3 * rows).map(|_| rng.random_range(-1.0..1.0)).collect();
        let actions = (0..rows).map(|_| rng.random_range(-2.0..2.0)).collect();
        (model, obs, actions)
    }

    /// Over a rollout the loop pays r̂ on every row and RUNE's bonus β·std with β at the row's
    /// step of its env copy: rows of the same step share β, later steps get less, and past
    /// `until` nothing but r̂ is paid.
    #[test]
    fn a_rollout_is_paid_r_hat_and_the_bonus_at_each_rows_step() {
        let (n, t_max) = (2, 4);
        let (model, obs, actions) = model_and_rollout(2, n * t_max);
        let explore = Explore {
            coef: 0.5,
            until: 12,
        };
        let mut rewards = vec![1.0; n * t_max];
        let bonuses = Bonuses {
            explore: Some(explore),
            alive: 0.0,
        };
        let r_hat = add_r_hat(&model, bonuses, 9, n, &obs, &actions, &mut rewards);
        let (_, std) = model.predict_rows_with_std(&obs, &actions);
        for k in 0..n * t_max {
            let beta = 0.5 * (1.0 - (9 + k / n) as f64 / 12.0).max(0.0);
            assert!(
                (rewards[k] - (1.0 + r_hat[k] + beta * std[k])).abs() < 1e-12,
                "row {k}"
            );
            assert!(std[k] > 0.0);
        }
        // Steps 9, 10, 11 pay a falling bonus, step 12 (the last two rows) none.
        assert!((rewards[7] - (1.0 + r_hat[7])).abs() < 1e-12);
        let mut plain = vec![1.0; n * t_max];
        add_r_hat(&model, Bonuses::default(), 9, n, &obs, &actions, &mut plain);
        let bonus: Vec<f64> = rewards.iter().zip(&plain).map(|(a, b)| a - b).collect();
        assert!(bonus[0] / std[0] > bonus[2] / std[2] && bonus[2] / std[2] > bonus[4] / std[4]);
        assert!((bonus[0] / std[0] - bonus[1] / std[1]).abs() < 1e-12);
    }

    /// `--alive-bonus` is paid on every row of a rollout on top of r̂ (and of RUNE's bonus),
    /// and r̂ itself, which the segments and metrics keep, is what it was without it.
    #[test]
    fn the_alive_bonus_is_paid_on_every_row_and_r_hat_stays() {
        let (n, t_max) = (2, 3);
        let (model, obs, actions) = model_and_rollout(3, n * t_max);
        let explore = Some(Explore {
            coef: 0.5,
            until: 100,
        });
        // The rewards and r̂ of the rollout paid with this alive bonus.
        let pay = |alive: f64| {
            let mut rewards = vec![0.0; n * t_max];
            let bonuses = Bonuses { explore, alive };
            let r_hat = add_r_hat(&model, bonuses, 0, n, &obs, &actions, &mut rewards);
            (rewards, r_hat)
        };
        let ((plain, r_plain), (paid, r_paid)) = (pay(0.0), pay(0.75));
        assert_eq!(r_plain, r_paid);
        for k in 0..n * t_max {
            assert!((paid[k] - plain[k] - 0.75).abs() < 1e-12, "row {k}");
        }
    }
}
