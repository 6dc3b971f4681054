//! The fixed-size network: `INPUTS` -> `HIDDEN` tanh units -> one linear output (volts).
//!
//! # Design
//! Owns the weights ([`MlpWeights`], a plain `#[repr(C)]` block that can sit in a `static`
//! and be flashed), copies of its bounds ([`MlpLimits`], validated once) and the cache of
//! the last forward pass (hidden activations, unclamped output, optionally the input).
//!
//! Per sample: [`Mlp::forward`] (`INPUTS HIDDEN` 16-bit multiply-accumulates of the q15 first
//! layer, [`crate::nn::fixed`], then `HIDDEN` [`crate::nn::arith::tanh`] and the `f32` output
//! layer), then, after the command has left, [`Mlp::backward_update`] (about
//! `2 INPUTS HIDDEN / B` FLOPs for `B` update blocks, plus `2 INPUTS + 8 HIDDEN`, and the
//! re-quantisation of the moved rows).
//! Units: inputs are normalised (dimensionless, O(1)), the output is volts at the coil.
//!
//! ## Two copies of the first layer
//! The learning step moves `f32` master weights (its steps are far below a q15 step); the
//! forward pass reads their q15 copy, each row with its own scale, which the learning step
//! quantises again for the rows it moved ([`crate::nn::fixed`], which also bounds the
//! difference to the exact network: at the reference, 0.36 mV measured and 4.7 mV worst case
//! against a DAC step of 0.61 mV and 0.95 V rms of output). The gradient is the `f32`
//! network's, taken at the activations of the forward pass that ran (tested against
//! finite differences of the network the forward pass computes).
//!
//! ## Learning rule (feedback-error learning, paper section 3)
//! The linear controller's output `V_L` is the error signal. One step per sample is gradient
//! descent on `E(w) = 0.5 (t - V_N(w))^2` with the target `t = V_N(w0) + V_L` held fixed at
//! its value for the current weights `w0`: `dE/dw = -V_L dV_N/dw`, so
//! `w <- w + lr_eff V_L phi` with `phi = dV_N/dw (w0, x)`. The network output moves towards
//! `V_N + V_L`, i.e. it takes over what the linear controller still has to supply, and `V_L`
//! shrinks as the network learns.
//!
//! ## Bounded learning (NLMS-like step)
//! `lr_eff = lr / ||phi||^2`. To first order the output for the same input then changes by
//! `phi . dw = lr V_L`: `lr` is the dimensionless fraction of the error corrected per step,
//! whatever the input scale or the size of the network; `0 < lr < 2` is the classical
//! stable range of NLMS. No epsilon is needed: `phi` contains `dV_N/db2 = 1`, so
//! `||phi||^2 = 1 + sum h_j^2 + (1 + ||x||^2) sum g_j^2 >= 1`, with
//! `g_j = w2_j (1 - h_j^2)` = `dV_N/da_j`.
//! After the step every weight is clamped to `+/- weight_max`; the output is clamped to
//! `+/- output_max` (the actuator limit). When the output is clamped and the error asks for
//! more in the same direction, the step is skipped (the clamped output has zero gradient;
//! this is the anti-windup that keeps the weights from creeping to their bound).
//!
//! ## Non-finite guard
//! [`Mlp::forward`] checks `sum_j a_j + z` (pre-activations plus output; `HIDDEN + 1`
//! additions) and the input's finiteness flag ([`Input::finite`]: the q15 copy maps NaN to 0
//! and cannot carry it). Any NaN/Inf in an input (via the flag), in `b1` (via `a_j`) or in
//! `w2`/`b2`/`h` (via `z`) makes the forward return `NaN` and refuse the next update; a
//! non-finite `w1` (only writable from outside) fails the refit of the q15 copy that the
//! next forward pass does, with the same result. [`Mlp::backward_update`] checks the step factor `k = lr V_L /
//! ||phi||^2` (error, learning rate, gradient scale). With finite weights, inputs and `k`
//! every updated weight is `clamp(w + k g x)` of finite values: an overflow gives +/-Inf,
//! which the clamp bounds, and NaN would need `Inf - Inf` or `0 * Inf`, which cannot occur.
//! So the updated weights are finite by construction and no per-weight scan is needed on
//! the per-sample path; [`MlpWeights::is_finite`] does the full scan off it.
//!
//! Arithmetic is fixed in [`crate::nn::fixed`] (the first layer: exact integer sums, one
//! conversion) and [`crate::nn::arith`] (eight-lane dot products with a fixed combination
//! tree, unfused multiply and add, the activation), and every target runs exactly that
//! ([`crate::nn::ops`], [`crate::nn::kernel`]), so results are bit-identical across targets.
//!
//! ## Update blocks
//! [`Mlp::with_update_blocks`]: the input weights of one block of hidden units move per step,
//! by `B` times the step, the blocks in turn; `w2` every step. `B = 1` (this type's default)
//! moves every weight; the hybrid controller's default is 8 (two of the reference's 16 units
//! per sample), which leaves the reference sweep's isolation unchanged (see
//! `HybridPaperConfig::update_blocks`).
//!
//! Cost on a Cortex-M4F (70 x 16, 8 update blocks), by design: the forward pass's 1 120 input
//! weights at ~2 cycles each through `SMLAD` (against ~4.4 in `f32`), the learning step's
//! re-quantisation of the two moved rows ~8.5 cycles per weight; the measured instructions
//! per step are generated into `docs/results.md` (`scripts/results.sh`).

use crate::nn::arith::{axpy, dot};
use crate::nn::fixed;
use crate::nn::ops::{self, axpy2};
use crate::params::ParamError;
use crate::rng::SplitMix64;

/// The weights, in the order in which they are flattened.
///
/// Layout (`#[repr(C)]`, all `f32`, no padding): `w1[j][i]` from input `i` to hidden unit
/// `j` (row-major, `HIDDEN` rows of `INPUTS`), `b1[j]` hidden biases, `w2[j]` from hidden
/// unit `j` to the output, `b2` output bias. The output is
/// `V_N = b2 + sum_j w2[j] tanh(b1[j] + sum_i w1[j][i] x[i])`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MlpWeights<const INPUTS: usize, const HIDDEN: usize> {
    /// Input-to-hidden weights, `[hidden][input]`.
    pub w1: [[f32; INPUTS]; HIDDEN],
    /// Hidden biases.
    pub b1: [f32; HIDDEN],
    /// Hidden-to-output weights, volts per unit activation.
    pub w2: [f32; HIDDEN],
    /// Output bias, volts.
    pub b2: f32,
}

impl<const INPUTS: usize, const HIDDEN: usize> MlpWeights<INPUTS, HIDDEN> {
    /// Number of parameters: `HIDDEN INPUTS + 2 HIDDEN + 1`.
    pub const PARAMS: usize = HIDDEN * INPUTS + 2 * HIDDEN + 1;

    /// All weights zero (output identically 0).
    pub const ZERO: Self = Self { w1: [[0.0; INPUTS]; HIDDEN], b1: [0.0; HIDDEN], w2: [0.0; HIDDEN], b2: 0.0 };

    /// Deterministic initialisation from `seed` (SplitMix64, row-major draw order).
    ///
    /// - `w1 ~ U(-1, 1) / sqrt(INPUTS)`: for inputs of unit amplitude a pre-activation has a
    ///   standard deviation of about `sqrt(INPUTS / (3 INPUTS))` = 0.58, in the near-linear part
    ///   of tanh, whatever the number of taps.
    /// - `b1 = 0`: the network starts odd in its input, like the linear law it learns from.
    /// - `w2 = 0, b2 = 0`: `V_N` is exactly 0 when hybrid mode switches on (no bump).
    pub fn seeded(seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let scale = 1.0 / libm::sqrtf(INPUTS.max(1) as f32);
        let mut w = Self::ZERO;
        for v in w.w1.iter_mut().flatten() {
            *v = symmetric_f32(&mut rng) * scale;
        }
        w
    }

    /// Every weight in the flat order `w1` (row-major), `b1`, `w2`, `b2`.
    pub fn iter(&self) -> impl Iterator<Item = &f32> + '_ {
        self.w1.iter().flatten().chain(self.b1.iter()).chain(self.w2.iter()).chain(core::iter::once(&self.b2))
    }

    /// Every weight, mutable, in the flat order of [`MlpWeights::iter`].
    pub fn iter_mut(&mut self) -> impl Iterator<Item = &mut f32> + '_ {
        self.w1
            .iter_mut()
            .flatten()
            .chain(self.b1.iter_mut())
            .chain(self.w2.iter_mut())
            .chain(core::iter::once(&mut self.b2))
    }

    /// Full scan: are all weights finite? (`PARAMS` checks; diagnostics, not per sample.)
    pub fn is_finite(&self) -> bool {
        self.iter().all(|w| w.is_finite())
    }
}

