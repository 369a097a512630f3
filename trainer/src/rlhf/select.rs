//! Which pairs to ask about (paper §2.2.4).
//!
//! - random (the seed's and the paper's "no ensemble" ablation): two distinct segments drawn
//!   uniformly from the pool of recent segments;
//! - disagreement (`--query-selection disagreement`, or `--disagreement`): draw `candidates_per_query`× as many random pairs, and ask
//!   about those whose predicted preference P̂[σ¹ ≻ σ²] = sigmoid(S¹ − S²) varies most across
//!   the ensemble members.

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
    let candidates = random_pairs(features.len(), n * factor, rng);
    // Only the segments some candidate uses are scored: slot[i] is segment i's row in `sums`.
    let mut slot = vec![usize::MAX; features.len()];
    let mut used: Vec<&[f32]> = Vec::new();
    for c in &candidates {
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
    let mut scored: Vec<(f64, PairIndex)> = candidates
        .into_iter()
        .map(|c| {
            let p: Vec<f64> = sums
                .iter()
                .map(|s| 1.0 / (1.0 + (s[c.right] - s[c.left]).exp()))
                .collect();
            let m = p.iter().sum::<f64>() / p.len() as f64;
            (
                p.iter().map(|x| (x - m).powi(2)).sum::<f64>() / p.len() as f64,
                c,
            )
        })
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    scored.into_iter().take(n).map(|(_, c)| c).collect()
}
