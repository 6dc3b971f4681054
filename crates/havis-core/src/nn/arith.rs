//! The network's arithmetic, defined once for every target: what is summed in which order,
//! and the activation.
//!
//! # Design
//! Bit-identity between the host and the Cortex-M4F needs the same IEEE 754 single-precision
//! operations in the same order, not scalar code. The order below is chosen so that both run
//! it fast. Every function here is plain `f32` code, the definition and the portable build;
//! [`crate::nn::kernel`] has target kernels that must give (and are tested to give) its bits:
//! - **Dot products** ([`dot`]: the output layer, `h . h`, `g . g`, `x . x`; the first layer
//!   is integer, [`crate::nn::fixed`]): eight partial sums. Element `i` is multiplied and
//!   added into lane `i mod 8`, lane by lane in increasing `i` (the last chunk of fewer than
//!   eight elements goes into lanes `0..n mod 8`); every lane starts at `+0.0`. The lanes
//!   are then combined in a fixed halving tree, `t_k = s_k + s_{k+4}` (k < 4),
//!   `u_k = t_k + t_{k+2}` (k < 2), `u_0 + u_1`: what an 8-wide (or 2 x 4-wide) SIMD register
//!   does when it folds its upper half onto its lower half. On the host the eight lanes are
//!   one AVX register or two SSE registers; on the M4F they are eight independent FPU
//!   accumulators (no add waits for the previous one).
//! - **Products and sums are never fused**: `s + a * b` is `round(s + round(a * b))`. Rust
//!   never contracts a multiply and an add, so this holds on every target without a flag. On
//!   the M4F LLVM emits it as `VMLA.F32`, the *chained* (not fused) multiply-accumulate, which
//!   rounds the product first and so gives the same bits; the hot loops use `VMUL` + `VADD`
//!   instead (1 + 1 cycles against 3 for `VMLA`, Cortex-M4 TRM). A fused path was rejected:
//!   the baseline x86-64 host has no FMA instruction (a software `fmaf` is a library call, as
//!   it is on the M4F, where `VFMA` also takes 3 cycles), so the two could not share it fast.
//! - **Element-wise updates** ([`axpy2`]): `w_i <- w_i + k x_i`, no order question.
//! - **Activation** ([`tanh`]): an `exp2`-based form whose every step is monotone, see there.
//!
//! Row pairs ([`axpy2`]) are an optimisation of memory traffic only: each row's arithmetic is
//! exactly that of the single-row function, the input element is loaded once for two rows.

/// Number of partial sums of a dot product.
pub const LANES: usize = 8;

/// The fixed combination tree of the eight partial sums (module docs).
#[inline(always)]
pub(crate) fn reduce(s: &[f32; LANES]) -> f32 {
    let t = [s[0] + s[4], s[1] + s[5], s[2] + s[6], s[3] + s[7]];
    let u = [t[0] + t[2], t[1] + t[3]];
    u[0] + u[1]
}

/// Dot product in the defined order (module docs) over the common length of `a` and `b`.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (ac, at) = a[..n].as_chunks::<LANES>();
    let (bc, bt) = b[..n].as_chunks::<LANES>();
    let mut s = [0.0f32; LANES];
    for (x, y) in ac.iter().zip(bc) {
        for ((sl, xl), yl) in s.iter_mut().zip(x).zip(y) {
            *sl += xl * yl;
        }
    }
    for ((sl, xl), yl) in s.iter_mut().zip(at).zip(bt) {
        *sl += xl * yl;
    }
    reduce(&s)
}

/// `w0 += k0 x`, `w1 += k1 x` element-wise (`w_i + round(k x_i)`, rounded), `x` read once.
#[inline(always)]
pub fn axpy2(w0: &mut [f32], w1: &mut [f32], k0: f32, k1: f32, x: &[f32]) {
    for ((a, b), xi) in w0.iter_mut().zip(w1.iter_mut()).zip(x) {
        *a += k0 * xi;
        *b += k1 * xi;
    }
}

/// `w += k x` element-wise.
#[inline(always)]
pub fn axpy(w: &mut [f32], k: f32, x: &[f32]) {
    for (a, xi) in w.iter_mut().zip(x) {
        *a += k * xi;
    }
}

/// Inputs beyond this magnitude give `tanh = +/-1` exactly (`tanh(9.02)` is within half an
/// ulp of 1 in `f32`); the clamp keeps `2^k` below in range.
pub const TANH_CLAMP: f32 = 9.5;
/// `2 log2(e)`, rounded to `f32`: `e^(2a) = 2^(a 2 log2 e)`.
pub(crate) const TWO_LOG2_E: f32 = 2.885_39;
/// `p(f) = 1 + f (c1 + f (c2 + f (c3 + f (c4 + f c5))))` ~ `2^f` on `[0, 1)`: the relative
/// minimax fit with `p(0) = 1` and `p(1) = 2` imposed (Lawson-weighted least squares; 9.2e-8
/// relative in exact arithmetic). All coefficients are positive.
pub(crate) const EXP2_C: [f32; 5] = [0.693_151_7, 0.240_159_27, 0.055_818_677, 0.008_990_995, 0.001_879_318_6];

