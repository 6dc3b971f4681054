//! `[excitation]` and `[evaluate]`: the base motion a broadband evaluation runs, and how.
//!
//! # Design
//! `[excitation]` is tagged by `kind`; each kind has its own keys and nothing else
//! (`deny_unknown_fields`). The stepped sine keeps its own table (`[sweep]`), which `havis
//! sweep` always runs; `[excitation]` is what `havis evaluate` (and `havis simulate
//! --excitation`) drive the base with. The embedded default is a VC-A floor, so that `havis
//! evaluate` with no arguments evaluates something an isolation engineer would ask about.
//! `[evaluate]` holds the run (settling, duration, modes, plants), the estimator's
//! resolution and which sensors measure (the seismic preset by default: see
//! [`SensorPreset`]).

use std::path::PathBuf;

use havis_core::controller::Mode;
use havis_core::io::ConverterScale;
use havis_core::sim::SensorConfig;
use serde::{Deserialize, Serialize};

use super::validate::{distinct, num, Shown};
use super::{ConfigError, PlantVariant, Scenario};

/// The generic vibration criteria, constant rms velocity per 1/3-octave band (1-80 Hz), m/s
/// (Ungar and Gordon; IEST-RP-CC012).
pub const VC_CLASSES: [(&str, f64); 7] = [
    ("VC-A", 50e-6),
    ("VC-B", 25e-6),
    ("VC-C", 12.5e-6),
    ("VC-D", 6.25e-6),
    ("VC-E", 3.12e-6),
    ("VC-F", 1.56e-6),
    ("VC-G", 0.78e-6),
];

/// Longest evaluation, s: a day (173 M samples at 2 kHz; the run streams, memory is fixed).
pub const MAX_DURATION_S: f64 = 86_400.0;

/// `[lo, hi]`, compactly.
fn pair(lo: f64, hi: f64) -> String {
    format!("[{}, {}]", num(lo), num(hi))
}

fn check(ok: bool, key: &str, shown: impl Shown, allowed: &str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::at(key, format!("= {}: must be {allowed}", shown.shown())))
    }
}

