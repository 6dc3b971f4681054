//! AVX2 kernels of the network's arithmetic, for an x86-64 host built for the baseline ISA.
//!
//! # Design
//! - Each kernel gives the values and bits of its definition ([`crate::nn::arith`],
//!   [`crate::nn::fixed`]) and knows nothing of the network: slices and arrays in, numbers
//!   out. They are `#[target_feature(enable = "avx2")]` functions, reached only through the
//!   methods of the [`Avx2`] token, which [`Avx2::detect`] makes only on a machine that
//!   runs them; so the methods are safe.
//! - [`Avx2::run`] compiles a closure (the network's forward pass or learning step, given
//!   by [`crate::nn::ops`]) with AVX2 enabled: LLVM vectorises the eight lanes of
//!   [`crate::nn::arith`] into one 256-bit register instead of two 128-bit ones, same
//!   operations, order and rounding. FMA is not enabled: Rust never contracts `a * b + c`,
//!   and the order is defined unfused for the Cortex-M4F anyway.
//! - The first layer's integer sums are `vpmaddwd` (four rows per pass over the input):
//!   integer sums are exact in any order, so they equal the definition by arithmetic; the
//!   tests check it for every length.

use core::arch::x86_64::*;

pub use super::detect::Avx2;

impl Avx2 {
    /// `f()` compiled with AVX2 enabled (inlined into a `#[target_feature]` function).
    #[inline(always)]
    pub fn run<R>(self, f: impl FnOnce() -> R) -> R {
        // SAFETY: an `Avx2` exists only where the CPU and the OS run AVX2 (`Avx2::detect`).
        unsafe { enabled(f) }
    }

    /// [`crate::nn::arith::dot`], bit for bit (the intrinsics below).
    #[inline(always)]
    pub fn dot(self, a: &[f32], b: &[f32]) -> f32 {
        // SAFETY: as in `run`.
        unsafe { dot(a, b) }
    }

    /// Four rows' [`crate::nn::fixed::dot_q`] against one `x` (`vpmaddwd`, below).
    #[inline(always)]
    pub fn sums4<const N: usize>(self, r: [&[i16; N]; 4], x: &[i16; N]) -> [i32; 4] {
        // SAFETY: as in `run`.
        unsafe { sums4(r, x) }
    }

    /// [`crate::nn::fixed::quantise_into`], same verdict and values (below).
    #[inline(always)]
    pub fn quantise_into<const N: usize>(self, w: &[f32; N], c: f32, q: &mut [i16; N]) -> (u32, bool) {
        // SAFETY: as in `run`.
        unsafe { quantise_into(w, c, q) }
    }
}

/// The body of [`Avx2::run`].
#[target_feature(enable = "avx2")]
#[inline]
fn enabled<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// The dot product of [`crate::nn::arith::dot`] in AVX2 intrinsics, bit for bit: the eight
/// lanes are one register, the last partial chunk a masked load (its missing lanes read
/// `+0.0`, whose products add exactly nothing to a lane sum, which is never `-0.0` since it
/// starts at `+0.0`), the tree `extract high half + add`, `movehl + add`, `shuffle + add`.
/// (LLVM's vectoriser splits the fully unrolled 70-element loop into 2-wide pieces instead.)
#[target_feature(enable = "avx2")]
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let full = n / 8;
    let mut s = _mm256_setzero_ps();
    for c in 0..full {
        // SAFETY: 8 c + 8 <= n <= a.len(), b.len(): both 8-float reads are in bounds.
        let (va, vb) = unsafe { (_mm256_loadu_ps(a.as_ptr().add(8 * c)), _mm256_loadu_ps(b.as_ptr().add(8 * c))) };
        s = _mm256_add_ps(s, _mm256_mul_ps(va, vb));
    }
    let rem = n - 8 * full;
    if rem > 0 {
        let mask = tail_mask(rem);
        // SAFETY: the mask enables lanes 0..rem only, and 8 full + rem = n is in bounds of
        // both slices; masked-off lanes are not read.
        let (va, vb) = unsafe {
            (_mm256_maskload_ps(a.as_ptr().add(8 * full), mask), _mm256_maskload_ps(b.as_ptr().add(8 * full), mask))
        };
        s = _mm256_add_ps(s, _mm256_mul_ps(va, vb));
    }
    let u = tree_u(s);
    _mm_cvtss_f32(_mm_add_ss(u, _mm_shuffle_ps::<0b01>(u, u))) // u_0 + u_1
}

