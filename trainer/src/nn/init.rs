//! Orthogonal initialisation (Saxe et al. 2014), as `torch.nn.init.orthogonal_` does it.
//!
//! Draw a standard-normal matrix, orthonormalise the longer side (QR with the signs fixed so
//! that R has a positive diagonal, which modified Gram–Schmidt gives directly), scale by the gain.
//! CleanRL initialises hidden layers with gain √2, the actor head with 0.01, the critic head
//! with 1.0, and biases with 0.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// A `rows × cols` row-major matrix whose rows (if rows ≤ cols) or columns (otherwise) are
/// orthonormal, times `gain`.
pub fn orthogonal<R: Rng + ?Sized>(rows: usize, cols: usize, gain: f32, rng: &mut R) -> Vec<f32> {
    // Work on the tall orientation: n vectors of length len, n ≤ len.
    let (n, len) = if rows <= cols {
        (rows, cols)
    } else {
        (cols, rows)
    };
    let mut v: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..len).map(|_| StandardNormal.sample(rng)).collect())
        .collect();
    for i in 0..n {
        for j in 0..i {
            let dot: f64 = v[i].iter().zip(&v[j]).map(|(a, b)| a * b).sum();
            let (head, tail) = v.split_at_mut(i);
            for (x, y) in tail[0].iter_mut().zip(&head[j]) {
                *x -= dot * y;
            }
        }
        let norm = v[i].iter().map(|x| x * x).sum::<f64>().sqrt();
        for x in &mut v[i] {
            *x /= norm;
        }
    }
    let mut out = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let x = if rows <= cols { v[r][c] } else { v[c][r] };
            out[r * cols + c] = (x * gain as f64) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn check(rows: usize, cols: usize) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let w = orthogonal(rows, cols, 2.0, &mut rng);
        // WWᵀ = 4·I when rows ≤ cols, WᵀW = 4·I otherwise.
        let (n, by_rows) = if rows <= cols {
            (rows, true)
        } else {
            (cols, false)
        };
        for i in 0..n {
            for j in 0..n {
                let dot: f32 = if by_rows {
                    (0..cols).map(|c| w[i * cols + c] * w[j * cols + c]).sum()
                } else {
                    (0..rows).map(|r| w[r * cols + i] * w[r * cols + j]).sum()
                };
                let want = if i == j { 4.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-4, "{rows}×{cols} ({i},{j}) = {dot}");
            }
        }
    }

    #[test]
    fn orthonormal_in_both_orientations() {
        check(3, 64);
        check(64, 64);
        check(64, 1);
        check(64, 3);
    }
}
