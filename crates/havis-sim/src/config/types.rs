//! The scenario's tables, one struct each, with the reference experiment as default.
//!
//! # Design
//! Field names are the TOML keys and carry their units. The plant's tables are the core's
//! own `PlantParams` and `BaseParams` (through havis-core's `serde` feature, `plant.rs`), and
//! so is every mode's section: `[controller.skyhook]` (`SkyhookConfig`), `[controller.fxlms]`
//! (`FxlmsConfig`), `[controller.hybrid]` (`HybridConfig`, its `[controller.hybrid.estimator]`
//! the `EstimatorConfig`) and `[controller.hybrid_paper]` (`HybridPaperConfig` and the sim's
//! `linear_law`, `own_keys.rs`), what the scenario gives elsewhere (the plant's voltage limit,
//! the seed, the sensors' noise) skipped: one declaration, one range check, in the core. The
//! other sections that mirror a `havis-core` type (`ConverterScale`, `Gains`) convert to it
//! with a method. Defaults come from the core's `REFERENCE` or `DEFAULT` constants.

use core::fmt;
use havis_core::controller::registry::ModeSettings;

use havis_core::conditioning::ConditionerConfig;
use havis_core::controller::fxlms::FxlmsConfig;
use havis_core::controller::gains::Gains;
pub use havis_core::controller::hybrid::Adaptation;
use havis_core::controller::hybrid::HybridConfig;
use havis_core::controller::hybrid_paper::HybridPaperConfig;
use havis_core::controller::skyhook::SkyhookConfig;
pub use havis_core::controller::Mode;
use havis_core::io::ConverterScale;
use havis_core::sim::SensorConfig;
use serde::de::{self, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::own_keys::{self, OwnKeys};

/// A whole scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Seed of every random source.
    pub seed: u64,
    /// `[sampling]`.
    pub sampling: Sampling,
    /// `[sweep]`.
    pub sweep: Sweep,
    /// `[plant]` (and `[plant.base]`).
    pub plant: super::Plant,
    /// `[design]`: the model the model-based laws are designed on.
    pub design: super::Design,
    /// `[sensors]`.
    pub sensors: Sensors,
    /// `[controller]` (`.gains`, `.conditioning`, and one section per mode with settings).
    pub controller: Controller,
    /// `[logging]`.
    pub logging: Logging,
    /// `[excitation]`: the base motion of `havis evaluate`.
    pub excitation: super::Excitation,
    /// `[evaluate]`.
    pub evaluate: super::Evaluate,
    /// `[uncertainty]`: the plant population of `havis robustness`.
    pub uncertainty: super::Uncertainty,
}

/// The reference seed; any fixed value makes runs repeatable.
pub const DEFAULT_SEED: u64 = 1;

impl Default for Scenario {
    fn default() -> Self {
        Self {
            seed: DEFAULT_SEED,
            sampling: Sampling::default(),
            sweep: Sweep::default(),
            plant: super::Plant::default(),
            design: super::Design::default(),
            sensors: Sensors::default(),
            controller: Controller::default(),
            logging: Logging::default(),
            excitation: super::Excitation::default(),
            evaluate: super::Evaluate::default(),
            uncertainty: super::Uncertainty::default(),
        }
    }
}

/// `[sampling]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sampling {
    /// Controller, ADC and DAC rate, Hz (1000..=20000).
    pub rate_hz: f64,
}

impl Default for Sampling {
    fn default() -> Self {
        Self { rate_hz: 2000.0 }
    }
}

/// Which plant a run simulates against the controller's nominal model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantVariant {
    /// The `[plant]` parameters as given.
    Nominal,
    /// `PlantParams::drifted()`: payload +25 %, stiffness -15 %, damping -30 %.
    Drifted,
}

impl PlantVariant {
    /// Every variant.
    pub const ALL: [PlantVariant; 2] = [PlantVariant::Nominal, PlantVariant::Drifted];

    /// The TOML / log name (`"drifted"`).
    pub fn as_str(&self) -> &'static str {
        match self {
            PlantVariant::Nominal => "nominal",
            PlantVariant::Drifted => "drifted",
        }
    }
}

