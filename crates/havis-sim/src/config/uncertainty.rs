//! `[uncertainty]`: the plant population of `havis robustness` (Monte Carlo over the plant).
//!
//! # Design
//! One distribution per uncertain parameter (the payload, the air spring's pressure, volume
//! and bellows stiffness, the damping, the actuator's force constant, the coil's resistance
//! and inductance, the accelerometer noise), each drawn independently around the `[plant]`
//! (or `[sensors]`) value the controller was designed for: the controller keeps the nominal
//! model, as for the drifted plant. A distribution is an inline table tagged by `dist`:
//!
//! - `{ dist = "fixed" }`: the nominal value;
//! - `{ dist = "uniform", low = -20.0, high = 50.0 }`: an offset uniform in `[low, high]`;
//! - `{ dist = "normal", sd = 5.0, mean = 0.0, truncate_sd = 3.0 }`: an offset normal with
//!   that mean and standard deviation, truncated to `mean +/- truncate_sd sd` (a draw outside
//!   is drawn again).
//!
//! Offsets are in percent of the nominal value (`unit = "percent"`, the default: value =
//! nominal (1 + offset / 100)) or in the parameter's own SI unit (`unit = "absolute"`: value
//! = nominal + offset). Every distribution has a bounded support, and validation refuses one
//! whose support reaches a non-physical plant (a mass <= 0, a negative damping, a total
//! stiffness <= 0, ...) with its key path and the value it would reach: no drawn plant can be
//! refused later, no NaN can come out of one. A key left out takes its default, as
//! everywhere in a scenario; `{ dist = "fixed" }` switches a parameter off.

use havis_core::params::{non_negative, ParamError, PlantParams};
use serde::{Deserialize, Serialize};

use super::validate::{num, Shown};
use super::{ConfigError, Scenario};

/// Largest plant population: 10^6 plants is ~2 days of a 2-core machine with the default
/// frequency set; more is a mistake.
pub const MAX_SAMPLES: u64 = 1_000_000;

/// Longest frequency list (the full `[sweep]` grid is 100 points).
pub const MAX_FREQUENCIES: usize = 1000;

/// Offsets in percent are limited to this range: beyond +1000 % the "uncertain plant" is a
/// different machine, below -100 % the value changes sign.
pub const PERCENT_RANGE: (f64, f64) = (-100.0, 1000.0);

/// Truncation of a normal distribution, in standard deviations.
pub const TRUNCATE_SD_RANGE: (f64, f64) = (1.0, 6.0);

/// The uncertain parameters in the order of [`Uncertainty::dists`] (the `[plant]` field names
/// and `[sensors] noise_rms_mps2`).
pub const UNCERTAIN_PARAMS: [&str; 9] = [
    "mass_kg",
    "pressure_pa",
    "volume_m3",
    "bellows_stiffness_n_per_m",
    "damping_n_s_per_m",
    "force_constant_n_per_a",
    "resistance_ohm",
    "inductance_h",
    "noise_rms_mps2",
];

/// How a distribution's offsets are counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Unit {
    /// Percent of the nominal value: value = nominal (1 + offset / 100).
    #[default]
    Percent,
    /// The parameter's SI unit (kg, Pa, m^3, N/m, N s/m, N/A, ohm, H, m/s^2): value = nominal + offset.
    Absolute,
}

fn three() -> f64 {
    3.0
}

/// The distribution of one parameter's offset from its nominal value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "dist", rename_all = "lowercase", deny_unknown_fields)]
pub enum Dist {
    /// Always the nominal value.
    Fixed,
    /// Uniform offset in `[low, high]`.
    Uniform {
        /// Lowest offset.
        low: f64,
        /// Highest offset.
        high: f64,
        /// Percent of nominal (default) or absolute.
        #[serde(default)]
        unit: Unit,
    },
    /// Normal offset, truncated to `mean +/- truncate_sd sd` (redrawn outside).
    Normal {
        /// Standard deviation of the offset (0 gives `mean`).
        sd: f64,
        /// Mean offset (default 0).
        #[serde(default)]
        mean: f64,
        /// Truncation, standard deviations (default 3, allowed 1..=6).
        #[serde(default = "three")]
        truncate_sd: f64,
        /// Percent of nominal (default) or absolute.
        #[serde(default)]
        unit: Unit,
    },
}

