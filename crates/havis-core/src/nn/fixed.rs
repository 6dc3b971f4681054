//! The first layer's fixed-point arithmetic: q15 inputs and weights, exact integer sums.
//!
//! # Design
//! The forward pass reads every input weight every sample (1 120 at the reference size),
//! and in `f32` each costs a load, a multiply and an add: about 4.4 Cortex-M4F cycles with
//! the lane trees. In 16-bit integers one `SMLAD` does two multiply-accumulates in one
//! cycle (the M4's DSP extension; on the host `vpmaddwd` does sixteen), so the first layer
//! runs in fixed point; everything after it (bias, activation, output layer) and the whole
//! learning step stay `f32`, on master weights that the quantised copy follows.
//!
//! - **Inputs** ([`quantise_input`]): `x_q = rne(x 2^11)`, limited to `+/-32767`. The
//!   normalised inputs are bounded at `+/-16` ([`crate::nn::normalise::INPUT_BOUND`] = 2^4),
//!   so 11 fraction bits are the most that fit 16 bits: one step is 2^-11 = 4.9e-4 of the
//!   reference amplitude. At the reference sensors that is finer than the accelerometer's
//!   ADC step (6.1e-4 m/s^2 per LSB against 2^-11 x 0.5 m/s^2 = 2.4e-4) and its rounding
//!   error (rms 2^-11 / sqrt(12)) is 14x below the sensor noise (1e-3 m/s^2 rms). Rounding
//!   is to nearest, ties to even (`rne`), by the `1.5 2^23` addition ([`rne_bits`]), the
//!   same on every IEEE 754 target. A NaN becomes 0: finiteness is tracked beside the quantised values
//!   ([`crate::nn::DelayLine`], [`crate::nn::Mlp::forward`]), not in them.
//! - **Weights** ([`fit_row`], [`quantise_row`]): row `j` of `w1` is held as
//!   `q_j = rne(w1_j c_j)` with one `f32` multiplier `c_j` per row, chosen so that
//!   `sum_i |q_ji| <= 65 535` ([`ROW_L1_MAX`]) and every `q_ji` is an `i16`. Then
//!   `|sum_i q_ji x_qi| <= 65 535 x 32 767 < 2^31` for any input (`|x_qi| <= 32 767`): **the
//!   32-bit sum cannot overflow**, whatever the input. That costs precision where a row's
//!   weights are spread: a fit puts `sum |q|` at 49 152 ([`ROW_L1_FIT`]), so a row's largest
//!   weight gets about 49 152 / (its L1 / its max) steps, about 1 400 (10.5 bits) for the
//!   seeded rows, whose L1 is about 35 times their max.
//! - **Sums** ([`dot_q`]): `sum_i q_ji x_qi` in `i32`. Integer addition is associative, so
//!   the order is free: every target takes the one that is fastest for it (the host sixteen
//!   products per instruction in eight lanes, the M4F two per `SMLAD` in two accumulators)
//!   and all give the same value; the sums wrap (two's complement) so that no intermediate
//!   order can trap, and the final sum is exact by the bound above.
//! - **Back to `f32`**: `a_j = (sum as f32) d_j + b1_j` with `d_j = 1 / (2048 c_j)` (one
//!   rounding of the conversion, one of the product, one of the sum; `d_j` is one correctly
//!   rounded division, done only when `c_j` changes).
//!
//! ## Keeping the copy in step
//! After a learning step moves a row it is quantised again with its multiplier
//! ([`quantise_row`]: one pass, which also returns `sum |q|`). If the row no longer fits
//! (`sum |q| > 65 535` or a value outside the `i16` range) or has shrunk below a quarter of
//! the bound ([`ROW_L1_MIN`]), [`fit_row`] chooses a new multiplier from the row's L1 and
//! largest weight, aiming at three quarters of the bound ([`ROW_L1_FIT`]), so a row can grow
//! by a third or shrink by three before the next fit: a second pass that this hysteresis
//! makes rare (no refit at all in the reference run's 4 000 hybrid steps: the step's
//! instruction count has max = mean + 2). The leak, which
//! scales a whole row by `keep`, scales `d_j` instead (exact in meaning: `q d keep` is the
//! leaked row), until the row's next quantisation.
//!
//! ## Error bound
//! With `e_x = 2^-12` (half an input step) and `e_j = 0.5 / c_j` (half a weight step), a
//! pre-activation differs from the `f32`-exact one by at most
//! `sum_i |w_ji| e_x + e_j sum_i |x_i| + e_j e_x I` plus the conversion's three roundings;
//! the activation's slope is at most 1, so the output differs by at most `sum_j |w2_j|`
//! times that ([`forward_error_bound`], checked against an `f64` model in the tests). The
//! bound is a worst case (every rounding the same way): on random networks the error
//! reaches 2-7 % of it; on the reference hybrid after its takeover the error is at most
//! 0.36 mV (the bound 4.7 mV), below the
//! DAC's step of 0.61 mV at the coil.