/// Bounds of a network: weight magnitude and output magnitude.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MlpLimits {
    weight_max: f32,
    output_max: f32,
}

impl MlpLimits {
    /// Largest accepted bound (either field): beyond it a bound protects nothing in `f32`.
    pub const BOUND_MAX: f32 = 1.0e6;

    /// Validated bounds: each finite and in `(0, 1e6]`. `const`, so a flashed network can be
    /// built at compile time.
    pub const fn new(weight_max: f32, output_max: f32) -> Result<Self, ParamError> {
        if !(weight_max > 0.0 && weight_max <= Self::BOUND_MAX) {
            return Err(ParamError {
                field: "weight_max",
                value: weight_max as f64,
                allowed: "finite and in (0, 1e6]",
            });
        }
        if !(output_max > 0.0 && output_max <= Self::BOUND_MAX) {
            return Err(ParamError {
                field: "output_max",
                value: output_max as f64,
                allowed: "finite and in (0, 1e6]",
            });
        }
        Ok(Self { weight_max, output_max })
    }

    /// Weight bound: every weight stays in `[-weight_max, weight_max]`.
    pub const fn weight_max(&self) -> f32 {
        self.weight_max
    }

    /// Output bound, volts: the output stays in `[-output_max, output_max]`.
    pub const fn output_max(&self) -> f32 {
        self.output_max
    }
}

/// Why a learning step was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepError {
    /// A non-finite error, learning rate or gradient scale (weights are left unchanged).
    NonFinite,
    /// No valid forward pass to learn from: none since the last update, the last one was
    /// non-finite, or it did not cache its input (see [`Mlp::backward_update`]).
    NoForward,
}

/// Uniform in `[-1, 1)` on a grid of 2^-23: the top 24 bits `u` of the next SplitMix64 word
/// give `u * 2^-23 - 1`, every step of which is exact in `f32` (24-bit significand), so the
/// draw is the same bits on every target.
pub fn symmetric_f32(rng: &mut SplitMix64) -> f32 {
    let u = (rng.next_u64() >> 40) as u32; // 24 bits, exact as f32
    (u as f32) * (1.0 / 8_388_608.0) - 1.0 // 1/2^23
}

/// Relative growth allowed per f32 operation on a tracked bound: one rounding of a result
/// of magnitude `<= b` is at most `b 2^-24`; `1 + 2^-22` covers it with a factor 4.
const ROUNDING_SLACK: f32 = 1.0 + 1.0 / 4_194_304.0;
/// `x . x` in `f32` is at least `max x_i^2 (1 - 16 2^-24)` (at most a dozen roundings of
/// positive partial sums on the path of the largest term), and the bound built from it two
/// more roundings; this factor covers them many times over (a larger bound only sends a row
/// to the clamped path earlier, with the same result).
const NORM_SLACK: f32 = 1.0 + 1.0 / 65_536.0;
/// A row is clamped once its tracked bound could pass this fraction of `weight_max`; the
/// margin covers the rounding of the bound's own additions between recomputations.
const BOUND_MARGIN: f32 = 0.999;

/// Which forward pass the cache holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Cache {
    /// Nothing valid to learn from.
    Empty,
    /// Hidden activations valid, input not copied ([`Mlp::forward_borrowed`],
    /// [`Mlp::forward_input`]).
    Hidden,
    /// Hidden activations and input copy valid ([`Mlp::forward`]).
    HiddenAndInput,
}

/// One-hidden-layer network with its forward cache. See the module docs for the rule.
#[derive(Clone, Debug)]
pub struct Mlp<const INPUTS: usize, const HIDDEN: usize> {
    weights: MlpWeights<INPUTS, HIDDEN>,
    limits: MlpLimits,
    /// Input of the last [`Mlp::forward`].
    x: [f32; INPUTS],
    /// Hidden activations `h_j = tanh(a_j)` of the last forward pass.
    h: [f32; HIDDEN],
    /// Unclamped output of the last forward pass, volts.
    z: f32,
    cache: Cache,
    /// Whether `b1`, `b2` are trained (see [`Mlp::with_bias_learning`]).
    learn_biases: bool,
    /// Hidden unit whose weights [`Mlp::leak_next_unit`] decays next.
    leak_cursor: usize,
    /// Number of blocks of hidden units whose input weights are stepped in turn
    /// ([`Mlp::with_update_blocks`]; 1: every unit every step).
    update_blocks: usize,
    /// Block whose input weights the next learning step moves.
    update_block: usize,
    /// Upper bound of `max_i |w1[j][i]|` per hidden unit, so that a learning step only
    /// clamps a row that could reach `weight_max` (see the learning step).
    row_bound: [f32; HIDDEN],
    /// `row_bound` must be recomputed (weights were set from outside).
    bounds_stale: bool,
    /// The first layer in q15 ([`crate::nn::fixed`]): row `j` is `rne(w1[j] qmul[j])`.
    w1q: fixed::Aligned<[[i16; INPUTS]; HIDDEN]>,
    /// Row multipliers `c_j` of `w1q`.
    qmul: [f32; HIDDEN],
    /// `1 / (2048 c_j)`, the dequantisation factor of row `j` as last quantised.
    qdeq_fit: [f32; HIDDEN],
    /// The factor the forward pass uses: `qdeq_fit` times the leak since the row's last
    /// quantisation.
    qdeq: [f32; HIDDEN],
    /// `w1q` must be fitted again from `w1` (construction, weights set from outside).
    q_stale: bool,
    /// The first layer's integer sums of the last forward pass (scratch).
    sums: [i32; HIDDEN],
}

/// The network's input in both forms: the normalised values (the learning step's `x`), their
/// q15 copy (the forward pass, [`crate::nn::fixed::quantise_input`] of each), and whether
/// every value is finite (the quantised copy cannot tell). [`crate::nn::DelayLine::input`]
/// keeps the three together.
#[derive(Clone, Copy, Debug)]
pub struct Input<'a, const N: usize> {
    /// Normalised values.
    pub x: &'a [f32; N],
    /// `quantise_input` of each value.
    pub q: &'a [i16; N],
    /// Whether every value of `x` is finite.
    pub finite: bool,
}

/// Fit a row's q15 copy afresh ([`fixed::fit_row`]) and set its multiplier `c` and
/// dequantisation factors (`d0` as fitted, `d` as used); `false` if the row is not finite.
#[inline(always)]
fn refit<const N: usize>(row: &[f32; N], q: &mut [i16; N], c: &mut f32, d0: &mut f32, d: &mut f32) -> bool {
    let Some(cj) = fixed::fit_row_with(row, q, ops::quantise_into) else { return false };
    *c = cj;
    *d0 = fixed::dequant(cj);
    *d = *d0;
    true
}

/// `v` limited to `[-m, m]`; NaN passes through (unlike `f32::clamp`, never panics).
#[inline(always)]
fn bound(v: f32, m: f32) -> f32 {
    if v > m {
        m
    } else if v < -m {
        -m
    } else {
        v
    }
}

impl<const INPUTS: usize, const HIDDEN: usize> Mlp<INPUTS, HIDDEN> {
    /// Number of parameters, `HIDDEN INPUTS + 2 HIDDEN + 1`.
    pub const PARAMS: usize = MlpWeights::<INPUTS, HIDDEN>::PARAMS;

    /// A network with the given weights (e.g. a trained set from a `static`). `const`.
    pub const fn from_weights(weights: MlpWeights<INPUTS, HIDDEN>, limits: MlpLimits) -> Self {
        Self {
            weights,
            limits,
            x: [0.0; INPUTS],
            h: [0.0; HIDDEN],
            z: 0.0,
            cache: Cache::Empty,
            learn_biases: true,
            leak_cursor: 0,
            update_blocks: 1,
            update_block: 0,
            row_bound: [0.0; HIDDEN],
            bounds_stale: true,
            w1q: fixed::Aligned([[0; INPUTS]; HIDDEN]),
            qmul: [1.0; HIDDEN],
            qdeq_fit: [1.0; HIDDEN],
            qdeq: [1.0; HIDDEN],
            q_stale: true,
            sums: [0; HIDDEN],
        }
    }

