//! Which pairs to ask about (paper §2.2.4).
//!
//! - random (the seed's and the paper's "no ensemble" ablation): two distinct segments drawn
//!   uniformly from the pool of recent segments;
//! - disagreement (`--query-selection disagreement`, or `--disagreement`): draw `candidates_per_query`× as many random pairs, and ask
//!   about those whose predicted preference P̂[σ¹ ≻ σ²] = sigmoid(S¹ − S²) varies most across
//!   the ensemble members.
//! - entropy (`--query-selection entropy`, B-Pref's entropy sampling, Lee et al. 2021): of the
//!   same candidates, those whose P̂ is nearest ½ on average over the members (the largest mean
//!   Bernoulli entropy): the pairs the model cannot yet tell apart.
//! - coverage (`--query-selection coverage`, B-Pref's k-center greedy): of the same
//!   candidates, one at a time the pair farthest from every pair asked so far and every pair
//!   already picked, in the space of the two segments' input rows (each column scaled by its
//!   spread over the candidates; a pair and its mirror image are the same point). Queries then
//!   spread over the states the policy visits instead of piling up where it spends most time.

use super::reward_model::RewardModel;
use rand::{Rng, RngExt};

/// A pair of indices into the segment pool.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PairIndex {
    pub left: usize,
    pub right: usize,
}

/// `n` pairs of distinct segments out of `pool_len`, uniformly.
pub fn random_pairs<R: Rng + ?Sized>(pool_len: usize, n: usize, rng: &mut R) -> Vec<PairIndex> {
    assert!(pool_len >= 2, "random_pairs needs two segments");
    (0..n)
        .map(|_| {
            let left = rng.random_range(0..pool_len);
            let right = (left + rng.random_range(1..pool_len)) % pool_len;
            PairIndex { left, right }
        })
        .collect()
}

/// The `n` of `n × factor` random pairs with the largest variance of P̂ across members.
/// `features[i]` is segment i's `(T, in_dim)` input rows.
pub fn disagreement_pairs<R: Rng + ?Sized>(
    features: &[Vec<f32>],
    n: usize,
    factor: usize,
    model: &RewardModel,
    rng: &mut R,
) -> Vec<PairIndex> {
    best_scored(features, n, factor, model, rng, |p| {
        let m = p.iter().sum::<f64>() / p.len() as f64;
        p.iter().map(|x| (x - m).powi(2)).sum::<f64>() / p.len() as f64
    })
}

/// The `n` of `n × factor` random pairs with the largest mean entropy of P̂ over the members.
pub fn entropy_pairs<R: Rng + ?Sized>(
    features: &[Vec<f32>],
    n: usize,
    factor: usize,
    model: &RewardModel,
    rng: &mut R,
) -> Vec<PairIndex> {
    best_scored(features, n, factor, model, rng, |p| {
        let h = |q: f64| {
            let q = q.clamp(1e-12, 1.0 - 1e-12);
            -(q * q.ln() + (1.0 - q) * (1.0 - q).ln())
        };
        p.iter().map(|&q| h(q)).sum::<f64>() / p.len() as f64
    })
}

/// Draws `n × factor` random candidate pairs and keeps the `n` whose members' P̂ (one per
/// member) `score` highest.
fn best_scored<R: Rng + ?Sized>(
    features: &[Vec<f32>],
    n: usize,
    factor: usize,
    model: &RewardModel,
    rng: &mut R,
    score: impl Fn(&[f64]) -> f64,
) -> Vec<PairIndex> {
    let candidates = random_pairs(features.len(), n * factor, rng);
    let scored = member_preferences(features, &candidates, model)
        .into_iter()
        .zip(candidates)
        .map(|(p, c)| (score(&p), c));
    top(scored, n)
}

/// The `n` highest-scored pairs, best first. A pair drawn twice (in either order) scores the
/// same both times; it is asked once, unless fewer than `n` distinct pairs were drawn.
fn top(scored: impl Iterator<Item = (f64, PairIndex)>, n: usize) -> Vec<PairIndex> {
    let mut scored: Vec<(f64, PairIndex)> = scored.collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let key = |c: &PairIndex| (c.left.min(c.right), c.left.max(c.right));
    let mut seen = std::collections::HashSet::new();
    let (mut picked, mut repeats) = (Vec::with_capacity(n), Vec::new());
    for (_, c) in scored {
        if seen.insert(key(&c)) {
            picked.push(c);
        } else {
            repeats.push(c);
        }
    }
    picked.truncate(n);
    let short = n.saturating_sub(picked.len());
    picked.extend(repeats.into_iter().take(short));
    picked
}

