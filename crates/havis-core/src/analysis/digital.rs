//! The digital closed loop as it runs: conditioning, sampling, one-sample delay, ZOH.
//!
//! # Design
//! At the sample instants the loop is exactly linear (quantisation and noise aside):
//! - the plant's response to the sinusoidal exciter is the continuous steady state
//!   `Y_e(jw)`, sampled;
//! - its response to the held coil voltage is the ZOH-discretised `P(z) = C (zI - Phi)^-1 Gamma`;
//! - the controller is `V = -z^-1 [Cm(z) A1 + Cb(z) A0]` with `Cm = Kp Hx + Kv Hv + Ka + Kj Hj`
//!   and `Cb = Kpb Hx + Kvb Hv + Kab` built from the conditioning filters' own responses
//!   (the `f32` coefficients the filters run with) and `z^-1` the command delay of
//!   [`crate::sim`].
//!
//! Solving for `V` gives `X1` and `X0` and `T = |X1 / X0|` at the sample instants, which is
//! what a lock-in on the sampled true motion measures. Stability: the eigenvalues of the
//! closed-loop transition matrix over plant, filter and delay states, computed in the delta
//! domain `(Phi_cl - I)/T` (eigenvalues `(z - 1)/T`) so that the filter poles clustered at
//! `z = 1 - 1.6e-4` are resolved; stable when the spectral radius is below one. The solve is
//! the analysis's capped one ([`super::eigenvalues`]: finiteness, balancing, at most
//! [`super::MAX_QR_ITERATIONS`] QR iterations, trace check); [`DigitalLoop::verdict`] returns
//! its failure as an error. Gains are checked against their range on the plant
//! ([`Gains::check_range`]) before anything is built.
//! [`DigitalLoop::learned_limit`] is the transmissibility when a learning controller has
//! driven `V_L` to zero at the excitation frequency (the feedback-error-learning limit).

use core::f64::consts::PI;

use nalgebra::{SMatrix, SVector};

use super::{abs, eigenvalues, AnalysisError, Stability};
use crate::conditioning::{ConditionerCoeffs, Section};
use crate::controller::gains::Gains;
use crate::lti::try_expm_and_integral;
use crate::params::{BaseParams, PlantParams};
use crate::plant::linear::LinearModel;
use crate::plant::rig::rig_matrices;
use crate::Complex;

/// Plant states in the analysis (5: the rig's; the 1-DOF model uses the first 3).
const NP: usize = 5;
/// Closed-loop states: 5 plant, 9 filter (4 per integrator chain, 1 differentiator),
/// 1 delay, 1 unused (kept at z = 0).
const NQ: usize = 16;

type C64 = Complex<f64>;

/// Which plant the digital loop is closed around.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LoopPlant {
    /// Linear 1-DOF; the base motion is the excitation.
    OneDof(PlantParams),
    /// The 2-DOF rig; the excitation moves the base's springs.
    Rig(PlantParams, BaseParams),
}

/// A loop plant's continuous state space, padded to [`LOOP_STATES`]: `x' = a x + b_v v +
/// b_e [e, e']`, its first `states` states used (the 1-DOF model's `[x1, x1', i]`, the rig's
/// `[x1, x1', i, xb, xb']`; the excitation `e` is the base's motion, or the rig's exciter).
#[derive(Clone, Copy, Debug)]
pub struct LoopStateSpace {
    /// State matrix.
    pub a: SMatrix<f64, NP, NP>,
    /// Voltage input.
    pub b_v: SVector<f64, NP>,
    /// Excitation input `[e, e']`.
    pub b_e: SMatrix<f64, NP, 2>,
    /// States in use.
    pub states: usize,
}

/// The padded size of [`LoopStateSpace`] (the rig's five states).
pub const LOOP_STATES: usize = NP;

impl LoopPlant {
    /// The plant's parameters (the payload's; the rig's base has its own).
    pub fn params(&self) -> &PlantParams {
        match self {
            LoopPlant::OneDof(p) | LoopPlant::Rig(p, _) => p,
        }
    }

