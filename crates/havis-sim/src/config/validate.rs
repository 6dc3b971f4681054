//! Range and consistency checks of a parsed scenario.
//!
//! # Design
//! One check per key, in file order, stopping at the first failure (the CLI prints one error;
//! fixing it and re-running is the loop). Each check names the full key path and the allowed
//! range in words. Physical parameters are checked by `havis-core`'s own `validate()`.

use havis_core::controller::fxlms::REFERENCE_MAX_TAPS;
use havis_core::controller::registry::ControllerDesign;

use crate::lockin;

use super::types::decimal;
use super::{ConfigError, Mode, PlantVariant, Scenario};

/// A list of names that must be non-empty and free of repeats (`sweep.modes`,
/// `evaluate.plants`, ...); `all` is what the message offers.
pub(super) fn distinct<T: PartialEq>(
    key: &str,
    list: &[T],
    name: impl Fn(&T) -> &'static str,
    all: &[&str],
) -> Result<(), ConfigError> {
    if list.is_empty() {
        return Err(ConfigError::at(key, format!("is empty: give at least one of {}", all.join(", "))));
    }
    if let Some(i) = (1..list.len()).find(|&i| list[..i].contains(&list[i])) {
        return Err(ConfigError::at(format!("{key}[{i}]"), format!("\"{}\" is repeated", name(&list[i]))));
    }
    Ok(())
}

/// Sampling rates the controller is specified for, Hz (the range the conditioning and the network are specified for: 1-20 kHz).
pub const RATE_RANGE_HZ: (f64, f64) = (1000.0, 20000.0);

/// The conditioner's lowest integrator corner, Hz (`havis_core::conditioning`'s range
/// [0.001, 5] Hz); `sweep.start_hz` must lie above it.
pub const MIN_INTEGRATOR_CORNER_HZ: f64 = 0.001;

/// Largest sweep: 10 000 points is 100x the reference and still minutes of simulation.
pub const MAX_SWEEP_POINTS: usize = 10_000;

/// Tolerance of "an integer number of samples / periods": the float error of `f * T` for
/// `T` up to 1e3 s is < 1e-12 relative, so 1e-9 only rejects genuinely fractional values.
pub const INTEGER_TOL: f64 = 1e-9;

/// Longest settling or lock-in window of one sweep point, s: one hour, 720 times the
/// reference's 5 s settling; at 2 kHz that is 7.2 M samples per point, seconds of wall time,
/// where 1e7 s would be 20 G samples (hours) for a single point.
pub const MAX_POINT_S: f64 = 3600.0;

/// How far a `[plant]` parameter may be from its reference value, as a factor either way:
/// 1e6. The isolator of the reference is 72 kg on 3 air springs; a million times heavier or
/// stiffer (or a millionth) is no longer a plant the controller's 1-20 kHz loop and its
/// plant-scaled gain ranges can describe: at 1e300 kg the gain ranges collapse to [0, 0] and
/// at 1e300 Pa the discretisation needs ||A T|| of 1e294.
pub const PLANT_FACTOR: f64 = 1e6;

/// `v` as text, compact: shortest round-trip form, in exponent notation when the plain form
/// is long and the exponent form shorter (1e300, not 301 digits).
pub fn num(v: f64) -> String {
    havis_core::params::Compact(v).to_string()
}

/// `v` to four significant figures, compactly: a derived value (a natural frequency, an LSB),
/// where the keys' own values are shown as written ([`num`]).
pub fn num4(v: f64) -> String {
    num(format!("{v:.3e}").parse().unwrap_or(v))
}

/// Every numeric `[plant]` key with its value in `p` and in the reference plant, by the
/// names the file uses (`PlantParams`' serde form, so a field added there is here too).
pub fn plant_keys(p: &havis_core::params::PlantParams) -> Vec<(String, f64, f64)> {
    let (Ok(serde_json::Value::Object(got)), Ok(serde_json::Value::Object(reference))) =
        (serde_json::to_value(p), serde_json::to_value(havis_core::params::PlantParams::REFERENCE))
    else {
        return Vec::new();
    };
    reference.iter().filter_map(|(key, r)| Some((key.clone(), got.get(key)?.as_f64()?, r.as_f64()?))).collect()
}

