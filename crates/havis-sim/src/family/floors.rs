//! The floors of a family: drawn from a seed, synthesised once by an inverse real FFT.
//!
//! # Design
//! A floor is a [`FloorSpec`] (its class and drawn values: slope, level, tones, VC class) and
//! its samples, [`synthesise`]d once at the sampling rate for the whole run (settling and
//! measurement) and shared by every curve and plant as a record (the record path of
//! [`crate::evaluate`]: no per-tone work per sample). The broadband part is a random-phase
//! multisine on the FFT grid `k / T` (`T` the run's length, 0.0067 Hz at 150 s): every bin in
//! the band gets the amplitude `sqrt(2 S(f) df)` of its target PSD `S` and a phase drawn
//! uniformly, so its periodogram is the target's, exactly, and its samples are close to
//! Gaussian. Machinery tones are added in time at their drawn (off-grid) frequencies.
//!
//! Classes ([`FloorClass`]), every value drawn, levels stratified over
//! [`FamilyOptions::level_mps2`](super::FamilyOptions) so that `n` floors of a class cover the
//! range evenly (floor `i` of `n` in the `i`-th of `n` equal log-slices):
//! - `slope`: acceleration PSD `f^s` over [`BAND_HZ`], `s` uniform in [-2, 1], scaled to the
//!   level (rms m/s^2);
//! - `tones`: a `slope` floor plus 1-3 tones, frequencies log-uniform over [`TONE_HZ`],
//!   amplitudes 0.2-2x the broadband rms;
//! - `vc`: a generic vibration criterion floor, every 1/3-octave band at the class's rms
//!   velocity (velocity PSD `v^2 / (f ln 2^(1/3))`, exactly `v^2` per band) less the
//!   evaluation's -0.25 dB margin ([`crate::source::VC_MARGIN`]); the class stratified over
//!   VC-A..VC-G (absolute level, not scaled);
//! - `nlnm`, `nhnm`: the shape of Peterson's new low- and high-noise models (USGS Open-File
//!   Report 93-322: `PSD_dB = A + B log10(P)` re 1 (m/s^2)^2/Hz on period segments), scaled
//!   to the level (a building's floor is decades above the Earth's quietest sites; the shape
//!   is what the model lends). The models start at 0.1 s: above 10 Hz the first segment's
//!   line continues.

use havis_core::rng::SplitMix64;
use realfft::num_complex::Complex;
use serde::Serialize;

use crate::config::VC_CLASSES;
use crate::robustness::param_seed;
use crate::source::VC_MARGIN;

/// Band of the broadband floors, Hz: about 0.7-90 Hz (the evaluation's bands 1-50 Hz and
/// the 1/3-octave set 0.87-88.4 Hz inside it).
pub const BAND_HZ: [f64; 2] = [0.7, 90.0];

/// Machinery tones' frequencies are drawn log-uniform over this range, Hz.
pub const TONE_HZ: [f64; 2] = [1.5, 80.0];

/// The classes of floor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FloorClass {
    /// `f^s` acceleration PSD.
    Slope,
    /// A slope floor with machinery tones.
    Tones,
    /// A VC-A..VC-G floor.
    Vc,
    /// Peterson's low-noise model's shape.
    Nlnm,
    /// Peterson's high-noise model's shape.
    Nhnm,
    /// A record given by the user.
    Record,
}

impl FloorClass {
    /// Every synthesised class.
    pub const SYNTHESISED: [FloorClass; 5] =
        [FloorClass::Slope, FloorClass::Tones, FloorClass::Vc, FloorClass::Nlnm, FloorClass::Nhnm];

    /// The name in reports and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            FloorClass::Slope => "slope",
            FloorClass::Tones => "tones",
            FloorClass::Vc => "vc",
            FloorClass::Nlnm => "nlnm",
            FloorClass::Nhnm => "nhnm",
            FloorClass::Record => "record",
        }
    }

    /// The class of a name (`"slope"`), if any.
    pub fn parse(name: &str) -> Option<Self> {
        Self::SYNTHESISED.into_iter().find(|c| c.as_str() == name)
    }
}

