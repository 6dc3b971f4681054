//! Physical parameters of the isolator (paper section 2, docs/plant.md).
//!
//! # Design
//! Plain configuration data in SI units, validated once by [`PlantParams::validate`]; every
//! model constructor calls it, so no model is ever built from a non-finite or non-physical
//! value. The reference values reproduce what the paper reports: 1.2 kgf/cm^2 in three air
//! springs, uncontrolled peak transmissibility 4.06 at 5.5 Hz, and Kpb = 10 285 = K R / KE.

use core::fmt;

/// Standard gravity, m/s^2 (used only to derive the reference payload).
pub const G_N_PER_KG: f64 = 9.806_65;

/// Why a parameter was refused: the field, its value and the allowed range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamError {
    /// Name of the offending field, as in the configuration (`mass_kg`, ...).
    pub field: &'static str,
    /// The refused value.
    pub value: f64,
    /// The allowed range, in words (`"finite and > 0"`).
    pub allowed: &'static str,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}: must be {}", self.field, Compact(self.value), self.allowed)
    }
}

/// A number as messages show it: the shortest round-trip form, in exponent notation when the
/// plain form is longer than 10 characters and the exponent form shorter (`1e300`, not 301
/// digits; `0.0005` and `40000` as written).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Compact(pub f64);

impl fmt::Display for Compact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        /// Counts the bytes a formatting would write (no allocation: the core is `no_std`).
        struct Len(usize);
        impl fmt::Write for Len {
            fn write_str(&mut self, s: &str) -> fmt::Result {
                self.0 += s.len();
                Ok(())
            }
        }
        let (mut plain, mut exp) = (Len(0), Len(0));
        fmt::write(&mut plain, format_args!("{}", self.0))?;
        fmt::write(&mut exp, format_args!("{:e}", self.0))?;
        if plain.0 > 10 && exp.0 < plain.0 {
            write!(f, "{:e}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

impl core::error::Error for ParamError {}

/// Check that `value` is finite and strictly positive.
pub fn positive(field: &'static str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ParamError { field, value, allowed: "finite and > 0" })
    }
}

/// Check that `value` is finite and not negative.
pub fn non_negative(field: &'static str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(ParamError { field, value, allowed: "finite and >= 0" })
    }
}

/// Check that `value` is finite (any sign).
pub fn finite(field: &'static str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ParamError { field, value, allowed: "finite" })
    }
}

/// Check that `value` lies in `[lo, hi]` (finite).
pub fn in_range(field: &'static str, value: f64, lo: f64, hi: f64, allowed: &'static str) -> Result<f64, ParamError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(ParamError { field, value, allowed })
    }
}

/// The 1-DOF isolator: payload on three air springs plus one electromagnetic actuator.
///
/// With the `serde` feature this is the scenario's `[plant]` table and the bindings' plant
/// input: the field names are the keys, a missing key takes its [`PlantParams::REFERENCE`]
/// value, an unknown key is refused. Ranges are checked by [`PlantParams::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct PlantParams {
    /// Payload mass M, kg.
    pub mass_kg: f64,
    /// Effective area A_R = A_V of one air spring, m^2 (A_Req = A_Veq = 3 A_R).
    pub spring_area_m2: f64,
    /// Number of air springs in parallel (3 in the paper).
    pub spring_count: f64,
    /// Reference absolute pressure P_R, Pa.
    pub pressure_pa: f64,
    /// Ratio of specific heats m (adiabatic exponent).
    pub heat_ratio: f64,
    /// Bellows stiffness K0, N/m.
    pub bellows_stiffness_n_per_m: f64,
    /// Actuator displacement stiffness Ky, N/m (negative for a permanent magnet).
    pub actuator_stiffness_n_per_m: f64,
    /// Volume V_R of springs plus surge tank at reference pressure, m^3.
    pub volume_m3: f64,
    /// Passive damping C0, N s/m.
    pub damping_n_s_per_m: f64,
    /// Actuator current stiffness KE, N/A.
    pub force_constant_n_per_a: f64,
    /// Coil resistance R, ohm.
    pub resistance_ohm: f64,
    /// Coil inductance L, H.
    pub inductance_h: f64,
    /// Amplifier output limit, V (symmetric).
    pub voltage_limit_v: f64,
}

