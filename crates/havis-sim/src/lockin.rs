//! Lock-in (single-bin DFT) estimation of a sinusoid's complex amplitude.
//!
//! # Design
//! For `x[n] = A cos(2 pi f n / fs + phi) + (other content)`, `n = 0 .. N-1`,
//!
//! `X = (2 / N) sum x[n] exp(-j 2 pi f n / fs) = A exp(j phi)`
//!
//! exactly when the window holds an integer number of periods (`N f / fs` integer): then DC
//! and every harmonic `k f` fall on other bins and their sums vanish, with no window function
//! and no leakage. The functions here therefore refuse a window that is not an integer number
//! of periods (tolerance [`PERIOD_TOL`]) instead of returning a biased value; [`window_len`]
//! finds the smallest admissible length at or above a requested one.
//!
//! The phase `2 pi frac(f n / fs)` is computed from `n` for every sample (not accumulated),
//! so the estimate is exact to rounding (~1e-15 relative per sample) for any `N`.
//! Transmissibility is `|X1 / X0|` of the two signals over the same window.

use core::fmt;

use havis_core::Complex;

pub use havis_core::analysis::lockin::PERIOD_TOL;
use havis_core::analysis::lockin::{whole_periods_len, LockIn};

/// How far [`window_len`] searches beyond the requested length, samples. One million samples
/// is 50 s at 20 kHz: any frequency that is a multiple of 1 mHz at an integer sampling rate
/// has an exact window far shorter than that.
pub const MAX_WINDOW_SEARCH: usize = 1_000_000;

/// Why an estimate was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum LockInError {
    /// The frequency is not in `(0, fs / 2)` or the rate is not finite and positive.
    BadFrequency {
        /// The requested frequency, Hz.
        freq_hz: f64,
        /// The sampling rate, Hz.
        rate_hz: f64,
    },
    /// The window is empty.
    Empty,
    /// `N f / fs` is not an integer.
    NotIntegerPeriods {
        /// Window length, samples.
        samples: usize,
        /// Frequency, Hz.
        freq_hz: f64,
        /// Sampling rate, Hz.
        rate_hz: f64,
        /// `N f / fs`.
        periods: f64,
    },
    /// No admissible window within [`MAX_WINDOW_SEARCH`] samples of the requested length.
    NoWindow {
        /// Requested minimum length, samples.
        min_samples: usize,
        /// Frequency, Hz.
        freq_hz: f64,
    },
    /// The two signals of a ratio have different lengths.
    LengthMismatch(usize, usize),
    /// The reference signal has no component at the frequency (ratio undefined).
    ZeroReference,
    /// A sample is NaN or infinite.
    NonFinite,
}

impl fmt::Display for LockInError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use havis_core::params::Compact as C;
        match self {
            Self::BadFrequency { freq_hz, rate_hz } => {
                write!(
                    f,
                    "frequency {} Hz is not in (0, {}) Hz at fs = {} Hz",
                    C(*freq_hz),
                    C(rate_hz / 2.0),
                    C(*rate_hz)
                )
            }
            Self::Empty => write!(f, "empty window"),
            Self::NotIntegerPeriods { samples, freq_hz, rate_hz, periods } => write!(
                f,
                "{samples} samples at {} Hz hold {} periods of {} Hz, not an integer number",
                C(*rate_hz),
                C(*periods),
                C(*freq_hz)
            ),
            Self::NoWindow { min_samples, freq_hz } => write!(
                f,
                "no window of {min_samples} to {} samples holds an integer number of periods of {} Hz",
                min_samples + MAX_WINDOW_SEARCH,
                C(*freq_hz)
            ),
            Self::LengthMismatch(a, b) => write!(f, "signals of different lengths ({a} and {b} samples)"),
            Self::ZeroReference => write!(f, "reference signal has no component at the frequency"),
            Self::NonFinite => write!(f, "a sample is NaN or infinite"),
        }
    }
}

impl std::error::Error for LockInError {}

/// Modulus `|z|` (the core's `Complex` is `no_std` without the float methods enabled).
pub use havis_core::analysis::abs as modulus;