/// Fraction bits of a quantised input: inputs are bounded at `+/-16 = 2^4`, so
/// `15 - 4 = 11`.
pub const INPUT_FRAC_BITS: u32 = 11;
/// `2^INPUT_FRAC_BITS`: quantised input per unit of normalised input.
pub const INPUT_SCALE: f32 = (1u32 << INPUT_FRAC_BITS) as f32;
/// Largest magnitude of a quantised input (symmetric: `-32 768` is never produced); a fit
/// also keeps each weight's `|q|` at most half of it (room to grow).
pub const Q_MAX: i32 = 32_767;
/// Largest `sum_i |q_ji|` of a quantised row: `65 535 x 32 767 = 2^31 - 2^16 - 2^15 + 1 < 2^31`.
pub const ROW_L1_MAX: i32 = 65_535;
/// A fit aims at this `sum_i |q_ji|`, three quarters of the bound: the row can then grow
/// by a third before it must be fitted again (a fit that filled the bound would be
/// repeated after every step that grows the row), at the cost of 0.4 bits.
pub const ROW_L1_FIT: i32 = ROW_L1_MAX / 4 * 3;
/// Below this `sum_i |q_ji|` a row gets a new multiplier (it has shrunk by a factor of 3
/// since the last fit and lost 1.6 bits).
pub const ROW_L1_MIN: i32 = ROW_L1_MAX / 4;
/// Largest row multiplier: keeps `d = 1 / (2048 c)` a normal `f32` (>= 2^-51) for rows of
/// near-zero weights.
pub const C_MAX: f32 = 1.0e12;

/// A value on a 4-byte boundary: the quantised rows and inputs, so that the Cortex-M4F
/// kernel reads them a word (two values) at a time.
#[repr(C, align(4))]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Aligned<T>(pub T);

/// `1.5 2^23`: adding it to `|v| < 2^22` leaves an `f32` whose unit in the last place is 1,
/// so the addition rounds `v` to an integer, to nearest with ties to even.
const RNE_MAGIC: f32 = 12_582_912.0;

/// `rne(v) as i32` (`v` rounded to the nearest integer, ties to even) for `|v| < 2^22`,
/// read from the bits: `v + 1.5 2^23` has unit last place, so its bits are those of
/// `1.5 2^23` plus the rounded integer. Outside that range (and for NaN) the result lies
/// outside `[-2^22, 2^22]`, so an `i16` range check rejects it exactly as it rejects
/// `rne(v)`. Integer operations only: vectorises on the host, where a saturating
/// float-to-int conversion does not.
#[inline(always)]
pub fn rne_bits(v: f32) -> i32 {
    ((v + RNE_MAGIC).to_bits() as i32).wrapping_sub(RNE_MAGIC.to_bits() as i32)
}