impl Scenario {
    /// `[excitation]` and `[evaluate]`: ranges and consistency (a record file is read and
    /// checked separately, before any work, by `crate::record`).
    pub(super) fn validate_base_motion(&self) -> Result<(), ConfigError> {
        let fs = self.sampling.rate_hz;
        let nyq = fs / 2.0;
        let e = &self.evaluate;
        check(
            e.settle_s.is_finite() && (0.0..=MAX_DURATION_S).contains(&e.settle_s),
            "evaluate.settle_s",
            e.settle_s,
            "in [0, 86400] s",
        )?;
        check(
            e.duration_s.is_finite() && e.duration_s > 0.0 && e.duration_s <= MAX_DURATION_S,
            "evaluate.duration_s",
            e.duration_s,
            "in (0, 86400] s",
        )?;
        check(
            e.resolution_hz.is_finite() && e.resolution_hz >= 0.01 && e.resolution_hz <= 0.2,
            "evaluate.resolution_hz",
            e.resolution_hz,
            "in [0.01, 0.2] Hz (the 1 Hz 1/3-octave band is 0.23 Hz wide and needs a bin)",
        )?;
        // At least 4 Welch averages (50 % overlap: duration >= 2.5 segments).
        check(
            e.duration_s * e.resolution_hz >= 2.5,
            "evaluate.duration_s",
            e.duration_s,
            &format!(">= 2.5 / evaluate.resolution_hz ({} s) for at least 4 averages", num(2.5 / e.resolution_hz)),
        )?;
        let [lo, hi] = e.h1_band_hz;
        check(
            lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi && hi < nyq,
            "evaluate.h1_band_hz",
            pair(lo, hi),
            &format!("[low, high] with 0 < low < high < rate_hz / 2 ({nyq}) Hz"),
        )?;
        let (s_lo, s_hi) = havis_core::plant::driven::SUBSTEPS_RANGE;
        check((s_lo..=s_hi).contains(&e.substeps), "evaluate.substeps", e.substeps, "an integer in [1, 64]")?;
        distinct("evaluate.modes", &e.modes, Mode::as_str, &Mode::ALL.map(|m| m.as_str()))?;
        distinct("evaluate.plants", &e.plants, PlantVariant::as_str, &PlantVariant::ALL.map(|p| p.as_str()))?;
        if e.modes.iter().any(|m| m.adapts()) {
            let start = super::types::decimal(self.controller.hybrid_paper.config.hybrid_start_s);
            check(
                start <= e.settle_s,
                "evaluate.settle_s",
                e.settle_s,
                &format!(
                    ">= controller.hybrid_paper.hybrid_start_s ({} s), so the estimate sees the adapted loop",
                    num(start)
                ),
            )?;
        }

        match &self.excitation {
            Excitation::SteppedSine => {}
            Excitation::Random { band_hz: [lo, hi], rms_mps2 } => {
                check(
                    lo.is_finite() && hi.is_finite() && *lo > 0.0 && lo < hi && *hi < nyq,
                    "excitation.band_hz",
                    pair(*lo, *hi),
                    &format!("[low, high] with 0 < low < high < rate_hz / 2 ({nyq}) Hz"),
                )?;
                check(
                    rms_mps2.is_finite() && *rms_mps2 > 0.0 && *rms_mps2 <= 100.0,
                    "excitation.rms_mps2",
                    rms_mps2,
                    "in (0, 100] m/s^2",
                )?;
            }
            Excitation::Vc { class } => {
                if vc_level_mps(class).is_none() {
                    let names: Vec<&str> = VC_CLASSES.iter().map(|c| c.0).collect();
                    return Err(ConfigError::at(
                        "excitation.class",
                        format!("= \"{class}\": must be one of {}", names.join(", ")),
                    ));
                }
            }
            Excitation::Multisine { tones } => {
                check(!tones.is_empty() && tones.len() <= 256, "excitation.tones", tones.len(), "1 to 256 tones")?;
                for (i, t) in tones.iter().enumerate() {
                    check(
                        t.freq_hz.is_finite() && t.freq_hz > 0.0 && t.freq_hz < nyq,
                        &format!("excitation.tones[{i}].freq_hz"),
                        t.freq_hz,
                        &format!("> 0 and < rate_hz / 2 ({nyq}) Hz"),
                    )?;
                    check(
                        t.amplitude_mps2.is_finite() && t.amplitude_mps2 >= 0.0 && t.amplitude_mps2 <= 100.0,
                        &format!("excitation.tones[{i}].amplitude_mps2"),
                        t.amplitude_mps2,
                        "in [0, 100] m/s^2",
                    )?;
                    check(t.phase_rad.is_finite(), &format!("excitation.tones[{i}].phase_rad"), t.phase_rad, "finite")?;
                }
            }
            Excitation::Record { wav_full_scale_mps2, .. } => {
                if let Some(w) = wav_full_scale_mps2 {
                    check(
                        w.is_finite() && *w > 0.0 && *w <= 1e4,
                        "excitation.wav_full_scale_mps2",
                        w,
                        "in (0, 1e4] m/s^2",
                    )?;
                }
            }
        }
        Ok(())
    }
}

/// The rms velocity per band of a VC class name (`"VC-A"`), m/s.
pub fn vc_level_mps(class: &str) -> Option<f64> {
    VC_CLASSES.iter().find(|c| c.0 == class).map(|c| c.1)
}

/// `[excitation]`: the base motion of `havis evaluate`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Excitation {
    /// The stepped sine of `[sweep]` (what `havis sweep` runs).
    SteppedSine,
    /// Random base acceleration, flat over a band.
    Random {
        /// `[low, high]` edges of the flat acceleration band, Hz.
        band_hz: [f64; 2],
        /// Total rms base acceleration over the band, m/s^2.
        rms_mps2: f64,
    },
    /// A generic vibration criterion floor: every 1/3-octave band from 1 to 80 Hz at the
    /// class's rms velocity.
    Vc {
        /// `"VC-A"` ... `"VC-G"`.
        class: String,
    },
    /// A sum of sines.
    Multisine {
        /// The tones.
        tones: Vec<Tone>,
    },
    /// A recorded base acceleration from a file.
    Record {
        /// CSV (a header row naming the columns) or WAV (`.wav`) file; relative to the
        /// working directory.
        file: PathBuf,
        /// CSV: the time column, s (uniformly spaced, increasing).
        #[serde(default = "default_time_column")]
        time_column: String,
        /// CSV: the base-acceleration column, m/s^2.
        #[serde(default = "default_accel_column")]
        accel_column: String,
        /// WAV: m/s^2 at digital full scale (a sample of 1.0, or i16::MAX).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        wav_full_scale_mps2: Option<f64>,
    },
}

fn default_time_column() -> String {
    "t_s".into()
}

fn default_accel_column() -> String {
    "accel_mps2".into()
}

impl Default for Excitation {
    fn default() -> Self {
        Excitation::Vc { class: "VC-A".into() }
    }
}

