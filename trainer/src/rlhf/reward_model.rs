//! The reward predictor r̂(o, a) and its loss (paper §2.2.3, seed §2).
//!
//! Each ensemble member is a tanh MLP `[o, a] → 64 → 64 → 1`. Preferences are modelled with
//! Bradley–Terry over the segments' summed predictions,
//!
//! ```text
//! P̂[σ¹ ≻ σ²] = exp Σ r̂(o¹ₜ, a¹ₜ) / (exp Σ r̂(o¹ₜ, a¹ₜ) + exp Σ r̂(o²ₜ, a²ₜ)) = sigmoid(S¹ − S²)
//! loss(r̂) = −Σ μ(1)·log P̂[σ¹ ≻ σ²] + μ(2)·log P̂[σ² ≻ σ¹]
//! ```
//!
//! with μ from the seed's table (left (1, 0), right (0, 1), equal (0.5, 0.5); incomparable pairs
//! never reach the loss). Under the paper's random-labeller assumption the model's P̂ is mixed
//! with a coin: P = ρ·0.5 + (1 − ρ)·P̂, ρ = 0.1.
//!
//! **Normalisation.** We follow the paper, not the seed's batch norm: the loss sees raw
//! outputs, and each member keeps running statistics (mean, variance; momentum 0.1, like batch
//! norm's running averages) of its raw outputs over the training minibatches' steps. The reward
//! the policy receives is the mean over members of (raw − mean)/std, so it has zero mean and
//! unit standard deviation on the labelled data. The loss only fixes the ordering of segment
//! returns, not the rewards' offset, so the normalisation is what pins r̂'s scale for PPO.

use crate::nn::io::{self, Checkpoint};
use crate::nn::mlp::ONE_ROW_WIDTH;
use crate::nn::normalize::RunningMeanStd;
use crate::nn::{Mlp, MlpCache};
use anyhow::{Context, Result};
use rand::Rng;
use std::collections::HashMap;
use std::path::Path;

/// Normalised inputs are clipped to ±this (as the policy's observations are).
pub const INPUT_CLIP: f32 = 10.0;

/// Momentum of a member's running output statistics.
pub const STATS_MOMENTUM: f64 = 0.1;

/// One labelled comparison as the reward model trains on it.
#[derive(Clone, Debug, PartialEq)]
pub struct Pair {
    /// `(T¹, obs_dim + act_dim)`: rows [o_t, a_t] of σ¹.
    pub left: Vec<f32>,
    /// `(T², obs_dim + act_dim)`: rows of σ².
    pub right: Vec<f32>,
    /// μ over (σ¹, σ²).
    pub mu: [f64; 2],
}

impl Pair {
    /// The pair cut to `len` steps of each segment (rows of width `d`), from steps
    /// `starts[0]` of σ¹ and `starts[1]` of σ²; a segment shorter than `len` stays whole.
    pub fn window(&self, d: usize, len: usize, starts: [usize; 2]) -> Pair {
        let cut = |seg: &[f32], start: usize| {
            let t = seg.len() / d;
            let (start, len) = if t <= len { (0, t) } else { (start, len) };
            seg[start * d..(start + len) * d].to_vec()
        };
        Pair {
            left: cut(&self.left, starts[0]),
            right: cut(&self.right, starts[1]),
            mu: self.mu,
        }
    }
}

impl Pair {
    /// The pair of an answered query: both clips' features ([`super::segment::clip_features`])
    /// and μ from its labels' counts (`None`: all incomparable, so the pair is discarded). The
    /// one way from an answer to training data, for the loop and for a resumed run alike.
    pub fn from_answer(
        left: &wire::Clip,
        right: &wire::Clip,
        counts: wire::Counts,
    ) -> Option<Self> {
        counts.mu().map(|mu| Pair {
            left: super::segment::clip_features(left),
            right: super::segment::clip_features(right),
            mu,
        })
    }
}

/// The loss of one pair and its derivative by the left segment's summed prediction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairLoss {
    /// −μ₁·log P − μ₂·log(1 − P).
    pub loss: f64,
    /// ∂loss/∂S¹ (and ∂loss/∂S² = −∂loss/∂S¹).
    pub d_s1: f64,
    /// P, the modelled probability that σ¹ is preferred (after the random-labeller mix).
    pub p_left: f64,
}