/// One machinery tone.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Tone {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Amplitude, m/s^2.
    pub amplitude_mps2: f64,
    /// Phase, rad.
    pub phase_rad: f64,
}

/// A drawn floor.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FloorSpec {
    /// Its class.
    pub class: FloorClass,
    /// Index within the class.
    pub index: usize,
    /// Seed of its draws (phases included).
    pub seed: u64,
    /// Acceleration PSD slope (`slope`, `tones`).
    pub slope: Option<f64>,
    /// Broadband rms acceleration over [`BAND_HZ`], m/s^2 (a record: its rms).
    pub level_mps2: f64,
    /// The VC class (`vc`).
    pub vc_class: Option<&'static str>,
    /// Machinery tones (`tones`).
    pub tones: Vec<Tone>,
    /// One line for reports.
    pub description: String,
}

/// Peterson's NLNM: period breakpoints (s) and the `A`, `B` of each segment (USGS OFR 93-322).
const NLNM: ([f64; 21], [f64; 21], [f64; 21]) = (
    [
        0.10, 0.17, 0.40, 0.80, 1.24, 2.40, 4.30, 5.00, 6.00, 10.00, 12.00, 15.60, 21.90, 31.60, 45.00, 70.00, 101.00,
        154.00, 328.00, 600.00, 10000.00,
    ],
    [
        -162.36, -166.70, -170.00, -166.40, -168.60, -159.98, -141.10, -71.36, -97.26, -132.18, -205.27, -37.65,
        -114.37, -160.58, -187.50, -216.47, -185.00, -168.34, -217.43, -258.28, -346.88,
    ],
    [
        5.64, 0.00, -8.30, 28.90, 52.48, 29.81, 0.00, -99.77, -66.49, -31.57, 36.16, -104.33, -47.10, -16.28, 0.00,
        15.70, 0.00, -7.61, 11.90, 26.60, 48.75,
    ],
);

/// Peterson's NHNM, as [`NLNM`].
const NHNM: ([f64; 11], [f64; 11], [f64; 11]) = (
    [0.10, 0.22, 0.32, 0.80, 3.80, 4.60, 6.30, 7.90, 15.40, 20.00, 354.80],
    [-108.73, -150.34, -122.31, -116.85, -108.48, -74.66, 0.66, -93.37, 73.54, -151.52, -206.66],
    [-17.23, -80.50, -23.87, 32.51, 18.08, -32.95, -127.18, -22.42, -162.98, 10.01, 31.63],
);

/// A Peterson model's acceleration PSD at `f_hz`, (m/s^2)^2/Hz: the segment whose period
/// range holds `1 / f` (the first one above 10 Hz).
fn peterson_psd(table: (&[f64], &[f64], &[f64]), f_hz: f64) -> f64 {
    let (p, a, b) = table;
    let period = 1.0 / f_hz;
    let i = p.iter().rposition(|&pi| pi <= period).unwrap_or(0);
    10f64.powf((a[i] + b[i] * period.log10()) / 10.0)
}

/// NLNM acceleration PSD, (m/s^2)^2/Hz.
pub fn nlnm_psd(f_hz: f64) -> f64 {
    peterson_psd((&NLNM.0, &NLNM.1, &NLNM.2), f_hz)
}

/// NHNM acceleration PSD, (m/s^2)^2/Hz.
pub fn nhnm_psd(f_hz: f64) -> f64 {
    peterson_psd((&NHNM.0, &NHNM.1, &NHNM.2), f_hz)
}

/// Acceleration PSD of a VC floor of band velocity `v_mps` (rms per 1/3 octave), at `f_hz`:
/// velocity PSD `v^2 / (f ln 2^(1/3))` (its integral over any band `[f 2^-1/6, f 2^1/6]` is
/// `v^2`) times `(2 pi f)^2`.
pub fn vc_psd(v_mps: f64, f_hz: f64) -> f64 {
    let w = std::f64::consts::TAU * f_hz;
    w * w * v_mps * v_mps / (f_hz * std::f64::consts::LN_2 / 3.0)
}