impl Excitation {
    /// The `kind` name.
    pub fn kind(&self) -> &'static str {
        match self {
            Excitation::SteppedSine => "stepped_sine",
            Excitation::Random { .. } => "random",
            Excitation::Vc { .. } => "vc",
            Excitation::Multisine { .. } => "multisine",
            Excitation::Record { .. } => "record",
        }
    }
}

/// One tone of a multi-sine.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tone {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Base acceleration amplitude, m/s^2.
    pub amplitude_mps2: f64,
    /// Phase at t = 0, rad.
    #[serde(default)]
    pub phase_rad: f64,
}

/// Which accelerometers and ADC measure in an evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorPreset {
    /// The `[sensors]` table as given (the reference: 1 mm/s^2 rms noise, 16-bit +/- 20 m/s^2).
    Scenario,
    /// Seismic-grade accelerometers: see [`SensorPreset::config`].
    Seismic,
}

/// Seismic accelerometer noise density, m/s^2/sqrt(Hz): 25 ng/sqrt(Hz), the 10 Hz figure of
/// the Meggitt (Wilcoxon) model 87-10 seismic IEPE accelerometer, 10 V/g (F. A. Levinzon,
/// "Ultra-low-noise seismic accelerometers for earthquake prediction and monitoring", in
/// *Earthquakes: Tectonics, Hazard and Risk Mitigation*, InTech 2017: 90 / 25 / 10 ng/sqrt(Hz)
/// at 1 / 10 / 100 Hz). Simulated as white at its 10 Hz value (the real floor rises about
/// 3.6x towards 1 Hz; say so when comparing at the lowest bands).
pub const SEISMIC_NOISE_DENSITY: f64 = 25.0e-9 * havis_core::params::G_N_PER_KG;
/// Seismic accelerometer range, m/s^2: +/- 0.5 g, 10 V/g into a +/- 5 V input.
pub const SEISMIC_FULL_SCALE_MPS2: f64 = 0.5 * havis_core::params::G_N_PER_KG;
/// Seismic ADC resolution: 24 bits (a delta-sigma converter), LSB 0.58 um/s^2 over +/- 0.5 g.
pub const SEISMIC_ADC_BITS: u32 = 24;

impl SensorPreset {
    /// The sensors an evaluation uses, at sampling rate `fs_hz`: for the seismic preset, the
    /// noise density over the Nyquist band (`rms = density sqrt(fs / 2)`) and the preset's
    /// ADC; the DAC and amplifier stay as the scenario has them.
    pub fn config(&self, scenario: SensorConfig, fs_hz: f64) -> SensorConfig {
        match self {
            SensorPreset::Scenario => scenario,
            SensorPreset::Seismic => SensorConfig {
                accel: ConverterScale { bits: SEISMIC_ADC_BITS, full_scale: SEISMIC_FULL_SCALE_MPS2 },
                noise_rms_mps2: SEISMIC_NOISE_DENSITY * (fs_hz / 2.0).sqrt(),
                ..scenario
            },
        }
    }

    /// The TOML name.
    pub fn as_str(&self) -> &'static str {
        match self {
            SensorPreset::Scenario => "scenario",
            SensorPreset::Seismic => "seismic",
        }
    }
}

/// `[evaluate]`: a broadband evaluation run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Evaluate {
    /// Time before the estimators start (the network's start and adaptation, filter
    /// transients), s.
    pub settle_s: f64,
    /// Estimation time after settling, s (a record sets its own: its length minus settle).
    pub duration_s: f64,
    /// Frequency resolution of the Welch estimate, Hz (segment length 1 / resolution,
    /// rounded to a power-of-two number of samples).
    pub resolution_hz: f64,
    /// Band over which the report's max |H1| is taken, `[low, high]` Hz.
    pub h1_band_hz: [f64; 2],
    /// Plant sub-steps per sample period for the base acceleration (first-order hold).
    pub substeps: u32,
    /// Which sensors measure.
    pub sensors: SensorPreset,
    /// Controllers to evaluate.
    pub modes: Vec<Mode>,
    /// Plants to evaluate.
    pub plants: Vec<PlantVariant>,
}

impl Default for Evaluate {
    fn default() -> Self {
        Self {
            settle_s: 30.0,
            duration_s: 120.0,
            resolution_hz: 0.2,
            h1_band_hz: [1.0, 50.0],
            substeps: havis_core::plant::driven::DEFAULT_SUBSTEPS,
            sensors: SensorPreset::Seismic,
            modes: Mode::ALL.to_vec(),
            plants: PlantVariant::ALL.to_vec(),
        }
    }
}
