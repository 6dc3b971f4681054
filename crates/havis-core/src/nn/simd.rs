//! Where the network's arithmetic runs: one definition ([`crate::nn::arith`] for the `f32`
//! parts, [`crate::nn::fixed`] for the q15 first layer, used by `Mlp::forward_lanes` /
//! `Mlp::update_lanes`), compiled once for the target and, on an x86-64 host built for the
//! baseline ISA, a second time with AVX2 enabled, chosen at run time.
//!
//! # Design
//! - The AVX2 copy is the same Rust code under `#[target_feature(enable = "avx2")]`: LLVM
//!   vectorises the eight lanes into one 256-bit register instead of two 128-bit ones. The
//!   operations, their order and their rounding are the source's, so both copies give the
//!   same bits (tested in `mlp.rs`). FMA is not enabled: Rust never contracts `a * b + c`,
//!   and the order is defined unfused for the Cortex-M4F anyway.
//! - The first layer's integer sums are AVX2 intrinsics (`avx2::sums4`: `vpmaddwd`, four
//!   rows per pass over the input); integer sums are exact in any order, so they equal the
//!   definition by arithmetic, and the tests check it for every length. The re-quantisation
//!   of a moved row (`avx2::quantise_into`) is intrinsics too; its verdict and values are
//!   tested against the definition.
//! - Detection without `std`: CPUID leaf 1 (OSXSAVE, AVX) and leaf 7 (AVX2), and XCR0 (the
//!   OS saves the YMM state), once, cached in an atomic. Anything else (another
//!   architecture, or a build that already targets AVX2) runs the one compiled copy.
//! - On the Cortex-M4F the first layer's row-pair sums (`SMLAD`), the quantisation of the
//!   inputs (`VCVTR` + `SSAT`) and of a moved row, the row-pair update, `x . x`, the leak's
//!   scaling and the activation are hand-scheduled `asm!` kernels with the same values and
//!   bits (`m4`; the QEMU digest equals the host's, and the bench image checks the
//!   activation and the quantisation kernels value by value).
//! - This is the only module of the crate with `unsafe`: the XGETBV read, the AVX2
//!   intrinsics and the M4F `asm!`, each with its `SAFETY` line.
#![allow(unsafe_code)]

use crate::nn::mlp::{Mlp, StepError};

#[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
mod detect {
    use core::sync::atomic::{AtomicU8, Ordering};

    /// 0: not yet checked, 1: no AVX2, 2: AVX2.
    static STATE: AtomicU8 = AtomicU8::new(0);

    fn probe() -> bool {
        use core::arch::x86_64::{__cpuid, __cpuid_count, _xgetbv};
        let l1 = __cpuid(1);
        let osxsave = l1.ecx & (1 << 27) != 0;
        let avx = l1.ecx & (1 << 28) != 0;
        if !(osxsave && avx) || __cpuid(0).eax < 7 {
            return false;
        }
        // SAFETY: XGETBV is available: CPUID.1:ECX.OSXSAVE (bit 27) is set, checked above.
        let xcr0 = unsafe { _xgetbv(0) };
        let ymm_saved = xcr0 & 0b110 == 0b110; // SSE and AVX state enabled by the OS
        ymm_saved && __cpuid_count(7, 0).ebx & (1 << 5) != 0
    }

    /// Does this CPU (and OS) run AVX2 code? Checked once.
    #[inline]
    pub fn avx2() -> bool {
        match STATE.load(Ordering::Relaxed) {
            2 => true,
            1 => false,
            _ => {
                let yes = probe();
                STATE.store(if yes { 2 } else { 1 }, Ordering::Relaxed);
                yes
            }
        }
    }
}

/// Whether the AVX2 copy is used on this machine (false off x86-64).
pub fn uses_avx2() -> bool {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
    {
        detect::avx2()
    }
    #[cfg(not(all(target_arch = "x86_64", not(target_feature = "avx2"))))]
    {
        false
    }
}

/// The dot product of [`crate::nn::arith::dot`] in AVX2 intrinsics, bit for bit: the eight
/// lanes are one register, the last partial chunk a masked load (its missing lanes read
/// `+0.0`, whose products add exactly nothing to a lane sum, which is never `-0.0` since it
/// starts at `+0.0`), the tree `extract high half + add`, `movehl + add`, `shuffle + add`.
/// (LLVM's vectoriser splits the fully unrolled 70-element loop into 2-wide pieces instead.)
#[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
mod avx2 {
    use core::arch::x86_64::*;

