//! The identification experiment: a periodic excitation added to another controller's
//! command (or to 0 V, open loop).
//!
//! # Design
//! [`Excited`] wraps any [`Controller`] and adds one sample of a periodic table per period to
//! its command, then clamps the sum to the amplifier's rails. The table is any
//! `AsRef<[f32]>` (a `Vec` on the host, a `static` array on the firmware), so the per-sample
//! path is a load, an add and a clamp: no heap, no transcendental, no panic (an empty table
//! adds 0 V). [`schroeder_multisine`] fills a table with a flat-spectrum multisine with
//! Schroeder's phases (low crest factor, IEEE Trans. IT-16, 1970): lines on every `step`-th
//! bin of `k_lo ..= k_hi` of the table's length `N`, so that a Welch estimator whose segment
//! length is `N` sees every line exactly on a bin. A Hann window's transform is non-zero
//! only at 0 and +/-1 bin, so with `step >= 3` a line's bin sees that line alone: its
//! estimate is the response at the line, not smoothed by the window.
//!
//! The wrapped controller sees the plant's response to the excitation and reacts to it (the
//! excitation is a disturbance to it); the excitation itself is reported by
//! [`Excited::last_excitation_v`] so that a record can carry it as the instrument of a
//! closed-loop estimate.

use crate::controller::{ControlOutput, Controller};
use crate::params::ParamError;

/// A controller with a periodic table added to its command.
#[derive(Clone, Debug)]
pub struct Excited<C, T> {
    inner: C,
    table: T,
    index: usize,
    limit_v: f32,
    last: f32,
}

impl<C: Controller, T: AsRef<[f32]>> Excited<C, T> {
    /// Wrap `inner`; the sum is clamped to `+/- limit_v` (finite and > 0).
    pub fn new(inner: C, table: T, limit_v: f32) -> Result<Self, ParamError> {
        if !(limit_v.is_finite() && limit_v > 0.0) {
            return Err(ParamError { field: "voltage_limit_v", value: limit_v as f64, allowed: "finite and > 0" });
        }
        if table.as_ref().iter().any(|v| !v.is_finite()) {
            return Err(ParamError { field: "excitation table", value: f64::NAN, allowed: "finite values" });
        }
        Ok(Self { inner, table, index: 0, limit_v, last: 0.0 })
    }

    /// The excitation added in the last [`Controller::compute`], V.
    pub fn last_excitation_v(&self) -> f32 {
        self.last
    }

    /// The wrapped controller.
    pub fn inner(&self) -> &C {
        &self.inner
    }
}

