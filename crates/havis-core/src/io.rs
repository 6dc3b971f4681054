//! ADC and DAC codes with their scale factors.
//!
//! # Design
//! Raw converter codes are newtypes so that a code is never mistaken for a physical value.
//! Conversions are `f32` (the controller's type); the scales are built once from the
//! converter's full-scale range and resolution. Defaults (docs/plant.md):
//! - accelerometer ADC: 16 bit, +/- 20 m/s^2 full scale -> 40 / 65 536 = 6.10e-4 m/s^2 per LSB;
//! - actuator DAC: 16 bit, +/- 10 V into an amplifier of gain 2 -> 20 / 65 536 = 3.05e-4 V per
//!   LSB at the DAC, 6.10e-4 V per LSB at the coil.

use crate::params::{in_range, positive, ParamError};

/// A signed ADC code (two's complement, centred on zero).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Default, Hash)]
pub struct AdcCode(pub i32);

/// A signed DAC code (two's complement, centred on zero).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Default, Hash)]
pub struct DacCode(pub i32);

/// A bipolar converter: `bits` of resolution over `+/- full_scale` physical units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConverterScale {
    /// Resolution in bits (2..=24).
    pub bits: u32,
    /// Half range: the code span covers `-full_scale .. +full_scale`.
    pub full_scale: f64,
}

impl ConverterScale {
    /// Accelerometer channel: 16 bit, +/- 20 m/s^2.
    pub const ACCEL_DEFAULT: Self = Self { bits: 16, full_scale: 20.0 };
    /// Actuator DAC: 16 bit, +/- 10 V.
    pub const DAC_DEFAULT: Self = Self { bits: 16, full_scale: 10.0 };

    /// Check the resolution and the range; `field` prefixes the error's field name.
    pub fn validate(&self, field_bits: &'static str, field_fs: &'static str) -> Result<(), ParamError> {
        in_range(field_bits, self.bits as f64, 2.0, 24.0, "an integer in [2, 24]")?;
        positive(field_fs, self.full_scale)?;
        Ok(())
    }

    /// Largest code, `2^(bits-1) - 1`.
    pub fn max_code(&self) -> i32 {
        (1i32 << (self.bits - 1)) - 1
    }

    /// Smallest code, `-2^(bits-1)`.
    pub fn min_code(&self) -> i32 {
        -(1i32 << (self.bits - 1))
    }

    /// Physical units per LSB: `2 full_scale / 2^bits`, computed as the product with
    /// `2^-bits` built from its exponent bits: the same real number, so the same rounding as
    /// the division (and the same value), without an `f64` division on every conversion (five
    /// per simulated period). `bits` is at most 24 once validated; up to 1022 is exact.
    pub fn units_per_lsb(&self) -> f64 {
        let inv = f64::from_bits(1023u64.saturating_sub(self.bits as u64) << 52); // 2^-bits
        2.0 * self.full_scale * inv
    }

    /// Quantise a physical value to the nearest code, saturating at the rails.
    /// A non-finite input gives code 0 (the caller counts it as a fault).
    pub fn quantise(&self, value: f64) -> i32 {
        if !value.is_finite() {
            return 0;
        }
        let c = round_half_away(value / self.units_per_lsb());
        if c >= self.max_code() as f64 {
            self.max_code()
        } else if c <= self.min_code() as f64 {
            self.min_code()
        } else {
            c as i32
        }
    }

    /// Physical value of a code, `f32` (controller side).
    pub fn to_units_f32(&self, code: i32) -> f32 {
        (code as f64 * self.units_per_lsb()) as f32
    }

    /// Physical value of a code, `f64` (plant side).
    pub fn to_units_f64(&self, code: i32) -> f64 {
        code as f64 * self.units_per_lsb()
    }

    /// `true` when `code` is at either rail.
    pub fn at_rail(&self, code: i32) -> bool {
        code >= self.max_code() || code <= self.min_code()
    }
}

/// `libm::round` (to nearest, halves away from zero) for finite `v`, without the library
/// call: `|v| >= 2^52` is already an integer; below it the truncation `v as i64` is exact and
/// so is the remainder `v - t`. The same integer as `libm::round` for every finite input
/// (the sign of a zero result may differ, which no caller can see: it is converted to `i32`
/// or compared).
#[inline(always)]
fn round_half_away(v: f64) -> f64 {
    if v.is_nan() || v.abs() >= 4_503_599_627_370_496.0 {
        return v; // >= 2^52: already an integer
    }
    let t = v as i64 as f64;
    let d = v - t;
    // Selects, not branches (the remainder is random in a simulation: a branch on it is
    // mispredicted half the time); the sums of integers are exact.
    let up = if d >= 0.5 { 1.0 } else { 0.0 };
    let down = if d <= -0.5 { 1.0 } else { 0.0 };
    t + up - down
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_round_is_libm_round() {
        extern crate std;
        let mut r = crate::rng::SplitMix64::new(8);
        let mut vals = std::vec![
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4503599627370495.5,
            -4503599627370495.5,
            4503599627370497.0,
            1e300,
            -1e300,
            0.0,
            -0.0
        ];
        for _ in 0..200_000 {
            vals.push((r.uniform() - 0.5) * 1e6);
            vals.push(libm::round((r.uniform() - 0.5) * 2e4) + 0.5); // exact halves
        }
        for v in vals {
            assert_eq!(round_half_away(v), libm::round(v), "v = {v}");
        }
    }

    #[test]
    fn default_lsb_sizes() {
        let a = ConverterScale::ACCEL_DEFAULT;
        assert!((a.units_per_lsb() - 40.0 / 65_536.0).abs() < 1e-15);
        assert_eq!(a.max_code(), 32_767);
        assert_eq!(a.min_code(), -32_768);
    }

    #[test]
    fn lsb_is_the_division_bit_for_bit() {
        for bits in 2..=24u32 {
            for fs in [20.0, 10.0, 1.0, 3.7, 1e-300, 1e300, 0.1, 123.456] {
                let c = ConverterScale { bits, full_scale: fs };
                let want = 2.0 * fs / (1u64 << bits) as f64;
                assert_eq!(c.units_per_lsb().to_bits(), want.to_bits(), "bits {bits} fs {fs:e}");
            }
        }
    }

    #[test]
    fn quantise_rounds_and_saturates() {
        let a = ConverterScale::ACCEL_DEFAULT;
        let lsb = a.units_per_lsb();
        assert_eq!(a.quantise(0.49 * lsb), 0);
        assert_eq!(a.quantise(0.51 * lsb), 1);
        assert_eq!(a.quantise(-3.2 * lsb), -3);
        assert_eq!(a.quantise(1e9), 32_767);
        assert_eq!(a.quantise(-1e9), -32_768);
        assert_eq!(a.quantise(f64::NAN), 0);
        assert!(a.at_rail(32_767) && !a.at_rail(0));
        // Round trip within half an LSB.
        let x = 3.21;
        assert!((a.to_units_f64(a.quantise(x)) - x).abs() <= 0.5 * lsb);
    }
}
