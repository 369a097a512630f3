//! PPO's clipped surrogate objective on one minibatch (Schulman et al. 2017, eq. 7 and 9, as
//! CleanRL computes it), its gradient with respect to the networks' outputs written out by
//! hand, and the minibatch step that backpropagates it, clips the global gradient norm and
//! takes one Adam step.

use super::agent::Agent;
use super::config::PpoConfig;
use crate::nn::gaussian::{log_prob, log_prob_backward};
use crate::nn::{Adam, Mlp, MlpCache, clip_grad_norm};

/// One minibatch, flattened rows of the rollout.
pub(super) struct Minibatch<'a> {
    pub(super) obs: &'a [f32],
    pub(super) actions: &'a [f32],
    pub(super) logprobs: &'a [f64],
    pub(super) advantages: &'a [f64],
    pub(super) returns: &'a [f64],
    pub(super) values: &'a [f64],
    /// The action space's bounds `(act_dim,)`, for the bound penalty.
    pub(super) low: &'a [f32],
    pub(super) high: &'a [f32],
}

/// Gradient accumulators, reused across minibatches.
pub(super) struct MinibatchGrads<'a> {
    pub(super) actor: &'a mut Mlp,
    pub(super) critic: &'a mut Mlp,
}

#[derive(Clone, Copy, Debug, Default)]
pub(super) struct MinibatchStats {
    pub(super) policy_loss: f64,
    pub(super) value_loss: f64,
    pub(super) entropy: f64,
    pub(super) old_approx_kl: f64,
    pub(super) approx_kl: f64,
    pub(super) clipfrac: f64,
    pub(super) bound_loss: f64,
}

impl MinibatchStats {
    pub(super) fn add(&mut self, o: &MinibatchStats) {
        self.policy_loss += o.policy_loss;
        self.value_loss += o.value_loss;
        self.entropy += o.entropy;
        self.old_approx_kl += o.old_approx_kl;
        self.approx_kl += o.approx_kl;
        self.clipfrac += o.clipfrac;
        self.bound_loss += o.bound_loss;
    }
}

/// Where the bound penalty starts, in half-widths of the action space from its centre
/// (rl_games' soft bound): a mean may sit just past a bound, as bang-bang control wants.
const BOUND_SOFT: f64 = 1.1;

/// The PPO loss of a minibatch as a function of the networks' outputs, and its gradient.
#[derive(Clone, Debug, Default)]
struct LossHead {
    /// `pg_loss − ent_coef·entropy + vf_coef·v_loss + bound_coef·bound_loss`
    loss: f64,
    stats: MinibatchStats,
    /// `∂loss/∂μ (B, act_dim)`, `∂loss/∂log σ (act_dim,)`, `∂loss/∂V (B,)`.
    d_mu: Vec<f64>,
    d_log_std: Vec<f64>,
    d_v: Vec<f64>,
}

