//! Single-bin DFT (lock-in) estimate of a sinusoid's complex amplitude.
//!
//! # Design
//! For samples `x[k]` at rate `fs` and a reference frequency `f`, the estimate is
//! `X = (2/N) sum x[k] e^{-j 2 pi f k / fs}` over `N` samples. When `N f / fs` is an integer
//! (a whole number of periods), DC and every harmonic of `f` fall exactly on the zeros of the
//! window's response and are rejected; [`whole_periods_len`] picks such an `N`.
//! Streaming, no storage: the reference phasor is computed from the sample index with `libm`
//! at every sample, so no rotation error accumulates over long windows. `havis-sim`'s
//! `lockin` adds the checks (whole periods, finite samples) for recorded signals.

use core::f64::consts::PI;

use crate::Complex;

/// Largest distance of `N f / fs` from an integer still taken as a whole number of periods.
/// The product's rounding is ~1e-16 N f / fs, far below; a genuinely fractional window misses
/// by at least 1 / (denominator of f / fs).
pub const PERIOD_TOL: f64 = 1e-9;

/// Most candidate period counts [`whole_periods_len`] tries. Each candidate is one more
/// period, at least 2 samples longer (the frequency is below Nyquist), so 1e7 candidates
/// cover any window up to 2e7 samples past `min_len` (1000 s at 20 kHz; `havis-sim` searches
/// 1e6 samples); the search is a few tens of milliseconds at most.
pub const MAX_SEARCH_STEPS: u64 = 10_000_000;

/// The smallest window length `N >= min_len` (samples) holding a whole number of periods of
/// `f_hz` at `fs_hz` (`N f / fs` within [`PERIOD_TOL`] of an integer), up to `max_len`.
/// `None` when there is none, when `f_hz` is not in `(0, fs_hz / 2)` (a window of whole
/// periods of an aliased tone means nothing) or after [`MAX_SEARCH_STEPS`] candidates.
pub fn whole_periods_len(f_hz: f64, fs_hz: f64, min_len: u64, max_len: u64) -> Option<u64> {
    if !(f_hz > 0.0 && fs_hz > 0.0 && f_hz.is_finite() && fs_hz.is_finite() && f_hz < fs_hz / 2.0) {
        return None;
    }
    let ratio = f_hz / fs_hz; // periods per sample, < 1/2
    let mut periods = libm::ceil(min_len.max(1) as f64 * ratio - PERIOD_TOL).max(1.0);
    for _ in 0..MAX_SEARCH_STEPS {
        let n = libm::round(periods / ratio);
        if !n.is_finite() || n > max_len as f64 {
            return None;
        }
        if n >= min_len as f64 && libm::fabs(n * ratio - periods) <= PERIOD_TOL {
            return Some(n as u64);
        }
        periods += 1.0;
    }
    None
}

/// Streaming single-bin DFT.
#[derive(Clone, Copy, Debug)]
pub struct LockIn {
    cycles_per_sample: f64,
    k: u64,
    acc: Complex<f64>,
}

impl LockIn {
    /// Reference at `f_hz` for samples at `fs_hz`; `k = 0` is the first sample pushed.
    pub fn new(f_hz: f64, fs_hz: f64) -> Self {
        Self { cycles_per_sample: f_hz / fs_hz, k: 0, acc: Complex::new(0.0, 0.0) }
    }

    /// Add one sample. The reference phase is `2 pi frac(k f / fs)`: reduced to one period
    /// before the multiplication by 2 pi, so it stays exact to rounding for any `k`.
    pub fn push(&mut self, x: f64) {
        let c = self.k as f64 * self.cycles_per_sample;
        let th = 2.0 * PI * (c - libm::floor(c));
        self.acc += Complex::new(libm::cos(th), -libm::sin(th)) * x;
        self.k += 1;
    }

    /// Samples so far.
    pub fn len(&self) -> u64 {
        self.k
    }

    /// `true` before the first sample.
    pub fn is_empty(&self) -> bool {
        self.k == 0
    }

    /// Complex amplitude `(2/N) sum x e^{-j w k}` (phase relative to a cosine at k = 0).
    ///
    /// Over whole periods a cosine's amplitude and a DC offset's rejection are exact to
    /// rounding:
    /// ```
    /// use havis_core::analysis::lockin::{whole_periods_len, LockIn};
    ///
    /// let (f, fs) = (7.5, 2000.0);
    /// let n = whole_periods_len(f, fs, 4000, 100_000).expect("whole periods");
    /// let mut l = LockIn::new(f, fs);
    /// for k in 0..n {
    ///     let t = k as f64 / fs;
    ///     l.push(0.3 + 2.0 * (2.0 * core::f64::consts::PI * f * t).cos());
    /// }
    /// let a = l.amplitude();
    /// assert!((a.re - 2.0).abs() < 1e-9 && a.im.abs() < 1e-9, "{a}");
    /// ```
    pub fn amplitude(&self) -> Complex<f64> {
        if self.k == 0 {
            Complex::new(0.0, 0.0)
        } else {
            self.acc * (2.0 / self.k as f64)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_on_whole_periods_with_dc_and_harmonic() {
        let (fs, f) = (2000.0, 7.5);
        let n = whole_periods_len(f, fs, 4000, 100_000).unwrap();
        assert_eq!(n, 4000); // 15 periods
        let mut l = LockIn::new(f, fs);
        for k in 0..n {
            let t = k as f64 / fs;
            l.push(0.3 + 1.5 * libm::cos(2.0 * PI * f * t - 0.4) + 0.7 * libm::sin(2.0 * PI * 2.0 * f * t));
        }
        let a = l.amplitude();
        assert!((crate::analysis::abs(a) - 1.5).abs() < 1e-12);
        assert!((libm::atan2(a.im, a.re) + 0.4).abs() < 1e-12);
    }

    #[test]
    fn window_length_search() {
        // 0.5 Hz at 2 kHz: 4000 samples per period.
        assert_eq!(whole_periods_len(0.5, 2000.0, 1, 10_000), Some(4000));
        // 3 Hz at 2 kHz: 2000/3 samples per period, so 3 periods = 2000 samples.
        assert_eq!(whole_periods_len(3.0, 2000.0, 1000, 10_000), Some(2000));
        assert_eq!(whole_periods_len(0.0, 2000.0, 1, 10), None);
        // Irrational ratio: no whole window below the cap.
        assert_eq!(whole_periods_len(core::f64::consts::PI, 2000.0, 1, 100_000), None);
        // At or above Nyquist, or not finite: none (these once could loop without end when
        // `periods + 1 == periods` above 2^53).
        for (f, fs) in [(1e20, 1.0), (1000.0, 2000.0), (f64::NAN, 2000.0), (1.0, f64::INFINITY)] {
            assert_eq!(whole_periods_len(f, fs, 1000, u64::MAX), None, "{f} at {fs}");
        }
        // Without a maximum the irrational ratio ends at the first window within PERIOD_TOL.
        let n = whole_periods_len(core::f64::consts::PI, 2000.0, 1, u64::MAX).unwrap();
        let periods = n as f64 * core::f64::consts::PI / 2000.0;
        assert!(libm::fabs(periods - libm::round(periods)) <= PERIOD_TOL && n > 100_000, "{n}");
    }
}