/// Hyperbolic tangent in `f32`, the network's activation.
///
/// `tanh(x) = sign(x) (1 - 2 / (1 + e^(2|x|)))` with `e^(2a) = 2^y`, `y = a 2 log2 e`, split
/// into `k = trunc(y)` and `f = y - k` (exact: Sterbenz), `2^f ~ p(f)` (degree 5, positive
/// coefficients) and `2^k` added to the exponent bits. Cost: one divide, six multiplies, nine
/// adds, two conversions, no branch and no table (LLVM vectorises it over the hidden units on
/// the host).
///
/// Properties, checked by the tests on every `f32` in `[2^-12, 10)`, every 13th below, and
/// on every exponent (an exhaustive scan of `[0, 10)` during the design found the same):
/// - **maximum absolute error 1.7e-7** against `tanh` in `f64` (the relative error is small
///   except near 0, where `1 - 2/(1 + e^(2a))` cancels: it is an absolute error of a few
///   `f32` ulps of 1, which is what a hidden activation feeding a weighted sum sees);
/// - **odd** exactly (`|x|` then the sign of `x`), `tanh(+/-0) = +/-0`;
/// - **bounded** `|tanh(x)| <= 1` by construction: `2 / (1 + e) >= 0`;
/// - **monotonic** (non-decreasing) by construction, not only up to rounding: every step is
///   a rounded monotone operation of a monotone input (`min`, `x c`, `trunc`, Horner with
///   positive terms, `1 + e`, `2 / s`, `1 - u`), and across a change of `k` the polynomial
///   stays below 2 (`p` rounds to at most `2 - 2^-23` for `f < 1`), so `p(f) 2^k` never
///   drops;
/// - NaN in, NaN out (the network's non-finite guard relies on it); `+/-inf` gives `+/-1`.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let a = x.abs();
    let a = if a > TANH_CLAMP { TANH_CLAMP } else { a }; // NaN passes
    let y = a * TWO_LOG2_E;
    let k = trunc_small(y); // 0..=27 (NaN -> 0)
    let f = y - k as f32;
    let mut p = EXP2_C[4];
    p = p * f + EXP2_C[3];
    p = p * f + EXP2_C[2];
    p = p * f + EXP2_C[1];
    p = p * f + EXP2_C[0];
    p = p * f + 1.0;
    // p in [1, 2): exponent field 127; + k stays far below the infinity exponent.
    let e = f32::from_bits(p.to_bits().wrapping_add((k as u32) << 23));
    let r = 1.0 - 2.0 / (1.0 + e); // in [0, 1]
    f32::from_bits(r.to_bits() | (x.to_bits() & 0x8000_0000))
}

/// `y as i32` for `y` in `[0, 2^22)` or NaN (0), without a float-to-int conversion: `y + 2^23`
/// has unit last place, so its bits are those of `2^23` plus `y` rounded to nearest, one
/// more than the truncation when the rounding went up. Integer operations and one compare:
/// the host vectorises it, where the saturating conversion `as i32` stays scalar.
#[inline(always)]
fn trunc_small(y: f32) -> i32 {
    const TWO23: f32 = 8_388_608.0;
    let t = y + TWO23;
    let k = (t.to_bits() as i32).wrapping_sub(TWO23.to_bits() as i32);
    let k = if t - TWO23 > y { k - 1 } else { k };
    if y.is_nan() {
        0
    } else {
        k
    }
}