/// Argument of `z`, rad in (-pi, pi].
pub fn phase(z: Complex<f64>) -> f64 {
    z.im.atan2(z.re)
}

fn check_frequency(freq_hz: f64, rate_hz: f64) -> Result<(), LockInError> {
    if rate_hz.is_finite() && rate_hz > 0.0 && freq_hz.is_finite() && freq_hz > 0.0 && freq_hz < rate_hz / 2.0 {
        Ok(())
    } else {
        Err(LockInError::BadFrequency { freq_hz, rate_hz })
    }
}

/// Check that `samples` at `rate_hz` hold an integer number of periods of `freq_hz`;
/// returns that number.
pub fn check_window(samples: usize, freq_hz: f64, rate_hz: f64) -> Result<u64, LockInError> {
    check_frequency(freq_hz, rate_hz)?;
    if samples == 0 {
        return Err(LockInError::Empty);
    }
    let periods = samples as f64 * freq_hz / rate_hz;
    if (periods - periods.round()).abs() <= PERIOD_TOL && periods.round() >= 1.0 {
        Ok(periods.round() as u64)
    } else {
        Err(LockInError::NotIntegerPeriods { samples, freq_hz, rate_hz, periods })
    }
}

/// The smallest window length `N >= min_samples` (and >= 1) holding an integer number of
/// periods of `freq_hz` at `rate_hz`, searched up to [`MAX_WINDOW_SEARCH`] samples further.
pub fn window_len(min_samples: usize, freq_hz: f64, rate_hz: f64) -> Result<usize, LockInError> {
    check_frequency(freq_hz, rate_hz)?;
    let start = min_samples.max(1);
    whole_periods_len(freq_hz, rate_hz, start as u64, (start + MAX_WINDOW_SEARCH) as u64)
        .map(|n| n as usize)
        .ok_or(LockInError::NoWindow { min_samples, freq_hz })
}

/// Complex amplitude `A exp(j phi)` of the `cos(2 pi f n / fs + phi)` component of `x`
/// (sample 0 at phase 0). `x` must hold an integer number of periods.
pub fn amplitude(x: &[f64], freq_hz: f64, rate_hz: f64) -> Result<Complex<f64>, LockInError> {
    check_window(x.len(), freq_hz, rate_hz)?;
    if x.iter().any(|v| !v.is_finite()) {
        return Err(LockInError::NonFinite);
    }
    let mut l = LockIn::new(freq_hz, rate_hz);
    for &v in x {
        l.push(v);
    }
    Ok(l.amplitude())
}

/// Complex ratio `X1 / X0` of two signals over the same window.
pub fn ratio(x1: &[f64], x0: &[f64], freq_hz: f64, rate_hz: f64) -> Result<Complex<f64>, LockInError> {
    if x1.len() != x0.len() {
        return Err(LockInError::LengthMismatch(x1.len(), x0.len()));
    }
    let a1 = amplitude(x1, freq_hz, rate_hz)?;
    let a0 = amplitude(x0, freq_hz, rate_hz)?;
    if modulus(a0) == 0.0 {
        return Err(LockInError::ZeroReference);
    }
    Ok(a1 / a0)
}