/// Per candidate, each member's P̂[left ≻ right] = sigmoid(S¹ − S²).
fn member_preferences(
    features: &[Vec<f32>],
    candidates: &[PairIndex],
    model: &RewardModel,
) -> Vec<Vec<f64>> {
    // Only the segments some candidate uses are scored: slot[i] is segment i's row in `sums`.
    let mut slot = vec![usize::MAX; features.len()];
    let mut used: Vec<&[f32]> = Vec::new();
    for c in candidates {
        for i in [c.left, c.right] {
            if slot[i] == usize::MAX {
                slot[i] = used.len();
                used.push(&features[i]);
            }
        }
    }
    // (K, used): each member's summed prediction of each scored segment.
    let sums: Vec<Vec<f64>> = (0..model.members.len())
        .map(|k| {
            let s = model.raw_sums(k, &used);
            slot.iter()
                .map(|&j| if j == usize::MAX { f64::NAN } else { s[j] })
                .collect()
        })
        .collect();
    candidates
        .iter()
        .map(|c| {
            sums.iter()
                .map(|s| 1.0 / (1.0 + (s[c.right] - s[c.left]).exp()))
                .collect()
        })
        .collect()
}

/// k-center greedy (B-Pref's `KCenterGreedy`): `n` of `n × factor` random pairs, each in turn
/// the candidate whose nearest neighbour among `asked` (the concatenated input rows
/// [left, right] of every pair asked before) and the pairs picked so far is farthest.
/// `features[i]` is segment i's `(T, in_dim)` input rows, all of one length; `in_dim` is the
/// row width (columns are scaled by their standard deviation over the candidates).
pub fn coverage_pairs<R: Rng + ?Sized>(
    features: &[Vec<f32>],
    asked: &[Vec<f32>],
    in_dim: usize,
    n: usize,
    factor: usize,
    rng: &mut R,
) -> Vec<PairIndex> {
    let candidates = random_pairs(features.len(), n * factor, rng);
    let point = |c: &PairIndex| -> Vec<f32> {
        [&features[c.left], &features[c.right]]
            .into_iter()
            .flat_map(|f| f.iter().copied())
            .collect()
    };
    let points: Vec<Vec<f32>> = candidates.iter().map(point).collect();
    let width = points[0].len();
    let half = width / 2;
    // Each input column's spread over the candidates' rows.
    let mut scale = vec![0.0f64; in_dim];
    let mut mean = vec![0.0f64; in_dim];
    let rows = points.iter().flat_map(|p| p.chunks_exact(in_dim));
    let mut count = 0.0f64;
    for r in rows.clone() {
        count += 1.0;
        for (m, &x) in mean.iter_mut().zip(r) {
            *m += x as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= count.max(1.0));
    for r in rows {
        for ((s, &m), &x) in scale.iter_mut().zip(&mean).zip(r) {
            *s += (x as f64 - m).powi(2);
        }
    }
    let inv: Vec<f32> = scale
        .iter()
        .map(|s| {
            let sd = (s / count.max(1.0)).sqrt();
            if sd > 1e-8 { (1.0 / sd) as f32 } else { 0.0 }
        })
        .collect();
    // Squared scaled distance between two pair points, the nearer of b and b mirrored.
    let dist = |a: &[f32], b: &[f32]| -> f32 {
        let mut same = 0.0f32;
        let mut mirrored = 0.0f32;
        for j in 0..half {
            let w = inv[j % in_dim];
            let (x0, x1) = (a[j], a[half + j]);
            same += ((x0 - b[j]) * w).powi(2) + ((x1 - b[half + j]) * w).powi(2);
            mirrored += ((x0 - b[half + j]) * w).powi(2) + ((x1 - b[j]) * w).powi(2);
        }
        same.min(mirrored)
    };
    let mut nearest: Vec<f32> = points
        .iter()
        .map(|p| {
            asked
                .iter()
                .filter(|q| q.len() == width)
                .map(|q| dist(p, q))
                .fold(f32::INFINITY, f32::min)
        })
        .collect();
    let mut picked = Vec::with_capacity(n);
    for _ in 0..n.min(candidates.len()) {
        let (best, _) = nearest
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("candidates are not empty");
        picked.push(candidates[best]);
        let chosen = points[best].clone();
        for (d, p) in nearest.iter_mut().zip(&points) {
            *d = d.min(dist(p, &chosen));
        }
        nearest[best] = f32::NEG_INFINITY;
    }
    picked
}
