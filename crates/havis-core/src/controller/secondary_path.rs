//! The secondary path of the adaptive feedforward controllers: the response from an added
//! command to the measured mass acceleration, as a replica of the controller's model.
//!
//! # Design
//! The path from an adaptive output `y` to the error `e` (the mass accelerometer) is the
//! plant's coil-voltage-to-mass-acceleration response *with the mass feedback closed around
//! it* (the feedback acts on whatever `y` does), through the one-sample command delay and the
//! zero-order hold. [`SecondaryPath::new`] builds it once from the controller's nominal model:
//! the ZOH discretisation of the plant (1-DOF, or the rig's 2-DOF), a replica of the
//! controller's own conditioner and mass law, and the delay; per sample it is a small IIR (a
//! 3- or 5-state plant replica, the 9 first-order conditioning sections, 7 multiply-adds),
//! exact for the model at every frequency. Used by filtered-x LMS
//! ([`crate::controller::fxlms`]) and the default hybrid ([`crate::controller::hybrid`]),
//! which filter their references through it.

use crate::analysis::digital::LoopPlant;
use crate::conditioning::{Conditioner, ConditionerCoeffs};
use crate::controller::gains::Gains;
use crate::controller::linear::LinearController;
use crate::lti::try_expm_and_integral;
use crate::params::{in_range, ParamError};

/// Plant states of the replica (the rig's 5; the 1-DOF model uses 3).
const NP: usize = crate::analysis::digital::LOOP_STATES;

/// The secondary path `y -> e` of the controller's nominal model: plant (ZOH), the one-sample
/// command delay and the controller's own mass feedback, as a replica run in `f32`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecondaryPath {
    n: usize,
    phi: [[f32; NP]; NP],
    gamma: [f32; NP],
    /// Mass acceleration as a row over the states.
    c: [f32; NP],
    /// Output gain (1 for the model; tests use others to mis-model the path).
    gain: f32,
    law: LinearController,
    // State.
    x: [f32; NP],
    conditioner: Conditioner,
    /// The command of the previous period (it drives the plant in this one).
    latched: f32,
}

impl SecondaryPath {
    /// The path of `plant` (the controller's model) with the mass feedback `gains` (their
    /// base gains are ignored) through the conditioning `coeffs` (whose rate is the sampling
    /// rate).
    pub fn new(plant: &LoopPlant, coeffs: ConditionerCoeffs, gains: &Gains) -> Result<Self, ParamError> {
        let mass = Gains { kpb: 0.0, kvb: 0.0, kab: 0.0, ..*gains };
        let law = LinearController::new(&mass)?;
        let ss = plant.state_space()?;
        let (a, b, n) = (ss.a, ss.b_v, ss.states);
        let t = 1.0 / in_range("fs_hz", coeffs.fs_hz, 1.0, 1.0e6, "finite and in [1, 1e6] Hz")?;
        let (phi, psi) = try_expm_and_integral(&a, t).map_err(|_| ParamError {
            field: "secondary_path",
            value: t,
            allowed: "a plant model that discretises at this sampling rate",
        })?;
        let gamma = psi * b;
        let mut out = Self {
            n,
            phi: [[0.0; NP]; NP],
            gamma: [0.0; NP],
            c: [0.0; NP],
            gain: 1.0,
            law,
            x: [0.0; NP],
            conditioner: Conditioner::new(coeffs),
            latched: 0.0,
        };
        for i in 0..NP {
            for j in 0..NP {
                out.phi[i][j] = phi[(i, j)] as f32;
            }
            out.gamma[i] = gamma[i] as f32;
            // Row 1 of A is x1'' (the exciter terms are the disturbance, not part of the path).
            out.c[i] = a[(1, i)] as f32;
        }
        let finite = out.phi.iter().flatten().chain(&out.gamma).chain(&out.c).all(|v| v.is_finite());
        if !finite {
            return Err(ParamError { field: "secondary_path", value: f64::NAN, allowed: "finite model matrices" });
        }
        Ok(out)
    }

    /// The same path with its output scaled by `gain` (a negative gain is a 180 degree
    /// model error: the LMS then climbs the error surface).
    pub fn scaled(mut self, gain: f32) -> Self {
        self.gain *= gain;
        self
    }

    /// One sample: the path's output now for input `u` (the input acts from two samples on:
    /// the command delay and the hold).
    #[inline]
    pub fn step(&mut self, u: f32) -> f32 {
        let n = self.n.min(NP);
        let mut acc = 0.0f32;
        for (c, x) in self.c.iter().zip(&self.x).take(n) {
            acc += c * x;
        }
        let s = self.conditioner.step(0.0, acc);
        let v = self.law.output(&s) + u;
        let mut next = [0.0f32; NP];
        for (i, nx) in next.iter_mut().enumerate().take(n) {
            let mut sum = self.gamma[i] * self.latched;
            for (p, x) in self.phi[i].iter().zip(&self.x).take(n) {
                sum += p * x;
            }
            *nx = sum;
        }
        self.x = next;
        self.latched = v;
        self.gain * acc
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.x = [0.0; NP];
        self.conditioner.reset();
        self.latched = 0.0;
    }

    /// `sum h[k]^2` over the first `n` samples of the impulse response; leaves `self`
    /// untouched.
    pub fn impulse_energy(&self, n: usize) -> f32 {
        let mut p = *self;
        p.reset();
        let mut e = 0.0f32;
        for k in 0..n {
            let h = p.step(if k == 0 { 1.0 } else { 0.0 });
            e += h * h;
        }
        e
    }

    /// `|S^(f)|` from the first `n` samples of the impulse response (`f64` sums; leaves
    /// `self` untouched).
    pub fn gain_at(&self, f_hz: f64, fs_hz: f64, n: usize) -> f64 {
        let mut p = *self;
        p.reset();
        let (mut re, mut im) = (0.0f64, 0.0f64);
        let w = 2.0 * core::f64::consts::PI * f_hz / fs_hz;
        for k in 0..n {
            let h = p.step(if k == 0 { 1.0 } else { 0.0 }) as f64;
            re += h * libm::cos(w * k as f64);
            im -= h * libm::sin(w * k as f64);
        }
        libm::sqrt(re * re + im * im)
    }

    /// The path's impulse response `h[0..N]` (from rest, unit input at sample 0), for
    /// analysis and tests; leaves `self` untouched.
    pub fn impulse_response<const N: usize>(&self) -> [f32; N] {
        let mut p = *self;
        p.reset();
        let mut h = [0.0f32; N];
        for (k, hk) in h.iter_mut().enumerate() {
            *hk = p.step(if k == 0 { 1.0 } else { 0.0 });
        }
        h
    }
}
