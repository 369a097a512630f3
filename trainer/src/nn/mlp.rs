//! A multi-layer perceptron with `tanh` between layers and a linear output, the network shape
//! of the policy, the value function and the reward predictor.

use super::linear::Linear;
use super::tanh::{tanh, tanh_backward_inplace, tanh_inplace};
use multiversion::multiversion;
use rand::Rng;

/// Outputs [`Mlp::forward_one`] sums at once.
const TILE: usize = 16;

/// The widest layer [`Mlp::forward_one`] keeps on the stack.
pub const ONE_ROW_WIDTH: usize = 256;

/// Layers `sizes[0] → sizes[1] → … → sizes[n]`, `tanh` after every layer but the last.
/// The same struct holds an MLP's gradients (see [`Mlp::zeros_like`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    pub layers: Vec<Linear>,
}

/// What a training forward pass keeps for the backward pass, reused across calls.
#[derive(Clone, Debug, Default)]
pub struct MlpCache {
    batch: usize,
    /// `acts[0]` is the input, `acts[l + 1]` the output of layer `l` (after `tanh` if hidden).
    acts: Vec<Vec<f32>>,
    /// Gradient w.r.t. each layer's output, `(B, sizes[l + 1])`.
    grads: Vec<Vec<f32>>,
}

impl Mlp {
    /// Orthogonal init: `hidden_gain` for hidden layers (CleanRL: √2), `out_gain` for the last.
    pub fn new<R: Rng + ?Sized>(
        sizes: &[usize],
        hidden_gain: f32,
        out_gain: f32,
        rng: &mut R,
    ) -> Self {
        assert!(sizes.len() >= 2, "an MLP needs an input and an output size");
        let n = sizes.len() - 1;
        let layers = (0..n)
            .map(|l| {
                let gain = if l + 1 == n { out_gain } else { hidden_gain };
                Linear::new(sizes[l], sizes[l + 1], gain, rng)
            })
            .collect();
        Self { layers }
    }

    pub fn in_dim(&self) -> usize {
        self.layers[0].in_dim
    }