    /// The continuous state space: the one assembly the digital loop's analysis and the
    /// adaptive laws' secondary path share.
    pub fn state_space(&self) -> Result<LoopStateSpace, crate::params::ParamError> {
        let mut ss = LoopStateSpace { a: SMatrix::zeros(), b_v: SVector::zeros(), b_e: SMatrix::zeros(), states: 3 };
        match self {
            LoopPlant::OneDof(p) => {
                let m = LinearModel::new(p)?;
                ss.a.fixed_view_mut::<3, 3>(0, 0).copy_from(&m.a);
                ss.b_v.fixed_rows_mut::<3>(0).copy_from(&m.b_v);
                ss.b_e.fixed_view_mut::<3, 2>(0, 0).copy_from(&m.b_base);
            }
            LoopPlant::Rig(p, b) => {
                (ss.a, ss.b_v, ss.b_e) = rig_matrices(p, b)?;
                ss.states = 5;
            }
        }
        Ok(ss)
    }

    /// The plant simulated at `fs_hz` at rest, without excitation (the exactly discretised
    /// model of the same parameters: [`crate::plant::linear::LinearPlant`] or
    /// [`crate::plant::rig::RigPlant`]).
    pub fn at_rest(&self, fs_hz: f64) -> Result<crate::plant::AnyPlant, crate::params::ParamError> {
        use crate::excitation::Excitation;
        use crate::plant::{linear::LinearPlant, rig::RigPlant, AnyPlant};
        Ok(match self {
            LoopPlant::OneDof(p) => AnyPlant::Linear(LinearPlant::new(p, fs_hz, Excitation::NONE)?),
            LoopPlant::Rig(p, b) => AnyPlant::Rig(RigPlant::new(p, b, fs_hz, Excitation::NONE)?),
        })
    }
}

/// A linear output `c . x + d . [e, e', e'']`.
#[derive(Clone, Copy, Debug)]
struct Output {
    c: SVector<f64, NP>,
    d: [f64; 3],
}

/// The sampled-data closed loop of a plant, the conditioning filters and a gain set.
#[derive(Clone, Debug)]
pub struct DigitalLoop {
    gains: Gains,
    coeffs: ConditionerCoeffs,
    n_states: usize,
    a: SMatrix<f64, NP, NP>,
    be: SMatrix<f64, NP, 2>,
    phi: SMatrix<f64, NP, NP>,
    psi: SMatrix<f64, NP, NP>,
    gamma: SVector<f64, NP>,
    x0: Output,
    x1: Output,
    a0: Output,
    a1: Output,
}

impl DigitalLoop {
    /// Build for a plant, conditioning coefficients (their `fs_hz` is the sampling rate) and
    /// gains (within their range on the plant, [`Gains::check_range`]).
    pub fn new(plant: &LoopPlant, coeffs: &ConditionerCoeffs, gains: &Gains) -> Result<Self, AnalysisError> {
        let p = plant.params();
        p.validate()?;
        gains.check_range(p)?;
        if !(coeffs.fs_hz.is_finite() && coeffs.fs_hz > 0.0) {
            return Err(AnalysisError::NonFinite { what: "sampling rate of the conditioning coefficients" });
        }
        let LoopStateSpace { a, b_v: bv, b_e: be, states: n_states } = plant.state_space()?;
        let e = |i: usize| {
            let mut v = SVector::<f64, NP>::zeros();
            v[i] = 1.0;
            v
        };
        let zero = SVector::zeros();
        let (x0, a0) = match plant {
            LoopPlant::OneDof(_) => (Output { c: zero, d: [1.0, 0.0, 0.0] }, Output { c: zero, d: [0.0, 0.0, 1.0] }),
            LoopPlant::Rig(..) => {
                (Output { c: e(3), d: [0.0; 3] }, Output { c: a.row(4).transpose(), d: [be[(4, 0)], be[(4, 1)], 0.0] })
            }
        };
        let x1 = Output { c: e(0), d: [0.0; 3] };
        let a1 = Output { c: a.row(1).transpose(), d: [be[(1, 0)], be[(1, 1)], 0.0] };
        let t = 1.0 / coeffs.fs_hz;
        let (phi, psi) = try_expm_and_integral(&a, t)?;
        let gamma = psi * bv;
        Ok(Self { gains: *gains, coeffs: *coeffs, n_states, a, be, phi, psi, gamma, x0, x1, a0, a1 })
    }

    fn period(&self) -> f64 {
        1.0 / self.coeffs.fs_hz
    }

