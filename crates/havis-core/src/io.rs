//! ADC and DAC codes with their scale factors.
//!
//! # Design
//! Raw converter codes are newtypes so that a code is never mistaken for a physical value.
//! Conversions are `f32` (the controller's type); the scales are built once from the
//! converter's full-scale range and resolution. [`ConverterScale::quantise`] defines a code;
//! [`Quantiser`] gives the same code without a division per sample (the simulated rig's five
//! conversions per period). Defaults (docs/plant.md):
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
        self.saturate(round_half_away(value / self.units_per_lsb()))
    }

    /// An integral `c` clamped to the codes.
    #[inline(always)]
    fn saturate(&self, c: f64) -> i32 {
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

/// [`ConverterScale::quantise`] of `value / gain` with the divisions done once: the same code
/// for every input, for the simulation's five conversions per period.
///
/// The fast path multiplies by the precomputed `1 / (gain lsb)`. Against the reference
/// `fl(fl(v / gain) / lsb)` its product `p` is off by at most about `5 u |p|` (`u = 2^-53`:
/// two roundings on each side, one in the precomputed factor), and rounding to the nearest
/// code can only differ where a half-integer lies between the two. So when `p` is closer than
/// `2^-48 |p|` (32 times that bound) to a half-integer, the code is taken from the two
/// divisions instead; a random value lands there with a probability of about `2^-47 |p|`
/// (2e-10 for a code near the rails of a 16-bit converter).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quantiser {
    scale: ConverterScale,
    gain: f64,
    /// `1 / (gain * lsb)`, codes per input unit.
    codes_per_unit: f64,
}

impl Quantiser {
    /// Quantiser of `value / gain` on `scale` (`gain` = 1 for a sensor channel). `gain` and
    /// the scale must be validated (positive, finite).
    pub fn new(scale: ConverterScale, gain: f64) -> Self {
        let step = gain * scale.units_per_lsb();
        let codes_per_unit = 1.0 / step;
        // The error bound needs a normal `gain lsb` and a finite factor; otherwise (a scale
        // near the ends of `f64`) NaN sends every value to the divisions.
        let codes_per_unit = if step.is_normal() && codes_per_unit.is_normal() { codes_per_unit } else { f64::NAN };
        Self { scale, gain, codes_per_unit }
    }

    /// `scale.quantise(value / gain)`, the same code for every `value`.
    #[inline]
    pub fn quantise(&self, value: f64) -> i32 {
        match rounded_far_from_half(value * self.codes_per_unit) {
            Some(c) => c.clamp(self.scale.min_code() as i64, self.scale.max_code() as i64) as i32,
            None => self.scale.quantise(value / self.gain), // the definition
        }
    }
}

/// `p` rounded to the nearest integer, halves away from zero, when `p` is farther than
/// `2^-48 |p|` from a half-integer; `None` there and for `|p| >= 2^52` or NaN (a non-finite
/// value, or a degenerate scale). Those are far outside any converter's codes; the divisions
/// give them the reference's code, which for a value whose `value / gain` overflows is 0 (not
/// finite), not a rail.
#[inline(always)]
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN must take the divisions too
fn rounded_far_from_half(p: f64) -> Option<i64> {
    let a = p.abs();
    if !(a < 4_503_599_627_370_496.0) {
        return None;
    }
    let t = a as i64; // exact below 2^52, and so is the remainder
    let frac = a - t as f64;
    if (frac - 0.5).abs() <= a * (1.0 / 281_474_976_710_656.0) {
        return None; // within 2^-48 |p| of a half
    }
    let magnitude = t + i64::from(frac > 0.5);
    Some(if p < 0.0 { -magnitude } else { magnitude })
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
    fn quantiser_is_the_two_divisions_code_for_code() {
        extern crate std;
        let mut r = crate::rng::SplitMix64::new(9);
        let (mut checked, mut exact_path, mut product_alone_wrong) = (0usize, 0usize, 0usize);
        for bits in [2u32, 8, 12, 16, 24] {
            for fs in [20.0, 10.0, 3.7, 1e-3, 123.456] {
                for gain in [1.0, 2.0, 0.37, 1e3, 3.0e-5] {
                    let scale = ConverterScale { bits, full_scale: fs };
                    let q = Quantiser::new(scale, gain);
                    let step = gain * scale.units_per_lsb();
                    let span = 1.2 * fs * gain;
                    let mut vals =
                        std::vec![0.0, -0.0, 1e300, -1e300, f64::MAX, f64::MIN_POSITIVE, f64::NAN, f64::INFINITY];
                    for _ in 0..4_000 {
                        vals.push((2.0 * r.uniform() - 1.0) * span);
                    }
                    // Values whose exact code is a half-integer, and their neighbours a few
                    // ulps away: where the product and the divisions could round apart.
                    for _ in 0..400 {
                        let k = libm::floor((2.0 * r.uniform() - 1.0) * (1u64 << (bits - 1)) as f64);
                        let h = (k + 0.5) * step;
                        let mut lo = h;
                        let mut hi = h;
                        for _ in 0..6 {
                            vals.extend([lo, hi]);
                            lo = f64::from_bits(lo.to_bits() - 1);
                            hi = f64::from_bits(hi.to_bits() + 1);
                        }
                    }
                    for v in vals {
                        let want = scale.quantise(v / gain);
                        assert_eq!(q.quantise(v), want, "bits {bits} fs {fs} gain {gain} v {v:e}");
                        checked += 1;
                        exact_path +=
                            usize::from(v.is_finite() && rounded_far_from_half(v * q.codes_per_unit).is_none());
                        if v.is_finite() && scale.saturate(round_half_away(v * q.codes_per_unit)) != want {
                            product_alone_wrong += 1;
                        }
                    }
                }
            }
        }
        // The near-half values must have exercised the divisions' path, and the product
        // alone (no fallback) must get some of them wrong: the set holds the hard cases.
        assert!(exact_path > 10_000 && checked > 1_000_000, "{exact_path} of {checked}");
        assert!(product_alone_wrong > 0, "{product_alone_wrong}");
        // A degenerate scale (subnormal `gain lsb`) takes the divisions for every value.
        let tiny_scale = ConverterScale { bits: 24, full_scale: 1e-300 };
        let tiny = Quantiser::new(tiny_scale, 1e-20);
        assert!(tiny.codes_per_unit.is_nan());
        for v in [0.0, 5e-324, 1e-318, 3e-311, -3e-311, 1e-300] {
            assert_eq!(tiny.quantise(v), tiny_scale.quantise(v / 1e-20), "v {v:e}");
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