impl Dist {
    /// A uniform offset in percent of nominal.
    pub const fn uniform_pct(low: f64, high: f64) -> Self {
        Dist::Uniform { low, high, unit: Unit::Percent }
    }

    /// The `dist` name.
    pub fn kind(&self) -> &'static str {
        match self {
            Dist::Fixed => "fixed",
            Dist::Uniform { .. } => "uniform",
            Dist::Normal { .. } => "normal",
        }
    }

    /// The offset's support `[lo, hi]` (`(0, 0)` for `fixed`).
    pub fn offset_range(&self) -> (f64, f64) {
        match *self {
            Dist::Fixed => (0.0, 0.0),
            Dist::Uniform { low, high, .. } => (low, high),
            Dist::Normal { sd, mean, truncate_sd, .. } => (mean - truncate_sd * sd, mean + truncate_sd * sd),
        }
    }

    /// The parameter's value at `offset` from `nominal`.
    pub fn value(&self, nominal: f64, offset: f64) -> f64 {
        match self {
            Dist::Fixed => nominal,
            Dist::Uniform { unit, .. } | Dist::Normal { unit, .. } => match unit {
                Unit::Percent => nominal * (1.0 + offset / 100.0),
                Unit::Absolute => nominal + offset,
            },
        }
    }

    /// Smallest and largest value the parameter can take around `nominal`.
    pub fn value_range(&self, nominal: f64) -> (f64, f64) {
        let (lo, hi) = self.offset_range();
        let (a, b) = (self.value(nominal, lo), self.value(nominal, hi));
        (a.min(b), a.max(b))
    }

    /// Is the support a single point (every draw is the same value)?
    pub fn is_point(&self) -> bool {
        let (lo, hi) = self.offset_range();
        lo == hi
    }
}

/// `[uncertainty]`: the plant population, the frequencies it is swept at, and the spec.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Uncertainty {
    /// Number of plants drawn (`havis robustness --samples` overrides it).
    pub samples: u64,
    /// Seed of the population: plant `i` is drawn from generators seeded with (seed, i).
    pub seed: u64,
    /// Frequencies of the stepped sine on every plant, Hz (strictly increasing); settling,
    /// window, amplitude rule, form and modes are `[sweep]`'s.
    pub freq_hz: Vec<f64>,
    /// The spec: a plant meets it when max |T| over `spec_band_hz` is <= this.
    pub spec_max_t: f64,
    /// `[low, high]` band of the max |T| (and of the spec), Hz.
    pub spec_band_hz: [f64; 2],
    /// Payload M, kg.
    pub mass_kg: Dist,
    /// Reference pressure P_R (stiffness through the air term), Pa.
    pub pressure_pa: Dist,
    /// Air volume V_R (stiffness through the air term), m^3.
    pub volume_m3: Dist,
    /// Bellows stiffness K0, N/m.
    pub bellows_stiffness_n_per_m: Dist,
    /// Passive damping C0, N s/m.
    pub damping_n_s_per_m: Dist,
    /// Actuator force constant KE, N/A.
    pub force_constant_n_per_a: Dist,
    /// Coil resistance R, ohm.
    pub resistance_ohm: Dist,
    /// Coil inductance L, H.
    pub inductance_h: Dist,
    /// Accelerometer noise (both channels), m/s^2 rms.
    pub noise_rms_mps2: Dist,
}