    /// Controller polynomials `(Cm, Cb)` at `f_hz` (without the delay).
    fn controller(&self, f_hz: f64) -> (C64, C64) {
        let g = &self.gains;
        let hv = self.coeffs.velocity_response(f_hz);
        let hx = self.coeffs.displacement_response(f_hz);
        let hj = self.coeffs.jerk_response(f_hz);
        let cm = hx * g.kp + hv * g.kv + hj * g.kj + g.ka;
        let cb = hx * g.kpb + hv * g.kvb + g.kab;
        (cm, cb)
    }

    /// The controller with its command delay, `z^-1 (Cm, Cb)`, at `f_hz`.
    fn delayed_controller(&self, f_hz: f64) -> (C64, C64) {
        let (cm, cb) = self.controller(f_hz);
        let th = 2.0 * PI * f_hz * self.period();
        let zi = C64::new(libm::cos(th), -libm::sin(th));
        (zi * cm, zi * cb)
    }

    /// Open-loop pieces at `f_hz`: exciter responses and voltage responses of
    /// `[x0, x1, a0, a1]` at the sample instants.
    fn pieces(&self, f_hz: f64) -> Option<([C64; 4], [C64; 4])> {
        let w = 2.0 * PI * f_hz;
        let jw = C64::new(0.0, w);
        let cplx = |m: &SMatrix<f64, NP, NP>| m.map(|x| C64::new(x, 0.0));
        let eye = SMatrix::<C64, NP, NP>::identity();
        let u = self.be.map(|x| C64::new(x, 0.0)) * nalgebra::Vector2::new(C64::new(1.0, 0.0), jw);
        let xe = (eye * jw - cplx(&self.a)).lu().solve(&u)?;
        let z = C64::new(libm::cos(w * self.period()), libm::sin(w * self.period()));
        let g = self.gamma.map(|x| C64::new(x, 0.0));
        let xv = (eye * z - cplx(&self.phi)).lu().solve(&g)?;
        let outs = [&self.x0, &self.x1, &self.a0, &self.a1];
        let dot = |c: &SVector<f64, NP>, v: &SVector<C64, NP>| {
            let mut s = C64::new(0.0, 0.0);
            for i in 0..NP {
                s += v[i] * c[i];
            }
            s
        };
        let mut ye = [C64::new(0.0, 0.0); 4];
        let mut pv = [C64::new(0.0, 0.0); 4];
        for (k, o) in outs.iter().enumerate() {
            ye[k] = dot(&o.c, &xe) + C64::new(o.d[0], 0.0) + jw * o.d[1] - C64::new(w * w * o.d[2], 0.0);
            pv[k] = dot(&o.c, &xv);
        }
        Some((ye, pv))
    }

    /// Complex `X1/X0` at the sample instants for a sinusoidal excitation at `f_hz`
    /// (below the Nyquist frequency).
    pub fn response(&self, f_hz: f64) -> C64 {
        let Some((ye, pv)) = self.pieces(f_hz) else {
            return C64::new(f64::NAN, f64::NAN);
        };
        let (dm, db) = self.delayed_controller(f_hz);
        let v = -(dm * ye[3] + db * ye[2]) / (C64::new(1.0, 0.0) + dm * pv[3] + db * pv[2]);
        (ye[1] + pv[1] * v) / (ye[0] + pv[0] * v)
    }

    /// Complex `A1/A0` (the accelerations) at the sample instants for a sinusoidal excitation
    /// at `f_hz`: what a lock-in on the two sampled accelerations reads, as the sweep's does.
    /// For a steady tone it is [`Self::response`] up to the held voltage's images, which the
    /// sampled acceleration carries and the sampled displacement shows `(f / fs)^2` less.
    pub fn acceleration_response(&self, f_hz: f64) -> C64 {
        let Some((ye, pv)) = self.pieces(f_hz) else {
            return C64::new(f64::NAN, f64::NAN);
        };
        let (dm, db) = self.delayed_controller(f_hz);
        let v = -(dm * ye[3] + db * ye[2]) / (C64::new(1.0, 0.0) + dm * pv[3] + db * pv[2]);
        (ye[3] + pv[3] * v) / (ye[2] + pv[2] * v)
    }

    /// `|A1/A0|` at `f_hz` (see [`Self::acceleration_response`]).
    pub fn acceleration_transmissibility(&self, f_hz: f64) -> f64 {
        abs(self.acceleration_response(f_hz))
    }

