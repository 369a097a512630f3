//! The diagonal Gaussian policy head of CleanRL's continuous PPO: an MLP gives the mean
//! `μ(s)`, and a learned, state-independent `log σ` (initialised to 0) gives the spread.
//!
//! `log π(a|s) = Σⱼ −½((aⱼ − μⱼ)/σⱼ)² − log σⱼ − ½ log 2π`, `H = Σⱼ log σⱼ + ½ log 2πe`,
//! with the gradients the PPO loss needs written out below.

use super::mlp::Mlp;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;

/// A Gaussian policy with a state-independent log standard deviation.
#[derive(Clone, Debug, PartialEq)]
pub struct GaussianPolicy {
    /// `obs → μ`.
    pub mean: Mlp,
    /// `(act_dim,)`.
    pub log_std: Vec<f32>,
}

impl GaussianPolicy {
    pub fn new(mean: Mlp) -> Self {
        let act_dim = mean.out_dim();
        Self {
            mean,
            log_std: vec![0.0; act_dim],
        }
    }

    pub fn act_dim(&self) -> usize {
        self.log_std.len()
    }

    /// Entropy of the action distribution (the same for every state).
    pub fn entropy(&self) -> f64 {
        self.log_std
            .iter()
            .map(|&l| l as f64 + HALF_LOG_2PI + 0.5)
            .sum()
    }

    /// Samples `a = μ + σ·ε` for each row of `mean (B, act_dim)`, into `out`.
    pub fn sample<R: Rng + ?Sized>(&self, mean: &[f32], rng: &mut R, out: &mut [f32]) {
        let d = self.act_dim();
        for (row_m, row_o) in mean.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
            for j in 0..d {
                let eps: f32 = StandardNormal.sample(rng);
                row_o[j] = row_m[j] + self.log_std[j].exp() * eps;
            }
        }
    }
}

/// `log π(a|s)` of one action under mean `mu` and `log_std` (f64: the PPO ratio is a
/// difference of log-probabilities, where f32 would lose digits).
pub fn log_prob(mu: &[f64], log_std: &[f64], action: &[f32]) -> f64 {
    mu.iter()
        .zip(log_std)
        .zip(action)
        .map(|((&m, &l), &a)| {
            let z = (a as f64 - m) / l.exp();
            -0.5 * z * z - l - HALF_LOG_2PI
        })
        .sum()
}

/// Adds `scale · ∂log π/∂μ` to `d_mu` and `scale · ∂log π/∂log σ` to `d_log_std`.
pub fn log_prob_backward(
    mu: &[f64],
    log_std: &[f64],
    action: &[f32],
    scale: f64,
    d_mu: &mut [f64],
    d_log_std: &mut [f64],
) {
    for j in 0..mu.len() {
        let inv_std = (-log_std[j]).exp();
        let z = (action[j] as f64 - mu[j]) * inv_std;
        d_mu[j] += scale * z * inv_std;
        d_log_std[j] += scale * (z * z - 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_prob_and_entropy_match_closed_forms() {
        // Standard normal at 0: −½ log 2π.
        assert!((log_prob(&[0.0], &[0.0], &[0.0]) + HALF_LOG_2PI).abs() < 1e-12);
        // N(1, e²) at a = 1 + e: −½ − 1 − ½ log 2π.
        let e = std::f32::consts::E;
        let lp = log_prob(&[1.0], &[1.0], &[1.0 + e]);
        assert!((lp - (-1.5 - HALF_LOG_2PI)).abs() < 1e-6, "{lp}");
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let p = GaussianPolicy {
            mean: Mlp::new(&[1, 2], 1.0, 1.0, &mut rng),
            log_std: vec![0.0, 1.0],
        };
        assert!((p.entropy() - (2.0 * (HALF_LOG_2PI + 0.5) + 1.0)).abs() < 1e-12);
    }

    #[test]
    fn log_prob_gradient_matches_finite_differences() {
        let (mu, ls, a) = ([0.3f64, -0.7], [-0.2f64, 0.4], [1.1f32, -0.1]);
        let mut d_mu = [0.0f64; 2];
        let mut d_ls = [0.0f64; 2];
        log_prob_backward(&mu, &ls, &a, 1.0, &mut d_mu, &mut d_ls);
        let h = 1e-6;
        for j in 0..2 {
            let (mut p, mut m) = (mu, mu);
            p[j] += h;
            m[j] -= h;
            let fd = (log_prob(&p, &ls, &a) - log_prob(&m, &ls, &a)) / (2.0 * h);
            assert!((fd - d_mu[j]).abs() < 1e-6, "mu {j}: {fd} vs {}", d_mu[j]);
            let (mut p, mut m) = (ls, ls);
            p[j] += h;
            m[j] -= h;
            let fd = (log_prob(&mu, &p, &a) - log_prob(&mu, &m, &a)) / (2.0 * h);
            assert!(
                (fd - d_ls[j]).abs() < 1e-6,
                "log_std {j}: {fd} vs {}",
                d_ls[j]
            );
        }
    }
}