/// The first two levels of the tree: lanes 0, 1 of the result are `u_0`, `u_1`.
#[target_feature(enable = "avx2")]
#[inline]
fn tree_u(s: __m256) -> __m128 {
    let t = _mm_add_ps(_mm256_castps256_ps128(s), _mm256_extractf128_ps::<1>(s)); // s_k + s_{k+4}
    _mm_add_ps(t, _mm_movehl_ps(t, t)) // t_k + t_{k+2}
}

/// Mask of the first `rem` lanes (`0 <= rem < 8`).
#[target_feature(enable = "avx2")]
#[inline]
fn tail_mask(rem: usize) -> __m256i {
    _mm256_cmpgt_epi32(_mm256_set1_epi32(rem as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7))
}

/// `[dot_q(r[0], x), .., dot_q(r[3], x)]` ([`crate::nn::fixed::dot_q`], the same
/// values: integer sums in any order): sixteen products per `vpmaddwd` (pairs summed
/// into eight 32-bit lanes, wrapping like the definition), four rows against one load of
/// `x`; the last `n mod 16` elements zero-padded into one more chunk; the four rows'
/// lanes folded together by three `vphaddd` and one 128-bit add. The length is a
/// constant, so the padding copies are a few moves.
#[target_feature(enable = "avx2")]
#[inline]
fn sums4<const N: usize>(r: [&[i16; N]; 4], x: &[i16; N]) -> [i32; 4] {
    let n = N;
    let full = n / 16;
    let mut s = [_mm256_setzero_si256(); 4];
    for c in 0..full {
        // SAFETY: 16 c + 16 <= n = N, every row's and x's length: all 32-byte reads are
        // in bounds (unaligned loads).
        let xv = unsafe { _mm256_loadu_si256(x.as_ptr().add(16 * c).cast()) };
        for (sk, row) in s.iter_mut().zip(r) {
            // SAFETY: as above.
            let a = unsafe { _mm256_loadu_si256(row.as_ptr().add(16 * c).cast()) };
            *sk = _mm256_add_epi32(*sk, _mm256_madd_epi16(a, xv));
        }
    }
    let rem = n - 16 * full;
    if rem > 0 {
        // The tail as one more chunk, its missing elements zero: an even tail is a masked
        // load of `rem / 2` dwords (lanes not enabled are not read), an odd one a copy
        // into a zeroed buffer (`N` is a constant: one of the two remains).
        let mask = tail_mask(rem / 2);
        let tail = |v: &[i16; N]| -> __m256i {
            if rem.is_multiple_of(2) {
                // SAFETY: the mask enables dwords 0..rem/2, i.e. elements 16 full ..
                // 16 full + rem = N of v: in bounds; masked-off lanes are not read.
                unsafe { _mm256_maskload_epi32(v.as_ptr().add(16 * full).cast(), mask) }
            } else {
                let mut t = [0i16; 16];
                if let (Some(d), Some(src)) = (t.get_mut(..rem), v.get(16 * full..)) {
                    d.copy_from_slice(src);
                }
                // SAFETY: t has 16 i16 (32 bytes).
                unsafe { _mm256_loadu_si256(t.as_ptr().cast()) }
            }
        };
        let xv = tail(x);
        for (sk, row) in s.iter_mut().zip(r) {
            *sk = _mm256_add_epi32(*sk, _mm256_madd_epi16(tail(row), xv));
        }
    }
    let h01 = _mm256_hadd_epi32(s[0], s[1]);
    let h23 = _mm256_hadd_epi32(s[2], s[3]);
    let h = _mm256_hadd_epi32(h01, h23); // per 128-bit half: rows 0..4
    let t = _mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256::<1>(h));
    let mut out = [0i32; 4];
    // SAFETY: out has 4 i32 (16 bytes).
    unsafe { _mm_storeu_si128(out.as_mut_ptr().cast(), t) };
    out
}