/// `[sweep]`: the stepped sine of the base.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sweep {
    /// First frequency, Hz.
    pub start_hz: f64,
    /// Last frequency, Hz (reached by whole steps).
    pub stop_hz: f64,
    /// Frequency step, Hz.
    pub step_hz: f64,
    /// Displacement cap of the amplitude rule, m.
    pub max_amplitude_m: f64,
    /// Acceleration cap of the amplitude rule, m/s^2.
    pub max_accel_mps2: f64,
    /// Settling time before the lock-in window, s.
    pub settle_s: f64,
    /// Lock-in window, s (integer number of samples and of periods).
    pub window_s: f64,
    /// Controllers to sweep.
    pub modes: Vec<Mode>,
    /// Plants to sweep.
    pub plants: Vec<PlantVariant>,
    /// `continuous` (one run per mode and plant, stepping the frequency, as the paper's
    /// experiment; the network keeps learning from step to step) or `independent` (every
    /// frequency from a fresh state, in parallel).
    pub form: SweepForm,
    /// Run the oracle beside the curves: `hybrid-fixed` designed on the simulated plant, on
    /// every plant of the sweep (every drawn plant of `havis robustness`), so that every
    /// curve carries its ratio to it. `false` saves one run per plant.
    pub oracle: bool,
}

/// How a sweep steps through its frequencies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SweepForm {
    /// One run per (mode, plant); the frequency steps at an upper turning point of the base.
    Continuous,
    /// Every point from rest: settle, then measure; points run in parallel.
    Independent,
}

impl SweepForm {
    /// The TOML name.
    pub fn as_str(&self) -> &'static str {
        match self {
            SweepForm::Continuous => "continuous",
            SweepForm::Independent => "independent",
        }
    }
}

impl Default for Sweep {
    fn default() -> Self {
        Self {
            start_hz: 0.5,
            stop_hz: 50.0,
            step_hz: 0.5,
            max_amplitude_m: havis_core::excitation::REF_MAX_AMPLITUDE_M,
            max_accel_mps2: havis_core::excitation::REF_MAX_ACCEL_MPS2,
            settle_s: 5.0,
            window_s: 2.0,
            modes: Mode::ALL.to_vec(),
            plants: vec![PlantVariant::Nominal, PlantVariant::Drifted],
            form: SweepForm::Continuous,
            oracle: true,
        }
    }
}

impl Sweep {
    /// Number of sweep points, `(stop - start) / step + 1` rounded to the nearest integer.
    pub fn point_count(&self) -> usize {
        let n = ((self.stop_hz - self.start_hz) / self.step_hz).round();
        if n.is_finite() && n >= 0.0 {
            n as usize + 1
        } else {
            0
        }
    }

    /// The sweep frequencies `start + i step`, Hz (computed, not accumulated).
    pub fn frequencies_hz(&self) -> Vec<f64> {
        (0..self.point_count()).map(|i| self.start_hz + i as f64 * self.step_hz).collect()
    }

    /// Base displacement amplitude at `freq_hz`: `min(max_amplitude_m, max_accel_mps2 / w^2)`.
    pub fn amplitude_m(&self, freq_hz: f64) -> f64 {
        let w = 2.0 * core::f64::consts::PI * freq_hz;
        if w > 0.0 {
            (self.max_accel_mps2 / (w * w)).min(self.max_amplitude_m)
        } else {
            self.max_amplitude_m
        }
    }
}

/// Which plant model the simulation integrates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantModel {
    /// Linear 1-DOF with the coil's electrical state (eq. 15/17), exact ZOH.
    Linear,
    /// Adiabatic air spring (eq. 6) with actuator saturation.
    Nonlinear,
    /// The experimental rig: 2-DOF with the base on its own springs.
    Rig,
}