impl<C: Controller, T: AsRef<[f32]>> Controller for Excited<C, T> {
    fn compute(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> ControlOutput {
        let mut out = self.inner.compute(acc_base_mps2, acc_mass_mps2);
        let t = self.table.as_ref();
        let e = t.get(self.index).copied().unwrap_or(0.0);
        self.index += 1;
        if self.index >= t.len() {
            self.index = 0;
        }
        self.last = e;
        let v = out.v + e;
        // `inner` returns a finite command and the table is finite: the sum is finite.
        out.v = v.clamp(-self.limit_v, self.limit_v);
        out
    }

    fn learn(&mut self) {
        self.inner.learn();
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.index = 0;
        self.last = 0.0;
    }
}

/// Fill `out` (one period, `N = out.len()` samples) with the Schroeder-phase multisine of
/// unit-amplitude cosines on bins `k_lo, k_lo + step, ... <= k_hi` (phase of the `j`-th line
/// `-pi j (j + 1) / J`, `J` lines), scaled so that its largest absolute sample is `peak`.
/// Returns the scale applied (the amplitude of each line, in the units of `peak`).
///
/// Errors: `N < 4`, `k_lo = 0`, `k_lo > k_hi`, `k_hi >= N / 2`, `step = 0`, `peak` not finite
/// and > 0.
pub fn schroeder_multisine(
    out: &mut [f32],
    k_lo: usize,
    k_hi: usize,
    step: usize,
    peak: f32,
) -> Result<f64, ParamError> {
    let n = out.len();
    if n < 4 || k_lo == 0 || k_lo > k_hi || k_hi >= n / 2 || step == 0 {
        return Err(ParamError {
            field: "excitation band",
            value: k_hi as f64,
            allowed: "bins 1 <= k_lo <= k_hi < N / 2 of a table of N >= 4 samples, step >= 1",
        });
    }
    if !(peak.is_finite() && peak > 0.0) {
        return Err(ParamError { field: "excitation peak", value: peak as f64, allowed: "finite and > 0" });
    }
    let lines = ((k_hi - k_lo) / step + 1) as f64;
    let two_pi_n = 2.0 * core::f64::consts::PI / n as f64;
    let mut max = 0.0f64;
    // Two passes (sum, then scale) so that the f32 table is rounded once.
    let value = |i: usize| {
        let mut s = 0.0f64;
        for (j, k) in (k_lo..=k_hi).step_by(step).enumerate() {
            let phase = -core::f64::consts::PI * (j as f64) * (j as f64 + 1.0) / lines;
            // k i mod n keeps the argument small (exact in integers).
            s += libm::cos(two_pi_n * ((k * i) % n) as f64 + phase);
        }
        s
    };
    for i in 0..n {
        max = max.max(libm::fabs(value(i)));
    }
    let scale = peak as f64 / max;
    for (i, o) in out.iter_mut().enumerate() {
        *o = (value(i) * scale) as f32;
    }
    Ok(scale)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Uncontrolled;

    #[test]
    fn schroeder_table_is_periodic_flat_and_low_crest() {
        let mut t = std::vec![0.0f32; 1024];
        let a = schroeder_multisine(&mut t, 4, 200, 3, 5.0).unwrap();
        let peak = t.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!((peak - 5.0).abs() < 1e-5, "{peak}");
        // rms of 66 lines (4, 7, ..., 199) of amplitude a: a sqrt(66 / 2); crest factor = peak /
        // rms. Schroeder phases give about 1.4-2 for a flat spectrum (random phases ~3-4).
        let rms = (t.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / 1024.0).sqrt();
        assert!((rms / (a * (66.0f64 / 2.0).sqrt()) - 1.0).abs() < 1e-5, "{rms} vs {a}");
        let crest = 5.0 / rms;
        assert!(crest < 2.0, "crest factor {crest}");
        // Every line at amplitude a, none outside the band: a single-bin DFT.
        for k in [3usize, 4, 5, 6, 100, 199, 200] {
            let (mut re, mut im) = (0.0, 0.0);
            for (i, v) in t.iter().enumerate() {
                let w = 2.0 * core::f64::consts::PI * (k * i) as f64 / 1024.0;
                re += *v as f64 * libm::cos(w);
                im += *v as f64 * libm::sin(w);
            }
            let amp = 2.0 * libm::sqrt(re * re + im * im) / 1024.0;
            let want = if (4..=200).contains(&k) && (k - 4) % 3 == 0 { a } else { 0.0 };
            assert!((amp - want).abs() < 1e-5 * a.max(1.0), "bin {k}: {amp} vs {want}");
        }
        assert!(schroeder_multisine(&mut t, 0, 10, 1, 1.0).is_err());
        assert!(schroeder_multisine(&mut t, 10, 512, 1, 1.0).is_err());
        assert!(schroeder_multisine(&mut t, 10, 20, 0, 1.0).is_err());
        assert!(schroeder_multisine(&mut t, 10, 20, 1, f32::NAN).is_err());
    }

    #[test]
    fn excitation_adds_wraps_and_clamps() {
        let mut c = Excited::new(Uncontrolled, [1.0f32, -2.0, 30.0], 20.0).unwrap();
        let v: std::vec::Vec<f32> = (0..7).map(|_| c.compute(0.0, 0.0).v).collect();
        assert_eq!(v, [1.0, -2.0, 20.0, 1.0, -2.0, 20.0, 1.0]);
        assert_eq!(c.last_excitation_v(), 1.0);
        c.reset();
        assert_eq!(c.compute(0.0, 0.0).v, 1.0);
        let mut empty = Excited::new(Uncontrolled, [0.0f32; 0], 20.0).unwrap();
        assert_eq!(empty.compute(0.0, 0.0).v, 0.0);
        assert!(Excited::new(Uncontrolled, [f32::NAN], 20.0).is_err());
        assert!(Excited::new(Uncontrolled, [0.0f32], 0.0).is_err());
    }
}