/// A normalised input in q15 with [`INPUT_FRAC_BITS`] fraction bits: `rne(x 2^11)` limited to
/// `+/-32 767`. Total: `+/-Inf` saturate, NaN gives 0.
#[inline(always)]
pub fn quantise_input(x: f32) -> i16 {
    let v = x * INPUT_SCALE;
    // Limited before rounding (constant ordered bounds: `clamp` cannot panic; it passes NaN,
    // which the select maps to 0), so `rne_bits` sees |v| <= 32 767 and no float-to-int
    // conversion is needed.
    let v = if v.is_nan() { 0.0 } else { v.clamp(-Q_MAX as f32, Q_MAX as f32) };
    rne_bits(v) as i16
}

/// `sum_i a_i b_i` over the common length, wrapping in `i32` (exact when the true sum fits,
/// which the row bound guarantees for the network's rows). The definition; the targets'
/// kernels ([`crate::nn::kernel`]) sum in other orders, which integers allow.
#[inline(always)]
pub fn dot_q(a: &[i16], b: &[i16]) -> i32 {
    a.iter().zip(b).fold(0i32, |s, (x, y)| s.wrapping_add(*x as i32 * *y as i32))
}

/// `[dot_q(a0, x), dot_q(a1, x)]` (two rows, the input read once).
#[inline(always)]
pub fn dot_q2(a0: &[i16], a1: &[i16], x: &[i16]) -> [i32; 2] {
    let mut s = [0i32; 2];
    for ((p, q), xi) in a0.iter().zip(a1).zip(x) {
        let xi = *xi as i32;
        s[0] = s[0].wrapping_add(*p as i32 * xi);
        s[1] = s[1].wrapping_add(*q as i32 * xi);
    }
    s
}

/// `q_i = rne(w_i c)` stored as `i16`: returns `sum |q_i|` (wrapping) and whether every
/// value was in the `i16` range (otherwise the stored value of that element is its low 16
/// bits, and the row must not be used). The element-wise definition behind
/// [`quantise_row`], also the tail of the Cortex-M4F kernel (`nn::kernel::m4`), which rounds with
/// `VCVTR` (to nearest even, the same integer for `|w c| < 2^22`, and out of range beyond).
#[inline(always)]
pub fn quantise_into(w: &[f32], c: f32, q: &mut [i16]) -> (u32, bool) {
    let (mut sum, mut ok) = (0u32, true);
    for (qi, wi) in q.iter_mut().zip(w) {
        let v = rne_bits(wi * c);
        let s = v as i16;
        ok &= s as i32 == v;
        sum = sum.wrapping_add(s.unsigned_abs() as u32);
        *qi = s;
    }
    (sum, ok)
}

/// A quantiser of one row, `(w, c, q) -> (sum |q_i|, every value in the i16 range)`:
/// [`quantise_into`] or a kernel with the same values and verdict (`nn::ops::quantise_into`).
pub trait Quantise<const N: usize>: Fn(&[f32; N], f32, &mut [i16; N]) -> (u32, bool) {}
impl<const N: usize, F: Fn(&[f32; N], f32, &mut [i16; N]) -> (u32, bool)> Quantise<N> for F {}

/// [`quantise_into`] as a [`Quantise`] of arrays.
#[inline(always)]
pub fn quantise_array<const N: usize>(w: &[f32; N], c: f32, q: &mut [i16; N]) -> (u32, bool) {
    quantise_into(w, c, q)
}

/// Quantise `w` with multiplier `c` into `q`: `q_i = rne(w_i c)`. Returns `sum |q_i|` if the
/// row fits the bounds (every value in the `i16` range, `sum <= ROW_L1_MAX`), else `None`
/// (then `q` holds values that must not be used: the caller refits). (`-32 768` can occur:
/// it fits the bound, since `x_q` never reaches `-32 768`.)
#[inline(always)]
pub fn quantise_row<const N: usize>(w: &[f32; N], c: f32, q: &mut [i16; N]) -> Option<i32> {
    quantise_row_with(w, c, q, quantise_array)
}