/// A value as a message shows it: numbers compactly ([`num`]: `1e300`, not 301 digits).
pub(super) trait Shown {
    /// The text.
    fn shown(&self) -> String;
}
impl Shown for f64 {
    fn shown(&self) -> String {
        num(*self)
    }
}
impl Shown for &f64 {
    fn shown(&self) -> String {
        num(**self)
    }
}
impl Shown for usize {
    fn shown(&self) -> String {
        self.to_string()
    }
}
impl Shown for u32 {
    fn shown(&self) -> String {
        self.to_string()
    }
}
impl Shown for String {
    fn shown(&self) -> String {
        self.clone()
    }
}

impl Shown for u64 {
    fn shown(&self) -> String {
        self.to_string()
    }
}

fn check(ok: bool, key: &str, value: f64, allowed: &str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::at(key, format!("= {}: must be {allowed}", num(value))))
    }
}

/// Each numeric `[plant]` key within [`PLANT_FACTOR`] of its reference value (same sign).
fn plant_in_reach(p: &havis_core::params::PlantParams) -> Result<(), ConfigError> {
    for (key, v, r) in plant_keys(p) {
        if r == 0.0 {
            continue;
        }
        let (lo, hi) = ((r / PLANT_FACTOR).abs(), (r * PLANT_FACTOR).abs());
        let ok = v.is_finite() && v.signum() == r.signum() && (lo..=hi).contains(&v.abs());
        if !ok {
            let range =
                if r > 0.0 { format!("[{}, {}]", num(lo), num(hi)) } else { format!("[{}, {}]", num(-hi), num(-lo)) };
            return Err(ConfigError::at(
                format!("plant.{key}"),
                format!(
                    "= {}: must be in {range} (within a factor {} of the reference plant's {}): beyond it the \
                     controller design and the plant's discretisation are numerically impossible",
                    num(v),
                    num(PLANT_FACTOR),
                    num(r)
                ),
            ));
        }
    }
    Ok(())
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    check(v.is_finite() && v > 0.0, key, v, "finite and > 0")
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    check(v.is_finite() && v >= 0.0, key, v, "finite and >= 0")
}

fn near_integer(x: f64) -> bool {
    (x - x.round()).abs() <= INTEGER_TOL * x.abs().max(1.0)
}

impl Scenario {
    /// Check every value; the first bad one is reported with its key path and allowed range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let fs = self.sampling.rate_hz;
        let (lo, hi) = RATE_RANGE_HZ;
        check(fs.is_finite() && (lo..=hi).contains(&fs), "sampling.rate_hz", fs, "in [1000, 20000] Hz")?;
        let nyquist = fs / 2.0;

