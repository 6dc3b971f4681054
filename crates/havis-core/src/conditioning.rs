//! Digital signal conditioning: accelerations -> the 7 state signals of the controllers.
//!
//! # Design
//! The paper derived displacement, velocity and jerk from the accelerometers with analog
//! integrators and differentiators; here they are first-order digital sections (`f32`,
//! bilinear transform, transposed direct form II, one state each), run once per sample:
//! - velocity     = HP(a) then leaky integral:  `H_v(s) = s / (s + wc)^2` (ideal `1/s`);
//! - displacement = HP(H_v a) then leaky integral: `H_x(s) = s^2 / (s + wc)^4` (ideal `1/s^2`);
//! - jerk (mass only) = band-limited derivative: `H_j(s) = s wd / (s + wd)` (ideal `s`).
//!
//! Each integrator is high-passed as well as leaky, so a constant accelerometer offset gives
//! zero velocity and displacement (no drift, no DC the base gain Kpb = 10 285 V/m would
//! amplify) instead of `offset / wc^2`.
//!
//! Corner choices (defaults of [`ConditionerConfig::REFERENCE`]):
//! - `wc = 2 pi * 0.05 Hz`, a decade below the 0.5 Hz bottom of the sweep: at 0.5 Hz the
//!   velocity is 1 % low and leads by 11.4 deg, the displacement 2 % low and leads by
//!   22.8 deg; at 1 Hz 0.25 %/5.7 deg and 0.5 %/11.4 deg; at 10 Hz 0.01 %/0.6 deg; at 50 Hz
//!   the bilinear map's frequency warping dominates (0.2 % low per integration). The
//!   filters settle with a time constant of 1/wc = 3.2 s. A lower corner trades settling
//!   time and low-frequency noise (displacement noise grows as wc^-3/2) for accuracy.
//! - `wd = 2 pi * 200 Hz`, four times the 50 Hz top of the sweep and a fifth of the 1 kHz
//!   Nyquist frequency at 2 kHz: at 50 Hz the jerk is 2.8 % low and lags 14 deg; the noise
//!   gain of the differentiator is capped at wd = 1257 1/s.
//!
//! Every section has its own frequency-response function, evaluated in `f64` from the
//! very `f32` coefficients the filter runs with, so analysis and simulation agree exactly.

use core::f64::consts::PI;

use crate::params::{in_range, ParamError};
use crate::Complex;

/// Number of state signals fed to the controllers.
pub const SIGNALS: usize = 7;

/// Index of each signal in the 7-vector `[x0, x0', x0'', x1, x1', x1'', x1''']`.
pub mod idx {
    /// Base displacement, m.
    pub const X0: usize = 0;
    /// Base velocity, m/s.
    pub const X0_DOT: usize = 1;
    /// Base acceleration, m/s^2.
    pub const X0_DDOT: usize = 2;
    /// Mass displacement, m.
    pub const X1: usize = 3;
    /// Mass velocity, m/s.
    pub const X1_DOT: usize = 4;
    /// Mass acceleration, m/s^2.
    pub const X1_DDOT: usize = 5;
    /// Mass jerk, m/s^3.
    pub const X1_DDDOT: usize = 6;
}

/// Names of the 7 signals, in order (also the MCAP and Python field names).
pub const SIGNAL_NAMES: [&str; SIGNALS] = ["x0", "x0_dot", "x0_ddot", "x1", "x1_dot", "x1_ddot", "x1_dddot"];

/// A first-order section `H(z) = (b0 + b1 z^-1) / (1 + a1 z^-1)`, transposed direct form II.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Section {
    /// Feed-forward coefficient of `z^0`.
    pub b0: f32,
    /// Feed-forward coefficient of `z^-1`.
    pub b1: f32,
    /// Feedback coefficient of `z^-1`.
    pub a1: f32,
}

impl Section {
    /// Leaky integrator `1 / (s + wc)` by the bilinear transform at period `t`.
    pub fn leaky_integrator(wc: f64, t: f64) -> Self {
        let d = 2.0 + wc * t;
        Self { b0: (t / d) as f32, b1: (t / d) as f32, a1: (-(2.0 - wc * t) / d) as f32 }
    }