/// `loss = pg_loss − ent_coef·entropy + vf_coef·v_loss + bound_coef·bound_loss` with
/// `pg_loss = mean(max(−A·ρ, −A·clip(ρ, 1±ε)))`, `ρ = exp(log π − log π_old)`, and
/// `v_loss = ½·mean((V − R)²)`, or with value clipping
/// `½·mean(max((V − R)², (V_old + clip(V − V_old, ±ε) − R)²))`, and
/// `bound_loss = mean Σⱼ max(0, |zⱼ| − BOUND_SOFT)²`, `zⱼ = (μⱼ − cⱼ)/hⱼ` with `c` the centre
/// and `h` the half-width of the action space (dimensions without finite bounds are skipped).
fn loss_head(
    mu: &[f64],
    log_std: &[f64],
    v: &[f64],
    mb: &Minibatch<'_>,
    cfg: &PpoConfig,
) -> LossHead {
    let len = mb.logprobs.len();
    let act_dim = log_std.len();
    // Advantage normalisation within the minibatch (torch's unbiased std).
    let adv: Vec<f64> = if cfg.no_norm_adv {
        mb.advantages.to_vec()
    } else {
        let mean = mb.advantages.iter().sum::<f64>() / len as f64;
        let var = mb
            .advantages
            .iter()
            .map(|a| (a - mean).powi(2))
            .sum::<f64>()
            / (len as f64 - 1.0).max(1.0);
        mb.advantages
            .iter()
            .map(|a| (a - mean) / (var.sqrt() + 1e-8))
            .collect()
    };
    let mut h = LossHead {
        d_mu: vec![0.0; len * act_dim],
        d_log_std: vec![0.0; act_dim],
        d_v: vec![0.0; len],
        ..Default::default()
    };
    let s = &mut h.stats;
    let inv = 1.0 / len as f64;
    let eps = cfg.clip_coef;
    for i in 0..len {
        let rows = i * act_dim..(i + 1) * act_dim;
        let a_i = &mb.actions[rows.clone()];
        let newlogprob = log_prob(&mu[rows.clone()], log_std, a_i);
        let logratio = newlogprob - mb.logprobs[i];
        let ratio = logratio.exp();
        s.old_approx_kl += -logratio * inv;
        s.approx_kl += ((ratio - 1.0) - logratio) * inv;
        if (ratio - 1.0).abs() > eps {
            s.clipfrac += inv;
        }
        // Policy loss: the gradient flows through the unclipped branch where it is the max
        // (where the clipped branch is larger, ρ is outside 1±ε and clip's gradient is 0).
        let pg1 = -adv[i] * ratio;
        let pg2 = -adv[i] * ratio.clamp(1.0 - eps, 1.0 + eps);
        s.policy_loss += pg1.max(pg2) * inv;
        if pg1 >= pg2 {
            // ∂pg1/∂log π = −A·ρ
            log_prob_backward(
                &mu[rows.clone()],
                log_std,
                a_i,
                -adv[i] * ratio * inv,
                &mut h.d_mu[rows],
                &mut h.d_log_std,
            );
        }
        // Value loss.
        let (vi, ret, old) = (v[i], mb.returns[i], mb.values[i]);
        let unclipped = (vi - ret).powi(2);
        let dv = if !cfg.clip_vloss {
            s.value_loss += 0.5 * unclipped * inv;
            vi - ret
        } else {
            let v_clipped = old + (vi - old).clamp(-eps, eps);
            let clipped = (v_clipped - ret).powi(2);
            s.value_loss += 0.5 * unclipped.max(clipped) * inv;
            if unclipped >= clipped {
                vi - ret
            } else if (vi - old).abs() < eps {
                v_clipped - ret
            } else {
                0.0
            }
        };
        h.d_v[i] = cfg.vf_coef * dv * inv;
        // Bound penalty on the mean.
        if cfg.bound_coef > 0.0 {
            for j in 0..act_dim {
                let (lo, hi) = (mb.low[j] as f64, mb.high[j] as f64);
                if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
                    continue;
                }
                let (c, half) = (0.5 * (hi + lo), 0.5 * (hi - lo));
                let z = (mu[i * act_dim + j] - c) / half;
                let excess = z.abs() - BOUND_SOFT;
                if excess > 0.0 {
                    s.bound_loss += excess * excess * inv;
                    h.d_mu[i * act_dim + j] +=
                        cfg.bound_coef * 2.0 * excess * z.signum() / half * inv;
                }
            }
        }
    }
    // Entropy of the diagonal Gaussian, Σ log σⱼ + ½ log 2πe: ∂(−c·H)/∂log σⱼ = −c.
    s.entropy = log_std
        .iter()
        .map(|l| l + 0.5 + 0.5 * (2.0 * std::f64::consts::PI).ln())
        .sum();
    for d in &mut h.d_log_std {
        *d -= cfg.ent_coef;
    }
    h.loss = s.policy_loss - cfg.ent_coef * s.entropy
        + cfg.vf_coef * s.value_loss
        + cfg.bound_coef * s.bound_loss;
    h
}