        let s = &self.sweep;
        // The conditioner's integrator corner must lie below the start and is at least
        // 0.001 Hz (havis_core::conditioning): a lower start has no corner below it (and a
        // 1e-9 Hz period no lock-in window).
        check(
            s.start_hz.is_finite() && s.start_hz > MIN_INTEGRATOR_CORNER_HZ,
            "sweep.start_hz",
            s.start_hz,
            &format!("> {MIN_INTEGRATOR_CORNER_HZ} Hz (the lowest integrator corner, which must lie below it)"),
        )?;
        // The start's own bound first: a start beyond Nyquist is the start's fault, not the
        // (default) stop's.
        check(s.start_hz < nyquist, "sweep.start_hz", s.start_hz, &format!("< rate_hz / 2 ({}) Hz", num(nyquist)))?;
        check(
            s.stop_hz.is_finite() && s.stop_hz >= s.start_hz && s.stop_hz < nyquist,
            "sweep.stop_hz",
            s.stop_hz,
            &format!(">= sweep.start_hz ({}) and < rate_hz / 2 ({}) Hz", num(s.start_hz), num(nyquist)),
        )?;
        positive("sweep.step_hz", s.step_hz)?;
        let steps = (s.stop_hz - s.start_hz) / s.step_hz;
        // Before anything counts the points: 1e-20 Hz steps would overflow the count.
        check(
            steps.is_finite() && steps.round() < MAX_SWEEP_POINTS as f64,
            "sweep.step_hz",
            s.step_hz,
            &format!(
                ">= (stop_hz - start_hz) / {} = {} Hz, for at most {MAX_SWEEP_POINTS} points",
                MAX_SWEEP_POINTS - 1,
                num((s.stop_hz - s.start_hz) / (MAX_SWEEP_POINTS - 1) as f64)
            ),
        )?;
        check(
            near_integer(steps),
            "sweep.stop_hz",
            s.stop_hz,
            &format!("sweep.start_hz + a whole number of sweep.step_hz ({})", num(s.step_hz)),
        )?;
        check(
            s.point_count() <= MAX_SWEEP_POINTS,
            "sweep.step_hz",
            s.step_hz,
            &format!("large enough for at most {MAX_SWEEP_POINTS} points"),
        )?;
        positive("sweep.max_amplitude_m", s.max_amplitude_m)?;
        positive("sweep.max_accel_mps2", s.max_accel_mps2)?;
        non_negative("sweep.settle_s", s.settle_s)?;
        check(s.settle_s <= MAX_POINT_S, "sweep.settle_s", s.settle_s, &format!("in [0, {MAX_POINT_S}] s"))?;
        positive("sweep.window_s", s.window_s)?;
        check(s.window_s <= MAX_POINT_S, "sweep.window_s", s.window_s, &format!("in (0, {MAX_POINT_S}] s"))?;
        let n = s.window_s * fs;
        check(
            near_integer(n),
            "sweep.window_s",
            s.window_s,
            &format!("an integer number of samples at {} Hz (window_s * rate_hz = {})", num(fs), num(n)),
        )?;
        for f in s.frequencies_hz() {
            if let Err(e) = lockin::check_window(n.round() as usize, f, fs) {
                return Err(ConfigError::at(
                    "sweep.window_s",
                    format!(
                        "= {}: must hold an integer number of periods of every sweep frequency: {e}",
                        num(s.window_s)
                    ),
                ));
            }
        }
        distinct("sweep.modes", &s.modes, Mode::as_str, &Mode::ALL.map(|m| m.as_str()))?;
        distinct("sweep.plants", &s.plants, PlantVariant::as_str, &PlantVariant::ALL.map(|p| p.as_str()))?;

        // A derived check (the total stiffness) failing because another parameter is out of
        // its reach blames that parameter (`spring_area_m2 = 1e300` made
        // `actuator_stiffness_n_per_m` the culprit); a key's own error (its sign) stays its.
        if let Err(e) = self.plant.params().validate() {
            if let Err(reach) = plant_in_reach(&self.plant.params()) {
                if reach.key.as_deref() != Some(&format!("plant.{}", e.field)) {
                    return Err(reach);
                }
            }
            return Err(ConfigError::param("plant.", e));
        }
        plant_in_reach(&self.plant.params())?;
        // BaseParams already names its fields `base.*`.
        self.plant.base.validate().map_err(|e| ConfigError::param("plant.", e))?;

        // SensorConfig names its fields as the `[sensors]` keys.
        self.sensors.config(self.seed).validate().map_err(|e| ConfigError::param("sensors.", e))?;