    /// High-pass `s / (s + wc)` by the bilinear transform.
    pub fn high_pass(wc: f64, t: f64) -> Self {
        let d = 2.0 + wc * t;
        Self { b0: (2.0 / d) as f32, b1: (-2.0 / d) as f32, a1: (-(2.0 - wc * t) / d) as f32 }
    }

    /// Band-limited differentiator `s wd / (s + wd)` by the bilinear transform.
    pub fn differentiator(wd: f64, t: f64) -> Self {
        let d = 2.0 + wd * t;
        Self { b0: (2.0 * wd / d) as f32, b1: (-2.0 * wd / d) as f32, a1: (-(2.0 - wd * t) / d) as f32 }
    }

    /// One sample: `y = b0 x + s; s <- b1 x - a1 y`.
    #[inline]
    pub fn step(&self, state: &mut f32, x: f32) -> f32 {
        let y = self.b0 * x + *state;
        *state = self.b1 * x - self.a1 * y;
        y
    }

    /// `H(e^{j w T})` at `freq_hz` for sampling rate `fs_hz`, from the `f32` coefficients.
    pub fn response(&self, freq_hz: f64, fs_hz: f64) -> Complex<f64> {
        let th = 2.0 * PI * freq_hz / fs_hz;
        let zi = Complex::new(libm::cos(th), -libm::sin(th)); // z^-1
        let num = Complex::new(self.b0 as f64, 0.0) + zi * self.b1 as f64;
        let den = Complex::new(1.0, 0.0) + zi * self.a1 as f64;
        num / den
    }
}

/// Conditioning configuration: sampling rate and corner frequencies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConditionerConfig {
    /// Sampling rate, Hz.
    pub fs_hz: f64,
    /// Corner `wc / 2 pi` of the high-passed leaky integrators, Hz.
    pub integrator_corner_hz: f64,
    /// Bandwidth `wd / 2 pi` of the jerk differentiator, Hz.
    pub jerk_bandwidth_hz: f64,
}

impl ConditionerConfig {
    /// 2 kHz, 0.05 Hz integrator corners, 200 Hz jerk bandwidth (see the module doc).
    pub const REFERENCE: Self = Self { fs_hz: 2000.0, integrator_corner_hz: 0.05, jerk_bandwidth_hz: 200.0 };

    /// The reference corners at another sampling rate.
    pub fn at_rate(fs_hz: f64) -> Self {
        Self { fs_hz, ..Self::REFERENCE }
    }

    /// Check ranges: fs in [100, 100000] Hz, corner in [0.001, 5] Hz, jerk bandwidth in
    /// [10 Hz, 0.45 fs] (below Nyquist, where the bilinear map is still well away from z=-1).
    pub fn validate(&self) -> Result<(), ParamError> {
        in_range("fs_hz", self.fs_hz, 100.0, 100_000.0, "in [100, 100000] Hz")?;
        in_range("integrator_corner_hz", self.integrator_corner_hz, 0.001, 5.0, "in [0.001, 5] Hz")?;
        in_range("jerk_bandwidth_hz", self.jerk_bandwidth_hz, 10.0, 0.45 * self.fs_hz, "in [10 Hz, 0.45 fs]")?;
        Ok(())
    }

    /// Build the filter coefficients (validated).
    pub fn coefficients(&self) -> Result<ConditionerCoeffs, ParamError> {
        self.validate()?;
        let t = 1.0 / self.fs_hz;
        let wc = 2.0 * PI * self.integrator_corner_hz;
        let wd = 2.0 * PI * self.jerk_bandwidth_hz;
        Ok(ConditionerCoeffs {
            high_pass: Section::high_pass(wc, t),
            integrator: Section::leaky_integrator(wc, t),
            differentiator: Section::differentiator(wd, t),
            fs_hz: self.fs_hz,
        })
    }
}

impl Default for ConditionerConfig {
    fn default() -> Self {
        Self::REFERENCE
    }
}

/// The coefficients the conditioner runs with, and their frequency responses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConditionerCoeffs {
    /// High-pass before each integrator.
    pub high_pass: Section,
    /// Leaky integrator.
    pub integrator: Section,
    /// Jerk differentiator.
    pub differentiator: Section,
    /// Sampling rate, Hz.
    pub fs_hz: f64,
}

impl ConditionerCoeffs {
    /// Acceleration -> velocity, `H_v(e^{jwT})`.
    pub fn velocity_response(&self, f_hz: f64) -> Complex<f64> {
        self.high_pass.response(f_hz, self.fs_hz) * self.integrator.response(f_hz, self.fs_hz)
    }

