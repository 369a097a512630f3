//! Running statistics for observation normalisation and reward scaling, as Gymnasium's
//! `NormalizeObservation` and `NormalizeReward` wrappers (which CleanRL uses) compute them.

use serde::{Deserialize, Serialize};

/// Running mean and variance over batches (Chan et al.'s parallel update, Gymnasium's
/// `RunningMeanStd` with its initial count of 1e-4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    /// Folds in a batch of rows `(B, dim)`.
    pub fn update(&mut self, rows: &[f32]) {
        let d = self.mean.len();
        let b = rows.len() / d;
        if b == 0 {
            return;
        }
        let mut bmean = vec![0.0f64; d];
        for row in rows.chunks_exact(d) {
            for (m, &x) in bmean.iter_mut().zip(row) {
                *m += x as f64;
            }
        }
        bmean.iter_mut().for_each(|m| *m /= b as f64);
        let mut bvar = vec![0.0f64; d];
        for row in rows.chunks_exact(d) {
            for ((v, &x), &m) in bvar.iter_mut().zip(row).zip(&bmean) {
                *v += (x as f64 - m).powi(2);
            }
        }
        bvar.iter_mut().for_each(|v| *v /= b as f64);
        let bcount = b as f64;
        let tot = self.count + bcount;
        for j in 0..d {
            let delta = bmean[j] - self.mean[j];
            let m_a = self.var[j] * self.count;
            let m_b = bvar[j] * bcount;
            let m2 = m_a + m_b + delta * delta * self.count * bcount / tot;
            self.mean[j] += delta * bcount / tot;
            self.var[j] = m2 / tot;
        }
        self.count = tot;
    }

    /// `clip((x − mean) / √(var + 1e-8), ±clip)`, in place.
    pub fn normalize(&self, rows: &mut [f32], clip: f32) {
        let d = self.mean.len();
        for row in rows.chunks_exact_mut(d) {
            for ((x, &m), &v) in row.iter_mut().zip(&self.mean).zip(&self.var) {
                *x = (((*x as f64 - m) / (v + 1e-8).sqrt()) as f32).clamp(-clip, clip);
            }
        }
    }
}

/// Gymnasium's `NormalizeReward`: divides rewards by the running std of the discounted return.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    pub gamma: f64,
    pub returns: Vec<f64>,
    pub rms: RunningMeanStd,
}

impl RewardScaler {
    pub fn new(num_envs: usize, gamma: f64) -> Self {
        Self {
            gamma,
            returns: vec![0.0; num_envs],
            rms: RunningMeanStd::new(1),
        }
    }

    /// Scales one vector step of rewards in place; `done[i]` restarts copy i's return.
    pub fn scale(&mut self, rewards: &mut [f64], done: &[bool]) {
        for (r, &x) in self.returns.iter_mut().zip(rewards.iter()) {
            *r = *r * self.gamma + x;
        }
        let rets: Vec<f32> = self.returns.iter().map(|&r| r as f32).collect();
        self.rms.update(&rets);
        let std = (self.rms.var[0] + 1e-8).sqrt();
        for ((x, r), &d) in rewards.iter_mut().zip(self.returns.iter_mut()).zip(done) {
            *x = (*x / std).clamp(-10.0, 10.0);
            if d {
                *r = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_match_the_batch_statistics() {
        let data: Vec<f32> = (0..1000).map(|i| ((i * 37) % 101) as f32 / 10.0).collect();
        let mut rms = RunningMeanStd::new(2);
        for chunk in data.chunks(50) {
            rms.update(chunk);
        }
        for j in 0..2 {
            let col: Vec<f64> = data.iter().skip(j).step_by(2).map(|&x| x as f64).collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
            assert!(
                (rms.mean[j] - mean).abs() < 1e-4,
                "{} vs {mean}",
                rms.mean[j]
            );
            assert!(
                (rms.var[j] - var).abs() / var < 1e-3,
                "{} vs {var}",
                rms.var[j]
            );
        }
        let mut x = vec![rms.mean[0] as f32, 1e9];
        rms.normalize(&mut x, 10.0);
        assert!(x[0].abs() < 1e-6 && x[1] == 10.0);
    }

    #[test]
    fn reward_scaler_divides_by_return_std_and_resets_on_done() {
        let mut s = RewardScaler::new(1, 0.9);
        let mut seen = Vec::new();
        let mut ret = 0.0f64;
        for t in 0..300 {
            let x = 1.0 + (t % 7) as f64;
            ret = ret * 0.9 + x;
            seen.push(ret);
            let mut r = [x];
            let done = t == 299;
            s.scale(&mut r, &[done]);
            let mean = seen.iter().sum::<f64>() / seen.len() as f64;
            let var = seen.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / seen.len() as f64;
            if t > 10 {
                let want = (x / var.sqrt()).clamp(-10.0, 10.0);
                assert!(
                    (r[0] - want).abs() / want < 1e-3,
                    "t={t}: {} vs {want}",
                    r[0]
                );
            }
        }
        assert_eq!(s.returns[0], 0.0, "done restarts the discounted return");
    }
}