/// `[sensors]`: accelerometers, converters and amplifier.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sensors {
    /// White noise added to each accelerometer, m/s^2 rms.
    pub noise_rms_mps2: f64,
    /// Accelerometer ADC resolution, bits (2..=24).
    pub adc_bits: u32,
    /// Accelerometer ADC half range, m/s^2.
    pub adc_full_scale_mps2: f64,
    /// Actuator DAC resolution, bits (2..=24).
    pub dac_bits: u32,
    /// Actuator DAC half range, V.
    pub dac_full_scale_v: f64,
    /// Power amplifier voltage gain, V/V.
    pub amplifier_gain: f64,
}

impl Default for Sensors {
    fn default() -> Self {
        let r = SensorConfig::REFERENCE;
        Self {
            noise_rms_mps2: r.noise_rms_mps2,
            adc_bits: r.accel.bits,
            adc_full_scale_mps2: r.accel.full_scale,
            dac_bits: r.dac.bits,
            dac_full_scale_v: r.dac.full_scale,
            amplifier_gain: r.amplifier_gain,
        }
    }
}

impl Sensors {
    /// The accelerometer ADC scale.
    pub fn adc(&self) -> ConverterScale {
        ConverterScale { bits: self.adc_bits, full_scale: self.adc_full_scale_mps2 }
    }

    /// The actuator DAC scale.
    pub fn dac(&self) -> ConverterScale {
        ConverterScale { bits: self.dac_bits, full_scale: self.dac_full_scale_v }
    }

    /// The core's sensor configuration, noise seeded with `seed`.
    pub fn config(&self, seed: u64) -> SensorConfig {
        SensorConfig {
            accel: self.adc(),
            dac: self.dac(),
            amplifier_gain: self.amplifier_gain,
            noise_rms_mps2: self.noise_rms_mps2,
            seed,
        }
    }
}

/// `[controller]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Controller {
    /// `[controller.gains]`.
    pub gains: GainsSection,
    /// `[controller.conditioning]`.
    pub conditioning: Conditioning,
    /// `[controller.hybrid_paper]`: the network of the paper's hybrid (`hybrid-paper`), the
    /// core's configuration and the linear law.
    pub hybrid_paper: HybridPaperSection,
    /// `[controller.skyhook]`: the gains of the `skyhook` mode, `V = -(Kv x1' + Ka x1'')`: the
    /// core's own configuration (keys `Kv`, `Ka`).
    pub skyhook: SkyhookConfig,
    /// `[controller.fxlms]`: the adaptive FIR of the `fxlms` mode (its mass feedback is the
    /// linear gains' `Kp`, `Kv`, `Ka`, `Kj`): the core's own configuration, read through
    /// havis-core's `serde` feature; its `voltage_limit_v` is not a key (the plant's is used).
    pub fxlms: FxlmsConfig,
    /// `[controller.hybrid]`: the adaptive part of the default `hybrid` mode, whose fixed law
    /// is the `feedforward` mode's (mass gains of `[controller.gains]`, base gains from the
    /// `[design]` model), and `[controller.hybrid.estimator]`: the core's own configuration;
    /// its `voltage_limit_v` and the estimator's `noise_rms_mps2` are not keys (the plant's
    /// limit is used, the sensors' noise is set where a loop is built, `setup::for_sensors`).
    pub hybrid: HybridConfig,
}

impl Controller {
    /// Every mode's settings from its section, at the plant's coil voltage limit (the
    /// network's seed is `seed ^ HybridPaperConfig::DEFAULT.seed`, so that it differs from the
    /// noise seed): the core's [`ModeSettings`], which the registry validates
    /// ([`ModeSettings::check`]) and builds from.
    pub fn settings(&self, seed: u64, voltage_limit_v: f64) -> ModeSettings {
        let voltage_limit_v = voltage_limit_v as f32;
        ModeSettings {
            hybrid_paper: HybridPaperConfig {
                seed: seed ^ HybridPaperConfig::DEFAULT.seed,
                voltage_limit_v,
                ..self.hybrid_paper.config
            },
            hybrid: HybridConfig { voltage_limit_v, ..self.hybrid },
            skyhook: self.skyhook,
            fxlms: FxlmsConfig { voltage_limit_v, ..self.fxlms },
        }
    }
}