/// Transmissibility `|X1 / X0| = |DFT(x1)| / |DFT(x0)|` at `freq_hz`.
pub fn transmissibility(x1: &[f64], x0: &[f64], freq_hz: f64, rate_hz: f64) -> Result<f64, LockInError> {
    ratio(x1, x0, freq_hz, rate_hz).map(modulus)
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    fn tone(n: usize, f: f64, fs: f64, a: f64, phi: f64) -> Vec<f64> {
        (0..n).map(|i| a * (2.0 * PI * f * i as f64 / fs + phi).cos()).collect()
    }

    #[test]
    fn exact_on_a_pure_sinusoid() {
        // 2 s at 2 kHz, 7.5 Hz: 15 periods. Tolerance 1e-12 relative (rounding of 4000 terms).
        let x = tone(4000, 7.5, 2000.0, 0.37, 0.8);
        let a = amplitude(&x, 7.5, 2000.0).unwrap();
        assert!((modulus(a) - 0.37).abs() < 1e-12 * 0.37, "{a}");
        assert!((phase(a) - 0.8).abs() < 1e-12, "{}", phase(a));
    }

    #[test]
    fn rejects_dc_and_second_harmonic() {
        // DC 5 and a 2nd harmonic of amplitude 3 against a tone of 1e-3: both must vanish to
        // rounding (1e-12 absolute, i.e. 1e-9 of the tone) over an integer window.
        let (f, fs, n) = (12.5, 2000.0, 4000);
        let base = tone(n, f, fs, 1e-3, -0.3);
        let h2 = tone(n, 2.0 * f, fs, 3.0, 1.1);
        let x: Vec<f64> = base.iter().zip(&h2).map(|(b, h)| b + h + 5.0).collect();
        let a = amplitude(&x, f, fs).unwrap();
        assert!(modulus(a - Complex::new(1e-3 * (-0.3f64).cos(), 1e-3 * (-0.3f64).sin())) < 1e-12, "{a}");
    }

    #[test]
    fn transmissibility_of_scaled_shifted_copy() {
        let (f, fs, n) = (50.0, 2000.0, 4000);
        let x0 = tone(n, f, fs, 2e-4, 0.0);
        let x1 = tone(n, f, fs, 0.63 * 2e-4, -2.0);
        let t = transmissibility(&x1, &x0, f, fs).unwrap();
        assert!((t - 0.63).abs() < 1e-12, "{t}");
        let r = ratio(&x1, &x0, f, fs).unwrap();
        assert!((phase(r) + 2.0).abs() < 1e-12);
    }

    #[test]
    fn refuses_a_fractional_window() {
        // 1000 samples at 2 kHz = 0.5 s: 0.75 Hz gives 0.375 periods.
        let x = tone(1000, 0.75, 2000.0, 1.0, 0.0);
        match amplitude(&x, 0.75, 2000.0) {
            Err(LockInError::NotIntegerPeriods { samples: 1000, periods, .. }) => {
                assert!((periods - 0.375).abs() < 1e-12)
            }
            other => panic!("{other:?}"),
        }
        let msg = check_window(1000, 0.75, 2000.0).unwrap_err().to_string();
        assert!(msg.contains("not an integer number"), "{msg}");
        assert!(matches!(amplitude(&[], 1.0, 2000.0), Err(LockInError::Empty)));
        assert!(matches!(amplitude(&x, 1000.0, 2000.0), Err(LockInError::BadFrequency { .. })));
    }

    #[test]
    fn window_len_finds_the_smallest_admissible() {
        // 0.75 Hz at 2 kHz: a period is 2666.67 samples, 3 periods = 8000 samples.
        assert_eq!(window_len(1000, 0.75, 2000.0).unwrap(), 8000);
        // Already admissible: unchanged.
        assert_eq!(window_len(4000, 0.5, 2000.0).unwrap(), 4000);
        // 7 Hz at 2 kHz: 2000/gcd(2000,7) = 2000 samples per whole-period window.
        assert_eq!(window_len(2001, 7.0, 2000.0).unwrap(), 4000);
        // An irrational ratio has no exact window within the search bound.
        assert!(matches!(window_len(1, 2f64.sqrt(), 2000.0), Err(LockInError::NoWindow { .. })));
    }

    #[test]
    fn reference_window_fits_every_sweep_frequency() {
        // docs/reference-experiment.md: 2 s at 2 kHz for 0.5 .. 50 Hz in 0.5 Hz steps.
        for i in 1..=100 {
            let f = 0.5 * i as f64;
            assert_eq!(check_window(4000, f, 2000.0).unwrap(), i as u64);
        }
    }

    #[test]
    fn nan_sample_is_refused() {
        let mut x = tone(4000, 1.0, 2000.0, 1.0, 0.0);
        x[17] = f64::NAN;
        assert_eq!(amplitude(&x, 1.0, 2000.0), Err(LockInError::NonFinite));
        let x0 = vec![0.0; 4000];
        assert_eq!(ratio(&x, &x0, 1.0, 2000.0).unwrap_err(), LockInError::NonFinite);
    }
}
