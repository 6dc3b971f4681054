//! The plant models driven by a base acceleration from an [`AccelSource`].
//!
//! # Design
//! Every non-sinusoidal base motion (multi-sine, shaped random, a record) enters as the base
//! acceleration `a0` on a grid of nodes `t_j = j h`, `h = T / substeps` (`T` the sample
//! period). Between two nodes `a0` is linear (**first-order hold**), the coil voltage is held
//! over the whole period (the DAC's zero-order hold, as for the sine). The base displacement
//! and velocity are states, integrated from `a0`:
//! - linear 1-DOF and rig: the same continuous models as the exact-sine plants, with the
//!   exosystem block replaced by a double integrator `x0'' = a0` (the rig: the exciter
//!   `e'' = a0`). Discretised exactly for the piecewise-linear input by the matrix
//!   exponential of the model augmented with `[a0, da0]` (`da0` the rise over one node step):
//!   `z <- Phi z + g_v v + g_0 a0_j + g_1 (a0_{j+1} - a0_j)`, `N^2 + 3N` multiply-adds per
//!   node. This is exact for the held-linear acceleration; what is left is the hold's own
//!   error against a smooth `a0`, about `(w h)^2 / 12` relative in the forcing at `w`
//!   (5e-5 at 80 Hz with `h` = 1/8 kHz; measured in the tests against RK4 at 64x the rate);
//! - nonlinear air spring: classical RK4 over each node step on `[x1, x1', i_a, x0, x0']`
//!   with the same held-linear `a0`.
//!
//! [`DEFAULT_SUBSTEPS`] nodes per sample period. The source is pulled `substeps` times per
//! period; a source built for another node rate plays back at the wrong speed, so build it
//! with [`DrivenPlant::node_rate_hz`].

use nalgebra::{SMatrix, SVector};

use crate::base_motion::AccelSource;
use crate::excitation::Excitation;
use crate::lti::expm_and_integral;
use crate::params::{in_range, BaseParams, ParamError, PlantParams};
use crate::plant::nonlinear::NonlinearPlant;
use crate::plant::{clamp_voltage, linear, rig, validate_fs, Plant, PlantOutputs};

/// Nodes per sample period: 4 puts the node rate at 8 kHz for the default 2 kHz loop, where
/// the first-order hold's error at the top of the 1-80 Hz floor band is
/// `(2 pi 80 / 8000)^2 / 12 = 3e-4` of the forcing.
pub const DEFAULT_SUBSTEPS: u32 = 4;
/// Allowed sub-steps per period.
pub const SUBSTEPS_RANGE: (u32, u32) = (1, 64);

/// An exactly discretised LTI model with a first-order-hold scalar input `u` (the base or
/// exciter acceleration) and a zero-order-hold voltage `v`, stepped at the node period.
#[derive(Clone, Debug)]
pub struct FohDiscrete<const N: usize> {
    a: SMatrix<f64, N, N>,
    b_v: SVector<f64, N>,
    b_u: SVector<f64, N>,
    phi: SMatrix<f64, N, N>,
    g_v: SVector<f64, N>,
    g_0: SVector<f64, N>,
    g_1: SVector<f64, N>,
    z: SVector<f64, N>,
}

impl<const N: usize> FohDiscrete<N> {
    /// Discretise `z' = a z + b_v v + b_u u` over a node step `h_s`, with `u` linear within a
    /// step and `v` held. Starts at rest.
    pub fn new(a: SMatrix<f64, N, N>, b_v: SVector<f64, N>, b_u: SVector<f64, N>, h_s: f64) -> Self {
        // Ramp input u(t) = u_j + d t / h over one step: with Phi = e^{A h},
        // Psi = int_0^h e^{A s} ds and Y = int_0^h Psi(s) ds,
        // z(h) = Phi z + Psi b_v v + Psi b_u u_j + (Y / h) b_u d.
        let (phi, psi) = expm_and_integral(&a, h_s);
        let upsilon = second_integral(&a, h_s) / h_s;
        Self { a, b_v, b_u, phi, g_v: psi * b_v, g_0: psi * b_u, g_1: upsilon * b_u, z: SVector::zeros() }
    }