    /// Train the biases `b1`, `b2` (default) or hold them at their current values.
    ///
    /// Held at 0 (the seeded initialisation), the network is odd, `V_N(-x) = -V_N(x)`: for a
    /// half-wave symmetric input (a sine excitation) its output has no DC part. This matters
    /// when the inputs come from accelerometers: a DC output (a static push on the mass) is
    /// invisible to AC-coupled signals, so the error cannot correct it and a trained bias
    /// drifts. The normalisation `||phi||^2` keeps its bias terms (the `1` then acts as the
    /// epsilon that keeps it >= 1), so the step is a little smaller than `lr` of the error.
    pub const fn with_bias_learning(mut self, on: bool) -> Self {
        self.learn_biases = on;
        self
    }

    /// Step the input weights (`w1`, and `b1` when biases learn) of one block of hidden
    /// units per learning step, the blocks in a fixed round-robin order; the output weights
    /// `w2` (and `b2`) are stepped every time. `blocks = 1` (the default) steps every weight.
    ///
    /// Block `p` of `B` is the units `p H / B .. (p + 1) H / B` (integer division; every unit
    /// in exactly one block, consecutive units so that the row-pair kernels still apply),
    /// block 0 first after construction and [`Mlp::reseed`], the next block after every
    /// step that moves the weights. The NLMS factor `k = lr V_L / ||phi||^2` is that of the
    /// whole network; the moved block's input weights take `B k g_j x` (`B` steps' worth,
    /// since each block moves once every `B` steps), `w2` takes `k h` as before. Over a
    /// cycle of `B` steps with a slowly varying input this is the full step on average; for
    /// one input the output moves by at most `B lr V_L` (when one block carries all of
    /// `||phi||^2`), so NLMS stability asks `B lr < 2` (checked by `HybridPaperConfig`).
    ///
    /// It saves `1 - 1/B` of the per-weight update work, the largest part of a learning
    /// step; the forward pass is unchanged. Refused unless `blocks` is in `1..=HIDDEN`.
    pub const fn with_update_blocks(mut self, blocks: usize) -> Result<Self, ParamError> {
        if blocks == 0 || blocks > HIDDEN {
            return Err(ParamError {
                field: "update_blocks",
                value: blocks as f64,
                allowed: "in 1..=HIDDEN (the network's hidden units)",
            });
        }
        self.update_blocks = blocks;
        self.update_block = 0;
        Ok(self)
    }

    /// Blocks of [`Mlp::with_update_blocks`].
    pub const fn update_blocks(&self) -> usize {
        self.update_blocks
    }

    /// A freshly initialised network ([`MlpWeights::seeded`]): output 0 for every input.
    pub fn seeded(seed: u64, limits: MlpLimits) -> Self {
        let mut n = Self::from_weights(MlpWeights::seeded(seed), limits);
        n.measure_row_bounds();
        n.fit_all_rows();
        n
    }

    /// Fit every row's q15 copy afresh ([`fixed::fit_row`]); `false` (and the copy stays
    /// stale) if a row is not finite. Outside the per-sample path: construction, and the
    /// first forward pass after weights were set from outside.
    fn fit_all_rows(&mut self) -> bool {
        let mut ok = true;
        for (((row, q), c), (d0, d)) in self
            .weights
            .w1
            .iter()
            .zip(self.w1q.0.iter_mut())
            .zip(self.qmul.iter_mut())
            .zip(self.qdeq_fit.iter_mut().zip(self.qdeq.iter_mut()))
        {
            ok &= refit(row, q, c, d0, d);
        }
        self.q_stale = !ok;
        ok
    }

    /// Quantise row `j` again after a learning step moved it: with its multiplier while it
    /// fits and keeps at least a quarter of the bound, else fitted afresh (module docs of
    /// [`crate::nn::fixed`]). Weights moved by a learning step are finite, so the refit
    /// cannot fail here; if it did, the whole copy is marked stale and the next forward
    /// pass reports it.
    #[inline(always)]
    fn requantise_row(&mut self, j: usize) {
        let (Some(row), Some(q), Some(c), Some(d0), Some(d)) = (
            self.weights.w1.get(j),
            self.w1q.0.get_mut(j),
            self.qmul.get_mut(j),
            self.qdeq_fit.get_mut(j),
            self.qdeq.get_mut(j),
        ) else {
            return;
        };
        match fixed::quantise_row_with(row, *c, q, ops::quantise_into) {
            Some(sum) if sum >= fixed::ROW_L1_MIN || *c >= fixed::C_MAX => *d = *d0,
            _ => {
                if !refit(row, q, c, d0, d) {
                    self.q_stale = true;
                }
            }
        }
    }

    /// Recompute the per-row weight bounds (outside the per-sample path: at construction and
    /// re-seeding; after an outside write the next learning step does it).
    fn measure_row_bounds(&mut self) {
        for (b, row) in self.row_bound.iter_mut().zip(&self.weights.w1) {
            *b = row.iter().fold(0.0f32, |a, v| if v.abs() > a { v.abs() } else { a });
        }
        self.bounds_stale = false;
    }

    /// Re-initialise the weights from `seed` and drop the forward cache.
    pub fn reseed(&mut self, seed: u64) {
        self.weights = MlpWeights::seeded(seed);
        self.cache = Cache::Empty;
        self.leak_cursor = 0;
        self.update_block = 0;
        self.measure_row_bounds();
        self.fit_all_rows();
    }

    /// The weights.
    pub fn weights(&self) -> &MlpWeights<INPUTS, HIDDEN> {
        &self.weights
    }

    /// The weights, mutable (loading a trained set, fault injection in tests). A non-finite
    /// value written here is caught by the next forward pass.
    pub fn weights_mut(&mut self) -> &mut MlpWeights<INPUTS, HIDDEN> {
        self.cache = Cache::Empty;
        self.bounds_stale = true;
        self.q_stale = true;
        &mut self.weights
    }

    /// The forward pass's q15 copy of `w1` and each row's dequantisation factor `d_j`
    /// ([`crate::nn::fixed`]): hidden unit `j` sums `d_j sum_i q_ji x_qi`, so its effective
    /// input weights are `q_ji d_j 2^11`. Diagnostics and tests; stale until the first
    /// forward pass after weights were set from outside.
    pub fn first_layer_q(&self) -> (&[[i16; INPUTS]; HIDDEN], &[f32; HIDDEN]) {
        (&self.w1q.0, &self.qdeq)
    }

    /// Bound on `|V_N - V_N(exact)|` for input `x` at the current weights, volts: how far
    /// the fixed-point first layer can put the output from the same network evaluated
    /// exactly ([`fixed::forward_error_bound`]; the few-`1e-7` roundings of the `f32` rest of
    /// the pass come on top). Refits the q15 copy first if weights were set from outside;
    /// `NaN` if they are not finite.
    pub fn forward_error_bound(&mut self, x: &[f32; INPUTS]) -> f64 {
        if self.q_stale && !self.fit_all_rows() {
            return f64::NAN;
        }
        fixed::forward_error_bound(&self.weights.w1, &self.qmul, &self.weights.w2, x)
    }

    /// The bounds.
    pub fn limits(&self) -> MlpLimits {
        self.limits
    }

