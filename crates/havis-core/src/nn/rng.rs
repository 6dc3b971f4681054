//! SplitMix64: the seeded pseudo-random generator for weight initialisation.
//!
//! # Design
//! Owns one `u64` of state. Steele, Lea and Flood's SplitMix64 (the generator behind Java's
//! `SplittableRandom`, also Vigna's recommended seeder for xoshiro): a Weyl sequence with
//! increment 0x9E37_79B9_7F4A_7C15 (2^64 / golden ratio, odd) passed through a 64-bit
//! finaliser. Every seed, including 0, gives a full-period (2^64) stream. Only integer
//! wrapping arithmetic and exact integer-to-float conversions are used, so the stream is the
//! same on every target. Not on the per-sample path (used at construction and on a reset).

/// SplitMix64 generator state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// Weyl increment: 2^64 / phi rounded to odd.
    const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

    /// A generator whose stream is fully determined by `seed`.
    pub const fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(Self::GAMMA);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[-1, 1)` on a grid of 2^-23: the top 24 bits `u` give `u * 2^-23 - 1`,
    /// every step of which is exact in `f32` (24-bit significand), so no rounding occurs.
    pub fn next_symmetric(&mut self) -> f32 {
        let u = (self.next_u64() >> 40) as u32; // 24 bits, exact as f32
        (u as f32) * (1.0 / 8_388_608.0) - 1.0 // 1/2^23
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_reference_stream() {
        // Reference values of SplitMix64 for seed 1234567 (Vigna's splitmix64.c; the same
        // numbers are printed by an independent Python implementation).
        let mut r = SplitMix64::new(1_234_567);
        let want = [6_457_827_717_110_365_317u64, 3_203_168_211_198_807_973, 9_817_491_932_198_370_423];
        for w in want {
            assert_eq!(r.next_u64(), w);
        }
    }

    #[test]
    fn symmetric_is_in_range_and_roughly_centred() {
        let mut r = SplitMix64::new(0);
        let mut sum = 0.0f64;
        let n = 100_000;
        for _ in 0..n {
            let v = r.next_symmetric();
            assert!((-1.0..1.0).contains(&v));
            sum += v as f64;
        }
        // Mean of n uniform(-1,1) has std 1/sqrt(3n) = 1.8e-3; 5 sigma = 9e-3.
        assert!((sum / n as f64).abs() < 9e-3, "{}", sum / n as f64);
    }
}
