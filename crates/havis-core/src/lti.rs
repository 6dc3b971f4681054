//! Exact discretisation of linear time-invariant models.
//!
//! # Design
//! [`expm_and_integral`] returns `Phi = e^{A T}` and `Psi = int_0^T e^{A tau} d tau` by scaling and
//! squaring with a Taylor series: `A T` is scaled by `2^-s` until its 1-norm is at most 1/2,
//! 20 Taylor terms are summed (truncation below `0.5^21 / 21! ~ 1e-26`), then `s` doublings
//! `Psi(2h) = Psi(h) + Phi(h) Psi(h)`, `Phi(2h) = Phi(h)^2` undo the scaling. With `Psi`, the
//! zero-order-hold input matrix is `Gamma = Psi B` and `Phi - I = A Psi` without cancellation.
//! This runs when a model is (re)built, never in the per-sample path.
//!
//! [`try_expm_and_integral`] refuses what it cannot compute: a non-finite `A T`, a norm that
//! would need more than [`MAX_DOUBLINGS`] doublings, or a result that overflowed.
//! [`expm_and_integral`] (the plant models', whose validated parameters stay far inside)
//! returns NaN matrices in those cases rather than plausible-looking garbage.

use core::fmt;

use nalgebra::SMatrix;

/// Taylor terms of the scaled series (see the module doc for the truncation bound).
const TAYLOR_TERMS: usize = 20;
/// Cap on scaling doublings: `2^60 / 2 ~ 5.8e17` is the largest `||A T||_1` handled. A
/// plant whose `||A T||` is that large has dynamics 1e17 times faster than its sampling and
/// nothing meaningful to discretise; each doubling also squares the rounding growth, so more
/// would not give an accurate result anyway.
pub const MAX_DOUBLINGS: u32 = 60;

/// Why [`try_expm_and_integral`] refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LtiError {
    /// `A T` has a non-finite entry, or `T` is not finite.
    NonFiniteInput,
    /// `||A T||_1` needs more than [`MAX_DOUBLINGS`] scaling doublings.
    NormTooLarge {
        /// `||A T||_1`.
        norm: f64,
    },
    /// The result overflowed.
    NonFiniteResult,
}

impl fmt::Display for LtiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFiniteInput => write!(f, "matrix exponential: A T is not finite"),
            Self::NormTooLarge { norm } => write!(
                f,
                "matrix exponential: ||A T|| = {norm:e} needs more than {MAX_DOUBLINGS} scaling doublings \
                 (dynamics far faster than the sampling)"
            ),
            Self::NonFiniteResult => write!(f, "matrix exponential: the result overflowed"),
        }
    }
}

/// `(e^{A t}, int_0^t e^{A tau} d tau)` for a square matrix `a` and a step `t`; matrices of
/// NaN where [`try_expm_and_integral`] refuses.
pub fn expm_and_integral<const N: usize>(a: &SMatrix<f64, N, N>, t: f64) -> (SMatrix<f64, N, N>, SMatrix<f64, N, N>) {
    try_expm_and_integral(a, t).unwrap_or_else(|_| {
        let nan = SMatrix::<f64, N, N>::from_element(f64::NAN);
        (nan, nan)
    })
}

/// `(e^{A t}, int_0^t e^{A tau} d tau)`, or why it cannot be computed (see [`LtiError`]).
pub fn try_expm_and_integral<const N: usize>(
    a: &SMatrix<f64, N, N>,
    t: f64,
) -> Result<(SMatrix<f64, N, N>, SMatrix<f64, N, N>), LtiError> {
    let at = a * t;
    if !t.is_finite() || at.iter().any(|x| !x.is_finite()) {
        return Err(LtiError::NonFiniteInput);
    }
    let norm = one_norm(&at);
    if !norm.is_finite() {
        return Err(LtiError::NonFiniteInput);
    }
    let mut s = 0u32;
    let mut scale = 1.0;
    while norm * scale > 0.5 {
        if s == MAX_DOUBLINGS {
            return Err(LtiError::NormTooLarge { norm });
        }
        s += 1;
        scale *= 0.5;
    }
    let h = t * scale;
    let ah = a * h;
    // Phi(h) = sum (Ah)^k / k!,  Psi(h) = h sum (Ah)^k / (k+1)!
    let eye = SMatrix::<f64, N, N>::identity();
    let mut term = eye; // (Ah)^k / k!
    let mut phi = eye;
    let mut psi = eye; // accumulates sum (Ah)^k/(k+1)!, times h at the end
    for k in 1..=TAYLOR_TERMS {
        term = term * ah / (k as f64);
        phi += term;
        psi += term / ((k + 1) as f64);
    }
    psi *= h;
    for _ in 0..s {
        psi = psi + phi * psi;
        phi = phi * phi;
    }
    if phi.iter().chain(psi.iter()).any(|x| !x.is_finite()) {
        return Err(LtiError::NonFiniteResult);
    }
    Ok((phi, psi))
}

