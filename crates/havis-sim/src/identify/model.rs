//! The paper's 1-DOF model as the two frequency responses a record measures, in the
//! parameters a record determines.
//!
//! # Design
//! `(L s + R)(M s^2 + C0 s + K) x1 = (L s + R)(C0 s + K) x0 + KE v` gives, for the payload
//! acceleration,
//! - coil path `KE s^2 / ((L s + R)(M s^2 + C0 s + K)) = alpha s^2 / ((1 + tau s)(s^2 + c s + k))`,
//! - base path `(C0 s + K) / (M s^2 + C0 s + K) = (c s + k) / (s^2 + c s + k)`,
//! - and, when the coil current is recorded, `1 / (L s + R) = (1 / R) / (1 + tau s)`,
//!
//! with `k = K / M`, `c = C0 / M`, `alpha = KE / (M R)`, `tau = L / R`: these four (five
//! with the current: `R` itself) are what the record determines, so they are what the fit
//! adjusts ([`Theta`]); the physical parameters follow from them and the known ones
//! ([`super::fit`]).
//!
//! **Counter-EMF** (an option of the fit): a real coil moving in its field puts `KE y'` back
//! into its own circuit, `L i' + R i = v - KE y'`, so that
//! `[(L s + R)(M s^2 + C0 s + K) + KE^2 s] x1 = [(L s + R)(C0 s + K) + KE^2 s] x0 + KE v`:
//! with `e = KE^2 / (M R)` every path's denominator is `(1 + tau s)(s^2 + c s + k) + e s`, the
//! base path's numerator `(1 + tau s)(c s + k) + e s` and the current's `(s^2 + c s + k) / R`.
//! Below `1 / tau` (80 Hz here) the term is a damping `KE^2 / R` (224 N s/m on the reference
//! coil, a third of `C0`); above, it falls away, which is what tells it from `C0`. `e = 0` is
//! the paper's model.
//!
//! **Sampling.** How the recorded voltage relates to the coil ([`VoltageTiming`]):
//! `command` is what havis records (the command computed at `t_k`, latched by the DAC and
//! applied from `t_k+1` over one period, docs/conventions.md and `havis_core::sim`), `held`
//! the voltage applied over `[t_k, t_k+1)`, `sampled` a voltage measured continuously and
//! sampled (no hold). For the first two the coil path is the exact zero-order-hold
//! equivalent `C (z I - Phi)^-1 Gamma` of the state model `[x1, x1', R i]` (matrix
//! exponential, `havis_core::lti`), times `z^-1` for `command`; for `sampled` it is the
//! continuous response at `j w`. Leaving the hold and the delay out would bias the fit:
//! they are 1.5 samples of phase, 0.47 rad at 100 Hz at 2 kHz.
//!
//! **The base path** is driven by a random floor, whose Welch estimate is the true response
//! smoothed by the window's kernel `|W(nu)|^2` ([`HannKernel`]): `E[S_xy] = |W|^2 * (H S_xx)`
//! exactly for a stationary input, so with `S_xx` flat over the kernel (4 bins) the expected
//! H1 is `|W|^2 * H`. At the reference resonance (half-power width 1.4 Hz) and 0.12 Hz bins
//! that is a 1 % bias at the peak, larger than the estimate's scatter: the model is passed
//! through the same kernel. The coil path needs no kernel: its multisine lines sit on bins.

use std::f64::consts::PI;

use havis_core::lti::expm_and_integral;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use realfft::num_complex::Complex;

/// How the recorded coil voltage relates to the voltage on the coil.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VoltageTiming {
    /// The command at `t_k`, applied (held) from `t_k+1`: what havis records.
    Command,
    /// The voltage held over `[t_k, t_k+1)`.
    Held,
    /// A continuously measured voltage, sampled.
    Sampled,
}