/// Draw floor `index` of `n` of a class from `seed`, its level in the `index`-th of `n`
/// log-slices of `level_mps2`.
pub fn draw(class: FloorClass, index: usize, n: usize, seed: u64, level_mps2: [f64; 2]) -> FloorSpec {
    let floor_seed = param_seed(seed, index as u64, class as usize);
    let mut rng = SplitMix64::new(floor_seed);
    let stratum = |u: f64| (index as f64 + u) / n.max(1) as f64;
    let [lo, hi] = level_mps2;
    let level = lo * (hi / lo).powf(stratum(rng.uniform()));
    let mut spec = FloorSpec {
        class,
        index,
        seed: floor_seed,
        slope: None,
        level_mps2: level,
        vc_class: None,
        tones: Vec::new(),
        description: String::new(),
    };
    match class {
        FloorClass::Slope | FloorClass::Tones => {
            let s = -2.0 + 3.0 * rng.uniform();
            spec.slope = Some(s);
            spec.description = format!("f^{s:+.2}, {level:.2e} m/s^2");
            if class == FloorClass::Tones {
                let count = 1 + (rng.uniform() * 3.0) as usize;
                for _ in 0..count.min(3) {
                    let f = TONE_HZ[0] * (TONE_HZ[1] / TONE_HZ[0]).powf(rng.uniform());
                    let a = level * 10f64.powf(-0.7 + rng.uniform());
                    let t = Tone { freq_hz: f, amplitude_mps2: a, phase_rad: std::f64::consts::TAU * rng.uniform() };
                    spec.description += &format!(", tone {f:.1} Hz {a:.1e}");
                    spec.tones.push(t);
                }
            }
        }
        FloorClass::Vc => {
            let k = ((stratum(rng.uniform()) * VC_CLASSES.len() as f64) as usize).min(VC_CLASSES.len() - 1);
            spec.vc_class = Some(VC_CLASSES[k].0);
            spec.description = VC_CLASSES[k].0.to_string();
        }
        FloorClass::Nlnm | FloorClass::Nhnm => {
            spec.description = format!("{}-shaped, {level:.2e} m/s^2", class.as_str().to_uppercase());
        }
        FloorClass::Record => {}
    }
    spec
}