    /// One node step from input `u0` to `u1` with `v` held.
    #[inline]
    pub fn step(&mut self, v: f64, u0: f64, u1: f64) {
        self.z = self.phi * self.z + self.g_v * v + self.g_0 * u0 + self.g_1 * (u1 - u0);
    }

    /// The state.
    pub fn state(&self) -> &SVector<f64, N> {
        &self.z
    }

    /// Continuous derivative `A z + b_v v + b_u u` at the current state.
    pub fn derivative(&self, v: f64, u: f64) -> SVector<f64, N> {
        self.a * self.z + self.b_v * v + self.b_u * u
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.z = SVector::zeros();
    }

    /// The motion now, for states laid out `[x1, x1', i_a, x0, x0', ...]` (accelerations do
    /// not depend on the voltage: it enters through the inductance), with `u` the input now.
    fn outputs(&self, u: f64) -> PlantOutputs {
        let (z, d) = (&self.z, self.derivative(0.0, u));
        PlantOutputs { x0: z[3], x0_dot: z[4], x0_ddot: d[4], x1: z[0], x1_dot: z[1], x1_ddot: d[1], current_a: z[2] }
    }
}

/// `Y(h) = int_0^h Psi(s) ds = h^2 sum_k (A h)^k / (k+2)!` (with `Psi(s) = int_0^s e^{A r} dr`),
/// by scaling and squaring as [`expm_and_integral`]: the series on a piece `r = h / 2^q`
/// with `||A r|| <= 1/2`, then `q` doublings with the exact recurrences
/// `Y(2s) = Y(s) + s Psi(s) + Phi(s) Y(s)` and `Psi(2s) = Psi(s) + Phi(s) Psi(s)`.
/// (`A` is singular here, the base integrator, so `A^-1 (Psi - h I)` is not an option.)
fn second_integral<const N: usize>(a: &SMatrix<f64, N, N>, h: f64) -> SMatrix<f64, N, N> {
    // Pieces small enough that ||A r|| <= 1/2.
    let norm = a.abs().row_sum().max() * h;
    let mut q = 0u32;
    while norm / (1u64 << q) as f64 > 0.5 && q < 60 {
        q += 1;
    }
    let r = h / (1u64 << q) as f64;
    let ar = a * r;
    let eye = SMatrix::<f64, N, N>::identity();
    // Series for one piece: Phi(r), Psi(r) = r sum (Ar)^k/(k+1)!, Y(r) = r^2 sum (Ar)^k/(k+2)!.
    let (mut phi, mut psi, mut y) = (eye, eye, eye * 0.5);
    let mut term = eye;
    for k in 1..=20usize {
        term = term * ar / (k as f64);
        phi += term;
        psi += term / ((k + 1) as f64);
        y += term / (((k + 1) * (k + 2)) as f64);
    }
    psi *= r;
    y *= r * r;
    // Doubling: Y(2s) = Y(s) + s Psi(s) + Phi(s) Y(s), Psi(2s) = Psi(s) + Phi(s) Psi(s).
    let mut s = r;
    for _ in 0..q {
        y = y + psi * s + phi * y;
        psi = psi + phi * psi;
        phi = phi * phi;
        s *= 2.0;
    }
    y
}

/// Which model a [`DrivenPlant`] integrates.
// One per plant, built once: boxing the larger variant would add a pointer chase per node.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
enum Model {
    /// 1-DOF, states `[x1, x1', i_a, x0, x0']`, `x0'' = a0`.
    Linear(FohDiscrete<5>),
    /// Rig, states `[x1, x1', i_a, x0, x0', e, e']`, `e'' = a0`.
    Rig(FohDiscrete<7>),
    /// Air spring, states `[x1, x1', i_a, x0, x0']`, RK4 per node step.
    Nonlinear { spring: NonlinearPlant, x: [f64; 5] },
}