    /// Weights in the flat order `w1[0][0..INPUTS], .., w1[HIDDEN-1][..], b1[..], w2[..], b2`
    /// (`PARAMS` values).
    pub fn weights_flat(&self) -> impl Iterator<Item = f32> + '_ {
        self.weights.iter().copied()
    }

    /// Load weights in the order of [`Mlp::weights_flat`]. Refused (nothing written) unless
    /// `src.len() == PARAMS` and every value is finite and within `+/- weight_max`.
    pub fn set_weights_flat(&mut self, src: &[f32]) -> Result<(), ParamError> {
        if src.len() != Self::PARAMS {
            return Err(ParamError {
                field: "weights_flat.len",
                value: src.len() as f64,
                allowed: "exactly PARAMS = HIDDEN*INPUTS + 2*HIDDEN + 1",
            });
        }
        let m = self.limits.weight_max;
        if let Some(bad) = src.iter().find(|v| !(v.is_finite() && v.abs() <= m)) {
            return Err(ParamError {
                field: "weights_flat",
                value: *bad as f64,
                allowed: "finite and within +/- weight_max",
            });
        }
        for (w, s) in self.weights.iter_mut().zip(src) {
            *w = *s;
        }
        self.cache = Cache::Empty;
        self.bounds_stale = true;
        self.q_stale = true;
        Ok(())
    }

    /// Forward pass on `x`, caching the hidden activations and a copy of `x` for
    /// [`Mlp::backward_update`]. Returns `V_N` clamped to `+/- output_max`, or `NaN` if any
    /// input or weight is non-finite (then no update is accepted until the next good pass).
    pub fn forward(&mut self, x: &[f32; INPUTS]) -> f32 {
        self.x = *x;
        let y = self.forward_borrowed(x);
        if self.cache == Cache::Hidden {
            self.cache = Cache::HiddenAndInput;
        }
        y
    }

    /// Forward pass without copying the input (the caller keeps `x` unchanged and hands it
    /// to [`Mlp::backward_update_with`]). Same result and guard as [`Mlp::forward`]; it
    /// quantises the `INPUTS` values itself, which [`Mlp::forward_input`] avoids.
    pub fn forward_borrowed(&mut self, x: &[f32; INPUTS]) -> f32 {
        let mut q = fixed::Aligned([0i16; INPUTS]);
        ops::quantise_inputs(x, &mut q.0);
        let finite = fixed::all_finite(x);
        self.forward_input(&Input { x, q: &q.0, finite })
    }

    /// Forward pass on an input already in both forms (a delay line's window, quantised as
    /// each sample entered: [`crate::nn::DelayLine::input`]). Same result and guard as
    /// [`Mlp::forward_borrowed`] on `input.x`; the caller hands `input.x` to
    /// [`Mlp::backward_update_with`].
    pub fn forward_input(&mut self, input: &Input<'_, INPUTS>) -> f32 {
        if self.q_stale && !self.fit_all_rows() {
            self.cache = Cache::Empty;
            return f32::NAN;
        }
        let (xq, finite) = (input.q, input.finite);
        // Every closure inlined: the AVX2 copy is the code inlined into `Avx2::run`'s
        // `#[target_feature]` function (see `ops::on_best_copy`).
        ops::on_best_copy(
            #[inline(always)]
            |k| {
                self.forward_lanes(
                    xq,
                    finite,
                    #[inline(always)]
                    |w, x, s| k.row_sums(w, x, s),
                    #[inline(always)]
                    |a, b| k.dot(a, b),
                )
            },
        )
    }

    /// The forward pass in the arithmetic of [`crate::nn::fixed`] and [`crate::nn::arith`]
    /// (every target; the host compiles it a second time for AVX2, see [`crate::nn::ops::on_best_copy`]).
    ///
    /// `sums` fills the first layer's integer sums ([`fixed::dot_q`] of each row, or a kernel with
    /// the same values), `dot` is [`crate::nn::arith::dot`] or a kernel with the same bits.
    /// Then `a_j = (s_j as f32) d_j + b1_j`, the activation, the output layer.
    #[inline(always)]
    pub(crate) fn forward_lanes<S, D>(&mut self, xq: &[i16; INPUTS], finite: bool, sums: S, dot: D) -> f32
    where
        S: Fn(&[[i16; INPUTS]; HIDDEN], &[i16; INPUTS], &mut [i32; HIDDEN]),
        D: Fn(&[f32], &[f32]) -> f32,
    {
        // Into a field rather than a fresh array: a zeroed local costs a `memclr` call on
        // the M4F (about 140 cycles), and every element is written by `sums` anyway.
        sums(&self.w1q.0, xq, &mut self.sums);
        let w = &self.weights;
        for (((hj, sj), dj), bj) in self.h.iter_mut().zip(&self.sums).zip(&self.qdeq).zip(&w.b1) {
            *hj = (*sj as f32) * dj + bj;
        }
        // Guard sum of the pre-activations (sequential, j increasing), then the activations.
        let a_sum = self.h.iter().fold(0.0f32, |s, a| s + a);
        ops::tanh_in_place(&mut self.h);
        let z = dot(&w.w2, &self.h) + w.b2;
        if !(finite && (a_sum + z).is_finite()) {
            self.cache = Cache::Empty;
            return f32::NAN;
        }
        self.z = z;
        self.cache = Cache::Hidden;
        bound(z, self.limits.output_max)
    }

    /// One feedback-error-learning step with the error `v_l` (volts; the linear controller's
    /// output) and the dimensionless step `lr` (module docs), on the input cached by the
    /// last [`Mlp::forward`]. At most one update per forward pass.
    pub fn backward_update(&mut self, v_l: f32, lr: f32) -> Result<(), StepError> {
        if self.cache != Cache::HiddenAndInput {
            return Err(StepError::NoForward);
        }
        let x = self.x;
        self.update(&x, v_l, lr)
    }

    /// As [`Mlp::backward_update`], on the input `x` given again; `x` must be the input of
    /// the last forward pass ([`Mlp::forward_borrowed`] or [`Mlp::forward`]).
    pub fn backward_update_with(&mut self, x: &[f32; INPUTS], v_l: f32, lr: f32) -> Result<(), StepError> {
        if self.cache == Cache::Empty {
            return Err(StepError::NoForward);
        }
        self.update(x, v_l, lr)
    }

    /// Leaky learning: multiply one hidden unit's weights (its `w1` row, `b1` and `w2`) by
    /// `keep`, the next unit at each call, so each unit decays once every `HIDDEN` calls
    /// (`INPUTS + 2` multiplies per call, a seventieth of a learning step at the reference
    /// size). The error `V_L` only constrains the weights along the input patterns it sees;
    /// along every other direction (sensor noise, frequencies no longer present) plain
    /// gradient steps random-walk and the output fills with their products. The leak pulls
    /// those directions back to zero while the steps keep the useful ones.
    pub fn leak_next_unit(&mut self, keep: f32) {
        let j = self.leak_cursor % HIDDEN.max(1);
        let w = &mut self.weights;
        if let (Some(row), Some(b1), Some(w2)) = (w.w1.get_mut(j), w.b1.get_mut(j), w.w2.get_mut(j)) {
            ops::scale(row, keep);
            *b1 *= keep;
            *w2 *= keep;
        }
        if let Some(b) = self.row_bound.get_mut(j) {
            // |w keep| rounds to at most |w| keep (1 + 2^-24).
            *b *= keep * ROUNDING_SLACK;
        }
        // The q15 copy keeps its integers; its scale takes the leak (`q d keep` is the
        // leaked row) until the row is next quantised.
        if let Some(d) = self.qdeq.get_mut(j) {
            *d *= keep;
        }
        self.leak_cursor = (j + 1) % HIDDEN.max(1);
    }

    fn update(&mut self, x: &[f32; INPUTS], v_l: f32, lr: f32) -> Result<(), StepError> {
        ops::on_best_copy(
            #[inline(always)]
            |_| self.update_lanes(x, v_l, lr),
        )
    }

    /// The learning step in the arithmetic of [`crate::nn::arith`] (see `forward_lanes`).
    #[inline(always)]
    pub(crate) fn update_lanes(&mut self, x: &[f32; INPUTS], v_l: f32, lr: f32) -> Result<(), StepError> {
        self.cache = Cache::Empty;
        let out_max = self.limits.output_max;
        // Anti-windup: the clamped output has zero gradient; do not push further out.
        if (self.z >= out_max && v_l > 0.0) || (self.z <= -out_max && v_l < 0.0) {
            return Ok(());
        }
        // g_j = dV_N/da_j at the current weights (before w2 moves).
        let mut g = [0.0f32; HIDDEN];
        for ((gj, hj), w2j) in g.iter_mut().zip(&self.h).zip(&self.weights.w2) {
            *gj = *w2j * (1.0 - hj * hj);
        }
        let x2 = ops::dot_self(x);
        let phi2 = 1.0 + dot(&self.h, &self.h) + (1.0 + x2) * dot(&g, &g); // ||dV_N/dw||^2 >= 1
        let k = lr * v_l / phi2;
        if !k.is_finite() {
            return Err(StepError::NonFinite);
        }
        // This step's block of units (all of them for one block) and its input weights' step
        // factor: `blocks` steps' worth, since each block moves once every `blocks` steps
        // (exactly `k` for one block: the product by 1.0 is exact).
        let blocks = self.update_blocks.clamp(1, HIDDEN.max(1));
        let block = self.update_block % blocks;
        let rows = block * HIDDEN / blocks..(block + 1) * HIDDEN / blocks;
        let moved = rows.clone();
        self.update_block = (block + 1) % blocks;
        let kb = k * blocks as f32;
        let m = self.limits.weight_max;
        if self.bounds_stale {
            self.measure_row_bounds();
        }
        // Rows far from the bound skip the per-weight clamp (two compares per weight, most of
        // a learning step's cost on a Cortex-M4F): |w + kg x| <= bound + |kg| max|x|, plus a
        // rounding slack, and max|x| <= ||x|| <= (||x||^2 / 4 + 4) / 2 (AM-GM; no square root:
        // libm's is a software routine on the M4F and a legacy-SSE instruction that stalls
        // AVX code on the host; tight for ||x|| near 4, a few times loose elsewhere, which
        // only sends a row to the clamped path earlier). A row whose bound could pass the
        // margin is clamped and re-measured, so no weight ever exceeds weight_max. The result
        // is the same bits either way.
        let xnorm = (x2 * 0.25 + 4.0) * 0.5 * NORM_SLACK;
        let w = &mut self.weights;
        let (Some(gb), Some(bounds), Some(w1), Some(b1)) =
            (g.get(rows.clone()), self.row_bound.get_mut(rows.clone()), w.w1.get_mut(rows.clone()), w.b1.get_mut(rows))
        else {
            return Ok(());
        };
        // Per row: its step factor, and whether it stays clear of the bound (its tracked
        // bound then grows by the step's largest possible move).
        let plan = |gj: f32, rb: &mut f32| -> (f32, bool) {
            let kgj = kb * gj;
            let grown = *rb * ROUNDING_SLACK + (kgj * xnorm).abs() * ROUNDING_SLACK;
            let fast = grown <= BOUND_MARGIN * m;
            if fast {
                *rb = grown;
            }
            (kgj, fast)
        };
        // One row alone: unclamped, or clamped per weight and its bound measured again.
        let one = |row: &mut [f32; INPUTS], kgj: f32, fast: bool, rb: &mut f32| {
            if fast {
                axpy(row, kgj, x);
                return;
            }
            let mut top = 0.0f32;
            for (wi, xi) in row.iter_mut().zip(x) {
                *wi = bound(*wi + kgj * xi, m);
                if wi.abs() > top {
                    top = wi.abs();
                }
            }
            *rb = top;
        };
        let learn_biases = self.learn_biases;
        let bias = |b: &mut f32, kgj: f32| {
            if learn_biases {
                *b = bound(*b + kgj, m);
            }
        };
        // Rows two at a time (x read once per pair when both are unclamped), then an odd one.
        let (rp, rl) = w1.as_chunks_mut::<2>();
        let (gp, gl) = gb.as_chunks::<2>();
        let (bp, bl) = bounds.as_chunks_mut::<2>();
        let (b1p, b1l) = b1.as_chunks_mut::<2>();
        for (((rows, gj), rb), b1j) in rp.iter_mut().zip(gp).zip(bp.iter_mut()).zip(b1p.iter_mut()) {
            let [r0, r1] = rows;
            let [rb0, rb1] = rb;
            let (k0, f0) = plan(gj[0], rb0);
            let (k1, f1) = plan(gj[1], rb1);
            if f0 && f1 {
                axpy2(r0, r1, k0, k1, x);
            } else {
                one(r0, k0, f0, rb0);
                one(r1, k1, f1, rb1);
            }
            bias(&mut b1j[0], k0);
            bias(&mut b1j[1], k1);
        }
        if let (Some(row), Some(gj), Some(rb), Some(b1j)) =
            (rl.first_mut(), gl.first(), bl.first_mut(), b1l.first_mut())
        {
            let (kgj, fast) = plan(*gj, rb);
            one(row, kgj, fast, rb);
            bias(b1j, kgj);
        }
        if learn_biases {
            w.b2 = bound(w.b2 + k, m);
        }
        for (w2, hj) in w.w2.iter_mut().zip(&self.h) {
            *w2 = bound(*w2 + k * hj, m);
        }
        // The forward pass's q15 copy of the moved rows.
        for j in moved {
            self.requantise_row(j);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::nn::arith;
    use std::vec::Vec;

    const I: usize = 12;
    const H: usize = 5;

    fn limits(w: f32, o: f32) -> MlpLimits {
        MlpLimits::new(w, o).unwrap()
    }

    fn random_weights<const NI: usize, const NH: usize>(seed: u64, scale: f32) -> MlpWeights<NI, NH> {
        let mut r = SplitMix64::new(seed);
        let mut w = MlpWeights::<NI, NH>::ZERO;
        for v in w.iter_mut() {
            *v = symmetric_f32(&mut r) * scale;
        }
        w
    }

    fn random_input<const N: usize>(r: &mut SplitMix64, scale: f32) -> [f32; N] {
        let mut x = [0.0; N];
        for v in x.iter_mut() {
            *v = symmetric_f32(r) * scale;
        }
        x
    }

    /// The activation of the forward pass ([`crate::nn::arith::tanh`]) in exact (f64) arithmetic: the
    /// same formula without the f32 roundings, so that the finite differences below are taken
    /// of the function the network computes. It differs from tanh by < 1e-7, and its slope
    /// from 1 - tanh^2 (what back-propagation uses) by < 1e-5 relative.
    fn tanh_model(x: f64) -> f64 {
        let c = [0.693_151_7f32, 0.240_159_27, 0.055_818_677, 0.008_990_995, 0.001_879_318_6];
        let a = x.abs().min(arith::TANH_CLAMP as f64);
        let y = a * 2.885_39f32 as f64;
        let k = y.trunc();
        let f = y - k;
        let p = 1.0 + f * (c[0] as f64 + f * (c[1] as f64 + f * (c[2] as f64 + f * (c[3] as f64 + f * c[4] as f64))));
        let e = p * libm::exp2(k);
        (1.0 - 2.0 / (1.0 + e)).copysign(x)
    }

    /// The same network in f64, from the flat weights (order of `weights_flat`).
    fn vn64(w: &[f64], x: &[f64], ni: usize, nh: usize) -> f64 {
        let (w1, rest) = w.split_at(ni * nh);
        let (b1, rest) = rest.split_at(nh);
        let (w2, b2) = rest.split_at(nh);
        let mut z = b2[0];
        for j in 0..nh {
            let a: f64 = b1[j] + (0..ni).map(|i| w1[j * ni + i] * x[i]).sum::<f64>();
            z += w2[j] * tanh_model(a);
        }
        z
    }

    /// The weights as the forward pass uses them, flat: the first layer's effective weights
    /// `q_ji d_j 2^11` (what multiplies `x_q / 2^11`), then `b1`, `w2`, `b2`.
    fn effective_flat<const NI: usize, const NH: usize>(net: &Mlp<NI, NH>) -> Vec<f64> {
        let (q, d) = net.first_layer_q();
        let mut out: Vec<f64> = Vec::new();
        for (row, dj) in q.iter().zip(d) {
            out.extend(row.iter().map(|v| *v as f64 * *dj as f64 * fixed::INPUT_SCALE as f64));
        }
        out.extend(net.weights_flat().skip(NI * NH).map(|v| v as f64));
        out
    }

    fn check_fd<const NI: usize, const NH: usize>(seed: u64) {
        let mut r = SplitMix64::new(seed ^ 0xABCD);
        let mut net = Mlp::<NI, NH>::from_weights(random_weights(seed, 0.8), limits(1e3, 1e3));
        // Inputs on the q15 grid (multiples of 2^-11), so that the first layer's integer sum
        // is exactly the model's sum of effective weights times inputs: the finite
        // differences are then taken of the function the forward pass computes.
        let x: [f32; NI] =
            random_input::<NI>(&mut r, 1.5).map(|v| fixed::quantise_input(v) as f32 / fixed::INPUT_SCALE);
        let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
        net.forward(&x); // fits the q15 copy
        let w0: Vec<f64> = effective_flat(&net);
        let master: Vec<f64> = net.weights_flat().map(|v| v as f64).collect();
        let e = 1.5f64; // V_L
        let lr = 4.0f32;
        let t = vn64(&w0, &x64, NI, NH) + e; // target held fixed
        let loss = |w: &[f64]| 0.5 * (t - vn64(w, &x64, NI, NH)).powi(2);
        // Central differences in f64: truncation ~ h^2 |L'''| ~ 1e-10, rounding ~ 1e-16/h.
        let hstep = 1e-5;
        let mut grad = Vec::with_capacity(w0.len());
        for k in 0..w0.len() {
            let mut wp = w0.clone();
            let mut wm = w0.clone();
            wp[k] += hstep;
            wm[k] -= hstep;
            grad.push((loss(&wp) - loss(&wm)) / (2.0 * hstep));
        }
        // dL/dw = -e dV_N/dw, so ||phi||^2 = sum (dL/dw / e)^2 and the NLMS step is
        // dw = -lr / ||phi||^2 * dL/dw.
        let phi2: f64 = grad.iter().map(|g| (g / e).powi(2)).sum();
        let want: Vec<f64> = grad.iter().map(|g| -(lr as f64) / phi2 * g).collect();

        let y = net.forward(&x);
        assert!((y as f64 - vn64(&w0, &x64, NI, NH)).abs() < 1e-4);
        net.backward_update(e as f32, lr).unwrap();
        // The step moves the f32 master weights (the q15 copy follows them).
        let got: Vec<f64> = net.weights_flat().zip(&master).map(|(w, w0)| w as f64 - w0).collect();

        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // Tolerance 2e-4 of the largest step: the f32 pass has ~INPUTS*6e-8 relative error and
        // storing w0 + dw in f32 rounds by ulp(|w| <= 1)/2 = 6e-8, against a largest step
        // of ~1e-2 here. A wrong index, sign or missing (1 - h^2) factor is an O(1) error;
        // a gradient taken at the master weights instead of the forward's (effective)
        // weights differs by the quantisation, ~1e-4 relative in each activation.
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!((g - w).abs() <= 2e-4 * scale, "seed {seed} weight {k}: bp {g:e} fd {w:e} (scale {scale:e})");
        }
        // Every class of weight has a real gradient, so the comparison above bites.
        let class_max = |lo: usize, hi: usize| want[lo..hi].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let n1 = NI * NH;
        for (lo, hi) in [(0, n1), (n1, n1 + NH), (n1 + NH, n1 + 2 * NH), (n1 + 2 * NH, n1 + 2 * NH + 1)] {
            assert!(class_max(lo, hi) > 1e-2 * scale, "seed {seed}: class {lo}..{hi} has no gradient");
        }
    }

    #[test]
    fn fixed_point_forward_stays_within_its_error_bound_of_the_exact_network() {
        // Random networks (three weight scales, both sizes) on random inputs, against the
        // same network in f64 with the master weights and the exact inputs: the difference
        // is the q15 rounding of inputs and first-layer weights, bounded by
        // `forward_error_bound`; 1e-5 V covers the f32 roundings of the rest of the pass
        // and the f64 model's activation (< 1e-7 from the f32 one, see `tanh_model`).
        fn check<const NI: usize, const NH: usize>(seed: u64) -> (f64, f64) {
            let mut r = SplitMix64::new(seed);
            let (mut worst, mut tight) = (0.0f64, 0.0f64);
            for (k, scale) in [0.05f32, 0.3, 1.0].into_iter().enumerate() {
                let mut net = Mlp::<NI, NH>::from_weights(random_weights(seed + k as u64, scale), limits(1e3, 1e3));
                for _ in 0..50 {
                    let x: [f32; NI] = random_input(&mut r, 2.0);
                    let y = net.forward(&x) as f64;
                    let w: Vec<f64> = net.weights_flat().map(|v| v as f64).collect();
                    let exact = vn64(&w, &x.map(|v| v as f64), NI, NH);
                    let bound = net.forward_error_bound(&x);
                    let err = (y - exact).abs();
                    assert!(err <= bound + 1e-5, "seed {seed} scale {scale}: error {err:e} > bound {bound:e}");
                    worst = worst.max(err);
                    tight = tight.max(err / bound);
                }
            }
            (worst, tight)
        }
        let (e1, t1) = check::<70, 16>(61);
        let (e2, t2) = check::<140, 32>(62);
        let (e3, _) = check::<12, 5>(63);
        std::println!(
            "largest error 70x16 {e1:.2e} V ({t1:.2} of its bound), 140x32 {e2:.2e} V ({t2:.2}), 12x5 {e3:.2e} V"
        );
        // The quantisation is visible (the comparison above is not of two f32 passes) ...
        assert!(e1 > 1e-6 && e2 > 1e-6);
        // ... and the bound is not vacuous: the worst case reaches a few per cent of it.
        assert!(t1 > 0.01 && t2 > 0.01, "bound loose: {t1} {t2}");
    }

    #[test]
    fn reference_network_error_is_below_a_dac_step() {
        // The reference hybrid's network after its takeover (reference rig, 3 s), on the
        // inputs it actually sees: the fixed-point pass against the same network in f64
        // (exact inputs, master weights). Its error stays below the DAC's step (6.1e-4 V at
        // the coil: the quantisation is finer than what the actuator resolves), its worst-case
        // bound below ten steps (0.6 % of the network's 0.95 V rms output).
        use crate::controller::Controller;
        let mut rig = crate::reference::reference_rig(2000.0).unwrap();
        let mut c = crate::reference::reference_controller(2000.0).unwrap();
        let (mut worst, mut err) = (0.0f64, 0.0f64);
        let sensors = crate::sim::SensorConfig::REFERENCE;
        for k in 0..6000 {
            let [b, m] = rig.read_adc();
            let o = c.compute(sensors.accel_mps2(b), sensors.accel_mps2(m));
            rig.write_dac(rig.dac_code(o.v));
            c.learn();
            rig.advance();
            if k > 2000 && k % 50 == 0 {
                let x = *c.input_window().unwrap();
                let mut n = c.network().clone();
                worst = worst.max(n.forward_error_bound(&x));
                // Unclamped outputs here (|V_N| < 20 V), so the f64 model compares directly.
                let w: Vec<f64> = n.weights_flat().map(|v| v as f64).collect();
                let y = n.forward(&x) as f64;
                err = err.max((y - vn64(&w, &x.map(|v| v as f64), 70, 16)).abs());
            }
        }
        let lsb = sensors.dac.units_per_lsb() * sensors.amplifier_gain;
        std::println!(
            "reference network after takeover: largest error {err:.2e} V, largest bound {worst:.2e} V (DAC step {lsb:.2e} V)"
        );
        assert!(err > 0.0 && err < lsb, "error {err:e} V against a DAC step of {lsb:e} V");
        assert!(worst < 10.0 * lsb, "bound {worst:e} V against a DAC step of {lsb:e} V");
    }

    #[test]
    fn backprop_matches_finite_difference_for_every_weight() {
        for seed in 1..=6 {
            check_fd::<I, H>(seed);
        }
        check_fd::<70, 16>(7);
        check_fd::<3, 1>(8);
    }

    #[test]
    fn same_seed_is_bit_identical_and_other_seed_differs() {
        fn run(seed: u64) -> (Vec<u32>, Vec<u32>) {
            let mut net = Mlp::<70, 16>::seeded(seed, limits(8.0, 20.0));
            let mut r = SplitMix64::new(99);
            let mut outs = Vec::new();
            for _ in 0..10_000 {
                let x: [f32; 70] = random_input(&mut r, 1.0);
                let y = net.forward(&x);
                outs.push(y.to_bits());
                let target = 3.0 * x[0] - 2.0 * x[9] + libm::sinf(x[20]);
                net.backward_update(target - y, 0.05).unwrap();
            }
            (net.weights_flat().map(f32::to_bits).collect(), outs)
        }
        let a = run(5);
        let b = run(5);
        assert_eq!(a, b);
        let c = run(6);
        assert_ne!(a.0, c.0);
        assert_ne!(a.1, c.1);
    }

    #[test]
    fn vector_copy_and_portable_copy_give_the_same_bits() {
        // `forward_borrowed` / `backward_update_with` dispatch (AVX2 on a host that has it);
        // `forward_lanes` / `update_lanes` inlined here are the baseline build of the same
        // source, the one the Cortex-M4F runs. Both sizes, clamps included (huge rate).
        fn run<const NI: usize, const NH: usize>(lr: f32, wmax: f32, blocks: usize) {
            let mut a = Mlp::<NI, NH>::seeded(17, limits(wmax, 20.0)).with_update_blocks(blocks).unwrap();
            let mut b = a.clone();
            let mut r = SplitMix64::new(18);
            for n in 0..3000 {
                let x: [f32; NI] = random_input(&mut r, 1.5);
                let ya = a.forward_borrowed(&x);
                let xq = x.map(fixed::quantise_input);
                let by_row = |w1q: &[[i16; NI]; NH], xq: &[i16; NI], s: &mut [i32; NH]| {
                    for (sj, row) in s.iter_mut().zip(w1q) {
                        *sj = fixed::dot_q(row, xq);
                    }
                };
                let yb = b.forward_lanes(&xq, true, by_row, dot);
                assert_eq!(ya.to_bits(), yb.to_bits(), "step {n}");
                let e = 20.0 * (2.0 * x[0] - x[NI - 1]) - ya;
                assert_eq!(a.backward_update_with(&x, e, lr), b.update_lanes(&x, e, lr));
                if n % 7 == 0 {
                    a.leak_next_unit(0.999);
                    b.leak_next_unit(0.999);
                }
            }
            assert!(a.weights_flat().map(f32::to_bits).eq(b.weights_flat().map(f32::to_bits)));
            if wmax < 1.0 {
                assert!(a.weights().w1.iter().flatten().any(|w| w.abs() == wmax), "the clamped path was not taken");
            }
        }
        std::println!("AVX2 copy in use: {}", ops::uses_avx2());
        run::<70, 16>(0.5, 0.3, 1);
        run::<140, 32>(0.5, 0.3, 1);
        run::<12, 5>(0.02, 32.0, 1);
        run::<70, 16>(0.5, 0.3, 8);
        run::<140, 32>(0.2, 0.3, 8);
        run::<12, 5>(0.02, 32.0, 3); // uneven blocks (1, 2, 2 units)
    }

    /// The rows block `p` of `blocks` moves (the documented `p H / B .. (p + 1) H / B`).
    fn block_rows(p: usize, blocks: usize, h: usize) -> std::ops::Range<usize> {
        p * h / blocks..(p + 1) * h / blocks
    }

    #[test]
    fn update_blocks_move_one_block_by_blocks_times_the_full_step() {
        // From the same state, one step with B blocks against one with every weight: the
        // moved block's input weights take B times the full step, every other row stays
        // bit for bit, w2 (and b2) take exactly the full step; the blocks come in turn.
        fn check<const NI: usize, const NH: usize>(blocks: usize, biases: bool) {
            let mut r = SplitMix64::new(40 + blocks as u64);
            let w = random_weights::<NI, NH>(blocks as u64, 0.5);
            let full = Mlp::<NI, NH>::from_weights(w, limits(8.0, 20.0)).with_bias_learning(biases);
            let mut part = full.clone().with_update_blocks(blocks).unwrap();
            for p in 0..2 * blocks {
                // The same state (weights and their q15 copy), stepping every weight.
                let mut one = part.clone().with_update_blocks(1).unwrap();
                let before = *part.weights();
                let x: [f32; NI] = random_input(&mut r, 1.0);
                assert_eq!(part.forward(&x).to_bits(), one.forward(&x).to_bits());
                part.backward_update(0.3, 0.05).unwrap();
                one.backward_update(0.3, 0.05).unwrap();
                let (a, b) = (part.weights(), one.weights());
                let moved = block_rows(p % blocks, blocks, NH);
                for j in 0..NH {
                    for i in 0..NI {
                        let (dp, df) = (a.w1[j][i] - before.w1[j][i], b.w1[j][i] - before.w1[j][i]);
                        if moved.contains(&j) {
                            // Storing w + step rounds by half an ulp of |w| < 0.5 (1.5e-8): once
                            // in dp, once in df, which B multiplies; plus the rounding of k B.
                            let tol = (1 + blocks) as f32 * 1.5e-8 + 1e-6 * (blocks as f32 * df).abs();
                            assert!(
                                (dp - blocks as f32 * df).abs() <= tol,
                                "B {blocks} step {p} w1[{j}][{i}]: {dp:e} vs {df:e}"
                            );
                        } else {
                            assert_eq!(
                                a.w1[j][i].to_bits(),
                                before.w1[j][i].to_bits(),
                                "B {blocks} step {p} row {j} moved"
                            );
                        }
                    }
                    let db = a.b1[j] - before.b1[j];
                    if biases && moved.contains(&j) {
                        assert!((db - blocks as f32 * (b.b1[j] - before.b1[j])).abs() <= 1e-6, "b1[{j}]");
                    } else if !moved.contains(&j) {
                        assert_eq!(db, 0.0, "b1[{j}]");
                    }
                }
                assert_eq!(a.w2.map(f32::to_bits), b.w2.map(f32::to_bits));
                assert_eq!(a.b2.to_bits(), b.b2.to_bits());
                // The comparison bites: the full step moved every row.
                assert!((0..NH).all(|j| b.w1[j] != before.w1[j]));
            }
        }
        check::<70, 16>(8, false);
        check::<12, 5>(5, true);
        check::<12, 5>(2, true); // blocks of 2 and 3 units
        check::<12, 5>(1, false);
    }

    #[test]
    fn update_blocks_restart_at_block_0_and_bad_counts_are_refused() {
        let mut net = Mlp::<12, 5>::seeded(3, limits(8.0, 20.0)).with_update_blocks(5).unwrap();
        assert_eq!(net.update_blocks(), 5);
        let mut r = SplitMix64::new(9);
        let moved_row = |net: &mut Mlp<12, 5>, r: &mut SplitMix64| {
            let before = *net.weights();
            let x: [f32; 12] = random_input(r, 1.0);
            net.forward(&x);
            net.backward_update(0.5, 0.1).unwrap();
            (0..5).filter(|&j| net.weights().w1[j] != before.w1[j]).collect::<Vec<_>>()
        };
        // A seeded network has w2 = 0 (so g = 0 and no w1 row would move): give w2 values.
        let mut w = *net.weights();
        w.w2 = [0.5, -0.4, 0.3, -0.2, 0.1];
        net.set_weights_flat(&w.iter().copied().collect::<Vec<_>>()).unwrap();
        let order: Vec<Vec<usize>> = (0..7).map(|_| moved_row(&mut net, &mut r)).collect();
        assert_eq!(order, [vec![0], vec![1], vec![2], vec![3], vec![4], vec![0], vec![1]]);
        // Reseeding starts again at block 0.
        net.reseed(3);
        net.set_weights_flat(&w.iter().copied().collect::<Vec<_>>()).unwrap();
        assert_eq!(moved_row(&mut net, &mut r), [0]);
        for bad in [0, 6] {
            let e = Mlp::<12, 5>::seeded(3, limits(8.0, 20.0)).with_update_blocks(bad).unwrap_err();
            assert_eq!(e.field, "update_blocks", "{bad}");
            assert_eq!(e.value, bad as f64);
        }
    }

    #[test]
    fn symmetric_draw_is_in_range_and_centred() {
        let mut r = SplitMix64::new(0);
        let n = 100_000;
        let mut sum = 0.0f64;
        for _ in 0..n {
            let v = symmetric_f32(&mut r);
            assert!((-1.0..1.0).contains(&v));
            sum += v as f64;
        }
        // The mean of n uniform(-1, 1) has std 1/sqrt(3n) = 1.8e-3; 5 sigma = 9e-3.
        assert!((sum / n as f64).abs() < 9e-3);
    }

    #[test]
    fn seeded_network_starts_at_zero_output() {
        let mut net = Mlp::<70, 16>::seeded(1, limits(8.0, 20.0));
        let mut r = SplitMix64::new(2);
        let x: [f32; 70] = random_input(&mut r, 1.0);
        assert_eq!(net.forward(&x), 0.0);
        let w = net.weights();
        let s = 1.0 / libm::sqrtf(70.0);
        assert!(w.w1.iter().flatten().all(|v| v.abs() <= s));
        assert!(w.w1.iter().flatten().any(|v| v.abs() > 0.5 * s));
    }

    #[test]
    fn training_on_a_linear_map_reduces_the_error() {
        // Target: a fixed linear map of the input (what a linear controller is), error =
        // target - V_N (what V_L is once the network supplies part of the command).
        let mut r = SplitMix64::new(11);
        let c: [f32; 70] = random_input(&mut r, 0.3);
        let mut net = Mlp::<70, 16>::seeded(3, limits(8.0, 20.0));
        let mut mse = Vec::new();
        let (blocks, per) = (20, 1000);
        for _ in 0..blocks {
            let mut acc = 0.0f64;
            for _ in 0..per {
                let x: [f32; 70] = random_input(&mut r, 1.0);
                let y = net.forward(&x);
                let e = dot(&c, &x) - y;
                acc += (e as f64).powi(2);
                net.backward_update(e, 0.1).unwrap();
            }
            mse.push(acc / per as f64);
        }
        // Variance of the target: 70 * (0.3^2/3) * (1/3) = 0.7. The first block already
        // contains most of the learning; NLMS with lr = 0.1 then settles on a misadjustment
        // floor. Require: last block below 2 % of the first, and the second half of the run
        // below half of block 1 (still falling after the first block, not just a lucky end).
        assert!(mse[blocks - 1] < 0.02 * mse[0], "{mse:?}");
        let late = mse[blocks / 2..].iter().sum::<f64>() / (blocks / 2) as f64;
        assert!(late < 0.5 * mse[1], "{mse:?}");
    }

    #[test]
    fn bounds_hold_under_huge_rate_and_large_inputs() {
        let (wmax, omax) = (4.0, 20.0);
        let mut net = Mlp::<70, 16>::seeded(4, limits(wmax, omax));
        let mut r = SplitMix64::new(12);
        for n in 0..5_000 {
            let x: [f32; 70] = random_input(&mut r, 10.0); // 10x the normalised range
            let y = net.forward(&x);
            assert!(y.is_finite() && y.abs() <= omax, "step {n}: {y}");
            let e = if n % 3 == 0 { -500.0 } else { 1000.0 * x[1] };
            net.backward_update(e, 1.0e6).unwrap();
            assert!(net.weights_flat().all(|w| w.is_finite() && w.abs() <= wmax), "step {n}");
        }
    }

    #[test]
    fn non_finite_inputs_and_weights_are_reported() {
        let mut r = SplitMix64::new(13);
        let x: [f32; I] = random_input(&mut r, 1.0);
        let good = random_weights::<I, H>(1, 0.5);
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for k in [0, I * H - 1, I * H + 2, I * H + H + 1, I * H + 2 * H] {
                let mut net = Mlp::<I, H>::from_weights(good, limits(8.0, 20.0));
                assert!(net.forward(&x).is_finite());
                *net.weights_mut().iter_mut().nth(k).unwrap() = bad;
                assert!(net.forward(&x).is_nan(), "weight {k} = {bad}");
                assert_eq!(net.backward_update(1.0, 0.1), Err(StepError::NoForward));
            }
            for i in [0, I - 1] {
                let mut net = Mlp::<I, H>::from_weights(good, limits(8.0, 20.0));
                let mut xb = x;
                xb[i] = bad;
                assert!(net.forward(&xb).is_nan(), "input {i} = {bad}");
            }
        }
        // Inf input with every weight from it zero: 0 * Inf = NaN is still caught.
        let mut w = good;
        for row in w.w1.iter_mut() {
            row[3] = 0.0;
        }
        let mut net = Mlp::<I, H>::from_weights(w, limits(8.0, 20.0));
        let mut xb = x;
        xb[3] = f32::INFINITY;
        assert!(net.forward(&xb).is_nan());
        // Non-finite error: refused, weights untouched.
        let mut net = Mlp::<I, H>::from_weights(good, limits(8.0, 20.0));
        net.forward(&x);
        assert_eq!(net.backward_update(f32::NAN, 0.1), Err(StepError::NonFinite));
        assert_eq!(*net.weights(), good);
    }

    #[test]
    fn one_update_per_forward_and_borrowed_path_agrees() {
        let mut r = SplitMix64::new(14);
        let x: [f32; I] = random_input(&mut r, 1.0);
        let w = random_weights::<I, H>(2, 0.5);
        let mut a = Mlp::<I, H>::from_weights(w, limits(8.0, 20.0));
        let mut b = a.clone();
        assert_eq!(a.backward_update(1.0, 0.1), Err(StepError::NoForward));
        let ya = a.forward(&x);
        let yb = b.forward_borrowed(&x);
        assert_eq!(ya.to_bits(), yb.to_bits());
        assert_eq!(b.backward_update(1.0, 0.1), Err(StepError::NoForward)); // input not cached
        a.backward_update(1.0, 0.1).unwrap();
        b.backward_update_with(&x, 1.0, 0.1).unwrap();
        assert_eq!(a.weights(), b.weights());
        assert_eq!(a.backward_update(1.0, 0.1), Err(StepError::NoForward));
    }

    #[test]
    fn nlms_step_corrects_the_stated_fraction() {
        // To first order one step moves the output for the same input by lr * error.
        let mut r = SplitMix64::new(15);
        let x: [f32; 70] = random_input(&mut r, 1.0);
        let mut net = Mlp::<70, 16>::from_weights(random_weights(3, 0.1), limits(8.0, 20.0));
        let y0 = net.forward(&x);
        net.backward_update(0.01, 0.5).unwrap();
        let y1 = net.forward(&x);
        // Second-order terms are O(step^2); 2 % of the 5 mV asked for.
        assert!(((y1 - y0) - 0.005).abs() < 1e-4, "{}", y1 - y0);
    }

    #[test]
    fn held_biases_stay_and_the_network_stays_odd() {
        let mut net = Mlp::<I, H>::seeded(5, limits(8.0, 20.0)).with_bias_learning(false);
        let mut r = SplitMix64::new(16);
        for _ in 0..2000 {
            let x: [f32; I] = random_input(&mut r, 1.0);
            let y = net.forward(&x);
            net.backward_update(1.0 + x[0] - y, 0.1).unwrap(); // a target with a DC part
        }
        let w = net.weights();
        assert!(w.b1.iter().all(|b| *b == 0.0) && w.b2 == 0.0);
        assert!(w.w2.iter().any(|v| *v != 0.0));
        let x: [f32; I] = random_input(&mut r, 1.0);
        let neg = x.map(|v| -v);
        assert_eq!(net.forward(&x), -net.forward(&neg));
    }

    #[test]
    fn clamped_output_does_not_wind_up() {
        let mut w = MlpWeights::<I, H>::ZERO;
        w.b2 = 25.0;
        let mut net = Mlp::<I, H>::from_weights(w, limits(30.0, 20.0));
        let x = [0.5; I];
        assert_eq!(net.forward(&x), 20.0);
        net.backward_update(1.0, 0.5).unwrap();
        assert_eq!(net.weights().b2, 25.0); // asked for more: skipped
        net.forward(&x);
        net.backward_update(-1.0, 0.5).unwrap();
        assert!(net.weights().b2 < 25.0); // asked for less: learns
    }

    #[test]
    fn flat_weights_round_trip_and_bad_loads_are_refused() {
        let w = random_weights::<I, H>(4, 0.5);
        let net = Mlp::<I, H>::from_weights(w, limits(8.0, 20.0));
        let flat: Vec<f32> = net.weights_flat().collect();
        assert_eq!(flat.len(), Mlp::<I, H>::PARAMS);
        assert_eq!(Mlp::<70, 16>::PARAMS, 70 * 16 + 2 * 16 + 1);
        assert_eq!(flat[0], w.w1[0][0]);
        assert_eq!(flat[I + 1], w.w1[1][1]);
        assert_eq!(flat[I * H], w.b1[0]);
        assert_eq!(flat[I * H + H], w.w2[0]);
        assert_eq!(flat[I * H + 2 * H], w.b2);
        let mut other = Mlp::<I, H>::seeded(9, limits(8.0, 20.0));
        other.set_weights_flat(&flat).unwrap();
        assert_eq!(other.weights(), &w);
        assert_eq!(other.set_weights_flat(&flat[1..]).unwrap_err().field, "weights_flat.len");
        let mut bad = flat.clone();
        bad[7] = f32::NAN;
        assert_eq!(other.set_weights_flat(&bad).unwrap_err().field, "weights_flat");
        bad[7] = 9.0;
        assert!(other.set_weights_flat(&bad).is_err());
        assert_eq!(other.weights(), &w); // nothing written
    }

    #[test]
    fn limits_are_validated_and_const() {
        const L: MlpLimits = match MlpLimits::new(4.0, 20.0) {
            Ok(l) => l,
            Err(_) => panic!(),
        };
        static FLASHED: MlpWeights<3, 2> =
            MlpWeights { w1: [[0.1, 0.2, 0.3], [0.0, -0.1, 0.5]], b1: [0.0; 2], w2: [1.0, -2.0], b2: 0.5 };
        let mut net = Mlp::from_weights(FLASHED, L);
        assert!(net.forward(&[1.0, 0.0, 0.0]).is_finite());
        assert_eq!(MlpLimits::new(0.0, 1.0).unwrap_err().field, "weight_max");
        assert_eq!(MlpLimits::new(1.0, f32::NAN).unwrap_err().field, "output_max");
        assert!(MlpLimits::new(f32::INFINITY, 1.0).is_err());
    }
}