/// [`crate::nn::fixed::quantise_into`], the same verdict and, when it is true, the same
/// values and sum: eight weights per pass, `w c + 1.5 2^23` read as integer bits
/// (`fixed::rne_bits`), the `i16` range checked by two compares, `|q|` summed in eight
/// lanes, the values packed to 16 bits (`vpackssdw` + a lane permute) and stored; the
/// last `n mod 8` zero-padded into one more chunk. (When the verdict is false, the values stored for
/// the out-of-range elements differ: they are refitted before any use.)
#[target_feature(enable = "avx2")]
#[inline]
fn quantise_into<const N: usize>(w: &[f32; N], c: f32, q: &mut [i16; N]) -> (u32, bool) {
    let n = N;
    let full = n / 8;
    let (cv, magic) = (_mm256_set1_ps(c), _mm256_set1_ps(12_582_912.0));
    let mbits = _mm256_set1_epi32(12_582_912.0f32.to_bits() as i32);
    let (lo, hi) = (_mm256_set1_epi32(-32_768), _mm256_set1_epi32(32_767));
    let (mut bad, mut sum) = (_mm256_setzero_si256(), _mm256_setzero_si256());
    let mut chunk = |v: __m256| -> __m128i {
        let k = _mm256_sub_epi32(_mm256_castps_si256(_mm256_add_ps(_mm256_mul_ps(v, cv), magic)), mbits);
        bad = _mm256_or_si256(bad, _mm256_or_si256(_mm256_cmpgt_epi32(k, hi), _mm256_cmpgt_epi32(lo, k)));
        sum = _mm256_add_epi32(sum, _mm256_abs_epi32(k));
        _mm256_castsi256_si128(_mm256_permute4x64_epi64::<0b1000>(_mm256_packs_epi32(k, k)))
    };
    for ch in 0..full {
        // SAFETY: 8 ch + 8 <= n <= w.len(): the 32-byte read is in bounds.
        let p = chunk(unsafe { _mm256_loadu_ps(w.as_ptr().add(8 * ch)) });
        // SAFETY: 8 ch + 8 <= n <= q.len(): the 16-byte write is in bounds.
        unsafe { _mm_storeu_si128(q.as_mut_ptr().add(8 * ch).cast(), p) };
    }
    let rem = n - 8 * full;
    if rem > 0 {
        // The last `rem` weights as one more chunk, the missing ones zero (a zero
        // quantises to 0: adds nothing to the sum, passes the range check): a masked
        // load; an even tail stored as `rem / 2` masked dwords, an odd one through a
        // buffer (`N` is a constant: one of the two remains).
        // SAFETY: the mask enables lanes 0..rem, elements 8 full .. N of w: in bounds;
        // masked-off lanes are not read.
        let p = chunk(unsafe { _mm256_maskload_ps(w.as_ptr().add(8 * full), tail_mask(rem)) });
        if rem.is_multiple_of(2) {
            let m = _mm256_castsi256_si128(tail_mask(rem / 2));
            // SAFETY: the mask enables dwords 0..rem/2, elements 8 full .. N of q: in
            // bounds; masked-off lanes are not written.
            unsafe { _mm_maskstore_epi32(q.as_mut_ptr().add(8 * full).cast(), m, p) };
        } else {
            let mut qt = [0i16; 8];
            // SAFETY: qt has 8 i16 (16 bytes).
            unsafe { _mm_storeu_si128(qt.as_mut_ptr().cast(), p) };
            if let (Some(d), Some(src)) = (q.get_mut(8 * full..n), qt.get(..rem)) {
                d.copy_from_slice(src);
            }
        }
    }
    let s4 = _mm_add_epi32(_mm256_castsi256_si128(sum), _mm256_extracti128_si256::<1>(sum));
    let s2 = _mm_add_epi32(s4, _mm_unpackhi_epi64(s4, s4));
    let total = _mm_cvtsi128_si32(_mm_add_epi32(s2, _mm_shuffle_epi32::<0b01>(s2))) as u32;
    (total, _mm256_testz_si256(bad, bad) == 1)
}

#[cfg(test)]
mod tests {
    /// Dispatch a run-time length in `0..=150` to the const-generic instance `$f::<N>`.
    macro_rules! seq {
        ($n:expr, $f:ident, $args:tt) => {{
            seq_impl!($n, $f, $args, [0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 26 27 28 29 30 31 32 33 34 35 36 37 38 39 40 41 42 43 44 45 46 47 48 49 50 51 52 53 54 55 56 57 58 59 60 61 62 63 64 65 66 67 68 69 70 71 72 73 74 75 76 77 78 79 80 81 82 83 84 85 86 87 88 89 90 91 92 93 94 95 96 97 98 99 100 101 102 103 104 105 106 107 108 109 110 111 112 113 114 115 116 117 118 119 120 121 122 123 124 125 126 127 128 129 130 131 132 133 134 135 136 137 138 139 140 141 142 143 144 145 146 147 148 149 150])
        }};
    }
    macro_rules! seq_impl {
        ($n:expr, $f:ident, $args:tt, [$($k:literal)*]) => {{
            match $n {
                $($k => $f::<$k> $args,)*
                _ => panic!("length out of the test's range"),
            }
        }};
    }

