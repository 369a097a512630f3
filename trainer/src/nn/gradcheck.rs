//! Backward passes checked against central finite differences **in f64**: an f64 copy of the
//! network (plain loops, exact `tanh`) is perturbed parameter by parameter, and its numerical
//! gradient is compared with the f32 analytical one. (f32 differences are too noisy: they report
//! ~4e-2 relative error on correct gradients; f64 ones ~1e-5.)

use super::mlp::{Mlp, MlpCache};
use rand::{RngExt, SeedableRng};

/// The f64 reference forward pass of an MLP given as per-layer `(weight, bias, in, out)`.
fn forward_f64(layers: &[(Vec<f64>, Vec<f64>, usize, usize)], x: &[f64], batch: usize) -> Vec<f64> {
    let mut cur = x.to_vec();
    for (l, (w, b, i, o)) in layers.iter().enumerate() {
        let mut next = vec![0.0; batch * o];
        for r in 0..batch {
            for j in 0..*o {
                let mut s = b[j];
                for k in 0..*i {
                    s += cur[r * i + k] * w[k * o + j];
                }
                next[r * o + j] = if l + 1 == layers.len() { s } else { s.tanh() };
            }
        }
        cur = next;
    }
    cur
}

fn check_mlp(sizes: &[usize], batch: usize) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut mlp = Mlp::new(sizes, 2f32.sqrt(), 1.0, &mut rng);
    for l in &mut mlp.layers {
        for b in &mut l.bias {
            *b = rng.random_range(-0.5..0.5);
        }
    }
    let x: Vec<f32> = (0..batch * sizes[0])
        .map(|_| rng.random_range(-2.0..2.0))
        .collect();
    let out_dim = *sizes.last().unwrap();
    let c: Vec<f32> = (0..batch * out_dim)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();

    // Analytical, f32: loss = Σ c · y, so dy = c.
    let mut cache = MlpCache::default();
    let y = mlp.forward_cached(&x, batch, &mut cache).to_vec();
    assert_eq!(y, mlp.forward(&x, batch), "cached and plain forward differ");
    let mut grads = mlp.zeros_like();
    let mut dx = vec![0.0f32; x.len()];
    mlp.backward(&mut cache, &c, &mut grads, Some(&mut dx));

    // Numerical, f64.
    let mut layers: Vec<_> = mlp
        .layers
        .iter()
        .map(|l| {
            (
                l.weight.iter().map(|&v| v as f64).collect::<Vec<_>>(),
                l.bias.iter().map(|&v| v as f64).collect::<Vec<_>>(),
                l.in_dim,
                l.out_dim,
            )
        })
        .collect();
    let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let c64: Vec<f64> = c.iter().map(|&v| v as f64).collect();
    let loss = |layers: &[(Vec<f64>, Vec<f64>, usize, usize)], x: &[f64]| -> f64 {
        forward_f64(layers, x, batch)
            .iter()
            .zip(&c64)
            .map(|(a, b)| a * b)
            .sum()
    };
    let y64 = forward_f64(&layers, &x64, batch);
    for (a, b) in y.iter().zip(&y64) {
        assert!(
            (*a as f64 - b).abs() < 1e-5,
            "forward differs from the f64 reference: {a} vs {b}"
        );
    }
    let h = 1e-6;
    let rel =
        |num: f64, ana: f32| (num - ana as f64).abs() / (num.abs().max(ana.abs() as f64)).max(1e-2);
    let mut worst = 0.0f64;
    for l in 0..layers.len() {
        for k in 0..layers[l].0.len() {
            let orig = layers[l].0[k];
            layers[l].0[k] = orig + h;
            let lp = loss(&layers, &x64);
            layers[l].0[k] = orig - h;
            let lm = loss(&layers, &x64);
            layers[l].0[k] = orig;
            worst = worst.max(rel((lp - lm) / (2.0 * h), grads.layers[l].weight[k]));
        }
        for k in 0..layers[l].1.len() {
            let orig = layers[l].1[k];
            layers[l].1[k] = orig + h;
            let lp = loss(&layers, &x64);
            layers[l].1[k] = orig - h;
            let lm = loss(&layers, &x64);
            layers[l].1[k] = orig;
            worst = worst.max(rel((lp - lm) / (2.0 * h), grads.layers[l].bias[k]));
        }
    }
    let mut xp = x64.clone();
    for k in 0..xp.len() {
        let orig = xp[k];
        xp[k] = orig + h;
        let lp = loss(&layers, &xp);
        xp[k] = orig - h;
        let lm = loss(&layers, &xp);
        xp[k] = orig;
        worst = worst.max(rel((lp - lm) / (2.0 * h), dx[k]));
    }
    assert!(
        worst < 1e-3,
        "{sizes:?} batch {batch}: worst relative gradient error {worst}"
    );
}

#[test]
fn mlp_backward_small_batch_loop_path() {
    check_mlp(&[3, 8, 8, 1], 3);
}

#[test]
fn mlp_backward_sgemm_path() {
    check_mlp(&[4, 16, 16, 2], 20);
}

#[test]
fn mlp_backward_scalar_head_path() {
    // A scalar output at a batch past the small-batch loop, and an input width that is no
    // multiple of the dot product's eight lanes.
    check_mlp(&[5, 13, 1], 11);
}

#[test]
fn mlp_backward_policy_sized() {
    check_mlp(&[3, 64, 64, 1], 9);
}

#[test]
fn gradients_accumulate_across_calls() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mlp = Mlp::new(&[2, 5, 1], 1.0, 1.0, &mut rng);
    let x = [0.3f32, -0.4, 1.0, 0.2];
    let mut cache = MlpCache::default();
    let mut once = mlp.zeros_like();
    mlp.forward_cached(&x, 2, &mut cache);
    mlp.backward(&mut cache, &[1.0, 1.0], &mut once, None);
    let mut twice = mlp.zeros_like();
    for _ in 0..2 {
        mlp.forward_cached(&x, 2, &mut cache);
        mlp.backward(&mut cache, &[1.0, 1.0], &mut twice, None);
    }
    for (a, b) in once.params().iter().zip(twice.params()) {
        for (x, y) in a.iter().zip(b) {
            assert!((2.0 * x - y).abs() < 1e-5);
        }
    }
    let mut one = [0.0f32];
    mlp.forward_one(&x[..2], &mut one);
    assert!((one[0] - mlp.forward(&x[..2], 1)[0]).abs() < 1e-6);
}

#[test]
fn one_row_forward_matches_the_batched_one() {
    // Full tiles (64), a partial tile (20 = 16 + 4), a narrow head (3), and a layer wider than
    // the stack buffers (300).
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    for sizes in [&[4usize, 64, 20, 3][..], &[3, 300, 1]] {
        let mlp = Mlp::new(sizes, 2f32.sqrt(), 1.0, &mut rng);
        let x: Vec<f32> = (0..sizes[0]).map(|i| (i as f32 * 0.7).sin()).collect();
        let mut one = vec![0.0f32; mlp.out_dim()];
        mlp.forward_one(&x, &mut one);
        for (a, b) in one.iter().zip(mlp.forward(&x, 1)) {
            assert!((a - b).abs() < 1e-5, "{sizes:?}: {a} against {b}");
        }
    }
}