/// The Bradley–Terry cross-entropy of one pair with summed predictions `s1`, `s2`.
/// `random_rate` ρ mixes in a labeller who answers at random: P = ρ/2 + (1 − ρ)·sigmoid(s1 − s2).
pub fn pair_loss(s1: f64, s2: f64, mu: [f64; 2], random_rate: f64) -> PairLoss {
    let d = s1 - s2;
    // log-sigmoid computed stably: log σ(d) = −softplus(−d).
    let softplus = |x: f64| {
        if x > 0.0 {
            x + (-x).exp().ln_1p()
        } else {
            x.exp().ln_1p()
        }
    };
    let sig = 1.0 / (1.0 + (-d).exp());
    if random_rate == 0.0 {
        let loss = mu[0] * softplus(-d) + mu[1] * softplus(d);
        // d/dd [μ₁·softplus(−d) + μ₂·softplus(d)] = −μ₁(1 − σ) + μ₂σ = (μ₁+μ₂)σ − μ₁.
        PairLoss {
            loss,
            d_s1: (mu[0] + mu[1]) * sig - mu[0],
            p_left: sig,
        }
    } else {
        let p = 0.5 * random_rate + (1.0 - random_rate) * sig;
        let loss = -mu[0] * p.ln() - mu[1] * (1.0 - p).ln();
        let dp = (1.0 - random_rate) * sig * (1.0 - sig);
        PairLoss {
            loss,
            d_s1: (-mu[0] / p + mu[1] / (1.0 - p)) * dp,
            p_left: p,
        }
    }
}

/// One ensemble member: the network and its running output statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Member {
    pub net: Mlp,
    pub mean: f64,
    pub var: f64,
    /// Whether the statistics have seen any data (the first batch sets them outright).
    pub stats_seen: bool,
}

impl Member {
    /// Folds the raw outputs of one training minibatch into the running statistics.
    pub fn observe(&mut self, raw: &[f32]) {
        let n = raw.len().max(1) as f64;
        let m = raw.iter().map(|&x| x as f64).sum::<f64>() / n;
        let v = raw.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n;
        if self.stats_seen {
            self.mean += STATS_MOMENTUM * (m - self.mean);
            self.var += STATS_MOMENTUM * (v - self.var);
        } else {
            (self.mean, self.var, self.stats_seen) = (m, v, true);
        }
    }

    fn normalize(&self, raw: f32) -> f64 {
        (raw as f64 - self.mean) / (self.var + 1e-8).sqrt()
    }
}

/// The reward predictor: an ensemble of K members (K = 1 is the seed's single predictor).
#[derive(Clone, Debug, PartialEq)]
pub struct RewardModel {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub members: Vec<Member>,
    /// Running statistics of the inputs [o, a] over the labelled segments' steps; every
    /// member sees (x − mean)/std. The identity (mean 0, variance 1) unless the learner
    /// updates it (`--reward-input-norm`).
    pub input_norm: RunningMeanStd,
}

/// The summed predictions of each side of a batch of pairs, from one forward pass.
#[derive(Clone, Debug, Default)]
pub struct BatchSums {
    /// `(P,)` S¹ and S² per pair.
    pub left: Vec<f64>,
    pub right: Vec<f64>,
}

/// What one loss evaluation over a batch of pairs found.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BatchLoss {
    /// Mean loss over the batch's pairs.
    pub loss: f64,
    /// Pairs with a strict preference whose sign the model gets right, and how many had one.
    pub correct: usize,
    pub decided: usize,
}

impl RewardModel {
    /// K members with orthogonal init (√2 hidden, 1.0 output), all drawn from `rng`.
    pub fn new<R: Rng + ?Sized>(
        obs_dim: usize,
        act_dim: usize,
        hidden: usize,
        ensemble: usize,
        rng: &mut R,
    ) -> Self {
        let members = (0..ensemble)
            .map(|_| Member {
                net: Mlp::new(
                    &[obs_dim + act_dim, hidden, hidden, 1],
                    2f32.sqrt(),
                    1.0,
                    rng,
                ),
                mean: 0.0,
                var: 1.0,
                stats_seen: false,
            })
            .collect();
        Self {
            obs_dim,
            act_dim,
            members,
            input_norm: RunningMeanStd::new(obs_dim + act_dim),
        }
    }

    pub fn in_dim(&self) -> usize {
        self.obs_dim + self.act_dim
    }

    /// r̂(o, a): the mean of the members' normalised outputs, for one step (~1 µs per member).
    pub fn predict(&self, obs: &[f32], action: &[f32]) -> f64 {
        self.predict_with_std(obs, action).0
    }

    /// r̂(o, a) as [`RewardModel::predict`] and the standard deviation of the members'
    /// normalised outputs around it (0 with one member): how unsure the ensemble is here.
    pub fn predict_with_std(&self, obs: &[f32], action: &[f32]) -> (f64, f64) {
        let mut buf = [0.0f32; ONE_ROW_WIDTH];
        let mut heap = Vec::new();
        let d = obs.len() + action.len();
        let x = if d <= ONE_ROW_WIDTH {
            &mut buf[..d]
        } else {
            heap.resize(d, 0.0);
            &mut heap[..]
        };
        x[..obs.len()].copy_from_slice(obs);
        x[obs.len()..].copy_from_slice(action);
        self.input_norm.normalize(x, INPUT_CLIP);
        let mut out = [0.0f32];
        let (mut sum, mut sum_sq) = (0.0, 0.0);
        for m in &self.members {
            m.net.forward_one(x, &mut out);
            let r = m.normalize(out[0]);
            sum += r;
            sum_sq += r * r;
        }
        let k = self.members.len() as f64;
        let mean = sum / k;
        (mean, (sum_sq / k - mean * mean).max(0.0).sqrt())
    }

