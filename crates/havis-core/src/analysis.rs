//! Closed-loop analysis: transmissibility, poles and stability.
//!
//! # Design
//! - [`continuous`]: the paper's analog loop, eqs. (20), (22), (24): the closed-form
//!   polynomial ratio and, independently, a direct solve of the plant's state-space model
//!   with the feedback law; poles from the characteristic polynomial.
//! - [`digital`]: the loop as it runs: conditioning filters, sampling, the one-sample command
//!   delay and the DAC's zero-order hold, exact at the sample instants; stability from the
//!   eigenvalues of the closed-loop transition matrix.
//! - [`lockin`]: single-bin DFT estimation of a sinusoid's complex amplitude, the measurement
//!   both the tests and the sweeps use.
//!
//! Analysis is `f64` and runs when a gain set is inspected, never in the per-sample path.

pub mod continuous;
pub mod digital;
pub mod lockin;

use crate::Complex;

/// Stability verdict of a closed loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stability {
    /// `true` when every pole is strictly inside the stability region.
    pub stable: bool,
    /// Continuous loop: the largest real part of the poles, rad/s. Digital loop: the
    /// spectral radius minus one (both negative when stable).
    pub margin: f64,
}

/// `|z|` without relying on a `Float` implementation.
pub fn abs(z: Complex<f64>) -> f64 {
    libm::hypot(z.re, z.im)
}

/// The largest value of `t(f)` on the grid `start, start + step, ..., stop` (inclusive,
/// at most 1e6 points): `(f_peak, t_peak)`.
pub fn peak_on_grid(start: f64, stop: f64, step: f64, mut t: impl FnMut(f64) -> f64) -> (f64, f64) {
    let n = grid_len(start, stop, step);
    let mut best = (start, f64::NEG_INFINITY);
    for i in 0..n {
        let f = start + i as f64 * step;
        let v = t(f);
        if v > best.1 {
            best = (f, v);
        }
    }
    best
}

/// Number of points of the inclusive grid `start:stop:step` (0 if it is empty or invalid),
/// tolerant to rounding at the end point, capped at 1e6.
pub fn grid_len(start: f64, stop: f64, step: f64) -> usize {
    if !(start.is_finite() && stop.is_finite() && step.is_finite()) || step <= 0.0 || stop < start {
        return 0;
    }
    let n = libm::floor((stop - start) / step + 1e-9) as usize + 1;
    n.min(1_000_000)
}
