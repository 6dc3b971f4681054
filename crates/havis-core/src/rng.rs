//! Deterministic pseudo-random numbers for sensor noise and weight initialisation.
//!
//! # Design
//! SplitMix64 (Steele, Lea and Flood 2014): one 64-bit state, a fixed sequence per seed on
//! every target. Gaussian samples by the ziggurat method ([`SplitMix64::normal`]): `f64`
//! products and comparisons against constant tables, `libm` only on the rare slow paths, so
//! host and firmware draw the same bits. A ziggurat sample takes one 64-bit draw, a product and
//! a comparison 98.5 % of the time, where Box-Muller takes a `log`, a `sqrt` and a `cos` per
//! sample (one value of each pair discarded): a sixth of a simulated period of the paper's
//! hybrid on the host.

pub mod ziggurat;

/// SplitMix64 generator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// Seeded generator. The sequence is the reference SplitMix64's (Steele, Lea and Flood
    /// 2014; its first output for seed 0 is the published test value), the same on every
    /// target:
    /// ```
    /// use havis_core::rng::SplitMix64;
    ///
    /// assert_eq!(SplitMix64::new(0).next_u64(), 0xE220_A839_7B1D_CDAF);
    /// let (mut a, mut b) = (SplitMix64::new(7), SplitMix64::new(7));
    /// assert_eq!(a.normal().to_bits(), b.normal().to_bits());
    /// ```
    pub const fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1): 53 random bits, never exactly 0.
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal sample: the ziggurat of [`ziggurat`] (256 layers of equal area under
    /// `exp(-x^2 / 2)`). One draw gives the layer (its low 8 bits), the sign (bit 8) and a
    /// uniform `u` in (0, 1) (its top 52 bits); `|x| = u X[i]` is returned when it lies inside
    /// the part of the layer that is under the curve, `|x| < X[i + 1]` (98.5 % of draws).
    /// Otherwise: in the base layer, a sample of the tail beyond `R` (Marsaglia 1964: two
    /// `log`s per try); in another, the wedge test against `exp` with a second uniform, and a
    /// new draw when it fails.
    pub fn normal(&mut self) -> f64 {
        use ziggurat::{F, R, X};
        loop {
            let bits = self.next_u64();
            let i = (bits & 0xff) as usize;
            let negative = bits & 0x100 != 0;
            let u = ((bits >> 12) as f64 + 0.5) * (1.0 / (1u64 << 52) as f64); // exact, (0, 1)
            let (Some(&xi), Some(&xn), Some(&fi), Some(&fn_)) = (X.get(i), X.get(i + 1), F.get(i), F.get(i + 1)) else {
                continue; // i <= 255: never
            };
            let mut x = u * xi;
            if x >= xn {
                if i == 0 {
                    x = R + self.normal_tail();
                } else if fn_ + (fi - fn_) * self.uniform() >= libm::exp(-0.5 * x * x) {
                    continue; // above the curve in the wedge
                }
            }
            return if negative { -x } else { x };
        }
    }

    /// `|x| - R` for a standard normal `|x| > R` (Marsaglia 1964): `t = -ln(u1) / R` until
    /// `-2 ln(u2) > t^2`.
    fn normal_tail(&mut self) -> f64 {
        loop {
            let t = -libm::log(self.uniform()) / ziggurat::R;
            let y = -libm::log(self.uniform());
            if 2.0 * y > t * t {
                return t;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ziggurat's tables by their recurrence (`rng/ziggurat.rs`), with `libm`.
    fn ziggurat_recurrence() -> ([f64; 257], [f64; 257]) {
        use ziggurat::{R, V};
        let f = |x: f64| libm::exp(-0.5 * x * x);
        let f_inv = |y: f64| libm::sqrt(-2.0 * libm::log(y));
        let mut x = [0.0; 257];
        x[0] = V / f(R);
        x[1] = R;
        for i in 2..256 {
            x[i] = f_inv(V / x[i - 1] + f(x[i - 1]));
        }
        x[256] = 0.0;
        (x, x.map(f))
    }

    #[test]
    fn ziggurat_tables_are_the_recurrence() {
        // On a mismatch the message holds the recurrence's values to paste into the tables.
        let (x, f) = ziggurat_recurrence();
        for i in 0..257 {
            assert_eq!(ziggurat::X[i].to_bits(), x[i].to_bits(), "X[{i}]; X = {x:?}");
            assert_eq!(ziggurat::F[i].to_bits(), f[i].to_bits(), "F[{i}]; F = {f:?}");
        }
    }

    #[test]
    fn ziggurat_layers_have_equal_area() {
        use ziggurat::{F, R, V, X};
        // The base layer: the rectangle under f(R) and the tail, int_R^inf exp(-x^2/2) dx =
        // sqrt(pi/2) erfc(R / sqrt 2); equal to V to its 12 digits (3e-12 relative).
        let tail = libm::sqrt(core::f64::consts::FRAC_PI_2) * libm::erfc(R / core::f64::consts::SQRT_2);
        assert!((R * F[1] + tail - V).abs() < 1e-11 * V, "base layer {}", R * F[1] + tail);
        // Its width as a rectangle of height f(R): X[0] f(R) = V, within two roundings.
        assert!((X[0] * F[1] - V).abs() < 4.0 * f64::EPSILON * V, "X[0] f(R) = {}", X[0] * F[1]);
        // Every other layer: width X[i], height F[i+1] - F[i]; the top one closes the
        // recurrence, within 1e-9 of V (R and V are given to 16 and 12 digits).
        for i in 1..256 {
            let area = X[i] * (F[i + 1] - F[i]);
            assert!((area - V).abs() < 1e-9 * V, "layer {i}: {area}");
            assert!(X[i + 1] < X[i] && F[i + 1] > F[i], "layer {i} not ordered");
        }
        // 256 layers cover the half-normal's area sqrt(pi/2) plus the wedges above the curve.
        let cover = 256.0 * V / libm::sqrt(core::f64::consts::FRAC_PI_2);
        assert!((1.0..1.01).contains(&cover), "{cover}");
    }

    #[test]
    fn normal_matches_the_normal_distribution() {
        extern crate std;
        use std::vec::Vec;
        // Kolmogorov-Smirnov against Phi on 1e6 samples: the 0.1 % critical value is
        // 1.95 / sqrt(n) = 0.00195. (The tables are checked bit for bit above; this is the
        // sampling logic.)
        let n = 1_000_000;
        for seed in [3u64, 77] {
            let mut r = SplitMix64::new(seed);
            let mut v: Vec<f64> = (0..n).map(|_| r.normal()).collect();
            let (mut m4, mut tails, mut neg) = (0.0, 0usize, 0usize);
            for &x in &v {
                m4 += x * x * x * x;
                tails += usize::from(x.abs() > ziggurat::R);
                neg += usize::from(x < 0.0);
            }
            v.sort_by(f64::total_cmp);
            let mut d = 0.0f64;
            for (k, &x) in v.iter().enumerate() {
                let phi = 0.5 * libm::erfc(-x / core::f64::consts::SQRT_2);
                d = d.max((phi - k as f64 / n as f64).abs()).max((phi - (k + 1) as f64 / n as f64).abs());
            }
            assert!(d < 1.95 / libm::sqrt(n as f64), "seed {seed}: KS distance {d}");
            // Fourth moment 3 (sd sqrt(96 / n) = 0.0098); accepting every wedge point
            // instead of testing it gives 3.067.
            assert!((m4 / n as f64 - 3.0).abs() < 0.05, "seed {seed}: m4 {}", m4 / n as f64);
            // P(|x| > R) = erfc(R / sqrt 2) = 2.58e-4: 258 expected, sd 16; the tail path runs.
            let p_tail = libm::erfc(ziggurat::R / core::f64::consts::SQRT_2) * n as f64;
            assert!((tails as f64 - p_tail).abs() < 5.0 * libm::sqrt(p_tail), "seed {seed}: {tails} tails, {p_tail}");
            // Symmetric: 500 000 negative, sd 500.
            assert!((neg as f64 - 0.5 * n as f64).abs() < 2_500.0, "seed {seed}: {neg} negative");
        }
    }

    #[test]
    fn known_first_output_and_moments() {
        // Reference value of SplitMix64 seeded with 0 (first output).
        assert_eq!(SplitMix64::new(0).next_u64(), 0xE220_A839_7B1D_CDAF);
        let mut r = SplitMix64::new(42);
        let n = 100_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let x = r.normal();
            s1 += x;
            s2 += x * x;
        }
        let mean = s1 / n as f64;
        let var = s2 / n as f64 - mean * mean;
        // Standard errors: 1/sqrt(n) = 0.003 for the mean, sqrt(2/n) = 0.0045 for the variance.
        assert!(mean.abs() < 0.015, "{mean}");
        assert!((var - 1.0).abs() < 0.025, "{var}");
    }
}