    pub fn out_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out_dim
    }

    /// Same shapes, all zeros: the gradient accumulator.
    pub fn zeros_like(&self) -> Self {
        Self {
            layers: self.layers.iter().map(Linear::zeros_like).collect(),
        }
    }

    /// Sets every parameter to zero (used on gradient accumulators).
    pub fn zero(&mut self) {
        for p in self.params_mut() {
            p.fill(0.0);
        }
    }

    /// Inference: `(B, in) → (B, out)`, keeping nothing for a backward pass.
    pub fn forward(&self, x: &[f32], batch: usize) -> Vec<f32> {
        let mut cur = x.to_vec();
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let mut next = vec![0.0; batch * layer.out_dim];
            layer.forward(&cur, batch, &mut next);
            if l != last {
                tanh_inplace(&mut next);
            }
            cur = next;
        }
        cur
    }

    /// Single-sample inference. Widths up to [`ONE_ROW_WIDTH`] stay in two stack buffers (no
    /// allocation: r̂ runs this once per member on every env step); wider layers use the heap.
    pub fn forward_one(&self, x: &[f32], out: &mut [f32]) {
        let widest = self
            .layers
            .iter()
            .map(|l| l.in_dim.max(l.out_dim))
            .max()
            .unwrap_or(0);
        if widest <= ONE_ROW_WIDTH {
            let (mut a, mut b) = ([0.0f32; ONE_ROW_WIDTH], [0.0f32; ONE_ROW_WIDTH]);
            self.forward_one_in(x, out, &mut a, &mut b);
        } else {
            let (mut a, mut b) = (vec![0.0f32; widest], vec![0.0f32; widest]);
            self.forward_one_in(x, out, &mut a, &mut b);
        }
    }

    /// [`Mlp::forward_one`] with the ping-pong activations in `a` and `b`.
    fn forward_one_in(&self, x: &[f32], out: &mut [f32], a: &mut [f32], b: &mut [f32]) {
        forward_one_layers(&self.layers, x, out, a, b);
    }

    /// Training forward pass: `(B, in) → (B, out)`, remembering activations in `cache`.
    pub fn forward_cached<'c>(
        &self,
        x: &[f32],
        batch: usize,
        cache: &'c mut MlpCache,
    ) -> &'c [f32] {
        let n = self.layers.len();
        cache.batch = batch;
        cache.acts.resize_with(n + 1, Vec::new);
        cache.grads.resize_with(n, Vec::new);
        cache.acts[0].clear();
        cache.acts[0].extend_from_slice(x);
        for (l, layer) in self.layers.iter().enumerate() {
            let (done, rest) = cache.acts.split_at_mut(l + 1);
            let out = &mut rest[0];
            out.resize(batch * layer.out_dim, 0.0);
            layer.forward(&done[l], batch, out);
            if l + 1 != n {
                tanh_inplace(out);
            }
        }
        &cache.acts[n]
    }

    /// Backward pass of the last [`Mlp::forward_cached`]: accumulates parameter gradients into
    /// `grads` given `dy = ∂loss/∂output (B, out)`, and writes `∂loss/∂input` into `dx` if asked.
    pub fn backward(
        &self,
        cache: &mut MlpCache,
        dy: &[f32],
        grads: &mut Mlp,
        dx: Option<&mut [f32]>,
    ) {
        let n = self.layers.len();
        let batch = cache.batch;
        cache.grads[n - 1].clear();
        cache.grads[n - 1].extend_from_slice(dy);
        let mut dx = dx;
        for l in (0..n).rev() {
            let layer = &self.layers[l];
            if l + 1 != n {
                // Through tanh: dz = dy · (1 − y²).
                tanh_backward_inplace(&mut cache.grads[l], &cache.acts[l + 1]);
            }
            let (lower, upper) = cache.grads.split_at_mut(l);
            let dz = &upper[0];
            if l > 0 {
                let d_in = &mut lower[l - 1];
                d_in.resize(batch * layer.in_dim, 0.0);
                layer.backward(&cache.acts[l], dz, batch, &mut grads.layers[l], Some(d_in));
            } else {
                layer.backward(&cache.acts[0], dz, batch, &mut grads.layers[0], dx.take());
            }
        }
    }

    /// Parameter slices in a fixed order (layer by layer: weight, bias).
    pub fn params(&self) -> Vec<&[f32]> {
        self.layers
            .iter()
            .flat_map(|l| [l.weight.as_slice(), l.bias.as_slice()])
            .collect()
    }

    pub fn params_mut(&mut self) -> Vec<&mut [f32]> {
        self.layers
            .iter_mut()
            .flat_map(|l| [l.weight.as_mut_slice(), l.bias.as_mut_slice()])
            .collect()
    }

    /// Named tensors for checkpoints: `{prefix}.{l}.weight` `(in, out)` and `{prefix}.{l}.bias`.
    pub fn named(&self, prefix: &str) -> Vec<(String, Vec<usize>, &[f32])> {
        self.layers
            .iter()
            .enumerate()
            .flat_map(|(l, layer)| {
                [
                    (
                        format!("{prefix}.{l}.weight"),
                        vec![layer.in_dim, layer.out_dim],
                        layer.weight.as_slice(),
                    ),
                    (
                        format!("{prefix}.{l}.bias"),
                        vec![layer.out_dim],
                        layer.bias.as_slice(),
                    ),
                ]
            })
            .collect()
    }

    pub fn named_mut(&mut self, prefix: &str) -> Vec<(String, Vec<usize>, &mut [f32])> {
        self.layers
            .iter_mut()
            .enumerate()
            .flat_map(|(l, layer)| {
                let shape = vec![layer.in_dim, layer.out_dim];
                [
                    (
                        format!("{prefix}.{l}.weight"),
                        shape,
                        layer.weight.as_mut_slice(),
                    ),
                    (
                        format!("{prefix}.{l}.bias"),
                        vec![layer.out_dim],
                        layer.bias.as_mut_slice(),
                    ),
                ]
            })
            .collect()
    }
}

/// The body of [`Mlp::forward_one`]: compiled for AVX2 too and picked at run time
/// (`multiversion`; r̂ runs it once per member on every env step), the same operations in the
/// same order on every target, so the same bits.
#[multiversion(targets("x86_64+avx2+fma", "x86_64+avx"))]
fn forward_one_layers(layers: &[Linear], x: &[f32], out: &mut [f32], a: &mut [f32], b: &mut [f32]) {
    let (mut a, mut b) = (a, b);
    a[..x.len()].copy_from_slice(x);
    let mut width = x.len();
    let last = layers.len() - 1;
    for (l, layer) in layers.iter().enumerate() {
        let (o, y) = (layer.out_dim, &mut b[..layer.out_dim]);
        // TILE outputs at a time, summed in registers over the whole input (a row of 64
        // sums does not fit in SSE registers and would be stored and reloaded per input).
        for (j0, yc) in (0..o).step_by(TILE).zip(y.chunks_mut(TILE)) {
            let mut acc = [0.0f32; TILE];
            let n = yc.len();
            acc[..n].copy_from_slice(&layer.bias[j0..j0 + n]);
            let rows = a[..width].iter().zip(layer.weight.chunks_exact(o));
            if n == TILE {
                for (&xv, wr) in rows {
                    let wr: &[f32; TILE] = wr[j0..j0 + TILE].try_into().expect("a full tile");
                    for (s, &wv) in acc.iter_mut().zip(wr) {
                        *s += xv * wv;
                    }
                }
            } else {
                for (&xv, wr) in rows {
                    for (s, &wv) in acc.iter_mut().zip(&wr[j0..]) {
                        *s += xv * wv;
                    }
                }
            }
            yc.copy_from_slice(&acc[..n]);
        }
        if l != last {
            for v in y.iter_mut() {
                *v = tanh(*v);
            }
        }
        width = layer.out_dim;
        std::mem::swap(&mut a, &mut b);
    }
    out.copy_from_slice(&a[..width]);
}