        let g = &self.controller.gains;
        for (name, v) in havis_core::controller::gains::Gains::NAMES.iter().zip(g.named()) {
            if let Some(v) = v {
                check(v.is_finite(), &format!("controller.gains.{name}"), v, "finite")?;
            }
        }
        // Each gain within its plant-scaled range (the core's one check), on every plant a
        // run may use; the hybrid's linear law is a subset of these gains.
        if let super::GainsSpec::Fixed(gains) = g.spec() {
            self.gains_in_range("controller.gains", &gains)?;
        }
        if let Some(f) = g.tune_at_hz {
            check(
                f.is_finite() && f > 0.0 && f < nyquist,
                "controller.gains.tune_at_hz",
                f,
                &format!("> 0 and < rate_hz / 2 ({nyquist}) Hz"),
            )?;
            if g.named().iter().any(Option::is_some) {
                return Err(ConfigError::at(
                    "controller.gains.tune_at_hz",
                    "is given together with named gains (Kp .. Kab): give one or the other",
                ));
            }
        }
        let c = &self.controller.conditioning;
        check(
            c.integrator_corner_hz.is_finite() && c.integrator_corner_hz > 0.0 && c.integrator_corner_hz < s.start_hz,
            "controller.conditioning.integrator_corner_hz",
            c.integrator_corner_hz,
            &format!("> 0 and < sweep.start_hz ({}) Hz", num(s.start_hz)),
        )?;
        // The core checks both corners' own ranges (jerk bandwidth 10 Hz .. 0.45 fs); fs is
        // already inside its [100, 100000] Hz.
        c.config(fs).validate().map_err(|e| ConfigError::param("controller.conditioning.", e))?;
        let nw = &self.controller.hybrid_paper;
        self.starts_in_the_settling(
            "controller.hybrid_paper.hybrid_start_s",
            decimal(nw.config.hybrid_start_s),
            "learning",
        )?;
        let sk = &self.controller.skyhook;
        for (name, v) in [("Kv", sk.kv), ("Ka", sk.ka)] {
            check(v.is_finite(), &format!("controller.skyhook.{name}"), v, "finite")?;
        }
        self.gains_in_range("controller.skyhook", &sk.gains())?;
        let fx = &self.controller.fxlms;
        check(
            (1..=REFERENCE_MAX_TAPS).contains(&fx.taps),
            "controller.fxlms.taps",
            fx.taps as f64,
            &format!("an integer in [1, {REFERENCE_MAX_TAPS}]"),
        )?;
        self.starts_in_the_settling("controller.fxlms.start_s", decimal(fx.start_s), "adaptation")?;
        let rs = &self.controller.hybrid;
        self.starts_in_the_settling("controller.hybrid.start_s", decimal(rs.start_s), "adaptation")?;
        // Every mode's settings with the core's own check (the constructor's, nothing built):
        // the voltage limit is the plant's key, every other field its section's.
        let settings = self.controller.settings(self.seed, self.plant.params.voltage_limit_v);
        for mode in Mode::ALL {
            settings.check(mode, fs).map_err(|e| {
                let section = if e.field == "voltage_limit_v" { "plant." } else { ControllerDesign::section(mode) };
                ConfigError::param(section, e)
            })?;
        }
        // Decimation::Every(0) cannot be deserialised; a value built in code is checked here.
        if self.logging.decimation == super::Decimation::Every(0) {
            return Err(ConfigError::at("logging.decimation", "= 0: must be an integer >= 1 or \"full\""));
        }
        self.validate_base_motion()?;
        // [evaluate] after the checks of its own section: the FIR must be on before the
        // estimators start (the network's start is checked with the section).
        for (mode, key, start) in [
            (Mode::Fxlms, "controller.fxlms.start_s", decimal(self.controller.fxlms.start_s)),
            (Mode::Hybrid, "controller.hybrid.start_s", decimal(self.controller.hybrid.start_s)),
        ] {
            if self.evaluate.modes.contains(&mode) {
                check(
                    start <= self.evaluate.settle_s,
                    "evaluate.settle_s",
                    self.evaluate.settle_s,
                    &format!(">= {key} ({} s), so the estimate sees the adapted loop", num(start)),
                )?;
            }
        }
        self.validate_uncertainty()
    }

    /// An adaptive part's start `start_s` (at `key`) within the sweep's settling time, so that
    /// `what` ("learning", "adaptation") starts before the measurement window.
    fn starts_in_the_settling(&self, key: &str, start_s: f64, what: &str) -> Result<(), ConfigError> {
        let settle_s = self.sweep.settle_s;
        check(
            start_s.is_finite() && start_s >= 0.0 && start_s <= settle_s,
            key,
            start_s,
            &format!(">= 0 and <= sweep.settle_s ({} s), so {what} starts before the window", num(settle_s)),
        )
    }

    /// Each gain of `gains` within its plant-scaled range (the core's one check) on every
    /// plant a run may use; errors name `{section}.{gain}`.
    fn gains_in_range(&self, section: &str, gains: &havis_core::controller::gains::Gains) -> Result<(), ConfigError> {
        for variant in super::PlantVariant::ALL {
            if let Err(e) = gains.check_range(&self.plant.params_for(variant)) {
                return Err(ConfigError::at(
                    format!("{section}.{}", e.gain),
                    format!(
                        "= {:e}: must be in [{:.4e}, {:.4e}] {} on the {} plant (beyond it the loop would have \
                         a closed-loop pole above 2 pi x 10 MHz, 100 x the highest sampling rate)",
                        e.value,
                        -e.max_abs,
                        e.max_abs,
                        e.unit,
                        variant.as_str()
                    ),
                ));
            }
        }
        Ok(())
    }
}