impl VoltageTiming {
    /// The name on the command line.
    pub fn as_str(&self) -> &'static str {
        match self {
            VoltageTiming::Command => "command",
            VoltageTiming::Held => "held",
            VoltageTiming::Sampled => "sampled",
        }
    }

    /// From the command-line name.
    pub fn from_name(s: &str) -> Option<Self> {
        [VoltageTiming::Command, VoltageTiming::Held, VoltageTiming::Sampled].into_iter().find(|v| v.as_str() == s)
    }

    /// Delay of the hold and latch at low frequency, samples (used for starting values).
    pub fn delay_samples(&self) -> f64 {
        match self {
            VoltageTiming::Command => 1.5,
            VoltageTiming::Held => 0.5,
            VoltageTiming::Sampled => 0.0,
        }
    }
}

/// The parameters a record determines (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Theta {
    /// `K / M`, s^-2.
    pub k: f64,
    /// `C0 / M`, s^-1.
    pub c: f64,
    /// `KE / (M R)`, m s^-2 / V per unit of `s^2 / (s^2 + c s + k)`.
    pub alpha: f64,
    /// `L / R`, s.
    pub tau: f64,
    /// `R`, ohm (only with the coil current recorded).
    pub r: Option<f64>,
    /// `KE^2 / (M R)`, s^-1: the counter-EMF's damping per mass (0: none, the paper's model).
    pub e: f64,
}

impl Theta {
    /// The denominator `(1 + tau s)(s^2 + c s + k) + e s` at `s`.
    fn denominator(&self, s: Complex<f64>) -> Complex<f64> {
        (s * self.tau + 1.0) * (s * s + s * self.c + self.k) + s * self.e
    }
}

/// The window kernel `|W(nu)|^2` of the periodic Hann window, sampled on a fine grid of
/// `nu` (bins) and normalised to sum 1.
#[derive(Clone, Debug)]
pub struct HannKernel {
    /// Offsets in bins.
    pub nu: Vec<f64>,
    /// Weights (sum 1).
    pub w: Vec<f64>,
}

impl HannKernel {
    /// Half-width of the sampled kernel, bins: outside +/-4 bins `|W|^2` is below 2e-6 of its
    /// peak (side lobes fall as `nu^-6`).
    pub const HALF_WIDTH_BINS: f64 = 4.0;
    /// Grid points per bin: 8 integrate a response varying over a bin to ~1e-4.
    pub const PER_BIN: usize = 8;

    /// The large-`N` kernel `(0.5 sinc nu + 0.25 sinc (nu - 1) + 0.25 sinc (nu + 1))^2`.
    pub fn new() -> Self {
        let sinc = |x: f64| if x.abs() < 1e-12 { 1.0 } else { (PI * x).sin() / (PI * x) };
        let n = (2.0 * Self::HALF_WIDTH_BINS) as usize * Self::PER_BIN;
        let nu: Vec<f64> = (0..=n).map(|i| -Self::HALF_WIDTH_BINS + i as f64 / Self::PER_BIN as f64).collect();
        let raw: Vec<f64> =
            nu.iter().map(|&v| (0.5 * sinc(v) + 0.25 * sinc(v - 1.0) + 0.25 * sinc(v + 1.0)).powi(2)).collect();
        let s: f64 = raw.iter().sum();
        Self { nu, w: raw.iter().map(|r| r / s).collect() }
    }
}

impl Default for HannKernel {
    fn default() -> Self {
        Self::new()
    }
}

/// Continuous base path `(c s + k) / (s^2 + c s + k)` at `f_hz` (with a counter-EMF,
/// `((1 + tau s)(c s + k) + e s) / ((1 + tau s)(s^2 + c s + k) + e s)`).
pub fn base_continuous(t: &Theta, f_hz: f64) -> Complex<f64> {
    let s = Complex::new(0.0, 2.0 * PI * f_hz);
    if t.e == 0.0 {
        return (s * t.c + t.k) / (s * s + s * t.c + t.k);
    }
    ((s * t.tau + 1.0) * (s * t.c + t.k) + s * t.e) / t.denominator(s)
}