/// The floor's acceleration, `seconds` at `fs_hz` (the phases drawn after the spec's own
/// draws from its seed, so a spec gives the same samples whatever else is drawn).
pub fn synthesise(spec: &FloorSpec, fs_hz: f64, seconds: f64) -> Vec<f64> {
    let n = ((seconds * fs_hz).round() as usize).max(2);
    let mut planner = realfft::RealFftPlanner::<f64>::new();
    let inverse = planner.plan_fft_inverse(n);
    let mut spectrum = inverse.make_input_vec();
    let df = fs_hz / n as f64;
    let v_vc = spec.vc_class.and_then(|c| VC_CLASSES.iter().find(|v| v.0 == c)).map(|v| v.1 * VC_MARGIN);
    let psd = |f: f64| -> f64 {
        match spec.class {
            FloorClass::Slope | FloorClass::Tones => f.powf(spec.slope.unwrap_or(0.0)),
            FloorClass::Vc => vc_psd(v_vc.unwrap_or(0.0), f),
            FloorClass::Nlnm => nlnm_psd(f),
            FloorClass::Nhnm => nhnm_psd(f),
            FloorClass::Record => 0.0,
        }
    };
    // Phases from a generator of their own, seeded by the spec's seed.
    let mut rng = SplitMix64::new(spec.seed ^ 0x9e37_79b9_7f4a_7c15);
    let mut power = 0.0;
    for (k, x) in spectrum.iter_mut().enumerate() {
        let f = k as f64 * df;
        if (BAND_HZ[0]..=BAND_HZ[1]).contains(&f) && 2 * k < n {
            // A tone of amplitude A = sqrt(2 S df) is 2 |X_k| of the unnormalised inverse.
            let a = (2.0 * psd(f) * df).sqrt();
            power += a * a / 2.0;
            *x = Complex::from_polar(a / 2.0, std::f64::consts::TAU * rng.uniform());
        }
    }
    let mut out = inverse.make_output_vec();
    // Only the DC and Nyquist bins' imaginary parts can fail the inverse; both are zero.
    inverse.process(&mut spectrum, &mut out).expect("a Hermitian spectrum");
    // Scaled to the level, except a VC floor, whose PSD is absolute.
    let scale = if spec.class == FloorClass::Vc || power <= 0.0 { 1.0 } else { spec.level_mps2 / power.sqrt() };
    for x in &mut out {
        *x *= scale;
    }
    for t in &spec.tones {
        let w = std::f64::consts::TAU * t.freq_hz / fs_hz;
        for (k, x) in out.iter_mut().enumerate() {
            *x += t.amplitude_mps2 * (w * k as f64 + t.phase_rad).sin();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rms(x: &[f64]) -> f64 {
        (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
    }

    #[test]
    fn a_scaled_floor_has_its_level_and_a_vc_floor_its_class() {
        // The broadband part's rms is its spectrum's power by Parseval (exact to rounding).
        let s = draw(FloorClass::Slope, 0, 1, 7, [1e-3, 1e-2]);
        let x = synthesise(&s, 2000.0, 20.0);
        assert!((rms(&x) / s.level_mps2 - 1.0).abs() < 1e-9, "{} vs {}", rms(&x), s.level_mps2);
        // A VC floor: its velocity in one band is the class's. Integrate the target PSD
        // over the 8 Hz band numerically (the closed form says v^2 exactly).
        let v = 50e-6;
        let (lo, hi) = (8.0 * 2f64.powf(-1.0 / 6.0), 8.0 * 2f64.powf(1.0 / 6.0));
        let steps = 20_000;
        let dv2: f64 = (0..steps)
            .map(|i| {
                let f = lo + (i as f64 + 0.5) * (hi - lo) / steps as f64;
                vc_psd(v, f) / (std::f64::consts::TAU * f).powi(2) * (hi - lo) / steps as f64
            })
            .sum();
        assert!((dv2 / (v * v) - 1.0).abs() < 1e-6, "{dv2}");
    }

    #[test]
    fn peterson_models_match_their_published_values() {
        // OFR 93-322: the NLNM's minimum near 0.4-0.8 s is about -170 dB; at 0.1 s it is
        // A + B log10(0.1) = -162.36 - 5.64 = -168.0 dB; the NHNM at 1 s: -116.85 + 0 +
        // 32.51 * 0 = ... (segment 0.8-3.8 s, log10(1) = 0) -116.85 dB.
        let db = |p: f64| 10.0 * p.log10();
        assert!((db(nlnm_psd(10.0)) - -168.0).abs() < 1e-9);
        assert!((db(nhnm_psd(1.0)) - -116.85).abs() < 1e-9);
        // NHNM over NLNM at 1 Hz: about 50 dB (the two models' span at 1 s).
        let span = db(nhnm_psd(1.0)) - db(nlnm_psd(1.0));
        assert!((45.0..55.0).contains(&span), "{span}");
    }

    #[test]
    fn draws_are_stratified_and_repeatable() {
        let n = 4;
        let levels: Vec<f64> = (0..n).map(|i| draw(FloorClass::Nhnm, i, n, 3, [1e-3, 1e-1]).level_mps2).collect();
        for (i, l) in levels.iter().enumerate() {
            let lo = 1e-3 * 100f64.powf(i as f64 / n as f64);
            assert!((lo..lo * 100f64.powf(1.0 / n as f64)).contains(l), "floor {i}: {l}");
        }
        assert_eq!(draw(FloorClass::Tones, 1, 2, 9, [1e-3, 1e-1]), draw(FloorClass::Tones, 1, 2, 9, [1e-3, 1e-1]));
        assert_ne!(draw(FloorClass::Tones, 1, 2, 9, [1e-3, 1e-1]), draw(FloorClass::Tones, 1, 2, 10, [1e-3, 1e-1]));
        let vc: Vec<_> = (0..7).map(|i| draw(FloorClass::Vc, i, 7, 1, [1e-3, 1e-1]).vc_class.unwrap()).collect();
        assert_eq!(vc, VC_CLASSES.map(|c| c.0).to_vec(), "seven floors, one per class");
    }
}