/// `[controller.gains]`: `tune_at_hz`, or the seven gains by name (a missing gain is 0).
///
/// Without the table the default is `tune_at_hz = 10`; with it, only what it says (no
/// field-level default of `tune_at_hz`, so `Kv = 500` alone means fixed gains).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // Kp..Kab are eq. (23)'s gains, see havis_core::controller::gains::Gains.
pub struct GainsSection {
    /// Tune the linear controller at this frequency, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tune_at_hz: Option<f64>,
    #[serde(default, rename = "Kp", skip_serializing_if = "Option::is_none")]
    pub kp: Option<f64>,
    #[serde(default, rename = "Kv", skip_serializing_if = "Option::is_none")]
    pub kv: Option<f64>,
    #[serde(default, rename = "Ka", skip_serializing_if = "Option::is_none")]
    pub ka: Option<f64>,
    #[serde(default, rename = "Kj", skip_serializing_if = "Option::is_none")]
    pub kj: Option<f64>,
    #[serde(default, rename = "Kpb", skip_serializing_if = "Option::is_none")]
    pub kpb: Option<f64>,
    #[serde(default, rename = "Kvb", skip_serializing_if = "Option::is_none")]
    pub kvb: Option<f64>,
    #[serde(default, rename = "Kab", skip_serializing_if = "Option::is_none")]
    pub kab: Option<f64>,
}

impl Default for GainsSection {
    fn default() -> Self {
        Self { tune_at_hz: Some(10.0), kp: None, kv: None, ka: None, kj: None, kpb: None, kvb: None, kab: None }
    }
}

/// What the linear controller's gains are: tuned at a frequency, or given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GainsSpec {
    /// Tune at this frequency (the paper's "fixed gain tuned at 10 Hz"), Hz.
    TuneAt(f64),
    /// These gains.
    Fixed(Gains),
}

impl GainsSection {
    /// The given gains in eq. (23)'s order, `None` where not given.
    pub fn named(&self) -> [Option<f64>; 7] {
        [self.kp, self.kv, self.ka, self.kj, self.kpb, self.kvb, self.kab]
    }

    /// `TuneAt` if `tune_at_hz` is set (validation refuses it together with named gains),
    /// else the named gains with the missing ones 0.
    pub fn spec(&self) -> GainsSpec {
        match self.tune_at_hz {
            Some(f) => GainsSpec::TuneAt(f),
            None => GainsSpec::Fixed(Gains::from_array(self.named().map(|g| g.unwrap_or(0.0)))),
        }
    }
}

/// `[controller.conditioning]`: corner frequencies of the digital signal conditioning.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Conditioning {
    /// Corner of the leaky integrators, Hz (< `sweep.start_hz`).
    pub integrator_corner_hz: f64,
    /// Bandwidth of the jerk differentiator, Hz (10 Hz .. 0.45 `rate_hz`).
    pub jerk_bandwidth_hz: f64,
}

impl Default for Conditioning {
    fn default() -> Self {
        let c = ConditionerConfig::REFERENCE;
        Self { integrator_corner_hz: c.integrator_corner_hz, jerk_bandwidth_hz: c.jerk_bandwidth_hz }
    }
}

impl Conditioning {
    /// The core's conditioning configuration at sampling rate `fs_hz`.
    pub fn config(&self, fs_hz: f64) -> ConditionerConfig {
        ConditionerConfig {
            fs_hz,
            integrator_corner_hz: self.integrator_corner_hz,
            jerk_bandwidth_hz: self.jerk_bandwidth_hz,
        }
    }
}

/// `[controller.hybrid_paper]`: online learning of the paper's hybrid's network: the core's
/// `HybridPaperConfig` (its seed, voltage limit, input scales and update blocks are not keys,
/// see [`Controller::settings`]) and the hybrid's `linear_law`, a key of the same table
/// (`own_keys.rs`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct HybridPaperSection {
    /// The core's configuration: every key of the table but `linear_law`.
    #[serde(flatten)]
    pub config: HybridPaperConfig,
    /// Which terms of eq. (23) form the hybrid's linear law, i.e. the error signal the
    /// network learns from: `mass` (Kp, Kv, Ka, Kj; the base gains set to 0) or `all`.
    pub linear_law: LinearLaw,
}