fn one_norm<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    let mut best = 0.0;
    for j in 0..N {
        let mut c = 0.0;
        for i in 0..N {
            c += libm::fabs(m[(i, j)]);
        }
        if c > best {
            best = c;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix2;

    #[test]
    fn harmonic_oscillator_is_a_rotation() {
        // x'' = -w^2 x: e^{At} = [[cos, sin/w], [-w sin, cos]] exactly.
        let w = 2.0 * core::f64::consts::PI * 7.0;
        let a = Matrix2::new(0.0, 1.0, -w * w, 0.0);
        let t = 0.013;
        let (phi, psi) = expm_and_integral(&a, t);
        let (s, c) = (libm::sin(w * t), libm::cos(w * t));
        let expect = Matrix2::new(c, s / w, -w * s, c);
        assert!((phi - expect).abs().max() < 1e-12, "{phi} vs {expect}");
        // Psi = int e^{A tau}: its (0,0) entry is sin(wt)/w.
        assert!((psi[(0, 0)] - s / w).abs() < 1e-14);
        // Phi - I = A Psi.
        assert!((phi - Matrix2::identity() - a * psi).abs().max() < 1e-12);
    }

    #[test]
    fn refuses_what_it_cannot_compute_instead_of_returning_garbage() {
        let a = nalgebra::Matrix2::new(0.0, 1.0, -1.0, f64::NAN);
        assert_eq!(try_expm_and_integral(&a, 1e-3), Err(LtiError::NonFiniteInput));
        assert_eq!(try_expm_and_integral(&nalgebra::Matrix1::new(1.0), f64::INFINITY), Err(LtiError::NonFiniteInput));
        // ||A T|| = 1e30 needs 100 doublings: refused, with the norm.
        let big = nalgebra::Matrix1::new(-1e33);
        assert!(matches!(try_expm_and_integral(&big, 1e-3), Err(LtiError::NormTooLarge { norm }) if norm == 1e30));
        // e^{+700 * 2} overflows f64.
        let grow = nalgebra::Matrix1::new(1400.0);
        assert_eq!(try_expm_and_integral(&grow, 1.0), Err(LtiError::NonFiniteResult));
        // The infallible form returns NaN, never a finite-looking value.
        let (phi, psi) = expm_and_integral(&big, 1e-3);
        assert!(phi[(0, 0)].is_nan() && psi[(0, 0)].is_nan());
    }

    #[test]
    fn scalar_decay_and_large_norm() {
        let a = nalgebra::Matrix1::new(-3.0e4);
        let (phi, psi) = expm_and_integral(&a, 1e-3);
        assert!((phi[(0, 0)] - libm::exp(-30.0)).abs() < 1e-20);
        assert!((psi[(0, 0)] - (1.0 - libm::exp(-30.0)) / 3.0e4).abs() < 1e-15);
    }
}

use crate::excitation::{oscillator_matrix, retune, Excitation};
use nalgebra::SVector;

/// A continuous LTI model `z' = A z + b v` whose last two states are an exosystem (the
/// exciter's displacement and velocity, a harmonic oscillator at the excitation frequency),
/// discretised exactly for a coil voltage `v` held over each sample period.
///
/// Per sample: `z <- Phi z + Gamma v` (`N^2 + N` multiply-adds). A change of excitation
/// rebuilds `Phi` and `Gamma` (not a per-sample cost) and keeps the phase continuous.
#[derive(Clone, Debug)]
pub struct ExoDiscrete<const N: usize> {
    a: SMatrix<f64, N, N>,
    b: SVector<f64, N>,
    phi: SMatrix<f64, N, N>,
    gamma: SVector<f64, N>,
    z: SVector<f64, N>,
    excitation: Excitation,
    period_s: f64,
    steps: u64,
}

impl<const N: usize> ExoDiscrete<N> {
    /// Build from the plant block of `a` (the exosystem block is filled in here), `b`, the
    /// excitation and the sample period. The model starts at rest with the exosystem at
    /// the excitation's phase.
    pub fn new(a: SMatrix<f64, N, N>, b: SVector<f64, N>, excitation: Excitation, period_s: f64) -> Self {
        let mut s = Self {
            a,
            b,
            phi: SMatrix::identity(),
            gamma: SVector::zeros(),
            z: SVector::zeros(),
            excitation,
            period_s,
            steps: 0,
        };
        s.rebuild();
        s.restart_exosystem();
        s
    }

    fn rebuild(&mut self) {
        let o = oscillator_matrix(&self.excitation);
        for (i, row) in o.iter().enumerate() {
            for (j, &x) in row.iter().enumerate() {
                self.a[(N - 2 + i, N - 2 + j)] = x;
            }
        }
        let (phi, psi) = expm_and_integral(&self.a, self.period_s);
        self.phi = phi;
        self.gamma = psi * self.b;
    }

    fn restart_exosystem(&mut self) {
        let [x, v, _] = self.excitation.at(0.0);
        self.z[N - 2] = x;
        self.z[N - 1] = v;
    }

    /// One sample period with `v` held.
    pub fn step(&mut self, v: f64) {
        self.z = self.phi * self.z + self.gamma * v;
        self.steps += 1;
    }

    /// The state vector (plant states, then exciter displacement and velocity).
    pub fn state(&self) -> &SVector<f64, N> {
        &self.z
    }

    /// Continuous state derivative `A z + b v` (for accelerations at the sample instant).
    pub fn derivative(&self, v: f64) -> SVector<f64, N> {
        self.a * self.z + self.b * v
    }

    /// Change excitation, phase-continuous.
    pub fn set_excitation(&mut self, e: Excitation) {
        let (x, v) = retune(self.z[N - 2], self.z[N - 1], &self.excitation, &e);
        self.excitation = e;
        self.z[N - 2] = x;
        self.z[N - 1] = v;
        self.rebuild();
    }

    /// Add `dx` to the states at `indices` (a change of coordinates of displacements; see
    /// [`crate::plant::SinePlant::set_excitation`]).
    pub fn shift_displacements(&mut self, indices: &[usize], dx: f64) {
        for &i in indices {
            self.z[i] += dx;
        }
    }

    /// Current excitation.
    pub fn excitation(&self) -> Excitation {
        self.excitation
    }

    /// Time of the current state, s.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.period_s
    }

    /// Sample period, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Back to rest at t = 0.
    pub fn reset(&mut self) {
        self.z = SVector::zeros();
        self.steps = 0;
        self.restart_exosystem();
    }
}
