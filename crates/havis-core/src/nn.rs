//! Fixed-size neural controller of paper section 3: a one-hidden-layer network fed by a
//! tapped delay line of the 7 state values, trained online by back-propagation.
//!
//! # Design
//! - [`mlp`]: the network `Mlp<INPUTS, HIDDEN>` (tanh hidden layer, linear output, volts),
//!   its flashable `#[repr(C)]` weight block [`MlpWeights`], one normalised (NLMS-like)
//!   feedback-error-learning step per sample, weight and output bounds, non-finite guard.
//! - [`delay_line`]: the "push the previous data, drop the oldest after N" history as a
//!   mirrored ring buffer whose newest-first window is one contiguous slice (no per-sample
//!   shift, no per-sample copy into the network input).
//! - [`normalise`]: fixed per-signal input scales derived from the reference excitation.
//! - Initialisation draws from [`crate::rng::SplitMix64`] (the crate's one generator).
//!
//! - [`fixed`]: the first layer in q15 fixed point (inputs with 11 fraction bits, one scale
//!   per weight row chosen so that no 32-bit sum can overflow, exact integer sums), its
//!   re-quantisation after a learning step and its error bound.
//! - [`arith`]: the arithmetic, defined once: dot products as eight partial sums combined
//!   in a fixed tree, unfused products and sums, and the activation [`arith::tanh`]
//!   (`exp2`-based, monotonic by construction, max error 1.7e-7).
//! - [`ops`]: the operations the network calls, on the fastest kernel of the target with the
//!   same bits (one facade, one choice of kernel).
//! - [`kernel`]: the leaf kernels, which know no network: run-time AVX2 detection and
//!   intrinsics on x86-64 hosts, hand-scheduled `asm!` on the Cortex-M4F (the crate's only
//!   `unsafe`).
//!
//! Imports go one way: `mlp`, `delay_line` -> `ops` -> `kernel` -> `fixed`, `arith`; the
//! definitions (`fixed`, `arith`) import nothing of the others.
//!
//! Everything is `f32` but the first layer's sums, allocation-free, panic-free in the per-sample path; the host and the
//! Cortex-M4F run the same operations in the same order and give bit-identical results
//! (`havis digest` against the QEMU image, and a test of the AVX2 copy against the portable one).

pub mod arith;
pub mod delay_line;
pub mod fixed;
pub mod kernel;
pub mod mlp;
pub mod normalise;
pub mod ops;

pub use delay_line::DelayLine;
pub use mlp::{symmetric_f32, Input, Mlp, MlpLimits, MlpWeights, StepError};
pub use normalise::Normaliser;
