//! The network's operations on the fastest kernel of the target, with the bits of their
//! definitions ([`crate::nn::arith`] for the `f32` parts, [`crate::nn::fixed`] for the q15
//! first layer).
//!
//! # Design
//! One facade, one choice of kernel: on the Cortex-M4F the operations are the `asm!`
//! kernels of `nn::kernel::m4`; everywhere else they are the definitions
//! themselves (module `portable` here). On an x86-64 host built for the baseline ISA,
//! [`on_best_copy`] runs the network's forward pass or learning step a second time compiled
//! with AVX2 (chosen at run time) and [`Kernels`] hands it the AVX2 row sums and dot
//! product; [`quantise_into`] checks for AVX2 itself. Every choice gives the same bits, so
//! results do not depend on the machine (the QEMU digest equals the host's; `tests` below
//! hold each operation to its definition on random inputs).
//!
//! Imports go one way: `mlp` and `delay_line` call `ops`, `ops` calls the kernels and the
//! definitions, the kernels read the definitions, the definitions import nothing of these.

use crate::nn::{arith, fixed};

#[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
use crate::nn::kernel::m4 as target;
#[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
use portable as target;

pub use target::{axpy2, dot_q2, dot_self, quantise_inputs, scale, tanh_in_place};

#[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
use crate::nn::kernel::detect::Avx2;

/// The definitions, as the operations of every target without kernels of its own.
#[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
mod portable {
    use crate::nn::{arith, fixed};

    /// Two rows' integer sums against `xq` ([`fixed::dot_q2`]).
    #[inline(always)]
    pub fn dot_q2(a0: &[i16], a1: &[i16], xq: &[i16]) -> [i32; 2] {
        fixed::dot_q2(a0, a1, xq)
    }

    /// [`fixed::quantise_input`] of each element of `x` into `q`.
    #[inline(always)]
    pub fn quantise_inputs(x: &[f32], q: &mut [i16]) {
        for (qi, xi) in q.iter_mut().zip(x) {
            *qi = fixed::quantise_input(*xi);
        }
    }

    /// [`fixed::quantise_into`].
    #[inline(always)]
    pub fn quantise_into(w: &[f32], c: f32, q: &mut [i16]) -> (u32, bool) {
        fixed::quantise_into(w, c, q)
    }

    /// [`arith::tanh`] of every element in place ([`arith::tanh_in_place`]).
    #[inline(always)]
    pub fn tanh_in_place(v: &mut [f32]) {
        arith::tanh_in_place(v)
    }

    /// `dot(x, x)` ([`arith::dot`]).
    #[inline(always)]
    pub fn dot_self(x: &[f32]) -> f32 {
        arith::dot(x, x)
    }

    /// `w *= k` element-wise.
    #[inline(always)]
    pub fn scale(w: &mut [f32], k: f32) {
        for v in w.iter_mut() {
            *v *= k;
        }
    }

    /// Two rows' updates ([`arith::axpy2`]).
    #[inline(always)]
    pub fn axpy2(w0: &mut [f32], w1: &mut [f32], k0: f32, k1: f32, x: &[f32]) {
        arith::axpy2(w0, w1, k0, k1, x)
    }
}

/// Quantise `w` with multiplier `c` into `q` ([`fixed::quantise_into`]: the same verdict and,
/// when it is true, the same values and sum), on the AVX2 or M4F kernel where there is one.
#[inline(always)]
pub fn quantise_into<const N: usize>(w: &[f32; N], c: f32, q: &mut [i16; N]) -> (u32, bool) {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
    if let Some(k) = Avx2::detect() {
        return k.quantise_into(w, c, q);
    }
    target::quantise_into(w, c, q)
}

/// Whether the AVX2 copy is used on this machine (false off x86-64, and on a build that
/// already targets AVX2: there the one compiled copy is it).
pub fn uses_avx2() -> bool {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
    {
        Avx2::detect().is_some()
    }
    #[cfg(not(all(target_arch = "x86_64", not(target_feature = "avx2"))))]
    {
        false
    }
}

/// The kernels of the copy [`on_best_copy`] runs: AVX2 or not.
#[derive(Clone, Copy, Debug)]
pub struct Kernels {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
    avx2: Option<Avx2>,
}

impl Kernels {
    /// The first layer's integer sums `s_j = fixed::dot_q(w1q[j], xq)` of every row: four
    /// rows per pass over `xq` with AVX2, else two ([`dot_q2`]), an odd last row alone.
    #[inline(always)]
    pub fn row_sums<const I: usize, const H: usize>(self, w1q: &[[i16; I]; H], xq: &[i16; I], s: &mut [i32; H]) {
        #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
        if let Some(k) = self.avx2 {
            let (quads, rest) = w1q.as_chunks::<4>();
            let (sq, sr) = s.as_chunks_mut::<4>();
            for (rows, sj) in quads.iter().zip(sq.iter_mut()) {
                *sj = k.sums4([&rows[0], &rows[1], &rows[2], &rows[3]], xq);
            }
            for (row, sj) in rest.iter().zip(sr.iter_mut()) {
                *sj = fixed::dot_q(row, xq);
            }
            return;
        }
        let (pairs, last) = w1q.as_chunks::<2>();
        let (sp, sl) = s.as_chunks_mut::<2>();
        for (rows, sj) in pairs.iter().zip(sp.iter_mut()) {
            *sj = dot_q2(&rows[0], &rows[1], xq);
        }
        if let (Some(row), Some(sj)) = (last.first(), sl.first_mut()) {
            *sj = fixed::dot_q(row, xq);
        }
    }