    /// How the linear controller's output answers a command added to it at `f_hz`:
    /// `dV_L / dV_N = -L / (1 + L)` with the loop gain `L = z^-1 (Cm P_a1 + Cb P_a0)`.
    /// Feedback-error learning assumes `-1`; a step along its gradient reduces `V_L` while
    /// the real part of `L / (1 + L)` is positive (the network's phase error below 90 deg).
    pub fn learning_sensitivity(&self, f_hz: f64) -> C64 {
        let Some((_, pv)) = self.pieces(f_hz) else {
            return C64::new(f64::NAN, f64::NAN);
        };
        let (dm, db) = self.delayed_controller(f_hz);
        let l = dm * pv[3] + db * pv[2];
        -(l / (C64::new(1.0, 0.0) + l))
    }

    /// The command phasor `V*` (per unit exciter amplitude) that makes `X1 = 0` at `f_hz`,
    /// with the measured acceleration phasors `(A0, A1)` it produces. Used for tuning.
    pub fn cancelling_command(&self, f_hz: f64) -> Option<(C64, C64, C64)> {
        let (ye, pv) = self.pieces(f_hz)?;
        if abs(pv[1]) == 0.0 {
            return None;
        }
        let v = -ye[1] / pv[1];
        Some((v, ye[2] + pv[2] * v, ye[3] + pv[3] * v))
    }

    /// `|X1/X0|` at `f_hz`.
    pub fn transmissibility(&self, f_hz: f64) -> f64 {
        abs(self.response(f_hz))
    }

    /// `|X1/X0|` when a learning controller has made `V_L = 0` at `f_hz` (the command is then
    /// whatever sinusoid achieves it; the linear gains only define which motion is nulled).
    pub fn learned_limit(&self, f_hz: f64) -> f64 {
        let Some((ye, pv)) = self.pieces(f_hz) else {
            return f64::NAN;
        };
        let (cm, cb) = self.controller(f_hz);
        let v = -(cm * ye[3] + cb * ye[2]) / (cm * pv[3] + cb * pv[2]);
        abs((ye[1] + pv[1] * v) / (ye[0] + pv[0] * v))
    }

    /// The closed-loop transition matrix in the delta domain, `(Phi_cl - I) / T`.
    pub fn delta_matrix(&self) -> SMatrix<f64, NQ, NQ> {
        let t = self.period();
        let g = &self.gains;
        let c = &self.coeffs;
        let unit = |i: usize| {
            let mut v = SVector::<f64, NQ>::zeros();
            v[i] = 1.0;
            v
        };
        let over_plant = |o: &Output| {
            let mut v = SVector::<f64, NQ>::zeros();
            v.fixed_rows_mut::<NP>(0).copy_from(&o.c);
            v
        };
        // State layout: 0..5 plant, 5..9 base chain, 9..13 mass chain, 13 jerk, 14 delay, 15 unused.
        let mut rows = SMatrix::<f64, NQ, NQ>::zeros(); // rows of (Phi_cl - I)
        let section = |sec: &Section, input: SVector<f64, NQ>, si: usize, rows: &mut SMatrix<f64, NQ, NQ>| {
            let (b0, b1, a1) = (sec.b0 as f64, sec.b1 as f64, sec.a1 as f64);
            let y = input * b0 + unit(si);
            let next = input * (b1 - a1 * b0) + unit(si) * (-a1 - 1.0);
            rows.set_row(si, &next.transpose());
            y
        };
        let a0 = over_plant(&self.a0);
        let a1 = over_plant(&self.a1);
        let chain = |a: SVector<f64, NQ>, base: usize, rows: &mut SMatrix<f64, NQ, NQ>| {
            let y1 = section(&c.high_pass, a, base, rows);
            let vel = section(&c.integrator, y1, base + 1, rows);
            let y3 = section(&c.high_pass, vel, base + 2, rows);
            let pos = section(&c.integrator, y3, base + 3, rows);
            (pos, vel)
        };
        let (pos0, vel0) = chain(a0, 5, &mut rows);
        let (pos1, vel1) = chain(a1, 9, &mut rows);
        let jerk = {
            let sec = &c.differentiator;
            let (b0, b1, a1c) = (sec.b0 as f64, sec.b1 as f64, sec.a1 as f64);
            let y = a1 * b0 + unit(13);
            let next = a1 * (b1 - a1c * b0) + unit(13) * (-a1c - 1.0);
            rows.set_row(13, &next.transpose());
            y
        };
        let u = -(pos1 * g.kp + vel1 * g.kv + a1 * g.ka + jerk * g.kj + pos0 * g.kpb + vel0 * g.kvb + a0 * g.kab);
        rows.set_row(14, &(u - unit(14)).transpose());
        // Plant: x <- Phi x + Gamma d, with Phi - I = A Psi (no cancellation).
        let phi_m_i = self.a * self.psi;
        for i in 0..NP {
            let mut r = SVector::<f64, NQ>::zeros();
            if i < self.n_states {
                for j in 0..NP {
                    r[j] = phi_m_i[(i, j)];
                }
                r[14] = self.gamma[i];
            } else {
                r[i] = -1.0; // unused plant slot: z = 0
            }
            rows.set_row(i, &r.transpose());
        }
        rows[(15, 15)] = -1.0;
        rows / t
    }