    /// Acceleration -> displacement, `H_x = H_v^2`.
    pub fn displacement_response(&self, f_hz: f64) -> Complex<f64> {
        let v = self.velocity_response(f_hz);
        v * v
    }

    /// The integrators' corner `wc`, rad/s, recovered from the `f32` leaky-integrator
    /// section (the bilinear map's `a1 = -(2 - wc T) / (2 + wc T)` inverted).
    pub fn integrator_corner_rad_s(&self) -> f64 {
        let a1 = self.integrator.a1 as f64;
        2.0 * (1.0 + a1) / (1.0 - a1) * self.fs_hz
    }

    /// Acceleration -> jerk, `H_j`.
    pub fn jerk_response(&self, f_hz: f64) -> Complex<f64> {
        self.differentiator.response(f_hz, self.fs_hz)
    }
}

/// Integrator chain state of one accelerometer channel: acceleration in, `(displacement,
/// velocity)` out through `H_x` and `H_v`. The conditioner runs one per accelerometer;
/// adaptive controllers run one more on a filtered copy of the base acceleration.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Chain {
    hp_v: f32,
    int_v: f32,
    hp_x: f32,
    int_x: f32,
}

impl Chain {
    /// One sample: `(x, v)` from the acceleration `a` with the coefficients `c`.
    #[inline]
    pub fn step(&mut self, c: &ConditionerCoeffs, a: f32) -> (f32, f32) {
        let v = c.integrator.step(&mut self.int_v, c.high_pass.step(&mut self.hp_v, a));
        let x = c.integrator.step(&mut self.int_x, c.high_pass.step(&mut self.hp_x, v));
        (x, v)
    }
}

/// The conditioner: two accelerations in, the 7 state signals out, once per sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conditioner {
    coeffs: ConditionerCoeffs,
    base: Chain,
    mass: Chain,
    jerk: f32,
}

impl Conditioner {
    /// A conditioner at rest.
    pub fn new(coeffs: ConditionerCoeffs) -> Self {
        Self { coeffs, base: Chain::default(), mass: Chain::default(), jerk: 0.0 }
    }

    /// The coefficients in use.
    pub fn coeffs(&self) -> &ConditionerCoeffs {
        &self.coeffs
    }