/// Base path as the Welch estimate sees it: [`base_continuous`] smoothed by `kernel` at
/// resolution `df_hz` (no kernel: the response itself).
pub fn base_path(t: &Theta, f_hz: &[f64], df_hz: f64, kernel: Option<&HannKernel>) -> Vec<Complex<f64>> {
    f_hz.iter()
        .map(|&f| match kernel {
            None => base_continuous(t, f),
            Some(k) => k.nu.iter().zip(&k.w).map(|(nu, w)| base_continuous(t, f + nu * df_hz) * *w).sum(),
        })
        .collect()
}

/// Coil paths at `f_hz`: payload acceleration per volt and (with `t.r`) current per volt.
pub fn coil_paths(
    t: &Theta,
    f_hz: &[f64],
    fs_hz: f64,
    timing: VoltageTiming,
) -> (Vec<Complex<f64>>, Vec<Complex<f64>>) {
    let r_inv = t.r.map(|r| 1.0 / r).unwrap_or(0.0);
    let continuous = |f: f64| {
        let s = Complex::new(0.0, 2.0 * PI * f);
        let d = t.denominator(s);
        (s * s * t.alpha / d, (s * s + s * t.c + t.k) * r_inv / d)
    };
    if timing == VoltageTiming::Sampled {
        return f_hz.iter().map(|&f| continuous(f)).unzip();
    }
    // States [x1, x1', j = R i]: x1'' = -k x1 - c x1' + alpha j, tau j' = v - j - KE x1'
    // (the counter-EMF, `KE = e / alpha`; 0 without).
    let ke = if t.e > 0.0 { t.e / t.alpha } else { 0.0 };
    #[rustfmt::skip]
    let a = SMatrix::<f64, 3, 3>::new(
        0.0, 1.0, 0.0,
        -t.k, -t.c, t.alpha,
        0.0, -ke / t.tau, -1.0 / t.tau,
    );
    let b = SVector::<f64, 3>::new(0.0, 0.0, 1.0 / t.tau);
    let period = 1.0 / fs_hz;
    let (phi, psi) = expm_and_integral(&a, period);
    let gamma = psi * b;
    let c_acc = Vector3::new(-t.k, -t.c, t.alpha);
    let phic: Matrix3<Complex<f64>> = phi.map(|v| Complex::new(v, 0.0));
    let gc: Vector3<Complex<f64>> = gamma.map(|v| Complex::new(v, 0.0));
    f_hz.iter()
        .map(|&f| {
            let z = Complex::from_polar(1.0, 2.0 * PI * f * period);
            let m = Matrix3::from_diagonal_element(z) - phic;
            let x = match m.lu().solve(&gc) {
                Some(x) => x,
                None => return (Complex::new(f64::NAN, 0.0), Complex::new(f64::NAN, 0.0)),
            };
            let delay = if timing == VoltageTiming::Command { z.inv() } else { Complex::new(1.0, 0.0) };
            let acc = (x[0] * c_acc[0] + x[1] * c_acc[1] + x[2] * c_acc[2]) * delay;
            (acc, x[2] * r_inv * delay)
        })
        .unzip()
}