/// One minibatch: forward both networks, the loss head, backward, grad-norm clip, Adam.
pub(super) fn minibatch_step(
    agent: &mut Agent,
    opt: &mut Adam,
    grads: &mut MinibatchGrads<'_>,
    caches: (&mut MlpCache, &mut MlpCache),
    mb: &Minibatch<'_>,
    cfg: &PpoConfig,
) -> MinibatchStats {
    let len = mb.logprobs.len();
    let (actor_cache, critic_cache) = caches;
    let to64 = |x: &[f32]| x.iter().map(|&v| v as f64).collect::<Vec<f64>>();
    let mu = to64(agent.actor.mean.forward_cached(mb.obs, len, actor_cache)); // (B, act_dim)
    let v = to64(agent.critic.forward_cached(mb.obs, len, critic_cache)); // (B, 1)
    let h = loss_head(&mu, &to64(&agent.actor.log_std), &v, mb, cfg);

    let to32 = |x: &[f64]| x.iter().map(|&v| v as f32).collect::<Vec<f32>>();
    grads.actor.zero();
    grads.critic.zero();
    agent
        .actor
        .mean
        .backward(actor_cache, &to32(&h.d_mu), grads.actor, None);
    agent
        .critic
        .backward(critic_cache, &to32(&h.d_v), grads.critic, None);
    let mut g_log_std = to32(&h.d_log_std);
    let mut g: Vec<&mut [f32]> = grads.actor.params_mut();
    g.push(&mut g_log_std);
    g.extend(grads.critic.params_mut());
    clip_grad_norm(&mut g, cfg.max_grad_norm);
    let g: Vec<&[f32]> = g.into_iter().map(|x| &*x).collect();
    opt.step(&mut agent.params_mut(), &g);
    h.stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The loss head's gradient against central differences in f64, for both value-loss modes,
    /// with advantages of both signs and ratios inside and outside the clip range.
    #[test]
    fn loss_head_gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (len, act_dim) = (12, 2);
        // Some means past the bounds ±2, for the bound penalty.
        let mu: Vec<f64> = (0..len * act_dim)
            .map(|_| rng.random_range(-4.0..4.0))
            .collect();
        let log_std = vec![-0.3, 0.2];
        let v: Vec<f64> = (0..len).map(|_| rng.random_range(-2.0..2.0)).collect();
        let actions: Vec<f32> = (0..len * act_dim)
            .map(|_| rng.random_range(-2.0..2.0))
            .collect();
        // Old log-probs a little off the current ones, so some ratios leave 1 ± 0.2.
        let logprobs: Vec<f64> = (0..len)
            .map(|i| {
                log_prob(
                    &mu[i * act_dim..(i + 1) * act_dim],
                    &log_std,
                    &actions[i * act_dim..(i + 1) * act_dim],
                ) + rng.random_range(-0.4..0.4)
            })
            .collect();
        let advantages: Vec<f64> = (0..len).map(|_| rng.random_range(-1.0..1.0)).collect();
        let returns: Vec<f64> = (0..len).map(|_| rng.random_range(-2.0..2.0)).collect();
        let values: Vec<f64> = v.iter().map(|x| x + rng.random_range(-0.5..0.5)).collect();
        let obs = vec![0.0f32; len];
        let mb = Minibatch {
            obs: &obs,
            actions: &actions,
            logprobs: &logprobs,
            advantages: &advantages,
            returns: &returns,
            values: &values,
            low: &[-2.0, -2.0],
            high: &[2.0, 2.0],
        };
        for (clip_vloss, bound_coef) in [(false, 0.0), (true, 0.0), (false, 0.3)] {
            let cfg = PpoConfig {
                clip_vloss,
                ent_coef: 0.05,
                bound_coef,
                ..Default::default()
            };
            let h = loss_head(&mu, &log_std, &v, &mb, &cfg);
            assert!(
                h.stats.clipfrac > 0.0 && h.stats.clipfrac < 1.0,
                "the test should cover both branches"
            );
            assert!(
                bound_coef == 0.0 || h.stats.bound_loss > 0.0,
                "the test should have means past the bounds"
            );
            let step = 1e-6;
            let fd = |f: &dyn Fn(f64) -> f64| (f(step) - f(-step)) / (2.0 * step);
            for k in 0..mu.len() {
                let num = fd(&|d| {
                    let mut m = mu.clone();
                    m[k] += d;
                    loss_head(&m, &log_std, &v, &mb, &cfg).loss
                });
                assert!(
                    (num - h.d_mu[k]).abs() < 1e-6,
                    "d_mu[{k}] {} vs {num}",
                    h.d_mu[k]
                );
            }
            for k in 0..act_dim {
                let num = fd(&|d| {
                    let mut l = log_std.clone();
                    l[k] += d;
                    loss_head(&mu, &l, &v, &mb, &cfg).loss
                });
                assert!(
                    (num - h.d_log_std[k]).abs() < 1e-6,
                    "d_log_std[{k}] {} vs {num}",
                    h.d_log_std[k]
                );
            }
            for k in 0..len {
                let num = fd(&|d| {
                    let mut vv = v.clone();
                    vv[k] += d;
                    loss_head(&mu, &log_std, &vv, &mb, &cfg).loss
                });
                assert!(
                    (num - h.d_v[k]).abs() < 1e-6,
                    "clip_vloss {clip_vloss}: d_v[{k}] {} vs {num}",
                    h.d_v[k]
                );
            }
        }
    }

    /// The bound penalty leaves means within 1.1 half-widths alone and pushes the others back
    /// towards the action space, harder the further out they are.
    #[test]
    fn bound_penalty_pulls_only_means_past_the_soft_bound() {
        let mu = vec![0.0, 2.1, -2.1, 3.0, -5.0, 9.0];
        let len = mu.len();
        let zeros = vec![0.0; len];
        let actions: Vec<f32> = mu.iter().map(|&m| m as f32).collect();
        let logprobs: Vec<f64> = mu
            .iter()
            .map(|&m| log_prob(&[m], &[0.0], &[m as f32]))
            .collect();
        let obs = vec![0.0f32; len];
        let mb = Minibatch {
            obs: &obs,
            actions: &actions,
            logprobs: &logprobs,
            advantages: &zeros,
            returns: &zeros,
            values: &zeros,
            low: &[-2.0],
            high: &[2.0],
        };
        let off = loss_head(&mu, &[0.0], &zeros, &mb, &PpoConfig::default());
        let cfg = PpoConfig {
            bound_coef: 1.0,
            ..Default::default()
        };
        let on = loss_head(&mu, &[0.0], &zeros, &mb, &cfg);
        let pull: Vec<f64> = on.d_mu.iter().zip(&off.d_mu).map(|(a, b)| a - b).collect();
        // |μ| ≤ 2.2 (1.1 half-widths of [−2, 2]): no penalty.
        assert_eq!(&pull[..3], &[0.0, 0.0, 0.0], "{pull:?}");
        // Past it: a gradient step (−∂loss/∂μ) moves the mean inwards, harder further out.
        assert!(
            pull[3] > 0.0 && pull[4] < 0.0 && pull[5] > pull[3],
            "{pull:?}"
        );
        assert!(on.stats.bound_loss > 0.0 && off.stats.bound_loss == 0.0);
    }
}