impl<'de> Deserialize<'de> for HybridPaperSection {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = HybridPaperSection;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("the [controller.hybrid_paper] table")
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<HybridPaperSection, A::Error> {
                let (config, linear_law) = own_keys::read(map)?;
                Ok(HybridPaperSection { config, linear_law })
            }
        }
        d.deserialize_map(V)
    }
}

/// The terms of eq. (23) kept in the hybrid controller's linear law.
///
/// Feedback-error learning drives `V_L` to zero. With base terms in the law, that nulls
/// `Cm A1 + Cb A0`, i.e. leaves `|X1/X0| = |Cb/Cm|` (0.10-0.23 over the sweep with the gains
/// tuned at 10 Hz, see `DigitalLoop::learned_limit`); with the mass terms only it nulls the
/// mass motion itself and the network learns the base feedforward. `mass` is the default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinearLaw {
    /// Kp, Kv, Ka, Kj as configured; Kpb = Kvb = Kab = 0.
    #[default]
    Mass,
    /// All seven gains as configured.
    All,
}

impl LinearLaw {
    /// Apply to a gain set.
    pub fn apply(&self, g: &Gains) -> Gains {
        match self {
            LinearLaw::Mass => Gains { kpb: 0.0, kvb: 0.0, kab: 0.0, ..*g },
            LinearLaw::All => *g,
        }
    }
}

/// `linear_law`, the own key of `[controller.hybrid_paper]`.
impl<'de> OwnKeys<'de> for LinearLaw {
    const KEYS: &'static [&'static str] = &["linear_law"];

    fn read<A: MapAccess<'de>>(&mut self, _: usize, map: &mut A) -> Result<(), A::Error> {
        *self = map.next_value()?;
        Ok(())
    }
}

/// The decimal value of an `f32` as `f64` (0.02f32 -> 0.02, not 0.019999999552965164), so
/// that a message shows a core field's value as the file wrote it.
pub(super) fn decimal(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

/// `[logging]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Logging {
    /// Write an MCAP log.
    pub mcap: bool,
    /// Which samples of the per-sample topics are kept.
    pub decimation: Decimation,
}

impl Default for Logging {
    fn default() -> Self {
        Self { mcap: true, decimation: Decimation::Every(80) }
    }
}

/// Every n-th sample (`decimation = 20`) or all of them (`decimation = "full"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decimation {
    /// Keep samples 0, n, 2n, ... (n >= 1; validation refuses 0).
    Every(u32),
    /// Keep every sample.
    Full,
}

impl Decimation {
    /// The step between kept samples (1 for `Full`).
    pub fn factor(&self) -> u64 {
        match *self {
            Decimation::Every(n) => u64::from(n.max(1)),
            Decimation::Full => 1,
        }
    }

    /// Is sample number `index` (counted from 0) kept?
    pub fn keeps(&self, index: u64) -> bool {
        index.is_multiple_of(self.factor())
    }
}

impl Serialize for Decimation {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match *self {
            Decimation::Every(n) => s.serialize_u32(n),
            Decimation::Full => s.serialize_str("full"),
        }
    }
}

impl<'de> Deserialize<'de> for Decimation {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Decimation;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an integer >= 1 or the string \"full\"")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Decimation, E> {
                match u32::try_from(v) {
                    Ok(n) if n >= 1 => Ok(Decimation::Every(n)),
                    _ => Err(E::invalid_value(de::Unexpected::Signed(v), &self)),
                }
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Decimation, E> {
                match u32::try_from(v) {
                    Ok(n) if n >= 1 => Ok(Decimation::Every(n)),
                    _ => Err(E::invalid_value(de::Unexpected::Unsigned(v), &self)),
                }
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Decimation, E> {
                if v == "full" {
                    Ok(Decimation::Full)
                } else {
                    Err(E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(V)
    }
}