    extern crate std;
    use crate::nn::arith;
    use crate::rng::SplitMix64;
    use std::vec::Vec;

    #[test]
    fn avx2_dot_gives_the_bits_of_the_definition_for_every_length() {
        let Some(k) = super::Avx2::detect() else {
            std::println!("no AVX2 on this machine: nothing to compare");
            return;
        };
        let mut r = SplitMix64::new(31);
        for n in 0..=150 {
            for scale in [1.0f32, 1e-30, 1e30] {
                let a: Vec<f32> = (0..n).map(|_| crate::nn::symmetric_f32(&mut r) * scale).collect();
                let b: Vec<f32> = (0..n).map(|_| crate::nn::symmetric_f32(&mut r)).collect();
                let v = k.dot(&a, &b);
                assert_eq!(v.to_bits(), arith::dot(&a, &b).to_bits(), "n {n} scale {scale}");
            }
        }
    }

    #[test]
    fn avx2_quantisation_gives_the_verdict_and_values_of_the_definition() {
        let Some(k) = super::Avx2::detect() else {
            std::println!("no AVX2 on this machine: nothing to compare");
            return;
        };
        let mut r = SplitMix64::new(33);
        for n in 0..=150 {
            // Multipliers that fit, that put a few values just outside, and far outside.
            for c in [1.0f32, 30_000.0, 33_000.0, 1e9] {
                let w: Vec<f32> = (0..n).map(|_| crate::nn::symmetric_f32(&mut r)).collect();
                let (mut qa, mut qb) = (std::vec![0i16; n], std::vec![0i16; n]);
                let (sa, oka) = quantise_dyn(k, &w, c, &mut qa);
                let (sb, okb) = crate::nn::fixed::quantise_into(&w, c, &mut qb);
                assert_eq!(oka, okb, "n {n} c {c}");
                if okb {
                    assert_eq!((sa, &qa), (sb, &qb), "n {n} c {c}");
                }
            }
        }
    }

    /// `avx2::quantise_into` at a run-time length (see `sums4_dyn`).
    fn quantise_dyn(k: super::Avx2, w: &[f32], c: f32, q: &mut [i16]) -> (u32, bool) {
        fn go<const N: usize>(k: super::Avx2, w: &[f32], c: f32, q: &mut [i16]) -> (u32, bool) {
            let wa: [f32; N] = w.try_into().unwrap();
            let mut qa = [0i16; N];
            let r = k.quantise_into(&wa, c, &mut qa);
            q.copy_from_slice(&qa);
            r
        }
        seq!(w.len(), go, (k, w, c, q))
    }

    #[test]
    fn avx2_four_row_sums_equal_the_definition_for_every_length() {
        let Some(k) = super::Avx2::detect() else {
            std::println!("no AVX2 on this machine: nothing to compare");
            return;
        };
        let mut r = SplitMix64::new(32);
        // Full-range values (the worst case wraps, like the definition) and small ones.
        let mut v = |n: usize, full: bool| -> Vec<i16> {
            (0..n)
                .map(|_| if full { (r.next_u64() as i16).max(-32_767) } else { (r.next_u64() % 64) as i16 - 32 })
                .collect()
        };
        for n in 0..=150 {
            for full in [true, false] {
                let rows = [v(n, full), v(n, true), v(n, full), v(n, false)];
                let x = v(n, full);
                let got = sums4_dyn(k, &rows, &x);
                for k in 0..4 {
                    assert_eq!(got[k], crate::nn::fixed::dot_q(&rows[k], &x), "n {n} row {k}");
                }
            }
        }
    }

    /// `avx2::sums4` at a run-time length (the kernel takes constant lengths): the lengths
    /// of the test, each its own instance.
    fn sums4_dyn(k: super::Avx2, rows: &[Vec<i16>; 4], x: &[i16]) -> [i32; 4] {
        fn go<const N: usize>(k: super::Avx2, rows: &[Vec<i16>; 4], x: &[i16]) -> [i32; 4] {
            let r: [[i16; N]; 4] = core::array::from_fn(|i| rows[i][..].try_into().unwrap());
            let xa: [i16; N] = x.try_into().unwrap();
            k.sums4([&r[0], &r[1], &r[2], &r[3]], &xa)
        }
        seq!(x.len(), go, (k, rows, x))
    }
}
