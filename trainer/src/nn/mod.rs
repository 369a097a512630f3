//! A small, fast neural-network module for the networks this project trains: MLPs of a few
//! thousand parameters (policy, value function, reward predictor).
//!
//! For networks this small, a framework's per-op overhead and `tanh` dominate the cost
//! (measured on this project's machine: candle 477 µs, burn 562 µs, this module ~70 µs for a
//! batch-64 train step of a 3→64→64→1 MLP; README, "The neural-net module"), so the layers are written here with manual gradients, on top of the
//! `gemm` crate's f32 kernel. The API keeps candle's shape — a struct with `new(...)` and
//! `forward` — so a framework can replace it if we ever need convolutions or a GPU.
//!
//! - [`gemm`]: the safe wrapper around the `gemm` crate's kernel, the one matrix product.
//! - [`tanh`]: a rational `tanh` approximation (max error < 1e-6), fused into the layers.
//! - [`linear`]: a dense layer and its backward pass.
//! - [`mlp`]: tanh MLPs, training forward with a cache, backward.
//! - [`gaussian`]: the diagonal Gaussian policy head with a learned state-independent log σ.
//! - [`adam`]: Adam as PyTorch computes it, and global gradient-norm clipping.
//! - [`init`]: orthogonal initialisation.
//! - [`normalize`]: running mean and variance (observation normalisation, reward scaling).
//! - [`io`]: safetensors checkpoints.
//!
//! Every backward pass is checked against f64 finite differences in `gradcheck`.

pub mod adam;
pub mod gaussian;
pub mod gemm;
pub mod init;
pub mod io;
pub mod linear;
pub mod mlp;
pub mod normalize;
pub mod tanh;

#[cfg(test)]
mod gradcheck;

pub use adam::{Adam, clip_grad_norm};
pub use gaussian::GaussianPolicy;
pub use linear::Linear;
pub use mlp::{Mlp, MlpCache};