    /// Normalised ensemble-mean predictions for rows `(B, in_dim)`.
    pub fn predict_batch(&self, x: &[f32]) -> Vec<f64> {
        let b = x.len() / self.in_dim();
        let mut x = x.to_vec();
        self.input_norm.normalize(&mut x, INPUT_CLIP);
        let mut acc = vec![0.0f64; b];
        for m in &self.members {
            for (a, &raw) in acc.iter_mut().zip(&m.net.forward(&x, b)) {
                *a += m.normalize(raw);
            }
        }
        acc.iter_mut().for_each(|a| *a /= self.members.len() as f64);
        acc
    }

    /// [`RewardModel::predict_with_std`] for every row of `obs (B, obs_dim)` and
    /// `actions (B, act_dim)` at once, one matrix product per layer and member instead of
    /// one vector product per row: r̂ and the members' spread, row by row.
    pub fn predict_rows_with_std(&self, obs: &[f32], actions: &[f32]) -> (Vec<f64>, Vec<f64>) {
        let (d, b) = (self.in_dim(), obs.len() / self.obs_dim);
        assert_eq!(
            actions.len(),
            b * self.act_dim,
            "obs and actions disagree on B"
        );
        let mut x = Vec::with_capacity(b * d);
        for (o, a) in obs
            .chunks_exact(self.obs_dim)
            .zip(actions.chunks_exact(self.act_dim))
        {
            x.extend_from_slice(o);
            x.extend_from_slice(a);
        }
        self.input_norm.normalize(&mut x, INPUT_CLIP);
        let (mut sum, mut sum_sq) = (vec![0.0f64; b], vec![0.0f64; b]);
        for m in &self.members {
            for ((s, q), &raw) in sum.iter_mut().zip(&mut sum_sq).zip(&m.net.forward(&x, b)) {
                let r = m.normalize(raw);
                *s += r;
                *q += r * r;
            }
        }
        let k = self.members.len() as f64;
        let std = sum
            .iter_mut()
            .zip(&sum_sq)
            .map(|(s, q)| {
                *s /= k;
                (q / k - *s * *s).max(0.0).sqrt()
            })
            .collect();
        (sum, std)
    }

    /// Member `k`'s raw summed predictions Σ r̂ over each segment `(T, in_dim)` in `segments`.
    pub fn raw_sums(&self, k: usize, segments: &[&[f32]]) -> Vec<f64> {
        let d = self.in_dim();
        let mut x: Vec<f32> = segments.iter().flat_map(|s| s.iter().copied()).collect();
        self.input_norm.normalize(&mut x, INPUT_CLIP);
        let raw = self.members[k].net.forward(&x, x.len() / d);
        let mut out = Vec::with_capacity(segments.len());
        let mut at = 0;
        for s in segments {
            let t = s.len() / d;
            out.push(raw[at..at + t].iter().map(|&v| v as f64).sum());
            at += t;
        }
        out
    }

    /// Loss of `pairs` under member `k` (no gradient), as in training.
    pub fn member_loss(&self, k: usize, pairs: &[&Pair], random_rate: f64) -> BatchLoss {
        self.member_loss_and_sums(k, pairs, random_rate).0
    }

    /// [`RewardModel::member_loss`] and the raw sums it came from: `[Ŝ(left), Ŝ(right)]` of
    /// each pair in turn.
    pub fn member_loss_and_sums(
        &self,
        k: usize,
        pairs: &[&Pair],
        random_rate: f64,
    ) -> (BatchLoss, Vec<f64>) {
        let segs: Vec<&[f32]> = pairs
            .iter()
            .flat_map(|p| [p.left.as_slice(), p.right.as_slice()])
            .collect();
        let sums = self.raw_sums(k, &segs);
        let mut out = BatchLoss::default();
        for (i, p) in pairs.iter().enumerate() {
            score(&mut out, p, sums[2 * i], sums[2 * i + 1], random_rate);
        }
        out.loss /= pairs.len().max(1) as f64;
        (out, sums)
    }