impl PlantParams {
    /// The reference plant of docs/plant.md.
    ///
    /// - M = 3 * 117.7 kPa (1.2 kgf/cm^2 gauge) * 20 cm^2 / g = 72.0 kg.
    /// - P_R = 117.7 kPa + 101.3 kPa = 219 kPa absolute.
    /// - V_R = 1.2863e-4 m^3 puts K = K0 + P_R A_Req m A_Veq / V_R + Ky at 88.8 kN/m, i.e.
    ///   a natural frequency sqrt(K/M)/2pi = 5.59 Hz.
    /// - C0 = 647.4 N s/m is a damping ratio of 0.128: peak |T| 4.06 at 5.51 Hz.
    /// - KE = K R / 10 285, so that the paper's Kpb = 10 285 cancels the constant term of the
    ///   numerator of eq. (24).
    /// - L = 6 mH with R = 3 ohm puts the electrical pole at R/(2 pi L) = 79.6 Hz.
    /// - +/- 20 V: the amplifier on the paper's 40 V supply.
    pub const REFERENCE: Self = Self {
        mass_kg: 72.0,
        spring_area_m2: 2.0e-3,
        spring_count: 3.0,
        pressure_pa: 219.0e3,
        heat_ratio: 1.4,
        bellows_stiffness_n_per_m: 5.0e3,
        actuator_stiffness_n_per_m: -2.0e3,
        volume_m3: 1.2863e-4,
        damping_n_s_per_m: 647.4,
        force_constant_n_per_a: 25.908,
        resistance_ohm: 3.0,
        inductance_h: 6.0e-3,
        voltage_limit_v: 20.0,
    };

    /// Check every field; the first bad one is reported by name with its allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("mass_kg", self.mass_kg)?;
        positive("spring_area_m2", self.spring_area_m2)?;
        positive("spring_count", self.spring_count)?;
        positive("pressure_pa", self.pressure_pa)?;
        in_range("heat_ratio", self.heat_ratio, 1.0, 2.0, "finite and in [1, 2]")?;
        non_negative("bellows_stiffness_n_per_m", self.bellows_stiffness_n_per_m)?;
        finite("actuator_stiffness_n_per_m", self.actuator_stiffness_n_per_m)?;
        positive("volume_m3", self.volume_m3)?;
        non_negative("damping_n_s_per_m", self.damping_n_s_per_m)?;
        positive("force_constant_n_per_a", self.force_constant_n_per_a)?;
        positive("resistance_ohm", self.resistance_ohm)?;
        positive("inductance_h", self.inductance_h)?;
        positive("voltage_limit_v", self.voltage_limit_v)?;
        let k = self.stiffness_n_per_m();
        if !(k.is_finite() && k > 0.0) {
            return Err(ParamError {
                field: "actuator_stiffness_n_per_m",
                value: self.actuator_stiffness_n_per_m,
                allowed: "such that the total stiffness K = Keq + Ky is > 0",
            });
        }
        Ok(())
    }

    /// Equivalent area A_Req = A_Veq = n A_R, m^2.
    pub fn equivalent_area_m2(&self) -> f64 {
        self.spring_count * self.spring_area_m2
    }

    /// Linearised air-spring stiffness Keq = K0 + P_R A_Req m A_Veq / V_R (eq. 9), N/m.
    pub fn air_stiffness_n_per_m(&self) -> f64 {
        let a = self.equivalent_area_m2();
        self.bellows_stiffness_n_per_m + self.pressure_pa * a * self.heat_ratio * a / self.volume_m3
    }

    /// Total stiffness K = Keq + Ky (eqs. 16, 18), N/m.
    pub fn stiffness_n_per_m(&self) -> f64 {
        self.air_stiffness_n_per_m() + self.actuator_stiffness_n_per_m
    }

    /// Undamped natural frequency sqrt(K/M)/(2 pi), Hz.
    pub fn natural_frequency_hz(&self) -> f64 {
        libm::sqrt(self.stiffness_n_per_m() / self.mass_kg) / (2.0 * core::f64::consts::PI)
    }

    /// Damping ratio C0 / (2 sqrt(K M)).
    pub fn damping_ratio(&self) -> f64 {
        self.damping_n_s_per_m / (2.0 * libm::sqrt(self.stiffness_n_per_m() * self.mass_kg))
    }

    /// The base-displacement gain that cancels the numerator's constant term of eq. (24):
    /// Kpb = K R / KE, V/m.
    pub fn cancelling_kpb(&self) -> f64 {
        self.stiffness_n_per_m() * self.resistance_ohm / self.force_constant_n_per_a
    }

    /// The "drifted" plant of docs/reference-experiment.md: payload +25 %, stiffness -15 %,
    /// damping -30 % against the nominal model. The stiffness change is applied to both
    /// the bellows and the air volume term (V_R scaled), so that K drops by exactly 15 %.
    pub fn drifted(&self) -> Self {
        let mut p = *self;
        p.mass_kg *= 1.25;
        p.damping_n_s_per_m *= 0.70;
        p.bellows_stiffness_n_per_m *= 0.85;
        p.actuator_stiffness_n_per_m *= 0.85;
        p.volume_m3 /= 0.85;
        p
    }
}

impl Default for PlantParams {
    fn default() -> Self {
        Self::REFERENCE
    }
}