impl Default for Uncertainty {
    /// The default population (reasons in default.toml): payload -20/+50 %, pressure +/-20 %
    /// (K +/-19 %), damping +/-40 %, force constant normal sd 5 % (truncated at +/-15 %),
    /// resistance -5/+20 %, inductance +/-10 %, noise -50/+100 %; 1000 plants, seed 1,
    /// 17 frequencies over 0.5-50 Hz, spec max |T| <= 0.2 over 0.5-50 Hz.
    fn default() -> Self {
        Self {
            samples: 1000,
            seed: 1,
            freq_hz: vec![0.5, 1.0, 2.0, 3.0, 4.0, 4.5, 5.0, 5.5, 6.0, 6.5, 7.0, 8.0, 10.0, 15.0, 20.0, 30.0, 50.0],
            spec_max_t: 0.2,
            spec_band_hz: [0.5, 50.0],
            mass_kg: Dist::uniform_pct(-20.0, 50.0),
            pressure_pa: Dist::uniform_pct(-20.0, 20.0),
            volume_m3: Dist::Fixed,
            bellows_stiffness_n_per_m: Dist::Fixed,
            damping_n_s_per_m: Dist::uniform_pct(-40.0, 40.0),
            force_constant_n_per_a: Dist::Normal { sd: 5.0, mean: 0.0, truncate_sd: 3.0, unit: Unit::Percent },
            resistance_ohm: Dist::uniform_pct(-5.0, 20.0),
            inductance_h: Dist::uniform_pct(-10.0, 10.0),
            noise_rms_mps2: Dist::uniform_pct(-50.0, 100.0),
        }
    }
}

/// Set the uncertain parameter `name` (one of [`UNCERTAIN_PARAMS`]) in `p` or `noise`.
pub fn set_param(p: &mut PlantParams, noise_rms_mps2: &mut f64, name: &str, v: f64) {
    match name {
        "mass_kg" => p.mass_kg = v,
        "pressure_pa" => p.pressure_pa = v,
        "volume_m3" => p.volume_m3 = v,
        "bellows_stiffness_n_per_m" => p.bellows_stiffness_n_per_m = v,
        "damping_n_s_per_m" => p.damping_n_s_per_m = v,
        "force_constant_n_per_a" => p.force_constant_n_per_a = v,
        "resistance_ohm" => p.resistance_ohm = v,
        "inductance_h" => p.inductance_h = v,
        "noise_rms_mps2" => *noise_rms_mps2 = v,
        _ => {}
    }
}

/// The nominal value of the uncertain parameter `name`.
pub fn nominal_param(p: &PlantParams, noise_rms_mps2: f64, name: &str) -> f64 {
    match name {
        "mass_kg" => p.mass_kg,
        "pressure_pa" => p.pressure_pa,
        "volume_m3" => p.volume_m3,
        "bellows_stiffness_n_per_m" => p.bellows_stiffness_n_per_m,
        "damping_n_s_per_m" => p.damping_n_s_per_m,
        "force_constant_n_per_a" => p.force_constant_n_per_a,
        "resistance_ohm" => p.resistance_ohm,
        "inductance_h" => p.inductance_h,
        "noise_rms_mps2" => noise_rms_mps2,
        _ => f64::NAN,
    }
}

impl Uncertainty {
    /// The distributions in the order of [`UNCERTAIN_PARAMS`].
    pub fn dists(&self) -> [(&'static str, &Dist); 9] {
        [
            ("mass_kg", &self.mass_kg),
            ("pressure_pa", &self.pressure_pa),
            ("volume_m3", &self.volume_m3),
            ("bellows_stiffness_n_per_m", &self.bellows_stiffness_n_per_m),
            ("damping_n_s_per_m", &self.damping_n_s_per_m),
            ("force_constant_n_per_a", &self.force_constant_n_per_a),
            ("resistance_ohm", &self.resistance_ohm),
            ("inductance_h", &self.inductance_h),
            ("noise_rms_mps2", &self.noise_rms_mps2),
        ]
    }
}

fn check(ok: bool, key: &str, shown: impl Shown, allowed: &str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::at(key, format!("= {}: must be {allowed}", shown.shown())))
    }
}