    /// Saves every member's weights and statistics as safetensors.
    pub fn save(&self, path: &Path, mut meta: HashMap<String, String>) -> Result<()> {
        let mut tensors = Vec::new();
        for (k, m) in self.members.iter().enumerate() {
            tensors.extend(m.net.named(&format!("member{k}")));
        }
        meta.insert("obs_dim".into(), self.obs_dim.to_string());
        meta.insert("act_dim".into(), self.act_dim.to_string());
        meta.insert(
            "hidden".into(),
            self.members[0].net.layers[0].out_dim.to_string(),
        );
        meta.insert("ensemble".into(), self.members.len().to_string());
        let stats: Vec<(f64, f64, bool)> = self
            .members
            .iter()
            .map(|m| (m.mean, m.var, m.stats_seen))
            .collect();
        meta.insert("stats".into(), serde_json::to_string(&stats)?);
        meta.insert(
            "input_norm".into(),
            serde_json::to_string(&self.input_norm)?,
        );
        io::save(path, &tensors, meta)
    }

    /// Loads a model saved by [`RewardModel::save`].
    pub fn load(path: &Path) -> Result<Self> {
        let ck = Checkpoint::open(path)?;
        let meta = ck.metadata()?;
        let num = |k: &str| -> Result<usize> {
            meta.get(k)
                .with_context(|| format!("{}: metadata has no {k}", path.display()))?
                .parse()
                .with_context(|| format!("{}: bad {k}", path.display()))
        };
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let mut model = RewardModel::new(
            num("obs_dim")?,
            num("act_dim")?,
            num("hidden")?,
            num("ensemble")?,
            &mut rng,
        );
        let stats: Vec<(f64, f64, bool)> =
            serde_json::from_str(meta.get("stats").context("metadata has no stats")?)?;
        if let Some(n) = meta.get("input_norm") {
            model.input_norm = serde_json::from_str(n)?;
        }
        let mut targets = Vec::new();
        for (k, m) in model.members.iter_mut().enumerate() {
            (m.mean, m.var, m.stats_seen) = stats[k];
            targets.extend(m.net.named_mut(&format!("member{k}")));
        }
        ck.load_into(targets)?;
        Ok(model)
    }
}

/// Adds one pair's loss and whether its sign is right to `out`.
fn score(out: &mut BatchLoss, p: &Pair, s1: f64, s2: f64, random_rate: f64) -> PairLoss {
    let l = pair_loss(s1, s2, p.mu, random_rate);
    out.loss += l.loss;
    if p.mu[0] != p.mu[1] {
        out.decided += 1;
        out.correct += ((s1 > s2) == (p.mu[0] > p.mu[1])) as usize;
    }
    l
}

/// Scratch reused across training minibatches.
#[derive(Default)]
pub struct TrainScratch {
    cache: MlpCache,
    x: Vec<f32>,
    raw: Vec<f32>,
    dy: Vec<f32>,
}

/// The mean loss of `pairs` under `net` (fed inputs normalised by `input_norm`) and its
/// gradient, accumulated into `grads` (which the caller zeroes). Returns the loss and the raw
/// outputs of every step `(rows,)`.
pub fn loss_and_grad<'s>(
    net: &Mlp,
    input_norm: &RunningMeanStd,
    pairs: &[&Pair],
    random_rate: f64,
    grads: &mut Mlp,
    scratch: &'s mut TrainScratch,
) -> (BatchLoss, &'s [f32]) {
    let d = net.in_dim();
    // Rows: σ¹ of pair 0, σ² of pair 0, σ¹ of pair 1, … — (Σ T, in_dim).
    scratch.x.clear();
    for p in pairs {
        scratch.x.extend_from_slice(&p.left);
        scratch.x.extend_from_slice(&p.right);
    }
    input_norm.normalize(&mut scratch.x, INPUT_CLIP);
    let rows = scratch.x.len() / d;
    let raw = net.forward_cached(&scratch.x, rows, &mut scratch.cache); // (rows, 1)
    scratch.raw.clear();
    scratch.raw.extend_from_slice(raw);
    let raw = &scratch.raw;
    scratch.dy.clear();
    scratch.dy.resize(rows, 0.0);
    let mut out = BatchLoss::default();
    let inv = 1.0 / pairs.len().max(1) as f64;
    let mut at = 0;
    for p in pairs {
        let (t1, t2) = (p.left.len() / d, p.right.len() / d);
        let s1: f64 = raw[at..at + t1].iter().map(|&v| v as f64).sum();
        let s2: f64 = raw[at + t1..at + t1 + t2].iter().map(|&v| v as f64).sum();
        let l = score(&mut out, p, s1, s2, random_rate);
        // ∂(mean loss)/∂r̂ is ∂loss/∂S¹ on every step of σ¹ and its negative on σ².
        scratch.dy[at..at + t1].fill((l.d_s1 * inv) as f32);
        scratch.dy[at + t1..at + t1 + t2].fill((-l.d_s1 * inv) as f32);
        at += t1 + t2;
    }
    out.loss *= inv;
    net.backward(&mut scratch.cache, &scratch.dy, grads, None);
    (out, &scratch.raw)
}