/// [`quantise_row`] with the quantiser `quantise` (the same result for any [`Quantise`]).
#[inline(always)]
pub fn quantise_row_with<const N: usize>(
    w: &[f32; N],
    c: f32,
    q: &mut [i16; N],
    quantise: impl Quantise<N>,
) -> Option<i32> {
    let (sum, ok) = quantise(w, c, q);
    (ok && sum <= ROW_L1_MAX as u32).then_some(sum as i32)
}

/// Choose the multiplier of row `w` and quantise it: `c = min(ROW_L1_FIT / L1, Q_MAX / 2 /
/// max)` (the largest weight at half the `i16` range, the same room to grow), limited to
/// [`C_MAX`], then halved until [`quantise_row`] accepts (it always does at the first try:
/// `ROW_L1_FIT + n/2` is far below the bound). Returns `c`, or `None` if the row is not
/// finite (`q` is then zero).
pub fn fit_row<const N: usize>(w: &[f32; N], q: &mut [i16; N]) -> Option<f32> {
    fit_row_with(w, q, quantise_array)
}

/// [`fit_row`] with the quantiser `quantise` (the same result for any [`Quantise`]).
pub fn fit_row_with<const N: usize>(w: &[f32; N], q: &mut [i16; N], quantise: impl Quantise<N>) -> Option<f32> {
    let (l1, top) = w.iter().fold((0.0f32, 0.0f32), |(s, m), v| (s + v.abs(), if v.abs() > m { v.abs() } else { m }));
    if !l1.is_finite() {
        q.fill(0);
        return None;
    }
    let mut c = C_MAX;
    if l1 > 0.0 {
        c = c.min(ROW_L1_FIT as f32 / l1).min((Q_MAX / 2) as f32 / top);
    }
    for _ in 0..64 {
        if quantise_row_with(w, c, q, &quantise).is_some() {
            return Some(c);
        }
        c *= 0.5;
    }
    q.fill(0);
    None
}

/// Whether every value is finite: `v 0` is +/-0 for a finite value and NaN for an infinite
/// or NaN one, so one sum and one test (no per-value branch).
#[inline(always)]
pub fn all_finite(x: &[f32]) -> bool {
    x.iter().fold(0.0f32, |p, v| p + v * 0.0) == 0.0
}

/// The dequantisation factor of a row with multiplier `c`: `1 / (2^11 c)`.
#[inline(always)]
pub fn dequant(c: f32) -> f32 {
    1.0 / (c * INPUT_SCALE)
}