/// [`tanh`] of every element, in place (a separate pass so that the host vectorises it).
#[inline(always)]
pub fn tanh_in_place(v: &mut [f32]) {
    for h in v.iter_mut() {
        *h = tanh(*h);
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::rng::SplitMix64;
    use std::vec::Vec;

    /// The order written out element by element, the reference the vector code must match.
    fn dot_reference(a: &[f32], b: &[f32]) -> f32 {
        let mut s = [0.0f32; LANES];
        for i in 0..a.len() {
            s[i % LANES] += a[i] * b[i];
        }
        let t = [s[0] + s[4], s[1] + s[5], s[2] + s[6], s[3] + s[7]];
        (t[0] + t[2]) + (t[1] + t[3])
    }

    #[test]
    fn dot_follows_the_documented_order_for_every_length() {
        let mut r = SplitMix64::new(21);
        for n in 0..=150 {
            let a: Vec<f32> = (0..n).map(|_| crate::nn::symmetric_f32(&mut r) * 3.0).collect();
            let b: Vec<f32> = (0..n).map(|_| crate::nn::symmetric_f32(&mut r)).collect();
            let c: Vec<f32> = (0..n).map(|_| crate::nn::symmetric_f32(&mut r)).collect();
            let d = dot(&a, &b);
            assert_eq!(d.to_bits(), dot_reference(&a, &b).to_bits(), "n {n}");
            assert_eq!(dot(&c, &b).to_bits(), dot_reference(&c, &b).to_bits(), "n {n}");
        }
    }

    #[test]
    fn small_truncation_is_the_cast() {
        // Every f32 in [0, 28) (the activation's range of y), every 7th bit pattern, and NaN.
        let mut bits = 0u32;
        while f32::from_bits(bits) < 28.0 {
            let y = f32::from_bits(bits);
            assert_eq!(trunc_small(y), y as i32, "y = {y}");
            bits += 7;
        }
        for y in [0.0f32, 1.0, 2.0, 27.0, 27.999998, 0.99999994, 1.0000001] {
            assert_eq!(trunc_small(y), y as i32, "y = {y}");
        }
        assert_eq!(trunc_small(f32::NAN), 0);
    }

    #[test]
    fn axpy2_is_two_axpys() {
        let mut r = SplitMix64::new(22);
        let x: Vec<f32> = (0..70).map(|_| crate::nn::symmetric_f32(&mut r)).collect();
        let w0: Vec<f32> = (0..70).map(|_| crate::nn::symmetric_f32(&mut r)).collect();
        let w1: Vec<f32> = (0..70).map(|_| crate::nn::symmetric_f32(&mut r)).collect();
        let (mut a0, mut a1, mut b0, mut b1) = (w0.clone(), w1.clone(), w0, w1);
        axpy2(&mut a0, &mut a1, 1e-3, -2e-4, &x);
        axpy(&mut b0, 1e-3, &x);
        axpy(&mut b1, -2e-4, &x);
        assert_eq!(a0, b0);
        assert_eq!(a1, b1);
    }

    fn err(x: f32) -> f64 {
        (tanh(x) as f64 - libm::tanh(x as f64)).abs()
    }

    /// Stated maximum absolute error (an exhaustive scan of every f32 in [0, 10) in numpy's
    /// f32 arithmetic, same operations, measured 1.62e-7 at x = 0.01453).
    const MAX_ERR: f64 = 1.7e-7;

    #[test]
    fn tanh_error_oddness_bound_and_monotonicity_up_to_10() {
        // Every f32 in [2^-12, 10) (1.3e8 values) and every 13th below (7.5e7): bound and
        // monotonicity; error against libm::tanh (f64) and oddness on every 13th value of the
        // whole range (every binade densely: 6.5e5 values per binade).
        let end = 10.0f32.to_bits();
        let dense = (1.0f32 / 4096.0).to_bits();
        let mut prev = 0.0f32;
        let mut worst = 0.0f64;
        let mut bits = 0u32;
        while bits < end {
            let x = f32::from_bits(bits);
            let y = tanh(x);
            assert!(y >= prev, "not monotonic at {x:e}: {y:e} < {prev:e}");
            assert!(y <= 1.0, "{x:e}: {y:e}");
            if bits.is_multiple_of(13) {
                let e = err(x);
                if e > worst {
                    worst = e;
                }
                assert_eq!(tanh(-x).to_bits(), (-y).to_bits(), "odd at {x:e}");
            }
            prev = y;
            bits += if bits < dense { 13 } else { 1 };
        }
        assert!(worst <= MAX_ERR, "max error {worst:e}");
        assert!(worst > 0.5 * MAX_ERR, "the stated error is not tight: {worst:e}");
    }

    #[test]
    fn tanh_over_every_exponent_and_the_special_values() {
        // Every exponent (all 256 binary exponents, both signs, first/middle/last significand).
        for e in 0..=255u32 {
            for m in [0u32, 1, 0x40_0000, 0x7f_ffff] {
                for s in [0u32, 0x8000_0000] {
                    let x = f32::from_bits(s | (e << 23) | m);
                    let y = tanh(x);
                    if x.is_nan() {
                        assert!(y.is_nan());
                        continue;
                    }
                    assert!(y.abs() <= 1.0 && err(x) <= MAX_ERR, "{x:e}: {y:e}");
                    assert_eq!(y.is_sign_negative(), x.is_sign_negative(), "{x:e}");
                }
            }
        }
        assert_eq!(tanh(0.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(tanh(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(tanh(f32::INFINITY), 1.0);
        assert_eq!(tanh(f32::NEG_INFINITY), -1.0);
        assert_eq!(tanh(9.1), 1.0);
        assert!(tanh(f32::NAN).is_nan());
    }
}