/// A plant model whose base (the rig: whose exciter) moves with the acceleration of an
/// [`AccelSource`], pulled `substeps` times per sample period.
#[derive(Clone, Debug)]
pub struct DrivenPlant<S: AccelSource> {
    model: Model,
    source: S,
    substeps: u32,
    period_s: f64,
    voltage_limit_v: f64,
    /// Acceleration at the current node (the start of the next step).
    a_now: f64,
    steps: u64,
}

/// The 1-DOF model with its base states, discretised at `substeps` nodes per period.
fn linear_model(p: &PlantParams, fs: f64, substeps: u32) -> Result<FohDiscrete<5>, ParamError> {
    let (mut a, b) = linear::base_augmented(p)?;
    a[(3, 4)] = 1.0; // x0' is the derivative of x0; x0'' = a0 enters through b_u.
    let mut bu = SVector::<f64, 5>::zeros();
    bu[4] = 1.0;
    Ok(FohDiscrete::new(a, b, bu, 1.0 / (fs * substeps as f64)))
}

fn validate_substeps(substeps: u32) -> Result<u32, ParamError> {
    in_range("substeps", substeps as f64, SUBSTEPS_RANGE.0 as f64, SUBSTEPS_RANGE.1 as f64, "an integer in [1, 64]")?;
    Ok(substeps)
}

impl<S: AccelSource> DrivenPlant<S> {
    fn build(model: Model, source: S, fs_hz: f64, substeps: u32, voltage_limit_v: f64) -> Self {
        let mut s = Self { model, source, substeps, period_s: 1.0 / fs_hz, voltage_limit_v, a_now: 0.0, steps: 0 };
        s.reset();
        s
    }

    /// The linear 1-DOF model driven at its base.
    pub fn linear(p: &PlantParams, fs_hz: f64, substeps: u32, source: S) -> Result<Self, ParamError> {
        let fs = validate_fs(fs_hz)?;
        let n = validate_substeps(substeps)?;
        let m = linear_model(p, fs, n)?;
        Ok(Self::build(Model::Linear(m), source, fs, n, p.voltage_limit_v))
    }

    /// The 2-DOF rig driven at its exciter (the lower end of the base springs).
    pub fn rig(p: &PlantParams, base: &BaseParams, fs_hz: f64, substeps: u32, source: S) -> Result<Self, ParamError> {
        let fs = validate_fs(fs_hz)?;
        let n = validate_substeps(substeps)?;
        let (mut a, b) = rig::exciter_augmented(p, base)?;
        a[(5, 6)] = 1.0;
        let mut bu = SVector::<f64, 7>::zeros();
        bu[6] = 1.0;
        let m = FohDiscrete::new(a, b, bu, 1.0 / (fs * n as f64));
        Ok(Self::build(Model::Rig(m), source, fs, n, p.voltage_limit_v))
    }

    /// The nonlinear air-spring model driven at its base.
    pub fn nonlinear(p: &PlantParams, fs_hz: f64, substeps: u32, source: S) -> Result<Self, ParamError> {
        let fs = validate_fs(fs_hz)?;
        let n = validate_substeps(substeps)?;
        let spring = NonlinearPlant::new(p, fs, Excitation::NONE)?;
        Ok(Self::build(Model::Nonlinear { spring, x: [0.0; 5] }, source, fs, n, p.voltage_limit_v))
    }

    /// Change the linear 1-DOF model's parameters from the next node on, keeping its motion
    /// (positions, velocities, current): a payload put on or taken off mid-run. The other
    /// models are refused.
    pub fn change_linear_params(&mut self, p: &PlantParams) -> Result<(), ParamError> {
        let Model::Linear(old) = &self.model else {
            return Err(ParamError { field: "model", value: f64::NAN, allowed: "the linear 1-DOF model" });
        };
        let mut m = linear_model(p, 1.0 / self.period_s, self.substeps)?;
        m.z = *old.state();
        self.model = Model::Linear(m);
        self.voltage_limit_v = p.voltage_limit_v;
        Ok(())
    }