    /// Closed-loop eigenvalues in the z-plane (16, including unused states at z = 0), from
    /// the delta-domain matrix by the capped, checked solve of [`super::eigenvalues`].
    pub fn eigenvalues(&self) -> Result<[C64; NQ], AnalysisError> {
        let ev = eigenvalues(&self.delta_matrix())?;
        let t = self.period();
        let mut out = [C64::new(0.0, 0.0); NQ];
        for i in 0..NQ {
            out[i] = C64::new(1.0, 0.0) + ev[i] * t;
        }
        if out.iter().any(|z| !(z.re.is_finite() && z.im.is_finite())) {
            return Err(AnalysisError::NonFinite { what: "closed-loop eigenvalues" });
        }
        Ok(out)
    }

    /// Stable when the spectral radius is below one; `margin` = radius - 1. A failed solve
    /// is an error, not a verdict.
    pub fn verdict(&self) -> Result<Stability, AnalysisError> {
        let ev = self.eigenvalues()?;
        let r = ev.iter().map(|z| abs(*z)).fold(0.0, f64::max);
        Ok(Stability { stable: r < 1.0, margin: r - 1.0 })
    }

    /// [`Self::verdict`] for callers that only need to know whether the loop is known to be
    /// stable: a failed solve is reported as unstable with an infinite margin.
    pub fn stability(&self) -> Stability {
        self.verdict().unwrap_or(Stability { stable: false, margin: f64::INFINITY })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::continuous::ContinuousLoop;
    use crate::conditioning::ConditionerConfig;

    fn one_dof(g: Gains) -> DigitalLoop {
        let c = ConditionerConfig::REFERENCE.coefficients().unwrap();
        DigitalLoop::new(&LoopPlant::OneDof(PlantParams::REFERENCE), &c, &g).unwrap()
    }

    #[test]
    fn uncontrolled_digital_loop_is_the_analog_plant() {
        let d = one_dof(Gains::ZERO);
        let c = ContinuousLoop::new(&PlantParams::REFERENCE, &Gains::ZERO).unwrap();
        for f in [0.5, 1.0, 5.5, 20.0, 50.0] {
            let r = abs(d.response(f) - c.response(f)) / abs(c.response(f));
            assert!(r < 1e-9, "{f} Hz: {r:e}");
        }
        assert!(d.stability().stable);
    }

    #[test]
    fn rig_transmissibility_ignores_base_dynamics_when_uncontrolled() {
        // |X1/X0| depends only on the mass equation when no voltage is applied.
        let c = ConditionerConfig::REFERENCE.coefficients().unwrap();
        let rig =
            DigitalLoop::new(&LoopPlant::Rig(PlantParams::REFERENCE, BaseParams::REFERENCE), &c, &Gains::ZERO).unwrap();
        let d = one_dof(Gains::ZERO);
        for f in [1.0, 5.5, 30.0] {
            assert!((rig.transmissibility(f) / d.transmissibility(f) - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn slow_sampling_limit_approaches_the_analog_loop() {
        // A stable mass-velocity set: at 20 kHz with 0.01 Hz integrator corners the digital
        // loop is within 1 % of eq. (24) over 2-20 Hz (the corners' phase lead, 0.6 deg at
        // 2 Hz, and the 50 us delay are the only differences).
        let g = Gains { kv: 500.0, ..Gains::ZERO };
        let cfg = ConditionerConfig { integrator_corner_hz: 0.01, ..ConditionerConfig::at_rate(20_000.0) };
        let c = cfg.coefficients().unwrap();
        let d = DigitalLoop::new(&LoopPlant::OneDof(PlantParams::REFERENCE), &c, &g).unwrap();
        let a = ContinuousLoop::new(&PlantParams::REFERENCE, &g).unwrap();
        for f in [2.0, 5.5, 20.0] {
            let r = d.transmissibility(f) / a.transmissibility(f) - 1.0;
            assert!(r.abs() < 0.01, "{f} Hz: {r}");
        }
        assert!(d.stability().stable);
    }

    #[test]
    fn learning_converges_where_the_loop_keeps_the_network_in_phase() {
        // Feedback-error learning steps along -V_L dV_N/dw, assuming dV_L/dV_N = -1; it
        // reduces V_L while Re(L/(1+L)) > 0. With the hybrid's law (Kv = 1000, Ka = 10) that
        // holds over the whole sweep on both plants (phase 84 deg at 0.5 Hz, -34 deg at 50 Hz);
        // without Ka the velocity loop's lag takes it past -90 deg above 40 Hz.
        let band = || (1..=100).map(|i| 0.5 * i as f64);
        let c = ConditionerConfig::REFERENCE.coefficients().unwrap();
        let law = Gains { kv: 1000.0, ka: 10.0, ..Gains::ZERO };
        for p in [PlantParams::REFERENCE, PlantParams::REFERENCE.drifted()] {
            let d = DigitalLoop::new(&LoopPlant::OneDof(p), &c, &law).unwrap();
            for f in band() {
                assert!((-d.learning_sensitivity(f)).re > 0.0, "{f} Hz");
            }
        }
        let no_ka = one_dof(Gains { kv: 1000.0, ..Gains::ZERO });
        assert!((-no_ka.learning_sensitivity(5.5)).re > 0.0);
        assert!((-no_ka.learning_sensitivity(50.0)).re < 0.0);
    }

    #[test]
    fn huge_and_extreme_gains_give_an_error_or_a_verdict_never_a_hang() {
        use crate::controller::gains::GainBounds;
        let p = PlantParams::REFERENCE;
        let c = ConditionerConfig::REFERENCE.coefficients().unwrap();
        // Beyond the range, or not finite: refused at construction, by name.
        for (name, v) in [("Kv", 1e305), ("Kp", -1e300), ("Ka", f64::INFINITY), ("Kj", f64::NAN), ("Kab", 1e200)] {
            let mut g = Gains::ZERO;
            g.set(name, v);
            match DigitalLoop::new(&LoopPlant::OneDof(p), &c, &g) {
                Err(AnalysisError::Gain(e)) => assert_eq!(e.gain, name),
                other => panic!("{name} = {v}: {other:?}"),
            }
        }
        // At the bounds, at the extreme sampling rates, on both plants: the solve finishes
        // with a finite verdict or says why not.
        let b = GainBounds::for_plant(&p).unwrap().max_abs;
        for fs in [100.0, 2000.0, 100_000.0] {
            let cfg = ConditionerConfig { jerk_bandwidth_hz: 10.0, ..ConditionerConfig::at_rate(fs) };
            let coeffs = cfg.coefficients().unwrap();
            for plant in [LoopPlant::OneDof(p), LoopPlant::Rig(p, BaseParams::REFERENCE)] {
                for i in 0..7 {
                    for sign in [1.0, -1.0] {
                        let mut a = [0.0; 7];
                        a[i] = sign * b[i];
                        let l = DigitalLoop::new(&plant, &coeffs, &Gains::from_array(a)).unwrap();
                        if let Ok(v) = l.verdict() {
                            assert!(v.margin.is_finite(), "{} = {:e} at {fs} Hz", Gains::NAMES[i], a[i]);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn base_gains_at_their_bounds_move_no_pole_of_the_one_dof_loop() {
        // On the 1-DOF plant the base terms are feed-forward: the eigenvalues must be those
        // of the mass law alone, however large the base gains (Kpb = 1e16 once came out
        // "unstable" by rounding, the 1e16 entries swamping the rest).
        use crate::controller::gains::GainBounds;
        let b = GainBounds::for_plant(&PlantParams::REFERENCE).unwrap().max_abs;
        let mass = Gains { kv: 500.0, ka: 5.0, ..Gains::ZERO };
        let mut reference: std::vec::Vec<C64> = one_dof(mass).eigenvalues().unwrap().to_vec();
        let key = |z: &C64| (abs(*z), z.im);
        reference.sort_by(|x, y| key(x).partial_cmp(&key(y)).unwrap());
        for (kpb, kvb, kab) in
            [(1e16, 0.0, 0.0), (b[4], 0.0, 0.0), (0.0, b[5], 0.0), (0.0, 0.0, -b[6]), (b[4], -b[5], b[6])]
        {
            let l = one_dof(Gains { kpb, kvb, kab, ..mass });
            assert!(l.verdict().unwrap().stable, "Kpb={kpb:e} Kvb={kvb:e} Kab={kab:e}");
            let mut ev: std::vec::Vec<C64> = l.eigenvalues().unwrap().to_vec();
            ev.sort_by(|x, y| key(x).partial_cmp(&key(y)).unwrap());
            for (a, r) in ev.iter().zip(&reference) {
                assert!(abs(*a - *r) < 1e-9, "Kpb={kpb:e} Kvb={kvb:e} Kab={kab:e}: {a} vs {r}");
            }
        }
    }

    #[test]
    fn structurally_isolated_eigenvalues_are_found_and_the_rest_kept() {
        use crate::analysis::{active_states, eigenvalues};
        // Upper block triangular: [[-1, 1e300], [0, B]] with B a rotation-like 2x2 block and
        // a huge coupling; the eigenvalues are -1 and those of B (+/- 2j - 0.5).
        #[rustfmt::skip]
        let m = SMatrix::<f64, 3, 3>::new(
            -1.0, 1e300, 1e300,
             0.0, -0.5, 2.0,
             0.0, -2.0, -0.5,
        );
        assert_eq!(active_states(&m), [false, true, true]);
        let mut ev = eigenvalues(&m).unwrap();
        ev.sort_by(|a, b| a.im.partial_cmp(&b.im).unwrap());
        for (z, e) in ev.iter().zip([C64::new(-0.5, -2.0), C64::new(-1.0, 0.0), C64::new(-0.5, 2.0)]) {
            assert!(abs(*z - e) < 1e-12, "{z} vs {e}");
        }
        // A full matrix has no isolated state.
        assert_eq!(active_states(&SMatrix::<f64, 2, 2>::new(1.0, 2.0, 3.0, 4.0)), [true, true]);
    }

    #[test]
    fn balancing_refuses_non_finite_matrices_and_terminates_on_extreme_ones() {
        use crate::analysis::balance;
        let mut m = SMatrix::<f64, 4, 4>::identity();
        m[(0, 3)] = f64::INFINITY;
        assert!(matches!(balance(m), Err(AnalysisError::NonFinite { .. })));
        m[(0, 3)] = f64::NAN;
        assert!(balance(m).is_err());
        // Entries spanning the whole f64 range: finite in, finite out, same eigenvalues.
        let mut m = SMatrix::<f64, 4, 4>::zeros();
        m[(0, 1)] = 1e300;
        m[(1, 2)] = 1e-300;
        m[(2, 3)] = 1.7e308;
        m[(3, 0)] = 1e-308;
        m[(1, 1)] = -2.0;
        let b = balance(m).unwrap();
        assert!(b.iter().all(|x| x.is_finite()));
        assert_eq!(b[(1, 1)], -2.0, "a diagonal similarity keeps the diagonal");
        // A matrix whose rows and columns are already balanced is left as it is.
        let sym = SMatrix::<f64, 3, 3>::new(1.0, 2.0, 3.0, 2.0, 5.0, 4.0, 3.0, 4.0, 6.0);
        assert_eq!(balance(sym).unwrap(), sym);
    }

    #[test]
    fn stability_verdicts() {
        assert!(one_dof(Gains { kv: 500.0, ..Gains::ZERO }).stability().stable);
        assert!(!one_dof(Gains::PAPER_FIG5).stability().stable);
        // Large base gains are feed-forward on the 1-DOF plant: they never destabilise it
        // (and the eigen-solver must still converge with them).
        let big = Gains { kv: 500.0, kpb: 1e6, kvb: 1e4, kab: 100.0, ..Gains::ZERO };
        assert!(one_dof(big).verdict().unwrap().stable);
        // Positive acceleration feedback beyond M / (KE/R) makes the loop unstable
        // (it cancels the mass): Ka = -30 V s^2/m.
        assert!(!one_dof(Gains { ka: -30.0, ..Gains::ZERO }).stability().stable);
    }
}