    #[target_feature(enable = "avx2")]
    #[inline]
    pub fn dot(a: &[f32], b: &[f32]) -> f32 {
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
    pub fn sums4<const N: usize>(r: [&[i16; N]; 4], x: &[i16; N]) -> [i32; 4] {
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
    pub fn quantise_into<const N: usize>(w: &[f32; N], c: f32, q: &mut [i16; N]) -> (u32, bool) {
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
}

#[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
#[target_feature(enable = "avx2")]
fn forward_avx2<const I: usize, const H: usize>(net: &mut Mlp<I, H>, xq: &[i16; I], finite: bool) -> f32 {
    // The closures inherit this function's target features: the avx2 kernels are safe to
    // call here. Rows four at a time, the rest one by one.
    let sums = |w1q: &[[i16; I]; H], xq: &[i16; I], s: &mut [i32; H]| {
        let (quads, rest) = w1q.as_chunks::<4>();
        let (sq, sr) = s.as_chunks_mut::<4>();
        for (rows, sj) in quads.iter().zip(sq.iter_mut()) {
            *sj = avx2::sums4([&rows[0], &rows[1], &rows[2], &rows[3]], xq);
        }
        for (row, sj) in rest.iter().zip(sr.iter_mut()) {
            *sj = crate::nn::fixed::dot_q(row, xq);
        }
    };
    net.forward_lanes(xq, finite, sums, |a, b| avx2::dot(a, b))
}

#[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
#[target_feature(enable = "avx2")]
fn update_avx2<const I: usize, const H: usize>(
    net: &mut Mlp<I, H>,
    x: &[f32; I],
    v_l: f32,
    lr: f32,
) -> Result<(), StepError> {
    net.update_lanes(x, v_l, lr)
}

/// The forward pass on the best copy for this machine.
#[inline]
pub(crate) fn forward<const I: usize, const H: usize>(net: &mut Mlp<I, H>, xq: &[i16; I], finite: bool) -> f32 {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
    if detect::avx2() {
        // SAFETY: the CPU and the OS support AVX2 (detect::avx2: CPUID and XCR0).
        return unsafe { forward_avx2(net, xq, finite) };
    }
    net.forward_lanes(xq, finite, Mlp::sums_paired, crate::nn::arith::dot)
}

/// The learning step on the best copy for this machine.
#[inline]
pub(crate) fn update<const I: usize, const H: usize>(
    net: &mut Mlp<I, H>,
    x: &[f32; I],
    v_l: f32,
    lr: f32,
) -> Result<(), StepError> {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
    if detect::avx2() {
        // SAFETY: the CPU and the OS support AVX2 (detect::avx2: CPUID and XCR0).
        return unsafe { update_avx2(net, x, v_l, lr) };
    }
    net.update_lanes(x, v_l, lr)
}

/// The row-pair kernels of [`crate::nn::arith`] on the Cortex-M4F (ARM hard-float, bare
/// metal), with the same bits, scheduled by hand: LLVM's generic ARM target turns
/// `s += a * b` into `VMLA.F32` (chained, so the same rounding, but 3 cycles against 1 + 1 for
/// `VMUL` + `VADD`) and interleaves single `VLDR`s with it, so no load pipelines with another
/// (2 cycles each). Here each chunk of eight is one `VLDM` (1 + 8 cycles), eight `VMUL` and
/// eight `VADD` into registers that the next instruction does not read (no result stall).
/// The forward kernel does a row pair whole (zeroed lanes, chunks, the partial last chunk
/// with pipelined single `VLDR`s, both lane trees), so no lane sum goes through memory;
/// the update kernel leaves the partial chunk to Rust. The activation has its own kernel
/// (two elements at a time, `tanh_in_place`).
#[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
mod m4 {
    use crate::nn::arith::LANES;

    /// +0.0 for the sixteen lane sums (one `VLDM`, 17 cycles).
    static ZERO16: [f32; 16] = [0.0; 16];

    /// One step of the `dot_q2` main loop: two words (four inputs) of `x` (`r0`), of row 0
    /// (`r1`) and of row 1 (`r2`), four `SMLAD` into the rows' accumulators `r4`, `r5`.
    macro_rules! smlad_step {
        () => {
            concat!(
                "ldm r0!, {{r8, r10}}\n",
                "ldm r1!, {{r11, r12}}\n",
                "smlad r4, r11, r8, r4\n",
                "smlad r4, r12, r10, r4\n",
                "ldm r2!, {{r11, r12}}\n",
                "smlad r5, r11, r8, r5\n",
                "smlad r5, r12, r10, r5",
            )
        };
    }

    /// Two rows' integer sums ([`crate::nn::fixed::dot_q2`], the same values): `SMLAD`
    /// (two 16 x 16-bit products added to a 32-bit accumulator, wrapping, one cycle), one
    /// accumulator per row. The main loop takes eight words (16 inputs) of both rows per
    /// pass, each step `LDM` two words of `x`, two of row 0 (two `SMLAD`), two of row 1 (two
    /// `SMLAD`): 13 cycles for 8 multiply-accumulates; the words left over go one at a time,
    /// and an odd last element to Rust. Word loads need the three slices 4-byte aligned (the
    /// network's rows and the delay line's window are, see `fixed::Aligned`); otherwise
    /// the portable definition runs.
    #[inline(always)]
    pub fn dot_q2(a0: &[i16], a1: &[i16], x: &[i16]) -> [i32; 2] {
        let n = x.len().min(a0.len()).min(a1.len());
        let aligned = |p: *const i16| (p as usize) & 3 == 0;
        if !(aligned(x.as_ptr()) && aligned(a0.as_ptr()) && aligned(a1.as_ptr())) {
            return crate::nn::fixed::dot_q2(a0, a1, x);
        }
        let words = n / 2;
        let (n8, rem) = (words / 8, words % 8);
        let (mut s0, mut s1) = (0i32, 0i32);
        // SAFETY: reads `words` 32-bit words (2 words <= n i16) from each of x, a0, a1, all
        // 4-byte aligned (checked above) and in bounds (2 words <= n <= every length);
        // writes only the declared registers; pointers and counters are inout, the flags
        // clobbered.
        unsafe {
            core::arch::asm!(
                "cmp r3, #0",
                "beq 3f",
                "2:",
                smlad_step!(),
                smlad_step!(),
                smlad_step!(),
                smlad_step!(),
                "subs r3, r3, #1",
                "bne 2b",
                "3:",
                "cmp lr, #0",
                "beq 5f",
                "4:",
                "ldr r8, [r0], #4",
                "ldr r11, [r1], #4",
                "smlad r4, r11, r8, r4",
                "ldr r12, [r2], #4",
                "smlad r5, r12, r8, r5",
                "subs lr, lr, #1",
                "bne 4b",
                "5:",
                inout("r0") x.as_ptr() => _,
                inout("r1") a0.as_ptr() => _,
                inout("r2") a1.as_ptr() => _,
                inout("r3") n8 => _,
                inout("lr") rem => _,
                inout("r4") s0,
                inout("r5") s1,
                out("r8") _, out("r10") _, out("r11") _, out("r12") _,
                options(nostack, readonly),
            );
        }
        if n % 2 == 1 {
            if let (Some(p), Some(q), Some(xi)) = (a0.get(n - 1), a1.get(n - 1), x.get(n - 1)) {
                s0 = s0.wrapping_add(*p as i32 * *xi as i32);
                s1 = s1.wrapping_add(*q as i32 * *xi as i32);
            }
        }
        [s0, s1]
    }

    /// `x . x` in the defined order: the row-pair kernel's template for one row against
    /// itself (each chunk loaded once, eight `VMUL` of a register by itself, eight `VADD`),
    /// one tree; `R` as there.
    macro_rules! sumsq_kernel {
        ($x:ident, $n8:ident, [$(($xr:literal, $p:literal, $off:literal, $l:literal)),*]) => {{
            let r: u32;
            // SAFETY: reads 8 n8 + R floats of x (the caller checks n8 >= 1 and 8 n8 + R =
            // x.len()) and 8 of ZERO16; writes only registers, every one declared; the
            // pointer and the counter are inout, the flags clobbered.
            unsafe {
                core::arch::asm!(
                "vldmia {z}, {{s0-s7}}",
                "2:",
                "vldmia {x}!, {{s16-s23}}",
                "vmul.f32 s24, s16, s16",
                "vmul.f32 s25, s17, s17",
                "vmul.f32 s26, s18, s18",
                "vmul.f32 s27, s19, s19",
                "vmul.f32 s28, s20, s20",
                "vmul.f32 s29, s21, s21",
                "vmul.f32 s30, s22, s22",
                "vmul.f32 s31, s23, s23",
                "vadd.f32 s0, s0, s24",
                "vadd.f32 s1, s1, s25",
                "vadd.f32 s2, s2, s26",
                "vadd.f32 s3, s3, s27",
                "vadd.f32 s4, s4, s28",
                "vadd.f32 s5, s5, s29",
                "vadd.f32 s6, s6, s30",
                "vadd.f32 s7, s7, s31",
                "subs {n}, {n}, #1",
                "bne 2b",
                $(concat!("vldr ", $xr, ", [{x}, ", $off, "]"),)*
                $(concat!("vmul.f32 ", $p, ", ", $xr, ", ", $xr),)*
                $(concat!("vadd.f32 ", $l, ", ", $l, ", ", $p),)*
                "vadd.f32 s0, s0, s4",
                "vadd.f32 s1, s1, s5",
                "vadd.f32 s2, s2, s6",
                "vadd.f32 s3, s3, s7",
                "vadd.f32 s0, s0, s2",
                "vadd.f32 s1, s1, s3",
                "vadd.f32 s0, s0, s1",
                "vmov {r}, s0",
                z = in(reg) ZERO16.as_ptr(),
                r = out(reg) r,
                x = inout(reg) $x => _,
                n = inout(reg) $n8 => _,
                out("s0") _, out("s1") _, out("s2") _, out("s3") _, out("s4") _, out("s5") _, out("s6") _, out("s7") _,
                out("s16") _, out("s17") _, out("s18") _, out("s19") _, out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                out("s24") _, out("s25") _, out("s26") _, out("s27") _, out("s28") _, out("s29") _, out("s30") _, out("s31") _,
                options(nostack, readonly),
                );
            }
            f32::from_bits(r)
        }};
    }

    /// `crate::nn::arith::dot(x, x)`, bit for bit.
    #[inline(always)]
    pub fn dot_self(x: &[f32]) -> f32 {
        let n8 = x.len() / LANES;
        if n8 == 0 {
            return crate::nn::arith::dot(x, x);
        }
        let xp = x.as_ptr();
        match x.len() % LANES {
            0 => sumsq_kernel!(xp, n8, []),
            1 => sumsq_kernel!(xp, n8, [("s16", "s24", "#0", "s0")]),
            2 => sumsq_kernel!(xp, n8, [("s16", "s24", "#0", "s0"), ("s17", "s25", "#4", "s1")]),
            3 => sumsq_kernel!(
                xp,
                n8,
                [("s16", "s24", "#0", "s0"), ("s17", "s25", "#4", "s1"), ("s18", "s26", "#8", "s2")]
            ),
            4 => sumsq_kernel!(
                xp,
                n8,
                [
                    ("s16", "s24", "#0", "s0"),
                    ("s17", "s25", "#4", "s1"),
                    ("s18", "s26", "#8", "s2"),
                    ("s19", "s27", "#12", "s3")
                ]
            ),
            5 => sumsq_kernel!(
                xp,
                n8,
                [
                    ("s16", "s24", "#0", "s0"),
                    ("s17", "s25", "#4", "s1"),
                    ("s18", "s26", "#8", "s2"),
                    ("s19", "s27", "#12", "s3"),
                    ("s20", "s28", "#16", "s4")
                ]
            ),
            6 => sumsq_kernel!(
                xp,
                n8,
                [
                    ("s16", "s24", "#0", "s0"),
                    ("s17", "s25", "#4", "s1"),
                    ("s18", "s26", "#8", "s2"),
                    ("s19", "s27", "#12", "s3"),
                    ("s20", "s28", "#16", "s4"),
                    ("s21", "s29", "#20", "s5")
                ]
            ),
            7 => sumsq_kernel!(
                xp,
                n8,
                [
                    ("s16", "s24", "#0", "s0"),
                    ("s17", "s25", "#4", "s1"),
                    ("s18", "s26", "#8", "s2"),
                    ("s19", "s27", "#12", "s3"),
                    ("s20", "s28", "#16", "s4"),
                    ("s21", "s29", "#20", "s5"),
                    ("s22", "s30", "#24", "s6")
                ]
            ),
            _ => 0.0, // len % 8 < 8
        }
    }

    /// Four rounded weights (two S register pairs, already `VCVTR`ed) to the row: moved to
    /// core registers, saturated by `SSAT` (the Q flag records a value that did not fit),
    /// packed in pairs, stored with `STRD`, and their magnitudes added to `{s}` (`SSUB16`
    /// from zero, `SEL` by the sign flags, two zero-extending `UXTAH`).
    macro_rules! quant_pair {
        ($p0:literal, $p1:literal) => {
            concat!(
                "vmov {a}, {b}, ",
                $p0,
                "\n",
                "ssat {a}, #16, {a}\n",
                "ssat {b}, #16, {b}\n",
                "pkhbt {a}, {a}, {b}, lsl #16\n",
                "vmov {b}, {t}, ",
                $p1,
                "\n",
                "ssat {b}, #16, {b}\n",
                "ssat {t}, #16, {t}\n",
                "pkhbt {b}, {b}, {t}, lsl #16\n",
                "strd {a}, {b}, [{q}], #8\n",
                "ssub16 {t}, {zero}, {a}\n",
                "sel {t}, {t}, {a}\n",
                "uxtah {s}, {s}, {t}\n",
                "uxtah {s}, {s}, {t}, ror #16\n",
                "ssub16 {t}, {zero}, {b}\n",
                "sel {t}, {t}, {b}\n",
                "uxtah {s}, {s}, {t}\n",
                "uxtah {s}, {s}, {t}, ror #16",
            )
        };
    }

    /// [`crate::nn::fixed::quantise_into`], the same values and verdict: eight weights per
    /// pass (then one of four), `VLDM`, `VMUL` by `c`, `VCVTR` (round to nearest even by the FPSCR's
    /// default mode; the same integer as `rne` wherever the row can fit), the integers
    /// saturated to 16 bits by `SSAT` (which sets the sticky Q flag when a value does not
    /// fit: the verdict, read once at the end), packed in pairs (`PKHBT`) and stored, and
    /// `sum |q|` per pair as `SSUB16` from zero + `SEL` (the halfwords' magnitudes, 32 768
    /// for -32 768 as `unsigned_abs`) and two zero-extending `UXTAH`. The partial chunk in
    /// Rust; `q` must be 4-byte aligned (the network's rows are), else the definition runs.
    #[inline(always)]
    pub fn quantise_into(w: &[f32], c: f32, q: &mut [i16]) -> (u32, bool) {
        let n = w.len().min(q.len());
        if q.as_ptr() as usize & 3 != 0 {
            return crate::nn::fixed::quantise_into(w, c, q);
        }
        let n4 = n / 4;
        let (mut sum, mut apsr) = (0u32, 0u32);
        if n4 > 0 {
            // SAFETY: reads 4 n4 <= n floats of w and writes 4 n4 i16 (2 n4 aligned words)
            // of q, both in bounds; every register used is declared; the flags (NZCV, GE and
            // the Q flag, cleared first) are clobbered, which asm! assumes by default.
            unsafe {
                core::arch::asm!(
                    "vmov s16, {c}",
                    "msr APSR_nzcvq, {zero}",
                    "cmp {n8}, #0",
                    "beq 3f",
                    "2:",
                    "vldmia {w}!, {{s0-s7}}",
                    "vmul.f32 s0, s0, s16",
                    "vmul.f32 s1, s1, s16",
                    "vmul.f32 s2, s2, s16",
                    "vmul.f32 s3, s3, s16",
                    "vmul.f32 s4, s4, s16",
                    "vmul.f32 s5, s5, s16",
                    "vmul.f32 s6, s6, s16",
                    "vmul.f32 s7, s7, s16",
                    "vcvtr.s32.f32 s0, s0",
                    "vcvtr.s32.f32 s1, s1",
                    "vcvtr.s32.f32 s2, s2",
                    "vcvtr.s32.f32 s3, s3",
                    "vcvtr.s32.f32 s4, s4",
                    "vcvtr.s32.f32 s5, s5",
                    "vcvtr.s32.f32 s6, s6",
                    "vcvtr.s32.f32 s7, s7",
                    quant_pair!("s0, s1", "s2, s3"),
                    quant_pair!("s4, s5", "s6, s7"),
                    "subs {n8}, {n8}, #1",
                    "bne 2b",
                    "3:",
                    "cmp {n4}, #0",
                    "beq 4f",
                    "vldmia {w}!, {{s0-s3}}",
                    "vmul.f32 s0, s0, s16",
                    "vmul.f32 s1, s1, s16",
                    "vmul.f32 s2, s2, s16",
                    "vmul.f32 s3, s3, s16",
                    "vcvtr.s32.f32 s0, s0",
                    "vcvtr.s32.f32 s1, s1",
                    "vcvtr.s32.f32 s2, s2",
                    "vcvtr.s32.f32 s3, s3",
                    quant_pair!("s0, s1", "s2, s3"),
                    "4:",
                    "mrs {t}, APSR",
                    c = in(reg) c.to_bits(),
                    zero = in(reg) 0u32,
                    w = inout(reg) w.as_ptr() => _,
                    q = inout(reg) q.as_mut_ptr() => _,
                    n8 = inout(reg) n4 / 2 => _,
                    n4 = in(reg) n4 % 2,
                    s = inout(reg) sum,
                    t = out(reg) apsr,
                    a = out(reg) _,
                    b = out(reg) _,
                    out("s0") _, out("s1") _, out("s2") _, out("s3") _,
                    out("s4") _, out("s5") _, out("s6") _, out("s7") _, out("s16") _,
                    options(nostack),
                );
            }
        }
        let ok = apsr & (1 << 27) == 0; // Q: some SSAT saturated
        let (ts, tok) = match (w.get(4 * n4..n), q.get_mut(4 * n4..n)) {
            (Some(wt), Some(qt)) => crate::nn::fixed::quantise_into(wt, c, qt),
            _ => (0, true),
        };
        (sum.wrapping_add(ts), ok && tok)
    }

    /// [`crate::nn::fixed::quantise_input`] of each element, the same values: `VMUL` by
    /// 2^11 (exact), `VCVTR` (round to nearest even; NaN gives 0, beyond the range
    /// saturates), `SSAT` to 16 bits and -32 768 moved to -32 767 (the symmetric range),
    /// `STRH`. Eight instructions a value where the portable code's clamps and NaN test
    /// take about twenty-five (each comparison a `VCMP` + `VMRS` + `IT`).
    #[inline(always)]
    pub fn quantise_inputs(x: &[f32], q: &mut [i16]) {
        let n = x.len().min(q.len());
        if n == 0 {
            return;
        }
        // SAFETY: reads n floats of x and writes n i16 of q, both in bounds; every register
        // used is declared; the flags are clobbered (asm! assumes it by default).
        unsafe {
            core::arch::asm!(
                "vmov s16, {k}",
                "2:",
                "vldmia {x}!, {{s0}}",
                "vmul.f32 s0, s0, s16",
                "vcvtr.s32.f32 s0, s0",
                "vmov {t}, s0",
                "ssat {t}, #16, {t}",
                "cmn {t}, #32768",
                "it eq",
                "addeq {t}, {t}, #1",
                "strh {t}, [{q}], #2",
                "subs {n}, {n}, #1",
                "bne 2b",
                k = in(reg) crate::nn::fixed::INPUT_SCALE.to_bits(),
                x = inout(reg) x.as_ptr() => _,
                q = inout(reg) q.as_mut_ptr() => _,
                n = inout(reg) n => _,
                t = out(reg) _,
                out("s0") _, out("s16") _,
                options(nostack),
            );
        }
    }

    /// `w *= k` element-wise, bit for bit: chunks of eight through `VLDM`, eight `VMUL`,
    /// `VSTM`; the partial chunk in Rust.
    #[inline(always)]
    pub fn scale(w: &mut [f32], k: f32) {
        let n8 = w.len() / LANES;
        if n8 > 0 {
            // SAFETY: reads and writes 8 n8 floats of w (n8 = len / 8); every FPU register
            // used is declared clobbered; k arrives as bits in a core register.
            unsafe {
                core::arch::asm!(
                    "vmov s0, {k}",
                    "2:",
                    "vldmia {p}, {{s8-s15}}",
                    "vmul.f32 s8, s8, s0",
                    "vmul.f32 s9, s9, s0",
                    "vmul.f32 s10, s10, s0",
                    "vmul.f32 s11, s11, s0",
                    "vmul.f32 s12, s12, s0",
                    "vmul.f32 s13, s13, s0",
                    "vmul.f32 s14, s14, s0",
                    "vmul.f32 s15, s15, s0",
                    "subs {n}, {n}, #1",
                    "vstmia {p}!, {{s8-s15}}",
                    "bne 2b",
                    p = inout(reg) w.as_mut_ptr() => _,
                    n = inout(reg) n8 => _,
                    k = in(reg) k.to_bits(),
                    out("s0") _,
                    out("s8") _, out("s9") _, out("s10") _, out("s11") _, out("s12") _, out("s13") _, out("s14") _, out("s15") _,
                    options(nostack),
                );
            }
        }
        for v in w[LANES * n8..].iter_mut() {
            *v *= k;
        }
    }

    /// The constants of [`crate::nn::arith::tanh`] in the order the kernel loads them
    /// (`s16`-`s24`): clamp, `2 log2 e`, `c5 .. c1`, 1, 2.
    static TANH_K: [f32; 9] = {
        use crate::nn::arith::{EXP2_C, TANH_CLAMP, TWO_LOG2_E};
        [TANH_CLAMP, TWO_LOG2_E, EXP2_C[4], EXP2_C[3], EXP2_C[2], EXP2_C[1], EXP2_C[0], 1.0, 2.0]
    };

    /// [`crate::nn::arith::tanh`] of every element in place, bit for bit: two elements per
    /// pass with their operations interleaved (no instruction waits for the one before), the
    /// constants loaded once, the Horner steps as `VMUL` + `VADD` (the rounding of Rust's
    /// `p * f + c`; LLVM emits the chained `VMLA`, 3 cycles, and stalls on every step). An
    /// odd last element goes through the Rust function.
    #[inline(always)]
    pub fn tanh_in_place(v: &mut [f32]) {
        let (pairs, last) = v.as_chunks_mut::<2>();
        if !pairs.is_empty() {
            // SAFETY: reads and writes 2 floats per pair of `pairs` (in bounds: pairs.len()
            // pairs from its start), reads the 9 of TANH_K; every register written is declared
            // (FPU ones clobbered, the compiler saves s16-s31; two core scratch registers);
            // the pointer and the counter are inout, the flags clobbered.
            unsafe {
                core::arch::asm!(
                    "vldmia {k}, {{s16-s24}}",
                    "2:",
                    "vldmia {p}, {{s0-s1}}",
                    "vabs.f32 s2, s0",
                    "vabs.f32 s3, s1",
                    // a = min(|x|, clamp), NaN passing (unordered is not "gt")
                    "vcmp.f32 s2, s16",
                    "vmrs APSR_nzcv, fpscr",
                    "it gt",
                    "vmovgt.f32 s2, s16",
                    "vcmp.f32 s3, s16",
                    "vmrs APSR_nzcv, fpscr",
                    "it gt",
                    "vmovgt.f32 s3, s16",
                    // y = a 2 log2 e, k = trunc(y) (NaN -> 0), f = y - k
                    "vmul.f32 s4, s2, s17",
                    "vmul.f32 s5, s3, s17",
                    "vcvt.s32.f32 s6, s4",
                    "vcvt.s32.f32 s7, s5",
                    "vcvt.f32.s32 s8, s6",
                    "vcvt.f32.s32 s9, s7",
                    "vsub.f32 s8, s4, s8",
                    "vsub.f32 s9, s5, s9",
                    // p = ((((c5 f + c4) f + c3) f + c2) f + c1) f + 1
                    "vmul.f32 s10, s18, s8",
                    "vmul.f32 s11, s18, s9",
                    "vadd.f32 s10, s10, s19",
                    "vadd.f32 s11, s11, s19",
                    "vmul.f32 s10, s10, s8",
                    "vmul.f32 s11, s11, s9",
                    "vadd.f32 s10, s10, s20",
                    "vadd.f32 s11, s11, s20",
                    "vmul.f32 s10, s10, s8",
                    "vmul.f32 s11, s11, s9",
                    "vadd.f32 s10, s10, s21",
                    "vadd.f32 s11, s11, s21",
                    "vmul.f32 s10, s10, s8",
                    "vmul.f32 s11, s11, s9",
                    "vadd.f32 s10, s10, s22",
                    "vadd.f32 s11, s11, s22",
                    "vmul.f32 s10, s10, s8",
                    "vmul.f32 s11, s11, s9",
                    "vadd.f32 s10, s10, s23",
                    "vadd.f32 s11, s11, s23",
                    // e = p 2^k: k added to the exponent bits
                    "vmov {t0}, s10",
                    "vmov {t1}, s6",
                    "add {t0}, {t0}, {t1}, lsl #23",
                    "vmov s10, {t0}",
                    "vmov {t0}, s11",
                    "vmov {t1}, s7",
                    "add {t0}, {t0}, {t1}, lsl #23",
                    "vmov s11, {t0}",
                    // r = 1 - 2 / (1 + e)
                    "vadd.f32 s10, s10, s23",
                    "vadd.f32 s11, s11, s23",
                    "vdiv.f32 s12, s24, s10",
                    "vdiv.f32 s13, s24, s11",
                    "vsub.f32 s12, s23, s12",
                    "vsub.f32 s13, s23, s13",
                    // the sign of x
                    "vmov {t0}, s12",
                    "vmov {t1}, s0",
                    "and {t1}, {t1}, #0x80000000",
                    "orr {t0}, {t0}, {t1}",
                    "vmov s12, {t0}",
                    "vmov {t0}, s13",
                    "vmov {t1}, s1",
                    "and {t1}, {t1}, #0x80000000",
                    "orr {t0}, {t0}, {t1}",
                    "vmov s13, {t0}",
                    "vstmia {p}!, {{s12-s13}}",
                    "subs {n}, {n}, #1",
                    "bne 2b",
                    k = in(reg) TANH_K.as_ptr(),
                    p = inout(reg) pairs.as_mut_ptr() => _,
                    n = inout(reg) pairs.len() => _,
                    t0 = out(reg) _,
                    t1 = out(reg) _,
                    out("s0") _, out("s1") _, out("s2") _, out("s3") _, out("s4") _, out("s5") _, out("s6") _, out("s7") _,
                    out("s8") _, out("s9") _, out("s10") _, out("s11") _, out("s12") _, out("s13") _,
                    out("s16") _, out("s17") _, out("s18") _, out("s19") _, out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                    out("s24") _,
                    options(nostack),
                );
            }
        }
        for h in last.iter_mut() {
            *h = crate::nn::arith::tanh(*h);
        }
    }

    /// [`crate::nn::arith::axpy2`], bit for bit: `w0 += k0 x`, `w1 += k1 x`.
    #[inline(always)]
    pub fn axpy2(w0: &mut [f32], w1: &mut [f32], k0: f32, k1: f32, x: &[f32]) {
        let n = x.len().min(w0.len()).min(w1.len());
        let n8 = n / LANES;
        if n8 > 0 {
            // SAFETY: reads 8 n8 floats of x and reads and writes 8 n8 floats of w0 and w1, in
            // bounds (n8 = n / 8); w0 and w1 are distinct &mut slices; every FPU register used
            // is declared clobbered; k0 and k1 arrive as bits in core registers and go to s0, s1.
            unsafe {
                core::arch::asm!(
                    "vmov s0, {k0}",
                    "vmov s1, {k1}",
                    "2:",
                    "vldmia {x}!, {{s16-s23}}",
                    "vldmia {a}, {{s24-s31}}",
                    "vmul.f32 s8, s16, s0",
                    "vmul.f32 s9, s17, s0",
                    "vmul.f32 s10, s18, s0",
                    "vmul.f32 s11, s19, s0",
                    "vmul.f32 s12, s20, s0",
                    "vmul.f32 s13, s21, s0",
                    "vmul.f32 s14, s22, s0",
                    "vmul.f32 s15, s23, s0",
                    "vadd.f32 s24, s24, s8",
                    "vadd.f32 s25, s25, s9",
                    "vadd.f32 s26, s26, s10",
                    "vadd.f32 s27, s27, s11",
                    "vadd.f32 s28, s28, s12",
                    "vadd.f32 s29, s29, s13",
                    "vadd.f32 s30, s30, s14",
                    "vadd.f32 s31, s31, s15",
                    // Row b's first product here: the store then does not wait for s31.
                    "vmul.f32 s8, s16, s1",
                    "vstmia {a}!, {{s24-s31}}",
                    "vldmia {b}, {{s24-s31}}",
                    "vmul.f32 s9, s17, s1",
                    "vmul.f32 s10, s18, s1",
                    "vmul.f32 s11, s19, s1",
                    "vmul.f32 s12, s20, s1",
                    "vmul.f32 s13, s21, s1",
                    "vmul.f32 s14, s22, s1",
                    "vmul.f32 s15, s23, s1",
                    "vadd.f32 s24, s24, s8",
                    "vadd.f32 s25, s25, s9",
                    "vadd.f32 s26, s26, s10",
                    "vadd.f32 s27, s27, s11",
                    "vadd.f32 s28, s28, s12",
                    "vadd.f32 s29, s29, s13",
                    "vadd.f32 s30, s30, s14",
                    "vadd.f32 s31, s31, s15",
                    "subs {n}, {n}, #1", // between the last add and the store that reads it
                    "vstmia {b}!, {{s24-s31}}",
                    "bne 2b",
                    x = inout(reg) x.as_ptr() => _,
                    a = inout(reg) w0.as_mut_ptr() => _,
                    b = inout(reg) w1.as_mut_ptr() => _,
                    n = inout(reg) n8 => _,
                    k0 = in(reg) k0.to_bits(),
                    k1 = in(reg) k1.to_bits(),
                    out("s0") _, out("s1") _,
                    out("s8") _, out("s9") _, out("s10") _, out("s11") _, out("s12") _, out("s13") _, out("s14") _, out("s15") _,
                    out("s16") _, out("s17") _, out("s18") _, out("s19") _, out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                    out("s24") _, out("s25") _, out("s26") _, out("s27") _, out("s28") _, out("s29") _, out("s30") _, out("s31") _,
                    options(nostack),
                );
            }
        }
        let tail = LANES * n8;
        for ((a, b), xi) in w0[tail..n].iter_mut().zip(w1[tail..n].iter_mut()).zip(&x[tail..n]) {
            *a += k0 * xi;
            *b += k1 * xi;
        }
    }
}

/// Two rows' integer sums against `xq` ([`crate::nn::fixed::dot_q2`]; the `SMLAD` kernel on
/// the Cortex-M4F).
#[inline(always)]
pub(crate) fn dot_q2(a0: &[i16], a1: &[i16], xq: &[i16]) -> [i32; 2] {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
    {
        m4::dot_q2(a0, a1, xq)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
    {
        crate::nn::fixed::dot_q2(a0, a1, xq)
    }
}

/// [`crate::nn::fixed::quantise_input`] of each element of `x` into `q` (the M4F kernel on
/// the Cortex-M4F, same values).
#[inline(always)]
pub fn quantise_inputs(x: &[f32], q: &mut [i16]) {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
    {
        m4::quantise_inputs(x, q)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
    {
        for (qi, xi) in q.iter_mut().zip(x) {
            *qi = crate::nn::fixed::quantise_input(*xi);
        }
    }
}

/// [`crate::nn::fixed::quantise_into`] (the M4F kernel on the Cortex-M4F, same values and
/// verdict).
#[inline(always)]
pub fn quantise_into<const N: usize>(w: &[f32; N], c: f32, q: &mut [i16; N]) -> (u32, bool) {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
    if detect::avx2() {
        // SAFETY: the CPU and the OS support AVX2 (detect::avx2: CPUID and XCR0).
        return unsafe { avx2::quantise_into(w, c, q) };
    }
    #[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
    {
        m4::quantise_into(w, c, q)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
    {
        crate::nn::fixed::quantise_into(w, c, q)
    }
}

/// [`crate::nn::arith::tanh`] of every element in place, as the network's forward pass runs
/// it (the M4F kernel on the Cortex-M4F, same bits).
#[inline(always)]
pub fn tanh_in_place(v: &mut [f32]) {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
    {
        m4::tanh_in_place(v)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
    {
        crate::nn::arith::tanh_in_place(v)
    }
}

/// `dot(x, x)` ([`crate::nn::arith::dot`]; the M4F kernel on the Cortex-M4F).
#[inline(always)]
pub(crate) fn dot_self(x: &[f32]) -> f32 {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
    {
        m4::dot_self(x)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
    {
        crate::nn::arith::dot(x, x)
    }
}

/// `w *= k` element-wise (the M4F kernel on the Cortex-M4F).
#[inline(always)]
pub(crate) fn scale(w: &mut [f32], k: f32) {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
    {
        m4::scale(w, k)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
    {
        for v in w.iter_mut() {
            *v *= k;
        }
    }
}

/// Two rows' updates ([`crate::nn::arith::axpy2`]; the M4F kernel on the Cortex-M4F).
#[inline(always)]
pub(crate) fn axpy2(w0: &mut [f32], w1: &mut [f32], k0: f32, k1: f32, x: &[f32]) {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
    {
        m4::axpy2(w0, w1, k0, k1, x)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
    {
        crate::nn::arith::axpy2(w0, w1, k0, k1, x)
    }
}

#[cfg(all(test, target_arch = "x86_64", not(target_feature = "avx2")))]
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
        if !super::uses_avx2() {
            std::println!("no AVX2 on this machine: nothing to compare");
            return;
        }
        let mut r = SplitMix64::new(31);
        for n in 0..=150 {
            for scale in [1.0f32, 1e-30, 1e30] {
                let a: Vec<f32> = (0..n).map(|_| crate::nn::symmetric_f32(&mut r) * scale).collect();
                let b: Vec<f32> = (0..n).map(|_| crate::nn::symmetric_f32(&mut r)).collect();
                // SAFETY: AVX2 is available (checked above).
                let v = unsafe { super::avx2::dot(&a, &b) };
                assert_eq!(v.to_bits(), arith::dot(&a, &b).to_bits(), "n {n} scale {scale}");
            }
        }
    }

    #[test]
    fn avx2_quantisation_gives_the_verdict_and_values_of_the_definition() {
        if !super::uses_avx2() {
            std::println!("no AVX2 on this machine: nothing to compare");
            return;
        }
        let mut r = SplitMix64::new(33);
        for n in 0..=150 {
            // Multipliers that fit, that put a few values just outside, and far outside.
            for c in [1.0f32, 30_000.0, 33_000.0, 1e9] {
                let w: Vec<f32> = (0..n).map(|_| crate::nn::symmetric_f32(&mut r)).collect();
                let (mut qa, mut qb) = (std::vec![0i16; n], std::vec![0i16; n]);
                let (sa, oka) = quantise_dyn(&w, c, &mut qa);
                let (sb, okb) = crate::nn::fixed::quantise_into(&w, c, &mut qb);
                assert_eq!(oka, okb, "n {n} c {c}");
                if okb {
                    assert_eq!((sa, &qa), (sb, &qb), "n {n} c {c}");
                }
            }
        }
    }

    /// `avx2::quantise_into` at a run-time length (see `sums4_dyn`).
    fn quantise_dyn(w: &[f32], c: f32, q: &mut [i16]) -> (u32, bool) {
        fn go<const N: usize>(w: &[f32], c: f32, q: &mut [i16]) -> (u32, bool) {
            let wa: [f32; N] = w.try_into().unwrap();
            let mut qa = [0i16; N];
            // SAFETY: AVX2 is available (checked by the caller).
            let r = unsafe { super::avx2::quantise_into(&wa, c, &mut qa) };
            q.copy_from_slice(&qa);
            r
        }
        seq!(w.len(), go, (w, c, q))
    }

    #[test]
    fn avx2_four_row_sums_equal_the_definition_for_every_length() {
        if !super::uses_avx2() {
            std::println!("no AVX2 on this machine: nothing to compare");
            return;
        }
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
                let got = sums4_dyn(&rows, &x);
                for k in 0..4 {
                    assert_eq!(got[k], crate::nn::fixed::dot_q(&rows[k], &x), "n {n} row {k}");
                }
            }
        }
    }

    /// `avx2::sums4` at a run-time length (the kernel takes constant lengths): the lengths
    /// of the test, each its own instance.
    fn sums4_dyn(rows: &[Vec<i16>; 4], x: &[i16]) -> [i32; 4] {
        fn go<const N: usize>(rows: &[Vec<i16>; 4], x: &[i16]) -> [i32; 4] {
            let r: [[i16; N]; 4] = core::array::from_fn(|k| rows[k][..].try_into().unwrap());
            let xa: [i16; N] = x.try_into().unwrap();
            // SAFETY: AVX2 is available (checked by the caller).
            unsafe { super::avx2::sums4([&r[0], &r[1], &r[2], &r[3]], &xa) }
        }
        seq!(x.len(), go, (rows, x))
    }
}