    /// The node rate the source must be built for, Hz (`substeps x fs`).
    pub fn node_rate_hz(&self) -> f64 {
        self.substeps as f64 / self.period_s
    }

    /// The source.
    pub fn source(&self) -> &S {
        &self.source
    }

    /// Sample periods the source lasts, for a finite source (its nodes / substeps, rounded
    /// down: the last partial period is not run).
    pub fn len_periods(&self) -> Option<u64> {
        self.source.len_nodes().map(|n| n.saturating_sub(1) / self.substeps as u64)
    }
}

/// `[x1, x1', i_a, x0, x0']` derivative of the air-spring model with base acceleration `a0`.
fn nonlinear_deriv(sp: &NonlinearPlant, p: &PlantParams, x: &[f64; 5], v: f64, a0: f64) -> [f64; 5] {
    let f = sp.spring_force_n(x[0] - x[3], x[1] - x[4]);
    [x[1], (-f + p.force_constant_n_per_a * x[2]) / p.mass_kg, (v - p.resistance_ohm * x[2]) / p.inductance_h, x[4], a0]
}

fn axpy5(x: &[f64; 5], h: f64, k: &[f64; 5]) -> [f64; 5] {
    core::array::from_fn(|i| x[i] + h * k[i])
}

impl<S: AccelSource> Plant for DrivenPlant<S> {
    fn step(&mut self, v_volts: f64) {
        let v = clamp_voltage(v_volts, self.voltage_limit_v);
        let h = self.period_s / self.substeps as f64;
        for _ in 0..self.substeps {
            let a1 = finite_or_zero(self.source.next_accel_mps2());
            let a0 = self.a_now;
            match &mut self.model {
                Model::Linear(m) => m.step(v, a0, a1),
                Model::Rig(m) => m.step(v, a0, a1),
                Model::Nonlinear { spring, x } => {
                    let p = *spring.params();
                    let am = 0.5 * (a0 + a1);
                    let k1 = nonlinear_deriv(spring, &p, x, v, a0);
                    let k2 = nonlinear_deriv(spring, &p, &axpy5(x, 0.5 * h, &k1), v, am);
                    let k3 = nonlinear_deriv(spring, &p, &axpy5(x, 0.5 * h, &k2), v, am);
                    let k4 = nonlinear_deriv(spring, &p, &axpy5(x, h, &k3), v, a1);
                    for j in 0..5 {
                        x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
                    }
                }
            }
            self.a_now = a1;
        }
        self.steps += 1;
    }

    fn outputs(&self) -> PlantOutputs {
        let a = self.a_now;
        match &self.model {
            Model::Linear(m) => m.outputs(a),
            Model::Rig(m) => m.outputs(a),
            Model::Nonlinear { spring, x } => {
                let d = nonlinear_deriv(spring, spring.params(), x, 0.0, a);
                PlantOutputs {
                    x0: x[3],
                    x0_dot: x[4],
                    x0_ddot: a,
                    x1: x[0],
                    x1_dot: x[1],
                    x1_ddot: d[1],
                    current_a: x[2],
                }
            }
        }
    }

    fn excitation(&self) -> Excitation {
        Excitation::NONE
    }

    fn base_kind(&self) -> &'static str {
        self.source.kind()
    }

    fn time_s(&self) -> f64 {
        self.steps as f64 * self.period_s
    }

    fn sample_period_s(&self) -> f64 {
        self.period_s
    }

    fn reset(&mut self) {
        match &mut self.model {
            Model::Linear(m) => m.reset(),
            Model::Rig(m) => m.reset(),
            Model::Nonlinear { x, .. } => *x = [0.0; 5],
        }
        self.source.reset();
        self.a_now = finite_or_zero(self.source.next_accel_mps2());
        self.steps = 0;
    }
}