    /// One sample: `[x0, x0', x0'', x1, x1', x1'', x1''']` from the accelerations, SI units.
    #[inline]
    pub fn step(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> [f32; SIGNALS] {
        let c = &self.coeffs;
        let (x0, v0) = self.base.step(c, acc_base_mps2);
        let (x1, v1) = self.mass.step(c, acc_mass_mps2);
        let j1 = c.differentiator.step(&mut self.jerk, acc_mass_mps2);
        [x0, v0, acc_base_mps2, x1, v1, acc_mass_mps2, j1]
    }

    /// Clear every filter state.
    pub fn reset(&mut self) {
        *self = Self::new(self.coeffs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mag_phase(z: Complex<f64>) -> (f64, f64) {
        (libm::hypot(z.re, z.im), libm::atan2(z.im, z.re))
    }

    /// Run a unit sine through a section, lock in on the output after settling.
    fn measured(sec: &Section, f: f64, fs: f64) -> Complex<f64> {
        let mut s = 0.0f32;
        let n_settle = (40.0 * fs) as usize; // 40 s >> 1/wc = 3.2 s at 0.05 Hz
        let periods = (f * 4.0).round().max(1.0); // whole periods in ~4 s
        let n = (periods * fs / f).round() as usize;
        let mut acc = Complex::new(0.0, 0.0);
        for k in 0..n_settle + n {
            let th = 2.0 * PI * f * k as f64 / fs;
            let y = sec.step(&mut s, libm::sin(th) as f32) as f64;
            if k >= n_settle {
                acc += Complex::new(libm::sin(th), libm::cos(th)) * y; // y * e^{j(th - pi/2)}...
            }
        }
        // x = sin(th) = Im e^{j th}; y = |H| sin(th + p). sum y * (sin th + j cos th) = n/2 |H| (cos p + j sin p)
        acc * (2.0 / n as f64)
    }

    #[test]
    fn sections_match_their_frequency_response() {
        let c = ConditionerConfig::REFERENCE.coefficients().unwrap();
        for sec in [c.high_pass, c.integrator, c.differentiator] {
            for f in [0.5, 1.0, 10.0, 50.0] {
                let h = sec.response(f, 2000.0);
                let m = measured(&sec, f, 2000.0);
                let (hm, hp) = mag_phase(h);
                let (mm, mp) = mag_phase(m);
                // f32 state and inputs: relative gain error within 1e-4, phase within 1e-4 rad.
                assert!((mm / hm - 1.0).abs() < 1e-4, "{sec:?} at {f} Hz: {mm} vs {hm}");
                assert!((mp - hp).abs() < 1e-4, "{sec:?} at {f} Hz: {mp} vs {hp}");
            }
        }
    }

    #[test]
    fn error_against_ideal_operators() {
        let c = ConditionerConfig::REFERENCE.coefficients().unwrap();
        for f in [0.5, 1.0, 10.0, 50.0] {
            let w = 2.0 * PI * f;
            let jw = Complex::new(0.0, w);
            let ev = c.velocity_response(f) * jw; // ideal: 1
            let ex = c.displacement_response(f) * jw * jw; // ideal: 1
            let ej = c.jerk_response(f) / jw; // ideal: 1
            let (vm, vp) = mag_phase(ev);
            let (xm, xp) = mag_phase(ex);
            let (jm, jp) = mag_phase(ej);
            std::println!(
                "{f:5.1} Hz: velocity {:+.3} % {:+.2} deg | displacement {:+.3} % {:+.2} deg | jerk {:+.3} % {:+.2} deg",
                (vm - 1.0) * 100.0, vp.to_degrees(), (xm - 1.0) * 100.0, xp.to_degrees(), (jm - 1.0) * 100.0, jp.to_degrees()
            );
            // Closed forms of the bilinear-mapped prototypes: s -> j W with the warped
            // frequency W = (2/T) tan(w T/2), so 1/s is off by w/W and s by W/w. Tolerance 2e-4:
            // the f32 rounding of the coefficients (pole 1 - 1.6e-4 held to 6e-8).
            let t = 1.0 / 2000.0;
            let ww = 2.0 / t * libm::tan(w * t / 2.0);
            let r = 2.0 * PI * 0.05 / ww;
            let v_expect = (w / ww) / (1.0 + r * r);
            assert!((vm - v_expect).abs() < 2e-4, "velocity gain at {f} Hz: {vm} vs {v_expect}");
            assert!((vp - 2.0 * libm::atan(r)).abs() < 2e-4, "velocity phase at {f} Hz");
            assert!((xm - v_expect * v_expect).abs() < 4e-4, "displacement gain at {f} Hz");
            assert!((xp - 4.0 * libm::atan(r)).abs() < 4e-4, "displacement phase at {f} Hz");
            let rd = ww / (2.0 * PI * 200.0);
            let j_expect = (ww / w) / libm::sqrt(1.0 + rd * rd);
            assert!((jm - j_expect).abs() < 2e-4, "jerk gain at {f} Hz: {jm} vs {j_expect}");
            assert!((jp + libm::atan(rd)).abs() < 2e-4, "jerk phase at {f} Hz: {jp}");
        }
    }

    #[test]
    fn offsets_do_not_drift() {
        let c = ConditionerConfig::REFERENCE.coefficients().unwrap();
        let mut k = Conditioner::new(c);
        let mut out = [0.0; SIGNALS];
        for _ in 0..(120.0 * 2000.0) as usize {
            out = k.step(0.01, -0.01); // 1 mg offsets for 120 s
        }
        // A plain double integrator would be at 0.5 * 0.01 * 120^2 = 72 m.
        assert!(out[idx::X0].abs() < 1e-4 && out[idx::X1].abs() < 1e-4, "{out:?}");
        assert!(out[idx::X0_DOT].abs() < 1e-4, "{out:?}");
    }

    #[test]
    fn config_errors_name_the_field() {
        let mut c = ConditionerConfig::REFERENCE;
        c.integrator_corner_hz = 0.0;
        assert_eq!(c.validate().unwrap_err().field, "integrator_corner_hz");
        let mut c = ConditionerConfig::REFERENCE;
        c.jerk_bandwidth_hz = 1500.0;
        assert_eq!(c.validate().unwrap_err().field, "jerk_bandwidth_hz");
    }
}