/// The plant and sensor noise with one uncertain parameter at `value`, checked as a plant.
fn physical(scenario: &Scenario, name: &str, value: f64) -> Result<(), ParamError> {
    let mut p = scenario.plant.params();
    let mut noise = scenario.sensors.noise_rms_mps2;
    set_param(&mut p, &mut noise, name, value);
    p.validate()?;
    non_negative("noise_rms_mps2", noise)?;
    // The drawn noise against the ADC's range, as the run's rig checks it.
    havis_core::sim::SensorConfig { noise_rms_mps2: noise, ..scenario.sensors.config(scenario.seed) }.validate()?;
    Ok(())
}

impl Scenario {
    /// `[uncertainty]`: its own ranges, its frequencies against `[sampling]`, `[sweep]` and
    /// the conditioning, and every distribution's support against the physical ranges of
    /// the plant it perturbs.
    pub(super) fn validate_uncertainty(&self) -> Result<(), ConfigError> {
        let u = &self.uncertainty;
        let fs = self.sampling.rate_hz;
        let nyq = fs / 2.0;
        check((1..=MAX_SAMPLES).contains(&u.samples), "uncertainty.samples", u.samples, "in [1, 1000000]")?;
        check(
            !u.freq_hz.is_empty() && u.freq_hz.len() <= MAX_FREQUENCIES,
            "uncertainty.freq_hz",
            format!("a list of {}", u.freq_hz.len()),
            "1 to 1000 frequencies",
        )?;
        let corner = self.controller.conditioning.integrator_corner_hz;
        let window = (self.sweep.window_s * fs).round() as usize;
        for (i, &f) in u.freq_hz.iter().enumerate() {
            let key = format!("uncertainty.freq_hz[{i}]");
            check(
                f.is_finite() && f > corner && f < nyq,
                &key,
                f,
                &format!("> controller.conditioning.integrator_corner_hz ({corner}) and < rate_hz / 2 ({nyq}) Hz"),
            )?;
            if i > 0 {
                let prev = u.freq_hz[i - 1];
                check(
                    f > prev,
                    &key,
                    f,
                    &format!("> the frequency before it ({} Hz): strictly increasing", num(prev)),
                )?;
            }
            let ok = crate::lockin::window_len(window, f, fs).is_ok_and(|n| n <= 10 * window.max(1));
            check(
                ok,
                &key,
                f,
                &format!(
                    "a frequency whose whole periods fill a lock-in window of at most 10 x sweep.window_s ({} s) \
                     at {fs} Hz (e.g. a multiple of 1 / sweep.window_s)",
                    self.sweep.window_s
                ),
            )?;
        }
        check(
            u.spec_max_t.is_finite() && u.spec_max_t > 0.0,
            "uncertainty.spec_max_t",
            u.spec_max_t,
            "finite and > 0",
        )?;
        let [lo, hi] = u.spec_band_hz;
        check(
            lo.is_finite() && hi.is_finite() && lo <= hi && u.freq_hz.iter().any(|f| (lo..=hi).contains(f)),
            "uncertainty.spec_band_hz",
            format!("[{}, {}]", num(lo), num(hi)),
            "[low, high] with low <= high, holding at least one of uncertainty.freq_hz",
        )?;

        let nominal = self.plant.params();
        let noise = self.sensors.noise_rms_mps2;
        for (name, d) in u.dists() {
            let key = format!("uncertainty.{name}");
            match *d {
                Dist::Fixed => continue,
                Dist::Uniform { low, high, unit } => {
                    check(low.is_finite(), &format!("{key}.low"), low, "finite")?;
                    check(
                        high.is_finite() && high >= low,
                        &format!("{key}.high"),
                        high,
                        &format!(">= low ({})", num(low)),
                    )?;
                    if unit == Unit::Percent {
                        let (a, b) = PERCENT_RANGE;
                        check(low >= a, &format!("{key}.low"), low, "in [-100, 1000] %")?;
                        check(high <= b, &format!("{key}.high"), high, "in [-100, 1000] %")?;
                    }
                }
                Dist::Normal { sd, mean, truncate_sd, unit } => {
                    check(sd.is_finite() && sd >= 0.0, &format!("{key}.sd"), sd, "finite and >= 0")?;
                    check(mean.is_finite(), &format!("{key}.mean"), mean, "finite")?;
                    let (a, b) = TRUNCATE_SD_RANGE;
                    check(
                        (a..=b).contains(&truncate_sd),
                        &format!("{key}.truncate_sd"),
                        truncate_sd,
                        "in [1, 6] standard deviations",
                    )?;
                    if unit == Unit::Percent {
                        let (lo, hi) = d.offset_range();
                        let (a, b) = PERCENT_RANGE;
                        check(
                            lo >= a && hi <= b,
                            &format!("{key}.sd"),
                            sd,
                            &format!(
                                "such that mean +/- truncate_sd sd stays in [-100, 1000] % (it spans [{}, {}] %)",
                                num(lo),
                                num(hi)
                            ),
                        )?;
                    }
                }
            }
            // Both ends of the support must be a physical plant (every field's check is
            // monotone in the value, so the ends bound every draw).
            let base = nominal_param(&nominal, noise, name);
            let (olo, ohi) = d.offset_range();
            for (end, offset) in [("low", olo), ("high", ohi)] {
                let v = d.value(base, offset);
                if let Err(why) = physical(self, name, v) {
                    let sub = match d {
                        Dist::Normal { .. } => "sd",
                        _ => end,
                    };
                    return Err(ConfigError::at(
                        format!("{key}.{sub}"),
                        format!(
                            "reaches {name} = {} at the {end} end of its distribution (offset {}{}): {why}; \
                             narrow the distribution",
                            num(v),
                            num(offset),
                            if matches!(
                                d,
                                Dist::Uniform { unit: Unit::Percent, .. } | Dist::Normal { unit: Unit::Percent, .. }
                            ) {
                                " %"
                            } else {
                                ""
                            }
                        ),
                    ));
                }
            }
        }
        // Jointly: the total stiffness K = K0 + P_R A^2 m / V_R + Ky grows with K0 and P_R and
        // falls with V_R, so its smallest value is at (K0 low, P_R low, V_R high).
        let mut p = nominal;
        let mut n = noise;
        let corner_of = |d: &Dist, base: f64, low: bool| {
            let (a, b) = d.value_range(base);
            if low {
                a
            } else {
                b
            }
        };
        set_param(
            &mut p,
            &mut n,
            "bellows_stiffness_n_per_m",
            corner_of(&u.bellows_stiffness_n_per_m, nominal.bellows_stiffness_n_per_m, true),
        );
        set_param(&mut p, &mut n, "pressure_pa", corner_of(&u.pressure_pa, nominal.pressure_pa, true));
        set_param(&mut p, &mut n, "volume_m3", corner_of(&u.volume_m3, nominal.volume_m3, false));
        let k = p.stiffness_n_per_m();
        check(
            k.is_finite() && k > 0.0,
            "uncertainty.pressure_pa",
            format!("{:?}", u.pressure_pa),
            &format!(
                "such that the total stiffness K = Keq + Ky stays > 0 with bellows_stiffness_n_per_m, pressure_pa \
                 and volume_m3 at their softest ends together (there K = {k} N/m)"
            ),
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> ConfigError {
        Scenario::from_toml(text, Some("u.toml")).unwrap_err()
    }

    #[test]
    fn a_non_physical_plant_in_reach_is_refused_by_key_and_line() {
        // Absolute offsets down to -100 kg reach a negative payload.
        let e = err("[uncertainty]\nmass_kg = { dist = \"uniform\", low = -100.0, high = 0.0, unit = \"absolute\" }\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.mass_kg.low"), "{e}");
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.message.contains("mass_kg = -28") && e.message.contains("> 0"), "{e}");
        // A normal reaches it through its truncation: 3 x 30 kg below 72 kg.
        let e = err("[uncertainty]\nmass_kg = { dist = \"normal\", sd = 30.0, unit = \"absolute\" }\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.mass_kg.sd"), "{e}");
        // ...and a narrower truncation makes it physical.
        Scenario::from_toml(
            "[uncertainty]\nmass_kg = { dist = \"normal\", sd = 30.0, truncate_sd = 2.0, unit = \"absolute\" }\n",
            None,
        )
        .unwrap();
        // Negative damping, below -100 %, a negative noise.
        let e = err("[uncertainty]\ndamping_n_s_per_m = { dist = \"uniform\", low = -700.0, high = 0.0, unit = \"absolute\" }\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.damping_n_s_per_m.low"), "{e}");
        let e = err("[uncertainty]\ninductance_h = { dist = \"uniform\", low = -120.0, high = 0.0 }\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.inductance_h.low"), "{e}");
        assert!(e.message.contains("[-100, 1000] %"), "{e}");
        let e = err("[uncertainty]\nnoise_rms_mps2 = { dist = \"normal\", sd = 50.0, mean = -50.0 }\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.noise_rms_mps2.sd"), "{e}");
        // Each alone is physical, together the stiffness goes negative.
        let both = "[uncertainty]\nbellows_stiffness_n_per_m = { dist = \"uniform\", low = -100.0, high = 0.0 }\npressure_pa = { dist = \"uniform\", low = -99.0, high = 0.0 }\n";
        let e = err(both);
        assert_eq!(e.key.as_deref(), Some("uncertainty.pressure_pa"), "{e}");
        assert!(e.message.contains("K = Keq + Ky"), "{e}");
    }

    #[test]
    fn own_keys_have_their_ranges() {
        let e = err("[uncertainty]\nsamples = 0\n");
        assert_eq!((e.key.as_deref(), e.line), (Some("uncertainty.samples"), Some(2)), "{e}");
        let e = err("[uncertainty]\nfreq_hz = [1.0, 3.0, 2.0]\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.freq_hz[2]"), "{e}");
        let e = err("[uncertainty]\nfreq_hz = [1.0, 1500.0]\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.freq_hz[1]"), "{e}");
        let e = err("[uncertainty]\nfreq_hz = []\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.freq_hz"), "{e}");
        let e = err("[uncertainty]\nspec_max_t = -1.0\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.spec_max_t"), "{e}");
        let e = err("[uncertainty]\nspec_band_hz = [60.0, 70.0]\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.spec_band_hz"), "{e}");
        let e = err("[uncertainty]\nmass_kg = { dist = \"uniform\", low = 10.0, high = -10.0 }\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.mass_kg.high"), "{e}");
        let e = err("[uncertainty]\nmass_kg = { dist = \"normal\", sd = 1.0, truncate_sd = 10.0 }\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.mass_kg.truncate_sd"), "{e}");
        // serde: unknown distribution, unknown key, unknown parameter.
        let e = err("[uncertainty]\nmass_kg = { dist = \"cauchy\" }\n");
        assert!(e.key.as_deref().is_some_and(|k| k.starts_with("uncertainty.mass_kg")), "{e}");
        let e = err("[uncertainty]\nmass_kg = { dist = \"uniform\", low = 0.0, high = 1.0, width = 2.0 }\n");
        assert!(e.message.contains("width"), "{e}");
        let e = err("[uncertainty]\nheat_ratio = { dist = \"fixed\" }\n");
        assert_eq!(e.key.as_deref(), Some("uncertainty.heat_ratio"), "{e}");
    }
}