    /// [`arith::dot`], bit for bit.
    #[inline(always)]
    pub fn dot(self, a: &[f32], b: &[f32]) -> f32 {
        #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
        if let Some(k) = self.avx2 {
            return k.dot(a, b);
        }
        arith::dot(a, b)
    }
}

/// `f(kernels)` on the best copy for this machine: on an x86-64 host with AVX2, compiled
/// with AVX2 enabled (so the closure's eight-lane loops use 256-bit registers) and with the
/// AVX2 kernels; elsewhere as compiled. The closure is the network's forward pass or
/// learning step; it must not depend on which copy runs (the kernels give the same bits).
/// Mark it `#[inline(always)]`: the AVX2 copy is what is inlined into the
/// `#[target_feature]` function of [`crate::nn::kernel::avx2::Avx2::run`].
#[inline(always)]
pub fn on_best_copy<R>(f: impl FnOnce(Kernels) -> R) -> R {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
    {
        if let Some(k) = Avx2::detect() {
            return k.run(
                #[inline(always)]
                || f(Kernels { avx2: Some(k) }),
            );
        }
        f(Kernels { avx2: None })
    }
    #[cfg(not(all(target_arch = "x86_64", not(target_feature = "avx2"))))]
    {
        f(Kernels {})
    }
}

#[cfg(test)]
mod tests {
    //! Property tests: every operation of this facade against its definition, on seeded
    //! random inputs of random lengths (0..=150: every tail of the 8-, 16- and 2-element
    //! chunks, and the reference sizes 70 and 140), scales from 1e-30 to 1e30, full-range and
    //! small integers, and non-finite values where the definition gives them a meaning.
    //! The bits must be equal, not close: the digest depends on it. On the M4F the same
    //! properties are checked by the QEMU bench image (activation, quantisation) and by the
    //! digest equality (every kernel).
    extern crate std;
    use super::*;
    use crate::nn::symmetric_f32;
    use crate::rng::SplitMix64;
    use std::vec::Vec;

    const CASES: usize = 400;

    struct Gen(SplitMix64);

    impl Gen {
        fn len(&mut self) -> usize {
            (self.0.next_u64() % 151) as usize
        }
        fn scale(&mut self) -> f32 {
            [1.0f32, 1e-30, 1e-3, 1e3, 1e30][(self.0.next_u64() % 5) as usize]
        }
        fn floats(&mut self, n: usize, scale: f32) -> Vec<f32> {
            (0..n).map(|_| symmetric_f32(&mut self.0) * scale).collect()
        }
        fn ints(&mut self, n: usize) -> Vec<i16> {
            let full = self.0.next_u64().is_multiple_of(2);
            (0..n)
                .map(|_| {
                    let r = self.0.next_u64();
                    if full {
                        (r as i16).max(-32_767)
                    } else {
                        (r % 64) as i16 - 32
                    }
                })
                .collect()
        }
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn dot_q2_equals_two_dot_q() {
        let mut g = Gen(SplitMix64::new(101));
        for _ in 0..CASES {
            let n = g.len();
            let (a0, a1, x) = (g.ints(n), g.ints(n), g.ints(n));
            assert_eq!(dot_q2(&a0, &a1, &x), [fixed::dot_q(&a0, &x), fixed::dot_q(&a1, &x)], "n {n}");
        }
    }

    #[test]
    fn quantise_inputs_equals_quantise_input_elementwise() {
        let mut g = Gen(SplitMix64::new(102));
        for case in 0..CASES {
            let n = g.len();
            let s = g.scale() * 20.0;
            let mut x = g.floats(n, s);
            if case % 7 == 0 && n > 2 {
                x[0] = f32::NAN;
                x[1] = f32::INFINITY;
                x[2] = -f32::INFINITY;
            }
            let mut q = std::vec![0i16; n];
            quantise_inputs(&x, &mut q);
            let want: Vec<i16> = x.iter().map(|v| fixed::quantise_input(*v)).collect();
            assert_eq!(q, want, "n {n} scale {s}");
        }
    }

    #[test]
    fn quantise_into_gives_the_verdict_and_values_of_the_definition() {
        let mut g = Gen(SplitMix64::new(103));
        for _ in 0..CASES {
            let n = g.len();
            // Multipliers that fit, that put a few values just outside, and far outside.
            let c = [1.0f32, 30_000.0, 33_000.0, 1e9][(g.0.next_u64() % 4) as usize];
            let w = g.floats(n, 1.0);
            let (mut qa, mut qb) = (std::vec![0i16; n], std::vec![0i16; n]);
            let (sa, oka) = quantise_into_dyn(&w, c, &mut qa);
            let (sb, okb) = fixed::quantise_into(&w, c, &mut qb);
            assert_eq!(oka, okb, "n {n} c {c}");
            if okb {
                assert_eq!((sa, &qa), (sb, &qb), "n {n} c {c}");
            }
        }
    }