/// The experimental rig's base (paper section 6): a mass on its own air springs, moved at
/// its lower end by the exciter. The actuator's reaction pushes the base down.
///
/// With the `serde` feature this is the scenario's `[plant.base]` table (missing keys take
/// [`BaseParams::REFERENCE`], unknown keys are refused).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct BaseParams {
    /// Base mass Mb, kg.
    pub mass_kg: f64,
    /// Natural frequency of the base on its springs (with the payload mass ignored), Hz.
    pub natural_frequency_hz: f64,
    /// Damping ratio of the base suspension.
    pub damping_ratio: f64,
}

impl BaseParams {
    /// docs/plant.md: Mb = 40 kg, 3.0 Hz, damping ratio 0.1.
    pub const REFERENCE: Self = Self { mass_kg: 40.0, natural_frequency_hz: 3.0, damping_ratio: 0.1 };

    /// Check every field.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("base.mass_kg", self.mass_kg)?;
        positive("base.natural_frequency_hz", self.natural_frequency_hz)?;
        non_negative("base.damping_ratio", self.damping_ratio)?;
        Ok(())
    }

    /// Base suspension stiffness Kb = Mb (2 pi fb)^2, N/m.
    pub fn stiffness_n_per_m(&self) -> f64 {
        let w = 2.0 * core::f64::consts::PI * self.natural_frequency_hz;
        self.mass_kg * w * w
    }

    /// Base suspension damping Cb = 2 zeta sqrt(Kb Mb), N s/m.
    pub fn damping_n_s_per_m(&self) -> f64 {
        2.0 * self.damping_ratio * libm::sqrt(self.stiffness_n_per_m() * self.mass_kg)
    }
}

impl Default for BaseParams {
    fn default() -> Self {
        Self::REFERENCE
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compact_numbers_read_as_written_or_in_exponent_form() {
        let c = |v: f64| Compact(v).to_string();
        assert_eq!(c(1e300), "1e300");
        assert_eq!(c(-1e-300), "-1e-300");
        assert_eq!(c(40000.0), "40000");
        assert_eq!(c(0.0005), "0.0005");
        assert_eq!(c(0.123456789123), "0.123456789123", "the exponent form is longer");
        assert_eq!(c(f64::NAN), "NaN");
        let e = ParamError { field: "mass_kg", value: 1e300, allowed: "finite and > 0" };
        assert_eq!(e.to_string(), "mass_kg = 1e300: must be finite and > 0");
    }

    #[test]
    fn reference_matches_design_numbers() {
        let p = PlantParams::REFERENCE;
        p.validate().unwrap();
        // K = 88.82 kN/m from the unrounded V_R (docs/plant.md; V_R is rounded to 5 digits): 0.05 % tolerance.
        assert!((p.stiffness_n_per_m() - 88_821.0).abs() / 88_821.0 < 5e-4, "{}", p.stiffness_n_per_m());
        assert!((p.natural_frequency_hz() - 5.59).abs() < 0.01);
        assert!((p.damping_ratio() - 0.128).abs() < 0.001);
        // Kpb = K R / KE = 10 285 within the rounding of V_R.
        assert!((p.cancelling_kpb() - 10_285.0).abs() < 10.0);
        // The payload follows from 1.2 kgf/cm^2 gauge on 3 x 20 cm^2.
        let m = 3.0 * 1.2 * G_N_PER_KG * 1e4 * 20e-4 / G_N_PER_KG;
        assert!((m - p.mass_kg).abs() < 0.1);
    }

    #[test]
    fn bad_fields_are_named() {
        let mut p = PlantParams::REFERENCE;
        p.mass_kg = -1.0;
        assert_eq!(p.validate().unwrap_err().field, "mass_kg");
        let mut p = PlantParams::REFERENCE;
        p.inductance_h = f64::NAN;
        let e = p.validate().unwrap_err();
        assert_eq!(e.field, "inductance_h");
        assert!(e.value.is_nan());
        let mut p = PlantParams::REFERENCE;
        p.actuator_stiffness_n_per_m = -1e9;
        assert_eq!(p.validate().unwrap_err().field, "actuator_stiffness_n_per_m");
        let mut p = PlantParams::REFERENCE;
        p.volume_m3 = 0.0;
        assert_eq!(p.validate().unwrap_err().field, "volume_m3");
    }

    #[test]
    fn drifted_plant_changes_by_the_stated_fractions() {
        let p = PlantParams::REFERENCE;
        let d = p.drifted();
        assert!((d.mass_kg / p.mass_kg - 1.25).abs() < 1e-12);
        assert!((d.stiffness_n_per_m() / p.stiffness_n_per_m() - 0.85).abs() < 1e-12);
        assert!((d.damping_n_s_per_m / p.damping_n_s_per_m - 0.70).abs() < 1e-12);
    }
}