/// A non-finite acceleration from a source is taken as 0 (the plant state stays finite).
#[inline]
fn finite_or_zero(a: f64) -> f64 {
    if a.is_finite() {
        a
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::linear::LinearPlant;
    use crate::plant::SinePlant;

    /// A sum of sines with analytic acceleration, sampled at any node rate.
    struct Tones {
        tones: [(f64, f64, f64); 3], // (Hz, m/s^2 amplitude, phase)
        rate_hz: f64,
        j: u64,
    }

    impl Tones {
        fn new(rate_hz: f64) -> Self {
            Self { tones: [(1.7, 0.2, 0.3), (9.3, 0.5, 1.1), (61.0, 0.3, -0.7)], rate_hz, j: 0 }
        }
        fn at(&self, t: f64) -> f64 {
            self.tones.iter().map(|&(f, a, ph)| a * libm::sin(2.0 * core::f64::consts::PI * f * t + ph)).sum()
        }
    }

    impl AccelSource for Tones {
        fn next_accel_mps2(&mut self) -> f64 {
            let a = self.at(self.j as f64 / self.rate_hz);
            self.j += 1;
            a
        }
        fn reset(&mut self) {
            self.j = 0;
        }
        fn kind(&self) -> &'static str {
            "test tones"
        }
    }

    /// Run `n` periods with a slow voltage pattern of amplitude `v_amp`; return
    /// (x1'', relative displacement y) per period.
    fn run<S: AccelSource>(p: &mut DrivenPlant<S>, n: usize, v_amp: f64) -> std::vec::Vec<[f64; 2]> {
        (0..n)
            .map(|k| {
                let v = v_amp * libm::sin(k as f64 * 0.01);
                p.step(v);
                let o = p.outputs();
                [o.x1_ddot, o.x1 - o.x0]
            })
            .collect()
    }

    fn rms_rel_err(a: &[[f64; 2]], b: &[[f64; 2]], col: usize) -> f64 {
        let (mut e, mut s) = (0.0, 0.0);
        for (x, y) in a.iter().zip(b) {
            e += (x[col] - y[col]) * (x[col] - y[col]);
            s += y[col] * y[col];
        }
        libm::sqrt(e / s)
    }

    #[test]
    fn first_order_hold_converges_to_a_fine_reference() {
        // Reference: the same model with 64 nodes per period (h = 1/128 kHz), where the
        // hold's error is (64/4)^2 = 256x smaller than at the default 4 nodes.
        let p = PlantParams::REFERENCE;
        let fs = 2000.0;
        let n = 4000; // 2 s
        let fine = run(&mut DrivenPlant::linear(&p, fs, 64, Tones::new(fs * 64.0)).unwrap(), n, 3.0);
        let mut errs = [0.0; 3];
        for (i, s) in [1u32, 4, 16].into_iter().enumerate() {
            let coarse = run(&mut DrivenPlant::linear(&p, fs, s, Tones::new(fs * s as f64)).unwrap(), n, 3.0);
            errs[i] = rms_rel_err(&coarse, &fine, 0);
        }
        std::println!("FOH rms relative error of x1'' at 1/4/16 nodes per period: {errs:?}");
        // The hold's error on the forcing is largest for the 61 Hz tone, (w h)^2/12 = 2e-4 at
        // 4 nodes per period; at the mass that tone is isolated ~100x below the 1.7 and 9.3 Hz
        // ones, so x1'' is bounded at 5e-5 (measured 5.5e-6).
        assert!(errs[1] < 5e-5, "{errs:?}");
        // Second order: 4x finer nodes, ~16x smaller error (allow 10x for the reference's own).
        assert!(errs[0] / errs[1] > 10.0 && errs[1] / errs[2] > 10.0, "{errs:?}");
    }

    #[test]
    fn nonlinear_driven_agrees_with_linear_for_small_motion_and_rk4_reference() {
        let p = PlantParams::REFERENCE;
        let fs = 2000.0;
        let scaled = |r| {
            let mut t = Tones::new(r);
            for x in &mut t.tones {
                x.1 *= 0.01; // ~0.1 mm-class motion: the air spring is linear there
            }
            t
        };
        // 0.03 V on the coil: about 3 um of static stroke, as small as the base motion.
        let lin = run(&mut DrivenPlant::linear(&p, fs, 4, scaled(8000.0)).unwrap(), 4000, 0.03);
        let nl = run(&mut DrivenPlant::nonlinear(&p, fs, 4, scaled(8000.0)).unwrap(), 4000, 0.03);
        let e = rms_rel_err(&nl, &lin, 1);
        // The linearised spring differs by the second-order term of eq. (6), about
        // (m + 1) / 2 * A y / V_R ~ 2e-4 relative at these strokes, plus RK4 against the
        // exact discretisation: 0.5 % is the bound the sine models meet too.
        assert!(e < 5e-3, "{e}");
        // At 100x the voltage (0.3 mm of stroke) the spring's curvature shows (percent level).
        let lin = run(&mut DrivenPlant::linear(&p, fs, 4, scaled(8000.0)).unwrap(), 4000, 3.0);
        let nl = run(&mut DrivenPlant::nonlinear(&p, fs, 4, scaled(8000.0)).unwrap(), 4000, 3.0);
        assert!(rms_rel_err(&nl, &lin, 1) > 5e-3);
    }

    #[test]
    fn a_zero_source_is_the_sine_plant_at_rest_and_nonfinite_input_is_zero() {
        struct Bad;
        impl AccelSource for Bad {
            fn next_accel_mps2(&mut self) -> f64 {
                f64::NAN
            }
            fn reset(&mut self) {}
            fn kind(&self) -> &'static str {
                "nan"
            }
        }
        let p = PlantParams::REFERENCE;
        let mut d = DrivenPlant::linear(&p, 2000.0, 4, Bad).unwrap();
        let mut s = LinearPlant::new(&p, 2000.0, Excitation::NONE).unwrap();
        s.set_excitation(Excitation::NONE);
        for _ in 0..200 {
            d.step(5.0);
            s.step(5.0);
        }
        let (a, b) = (d.outputs(), s.outputs());
        assert!(a.x1.is_finite() && (a.x1 - b.x1).abs() < 1e-9 * b.x1.abs().max(1e-9), "{a:?} vs {b:?}");
        assert_eq!(a.x0, 0.0);
    }

    #[test]
    fn rig_exciter_motion_reaches_the_base_through_its_springs() {
        // A slow exciter tone far below the base suspension's 3 Hz: the base follows the
        // exciter (|x0''/e''| -> 1) and the isolator follows the base.
        struct Slow(u64);
        impl AccelSource for Slow {
            fn next_accel_mps2(&mut self) -> f64 {
                let t = self.0 as f64 / 8000.0;
                self.0 += 1;
                0.1 * libm::sin(2.0 * core::f64::consts::PI * 0.3 * t)
            }
            fn reset(&mut self) {
                self.0 = 0;
            }
            fn kind(&self) -> &'static str {
                "slow"
            }
        }
        let p = PlantParams::REFERENCE;
        let mut r = DrivenPlant::rig(&p, &BaseParams::REFERENCE, 2000.0, 4, Slow(0)).unwrap();
        let (mut peak_b, mut peak_e) = (0.0f64, 0.0f64);
        for k in 0..40_000 {
            r.step(0.0);
            if k > 20_000 {
                peak_b = peak_b.max(r.outputs().x0_ddot.abs());
                peak_e = peak_e.max(r.a_now.abs());
            }
        }
        // Far below resonance the isolator rides on the base as a rigid mass: the base
        // springs carry Mb + M, resonance f_b sqrt(Mb / (Mb + M)) = 1.79 Hz, and the base
        // moves 1 / (1 - (0.3 / 1.79)^2) = 1.029x the exciter. Within 0.5 % (damping and
        // the isolator's own 5.6 Hz mode shift it by less).
        let b = BaseParams::REFERENCE;
        let f_eff = b.natural_frequency_hz * libm::sqrt(b.mass_kg / (b.mass_kg + p.mass_kg));
        let expect = 1.0 / (1.0 - (0.3 / f_eff) * (0.3 / f_eff));
        assert!((peak_b / peak_e / expect - 1.0).abs() < 5e-3, "{peak_b} vs {peak_e}, expected ratio {expect}");
    }
}