/// Bound on `|V_N(fixed) - V_N(exact)|` for one input (module docs): `w1` rows, their
/// multipliers `c`, `w2`, and the input. The `f32` roundings of the rest of the pass (bias,
/// activation, output sum) come on top; they are those of an all-`f32` pass, a few `1e-7`
/// relative.
pub fn forward_error_bound<const I: usize, const H: usize>(
    w1: &[[f32; I]; H],
    c: &[f32; H],
    w2: &[f32; H],
    x: &[f32; I],
) -> f64 {
    let ex = 0.5 / INPUT_SCALE as f64;
    let x1: f64 = x.iter().map(|v| v.abs() as f64).sum();
    let mut out = 0.0;
    for ((row, cj), w2j) in w1.iter().zip(c).zip(w2) {
        let l1: f64 = row.iter().map(|v| v.abs() as f64).sum();
        let ej = 0.5 / *cj as f64;
        // The three roundings of the conversion: each <= 2^-24 of |a| <= the exact pre-activation
        // bound l1 max|x| + its own errors; 4 2^-24 of (l1 + e) (16 + e) covers them.
        let conv = 4.0 * f64::from(f32::EPSILON) * 0.5 * (l1 + ej * I as f64) * (16.0 + ex);
        let da = l1 * ex + ej * x1 + ej * ex * I as f64 + conv;
        out += w2j.abs() as f64 * da;
    }
    out
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::rng::SplitMix64;

    #[test]
    fn rne_rounds_to_nearest_even_like_libm() {
        let mut r = SplitMix64::new(3);
        for k in 0..200_000 {
            let v = if k < 2_000 {
                (k as f32 - 1_000.0) * 0.5 // exact halves: the ties
            } else {
                crate::nn::symmetric_f32(&mut r) * 70_000.0
            };
            // The same integer (rintf keeps the sign of a zero; both are 0 as f32 values).
            assert_eq!(rne_bits(v) as f32, libm::rintf(v), "v = {v}");
            assert_eq!(rne_bits(v), libm::rintf(v) as i32, "v = {v}");
        }
    }

    #[test]
    fn rne_bits_lands_outside_the_i16_range_for_every_large_or_non_finite_value() {
        let mut r = SplitMix64::new(7);
        let mut vals =
            std::vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, f32::MIN, 4_194_304.0, -4_194_304.0];
        vals.extend((0..100_000).map(|_| crate::nn::symmetric_f32(&mut r) * 1e30));
        vals.extend((0..100_000).map(|_| crate::nn::symmetric_f32(&mut r) * 4.0e7));
        for v in vals {
            let k = rne_bits(v);
            if v.is_finite() && v.abs() < 4_194_304.0 {
                assert_eq!(k, libm::rintf(v) as i32);
            } else {
                assert!(!(-32_768..=32_767).contains(&k), "v = {v}: {k}");
            }
        }
    }

    #[test]
    fn inputs_quantise_with_eleven_fraction_bits_and_saturate() {
        assert_eq!(quantise_input(1.0), 2048);
        assert_eq!(quantise_input(-0.5), -1024);
        assert_eq!(quantise_input(3.0 / 4096.0), 2); // 1.5 steps: tie to even
        assert_eq!(quantise_input(5.0 / 4096.0), 2); // 2.5 steps: tie to even
        assert_eq!(quantise_input(16.0), 32_767); // 32 768 does not fit
        assert_eq!(quantise_input(-16.0), -32_767);
        assert_eq!(quantise_input(1.0e30), 32_767);
        assert_eq!(quantise_input(f32::NEG_INFINITY), -32_767);
        assert_eq!(quantise_input(f32::NAN), 0);
        // Within half a step everywhere inside the bound.
        let mut r = SplitMix64::new(4);
        for _ in 0..100_000 {
            let x = crate::nn::symmetric_f32(&mut r) * 15.99;
            let e = (quantise_input(x) as f64 / 2048.0 - x as f64).abs();
            assert!(e <= 0.5 / 2048.0, "x = {x}: error {e}");
        }
    }

    #[test]
    fn integer_dot_products_are_exact() {
        let mut r = SplitMix64::new(5);
        for n in [0usize, 1, 2, 7, 16, 70, 140] {
            let a: std::vec::Vec<i16> = (0..n).map(|_| (r.next_u64() as i16).max(-Q_MAX as i16)).collect();
            let b: std::vec::Vec<i16> = (0..n).map(|_| (r.next_u64() as i16).max(-Q_MAX as i16)).collect();
            let exact: i64 = a.iter().zip(&b).map(|(x, y)| *x as i64 * *y as i64).sum();
            assert_eq!(dot_q(&a, &b) as i64, (exact as i32) as i64, "n = {n}"); // modular
            let [p, q] = dot_q2(&a, &b, &b);
            assert_eq!((p, q), (dot_q(&a, &b), dot_q(&b, &b)));
        }
    }

    #[test]
    fn fitted_rows_keep_every_sum_inside_i32() {
        let mut r = SplitMix64::new(6);
        let mut q = [0i16; 70];
        // Spread rows, one dominant weight, tiny, huge, zero, alternating signs.
        let mut rows: std::vec::Vec<[f32; 70]> = std::vec::Vec::new();
        for scale in [1e-30f32, 1e-6, 0.1, 1.0, 8.0, 1e6] {
            let mut w = [0.0f32; 70];
            for v in w.iter_mut() {
                *v = crate::nn::symmetric_f32(&mut r) * scale;
            }
            rows.push(w);
            let mut d = w;
            d[13] = 50.0 * scale;
            rows.push(d);
        }
        rows.push([0.0; 70]);
        rows.push(core::array::from_fn(|i| if i % 2 == 0 { 1.0 } else { -1.0 }));
        for w in &rows {
            let c = fit_row(w, &mut q).unwrap();
            let l1: i64 = q.iter().map(|v| (*v as i64).abs()).sum();
            assert!(l1 <= ROW_L1_MAX as i64 && q.iter().all(|v| (*v as i32).abs() <= Q_MAX));
            // The fast path's check agrees with the fit.
            assert_eq!(quantise_row(w, c, &mut q.clone()), Some(l1 as i32));
            // The worst input (every |x_q| = 32 767, signs matching) stays inside i32.
            let worst: i64 = q.iter().map(|v| (*v as i64).abs() * Q_MAX as i64).sum();
            assert!(worst < i32::MAX as i64);
            // The fit lands at ROW_L1_FIT (or its largest weight at Q_MAX / 2): between the
            // refit thresholds, with room to grow by a third and to shrink by three.
            let top = q.iter().map(|v| (*v as i32).abs()).max().unwrap();
            if w.iter().any(|v| *v != 0.0) && c < C_MAX {
                let at_fit = (l1 - ROW_L1_FIT as i64).abs() <= 40;
                assert!(at_fit || (top - Q_MAX / 2).abs() <= 1, "l1 {l1} top {top}");
                assert!(l1 >= ROW_L1_MIN as i64 || top >= Q_MAX / 2 - 1);
            }
            // Each weight within half a step.
            for (wi, qi) in w.iter().zip(&q) {
                // Half a step, plus the product's rounding (2^-24 of |w c| <= 65 535).
                let tol = 0.5 / c as f64 + wi.abs() as f64 * 6e-8;
                assert!((*qi as f64 / c as f64 - *wi as f64).abs() <= tol, "w {wi} c {c}");
            }
        }
        assert!(fit_row(&[f32::NAN; 70], &mut q).is_none());
        assert!(q.iter().all(|v| *v == 0));
        assert!(fit_row(&[f32::INFINITY; 70], &mut q).is_none());
    }

    #[test]
    fn quantise_row_refuses_rows_that_outgrew_their_multiplier() {
        let mut q = [0i16; 8];
        let w = [0.5f32; 8];
        let c = fit_row(&w, &mut q).unwrap();
        assert!(quantise_row(&w, c, &mut q).is_some());
        assert!(quantise_row(&w.map(|v| v * 1.3), c, &mut q).is_some(), "room to grow by 30 %");
        assert!(quantise_row(&w.map(|v| v * 1.34), c, &mut q).is_none(), "L1 over the bound");
        let mut one = [0.0f32; 8];
        one[0] = 1.0;
        let c1 = Q_MAX as f32; // the weight at Q_MAX (a fit would put it at Q_MAX / 2)
        assert_eq!(quantise_row(&one, c1, &mut q), Some(Q_MAX));
        assert!(quantise_row(&one.map(|v| v * 1.001), c1, &mut q).is_none(), "one weight beyond i16");
        // -32 768 is an i16 and fits the bound; -32 769 does not.
        assert_eq!(quantise_row(&one.map(|v| -v * (32_768.0 / 32_767.0)), c1, &mut q), Some(32_768));
        assert_eq!(q[0], i16::MIN);
        assert!(quantise_row(&one.map(|v| -v * (32_769.0 / 32_767.0)), c1, &mut q).is_none());
    }
}