    /// [`quantise_into`] at a run-time length: the lengths the kernels treat differently
    /// (the tails of 8-element chunks, odd and even) and the reference row length.
    fn quantise_into_dyn(w: &[f32], c: f32, q: &mut [i16]) -> (u32, bool) {
        fn go<const N: usize>(w: &[f32], c: f32, q: &mut [i16]) -> (u32, bool) {
            let mut wa = [0.0f32; N];
            let mut qa = [0i16; N];
            wa[..w.len()].copy_from_slice(w);
            let r = quantise_into(&wa, c, &mut qa);
            q.copy_from_slice(&qa[..w.len()]);
            r
        }
        // Zero padding adds 0 to the sum and passes the range check: the same verdict.
        match w.len() {
            0..=7 => go::<7>(w, c, q),
            8 => go::<8>(w, c, q),
            9..=16 => go::<16>(w, c, q),
            17..=23 => go::<23>(w, c, q),
            24..=70 => go::<70>(w, c, q),
            71..=140 => go::<140>(w, c, q),
            _ => go::<150>(w, c, q),
        }
    }

    #[test]
    fn tanh_in_place_equals_tanh_elementwise() {
        let mut g = Gen(SplitMix64::new(104));
        for case in 0..CASES {
            let n = g.len();
            let s = g.scale() * 10.0;
            let mut v = g.floats(n, s);
            if case % 5 == 0 && n > 1 {
                v[0] = f32::NAN;
                v[1] = -0.0;
            }
            let want: Vec<f32> = v.iter().map(|x| arith::tanh(*x)).collect();
            tanh_in_place(&mut v);
            assert_eq!(bits(&v), bits(&want), "n {n} scale {s}");
        }
    }

    #[test]
    fn dot_self_scale_and_axpy2_equal_their_definitions() {
        let mut g = Gen(SplitMix64::new(105));
        for _ in 0..CASES {
            let n = g.len();
            let s = g.scale();
            let x = g.floats(n, s);
            assert_eq!(dot_self(&x).to_bits(), arith::dot(&x, &x).to_bits(), "dot_self n {n}");

            let k = symmetric_f32(&mut g.0);
            let mut w = g.floats(n, 1.0);
            let want: Vec<f32> = w.iter().map(|v| v * k).collect();
            scale(&mut w, k);
            assert_eq!(bits(&w), bits(&want), "scale n {n}");

            let (k0, k1) = (symmetric_f32(&mut g.0) * s, symmetric_f32(&mut g.0));
            let (mut a0, mut a1) = (g.floats(n, 1.0), g.floats(n, 1.0));
            let (mut b0, mut b1) = (a0.clone(), a1.clone());
            axpy2(&mut a0, &mut a1, k0, k1, &x);
            arith::axpy2(&mut b0, &mut b1, k0, k1, &x);
            assert_eq!((bits(&a0), bits(&a1)), (bits(&b0), bits(&b1)), "axpy2 n {n}");
        }
    }

    #[test]
    fn best_copy_row_sums_and_dot_equal_their_definitions() {
        std::println!("AVX2 copy in use: {}", uses_avx2());
        let mut g = Gen(SplitMix64::new(106));
        for _ in 0..CASES / 4 {
            // Rows of the reference input length, every row count up to 17 (quads, pairs and
            // their remainders).
            let h = (g.0.next_u64() % 18) as usize;
            let rows: Vec<[i16; 70]> = (0..h).map(|_| g.ints(70).try_into().unwrap()).collect();
            let x: [i16; 70] = g.ints(70).try_into().unwrap();
            let want: Vec<i32> = rows.iter().map(|r| fixed::dot_q(r, &x)).collect();
            let got = row_sums_dyn(&rows, &x);
            assert_eq!(got, want, "{h} rows");

            let n = g.len();
            let s = g.scale();
            let (a, b) = (g.floats(n, s), g.floats(n, 1.0));
            let d = on_best_copy(|k| k.dot(&a, &b));
            assert_eq!(d.to_bits(), arith::dot(&a, &b).to_bits(), "dot n {n} scale {s}");
        }
    }

    /// [`Kernels::row_sums`] on the best copy for `rows.len()` rows (a const generic).
    fn row_sums_dyn(rows: &[[i16; 70]], x: &[i16; 70]) -> Vec<i32> {
        fn go<const H: usize>(rows: &[[i16; 70]], x: &[i16; 70]) -> Vec<i32> {
            let w: [[i16; 70]; H] = core::array::from_fn(|j| rows[j]);
            let mut s = [0i32; H];
            on_best_copy(|k| k.row_sums(&w, x, &mut s));
            s.to_vec()
        }
        macro_rules! by_len {
            ($($h:literal)*) => {
                match rows.len() {
                    $($h => go::<$h>(rows, x),)*
                    _ => unreachable!(),
                }
            };
        }
        by_len!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17)
    }
}