/// The coil path (payload acceleration per volt) smoothed by `kernel` at resolution `df_hz`:
/// how the Welch estimate sees it under a random (not line) excitation.
pub fn coil_path_smoothed(
    t: &Theta,
    f_hz: &[f64],
    fs_hz: f64,
    timing: VoltageTiming,
    df_hz: f64,
    kernel: &HannKernel,
) -> Vec<Complex<f64>> {
    let fine: Vec<f64> = f_hz.iter().flat_map(|f| kernel.nu.iter().map(move |nu| f + nu * df_hz)).collect();
    let (g, _) = coil_paths(t, &fine, fs_hz, timing);
    g.chunks(kernel.nu.len()).map(|c| c.iter().zip(&kernel.w).map(|(g, w)| g * *w).sum()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Theta = Theta { k: 1233.0, c: 8.99, alpha: 0.12, tau: 0.002, r: Some(3.0), e: 0.0 };

    /// The hold equivalent approaches the continuous response times `e^{-j w T d}` at low
    /// frequency (d = 0.5 held, 1.5 command), and the kernel is normalised and symmetric.
    #[test]
    fn hold_equivalent_and_kernel() {
        let fs = 2000.0;
        let f = [2.0, 5.0, 20.0];
        for timing in [VoltageTiming::Held, VoltageTiming::Command] {
            let (d, i) = coil_paths(&T, &f, fs, timing);
            let (c, ic) = coil_paths(&T, &f, fs, VoltageTiming::Sampled);
            for j in 0..f.len() {
                let shift = Complex::from_polar(1.0, -2.0 * PI * f[j] / fs * timing.delay_samples());
                // The delay is the hold's first-order effect; what is left is second order in
                // the sample period against the model's own time constants, largest for the
                // coil's: (T / tau)^2 / 12 = (0.5 ms / 2 ms)^2 / 12 = 5e-3.
                let e = (d[j] / (c[j] * shift) - 1.0).norm();
                assert!(e < 1e-2, "{timing:?} {} Hz: {e}", f[j]);
                assert!((i[j] / (ic[j] * shift) - 1.0).norm() < 1e-2);
            }
        }
        let k = HannKernel::new();
        assert!((k.w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // Second moment 1/3 bin^2 minus the truncated tails (Hann's |W|^2 second moment).
        let m2: f64 = k.nu.iter().zip(&k.w).map(|(n, w)| n * n * w).sum();
        assert!((m2 - 1.0 / 3.0).abs() < 0.01, "{m2}");
        let b = base_path(&T, &[3.0], 0.1, Some(&k));
        assert!((b[0] / base_continuous(&T, 3.0) - 1.0).norm() < 0.01);
    }

    /// The counter-EMF's three paths against the equations of motion solved at `s = j w` as a
    /// linear system (an independent route: `[M s^2 + C0 s + K, -KE; KE s, L s + R] [x1; i] =
    /// [0; v]` for the coil, `x0` on the right for the base), and the hold equivalent against
    /// the continuous response as in the test above.
    #[test]
    fn counter_emf_paths_are_the_equations_of_motion() {
        let (m, r, ke, l) = (72.0, 3.0, 25.9, 0.006);
        let (k, c0) = (1233.0 * m, 8.99 * m);
        let t = Theta { k: k / m, c: c0 / m, alpha: ke / (m * r), tau: l / r, r: Some(r), e: ke * ke / (m * r) };
        for f in [1.0, 2.6, 9.0, 40.0, 150.0] {
            let s = Complex::new(0.0, 2.0 * PI * f);
            let a = nalgebra::Matrix2::new(s * s * m + s * c0 + k, Complex::new(-ke, 0.0), s * ke, s * l + r);
            let inv = a.try_inverse().unwrap();
            // Coil: v = 1, x0 = 0. Base: x0 = 1, v = 0, forces (C0 s + K) x0 and -KE s x0.
            let (x1_v, i_v) = (inv[(0, 1)], inv[(1, 1)]);
            let x1_b = inv[(0, 0)] * (s * c0 + k) + inv[(0, 1)] * (s * ke);
            let (acc, cur) = coil_paths(&t, &[f], 1e9, VoltageTiming::Sampled);
            assert!((acc[0] / (x1_v * s * s) - 1.0).norm() < 1e-12, "{f} Hz coil");
            assert!((cur[0] / i_v - 1.0).norm() < 1e-12, "{f} Hz current");
            assert!((base_continuous(&t, f) / x1_b - 1.0).norm() < 1e-12, "{f} Hz base");
        }
        let fs = 2000.0;
        for timing in [VoltageTiming::Held, VoltageTiming::Command] {
            let (d, i) = coil_paths(&t, &[2.0, 20.0], fs, timing);
            let (c, ic) = coil_paths(&t, &[2.0, 20.0], fs, VoltageTiming::Sampled);
            for (j, f) in [2.0, 20.0].into_iter().enumerate() {
                let shift = Complex::from_polar(1.0, -2.0 * PI * f / fs * timing.delay_samples());
                assert!((d[j] / (c[j] * shift) - 1.0).norm() < 1e-2, "{timing:?} {f} Hz");
                assert!((i[j] / (ic[j] * shift) - 1.0).norm() < 1e-2);
            }
        }
    }
}
