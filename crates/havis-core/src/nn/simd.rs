//! Where the network's arithmetic runs: one definition ([`crate::nn::arith`], used by
//! `Mlp::forward_lanes` / `Mlp::update_lanes`), compiled once for the target and, on an
//! x86-64 host built for the baseline ISA, a second time with AVX2 enabled, chosen at run
//! time.
//!
//! # Design
//! - The AVX2 copy is the same Rust code under `#[target_feature(enable = "avx2")]`: LLVM
//!   vectorises the eight lanes into one 256-bit register instead of two 128-bit ones. The
//!   operations, their order and their rounding are the source's, so both copies give the
//!   same bits (tested in `mlp.rs`). The pre-activations are AVX2 intrinsics, four rows per
//!   pass over the input (four independent chains of additions in flight, the four trees'
//!   last level one vector addition), tested against the definition for every length. FMA is not enabled: Rust never contracts `a * b + c`,
//!   and the order is defined unfused for the Cortex-M4F anyway.
//! - Detection without `std`: CPUID leaf 1 (OSXSAVE, AVX) and leaf 7 (AVX2), and XCR0 (the
//!   OS saves the YMM state), once, cached in an atomic. Anything else (another
//!   architecture, or a build that already targets AVX2) runs the one compiled copy.
//! - On the Cortex-M4F the row-pair dot products, the row-pair update and the activation are
//!   hand-scheduled `asm!` kernels with the same bits (`m4`; the QEMU digest equals the
//!   host's, and the bench image checks the activation kernel value by value).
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

    /// `[dot(r[0], x), .., dot(r[3], x)] + b`, each bit for bit [`dot`]: four rows against
    /// one `x` (loaded once per chunk for the four), so that four independent chains of
    /// additions are in flight; the four trees' last level is one vector addition. Every row
    /// must have `x.len()` elements (the network's rows do; checked, else `None`).
    #[target_feature(enable = "avx2")]
    #[inline]
    pub fn dot4_plus(r: [&[f32]; 4], x: &[f32], b: [f32; 4]) -> Option<[f32; 4]> {
        let n = x.len();
        if r.iter().any(|row| row.len() != n) {
            return None;
        }
        let full = n / 8;
        let mut s = [_mm256_setzero_ps(); 4];
        for c in 0..full {
            // SAFETY: 8 c + 8 <= n = x.len() = every row's length: all reads are in bounds.
            let xv = unsafe { _mm256_loadu_ps(x.as_ptr().add(8 * c)) };
            for (sk, row) in s.iter_mut().zip(r) {
                // SAFETY: as above.
                let a = unsafe { _mm256_loadu_ps(row.as_ptr().add(8 * c)) };
                *sk = _mm256_add_ps(*sk, _mm256_mul_ps(a, xv));
            }
        }
        let rem = n - 8 * full;
        if rem > 0 {
            let mask = tail_mask(rem);
            // SAFETY: the mask enables lanes 0..rem only, and 8 full + rem = n is in bounds of
            // x and of every row; masked-off lanes are not read.
            let xv = unsafe { _mm256_maskload_ps(x.as_ptr().add(8 * full), mask) };
            for (sk, row) in s.iter_mut().zip(r) {
                // SAFETY: as above.
                let a = unsafe { _mm256_maskload_ps(row.as_ptr().add(8 * full), mask) };
                *sk = _mm256_add_ps(*sk, _mm256_mul_ps(a, xv));
            }
        }
        // u of rows 0..4 (lanes 0, 1 each), transposed into [u_0 of rows 0..4] and [u_1 ...].
        let [u0, u1, u2, u3] = [tree_u(s[0]), tree_u(s[1]), tree_u(s[2]), tree_u(s[3])];
        let a = _mm_unpacklo_ps(u0, u1); // u0_0 u0_1 u1_0 u1_1 (rows 0, 1)
        let c = _mm_unpacklo_ps(u2, u3); // rows 2, 3
        let first = _mm_movelh_ps(a, c); // u_0 of rows 0..4
        let second = _mm_movehl_ps(c, a); // u_1 of rows 0..4
        let sum = _mm_add_ps(_mm_add_ps(first, second), _mm_setr_ps(b[0], b[1], b[2], b[3]));
        let mut out = [0.0f32; 4];
        // SAFETY: out has 4 floats.
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), sum) };
        Some(out)
    }
}

#[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
#[target_feature(enable = "avx2")]
fn forward_avx2<const I: usize, const H: usize>(net: &mut Mlp<I, H>, x: &[f32; I]) -> f32 {
    // The closures inherit this function's target features: the avx2 kernels are safe to
    // call here. Rows four at a time, the rest one by one.
    let pre = |w: &crate::nn::MlpWeights<I, H>, x: &[f32; I], h: &mut [f32; H]| {
        let (quads, rest) = w.w1.as_chunks::<4>();
        let (hq, hr) = h.as_chunks_mut::<4>();
        let (bq, br) = w.b1.as_chunks::<4>();
        for ((rows, hj), bj) in quads.iter().zip(hq.iter_mut()).zip(bq) {
            let r = [&rows[0][..], &rows[1][..], &rows[2][..], &rows[3][..]];
            // Always Some: every row has I elements.
            if let Some(v) = avx2::dot4_plus(r, x, *bj) {
                *hj = v;
            }
        }
        for ((row, hj), bj) in rest.iter().zip(hr.iter_mut()).zip(br) {
            *hj = avx2::dot(row, x) + *bj;
        }
    };
    net.forward_lanes(x, pre, |a, b| avx2::dot(a, b))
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
pub(crate) fn forward<const I: usize, const H: usize>(net: &mut Mlp<I, H>, x: &[f32; I]) -> f32 {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
    if detect::avx2() {
        // SAFETY: the CPU and the OS support AVX2 (detect::avx2: CPUID and XCR0).
        return unsafe { forward_avx2(net, x) };
    }
    net.forward_lanes(x, Mlp::pre_activations_paired, crate::nn::arith::dot)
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

    /// The row-pair kernel: zero the 2 x 8 lane sums, `n8` chunks of eight (`VLDM`, eight
    /// `VMUL`, eight `VADD` per row, the input chunk loaded once for both rows), the tail of
    /// `R < 8` elements into lanes `0..R` (single `VLDR`s, which pipeline), and the two lane
    /// trees interleaved; the sums come out of `s0` and `s8`. The tail's registers are listed
    /// per lane, `(x, product, byte offset, lane of row 0, lane of row 1)`: a `VLDM` register
    /// list is fixed in the instruction, so each `R` is its own instance of this one template.
    macro_rules! dot2_kernel {
        ($x:ident, $a:ident, $b:ident, $n8:ident, [$(($xr:literal, $p:literal, $off:literal, $l0:literal, $l1:literal)),*]) => {{
            let (r0, r1): (u32, u32);
            // SAFETY: reads 8 n8 + R floats from each of x, a0, a1 (the caller checks n8 >= 1
            // and 8 n8 + R = their common length) and ZERO16; writes only registers, every
            // one declared (the compiler saves the callee-saved s16-s31); the pointers and the
            // counter are inout, the flags clobbered.
            unsafe {
                core::arch::asm!(
                "vldmia {z}, {{s0-s15}}",
                "2:",
                "vldmia {x}!, {{s16-s23}}",
                "vldmia {a}!, {{s24-s31}}",
                "vmul.f32 s24, s24, s16",
                "vmul.f32 s25, s25, s17",
                "vmul.f32 s26, s26, s18",
                "vmul.f32 s27, s27, s19",
                "vmul.f32 s28, s28, s20",
                "vmul.f32 s29, s29, s21",
                "vmul.f32 s30, s30, s22",
                "vmul.f32 s31, s31, s23",
                "vadd.f32 s0, s0, s24",
                "vadd.f32 s1, s1, s25",
                "vadd.f32 s2, s2, s26",
                "vadd.f32 s3, s3, s27",
                "vadd.f32 s4, s4, s28",
                "vadd.f32 s5, s5, s29",
                "vadd.f32 s6, s6, s30",
                "vadd.f32 s7, s7, s31",
                "vldmia {b}!, {{s24-s31}}",
                "vmul.f32 s24, s24, s16",
                "vmul.f32 s25, s25, s17",
                "vmul.f32 s26, s26, s18",
                "vmul.f32 s27, s27, s19",
                "vmul.f32 s28, s28, s20",
                "vmul.f32 s29, s29, s21",
                "vmul.f32 s30, s30, s22",
                "vmul.f32 s31, s31, s23",
                "vadd.f32 s8, s8, s24",
                "vadd.f32 s9, s9, s25",
                "vadd.f32 s10, s10, s26",
                "vadd.f32 s11, s11, s27",
                "vadd.f32 s12, s12, s28",
                "vadd.f32 s13, s13, s29",
                "vadd.f32 s14, s14, s30",
                "vadd.f32 s15, s15, s31",
                "subs {n}, {n}, #1",
                "bne 2b",
                $(concat!("vldr ", $xr, ", [{x}, ", $off, "]"),)*
                $(concat!("vldr ", $p, ", [{a}, ", $off, "]"),)*
                $(concat!("vmul.f32 ", $p, ", ", $p, ", ", $xr),)*
                $(concat!("vadd.f32 ", $l0, ", ", $l0, ", ", $p),)*
                $(concat!("vldr ", $p, ", [{b}, ", $off, "]"),)*
                $(concat!("vmul.f32 ", $p, ", ", $p, ", ", $xr),)*
                $(concat!("vadd.f32 ", $l1, ", ", $l1, ", ", $p),)*
                // t_k = s_k + s_{k+4}, both rows
                "vadd.f32 s0, s0, s4",
                "vadd.f32 s8, s8, s12",
                "vadd.f32 s1, s1, s5",
                "vadd.f32 s9, s9, s13",
                "vadd.f32 s2, s2, s6",
                "vadd.f32 s10, s10, s14",
                "vadd.f32 s3, s3, s7",
                "vadd.f32 s11, s11, s15",
                // u_k = t_k + t_{k+2}
                "vadd.f32 s0, s0, s2",
                "vadd.f32 s8, s8, s10",
                "vadd.f32 s1, s1, s3",
                "vadd.f32 s9, s9, s11",
                // u_0 + u_1, out through core registers (an FPU register output needs the
                // double-precision `vfp2` feature, which the M4F has not)
                "vadd.f32 s0, s0, s1",
                "vadd.f32 s8, s8, s9",
                "vmov {r0}, s0",
                "vmov {r1}, s8",
                z = in(reg) ZERO16.as_ptr(),
                r0 = out(reg) r0,
                r1 = out(reg) r1,
                x = inout(reg) $x => _,
                a = inout(reg) $a => _,
                b = inout(reg) $b => _,
                n = inout(reg) $n8 => _,
                out("s0") _, out("s1") _, out("s2") _, out("s3") _, out("s4") _, out("s5") _, out("s6") _, out("s7") _,
                out("s8") _, out("s9") _, out("s10") _, out("s11") _, out("s12") _, out("s13") _, out("s14") _, out("s15") _,
                out("s16") _, out("s17") _, out("s18") _, out("s19") _, out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                out("s24") _, out("s25") _, out("s26") _, out("s27") _, out("s28") _, out("s29") _, out("s30") _, out("s31") _,
                options(nostack, readonly),
                );
            }
            [f32::from_bits(r0), f32::from_bits(r1)]
        }};
    }

    /// [`crate::nn::arith::dot2`], bit for bit.
    #[inline(always)]
    pub fn dot2(a0: &[f32], a1: &[f32], x: &[f32]) -> [f32; 2] {
        let n = x.len().min(a0.len()).min(a1.len());
        let n8 = n / LANES;
        if n8 == 0 {
            return crate::nn::arith::dot2(a0, a1, x);
        }
        let (xp, ap, bp) = (x.as_ptr(), a0.as_ptr(), a1.as_ptr());
        // n % 8 is a constant wherever the rows are arrays (the network's are): one arm stays.
        match n % LANES {
            0 => dot2_kernel!(xp, ap, bp, n8, []),
            1 => dot2_kernel!(xp, ap, bp, n8, [("s16", "s24", "#0", "s0", "s8")]),
            2 => dot2_kernel!(xp, ap, bp, n8, [("s16", "s24", "#0", "s0", "s8"), ("s17", "s25", "#4", "s1", "s9")]),
            3 => dot2_kernel!(
                xp,
                ap,
                bp,
                n8,
                [("s16", "s24", "#0", "s0", "s8"), ("s17", "s25", "#4", "s1", "s9"), ("s18", "s26", "#8", "s2", "s10")]
            ),
            4 => dot2_kernel!(
                xp,
                ap,
                bp,
                n8,
                [
                    ("s16", "s24", "#0", "s0", "s8"),
                    ("s17", "s25", "#4", "s1", "s9"),
                    ("s18", "s26", "#8", "s2", "s10"),
                    ("s19", "s27", "#12", "s3", "s11")
                ]
            ),
            5 => dot2_kernel!(
                xp,
                ap,
                bp,
                n8,
                [
                    ("s16", "s24", "#0", "s0", "s8"),
                    ("s17", "s25", "#4", "s1", "s9"),
                    ("s18", "s26", "#8", "s2", "s10"),
                    ("s19", "s27", "#12", "s3", "s11"),
                    ("s20", "s28", "#16", "s4", "s12")
                ]
            ),
            6 => dot2_kernel!(
                xp,
                ap,
                bp,
                n8,
                [
                    ("s16", "s24", "#0", "s0", "s8"),
                    ("s17", "s25", "#4", "s1", "s9"),
                    ("s18", "s26", "#8", "s2", "s10"),
                    ("s19", "s27", "#12", "s3", "s11"),
                    ("s20", "s28", "#16", "s4", "s12"),
                    ("s21", "s29", "#20", "s5", "s13")
                ]
            ),
            7 => dot2_kernel!(
                xp,
                ap,
                bp,
                n8,
                [
                    ("s16", "s24", "#0", "s0", "s8"),
                    ("s17", "s25", "#4", "s1", "s9"),
                    ("s18", "s26", "#8", "s2", "s10"),
                    ("s19", "s27", "#12", "s3", "s11"),
                    ("s20", "s28", "#16", "s4", "s12"),
                    ("s21", "s29", "#20", "s5", "s13"),
                    ("s22", "s30", "#24", "s6", "s14")
                ]
            ),
            _ => [0.0; 2], // n % 8 < 8
        }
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

/// Two rows' dot products against `x` ([`crate::nn::arith::dot2`]; the M4F kernel on the
/// Cortex-M4F).
#[inline(always)]
pub(crate) fn dot2(a0: &[f32], a1: &[f32], x: &[f32]) -> [f32; 2] {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
    {
        m4::dot2(a0, a1, x)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf", target_os = "none")))]
    {
        crate::nn::arith::dot2(a0, a1, x)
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
    fn avx2_four_rows_give_the_bits_of_four_dots_plus_bias() {
        if !super::uses_avx2() {
            std::println!("no AVX2 on this machine: nothing to compare");
            return;
        }
        let mut r = SplitMix64::new(32);
        let mut v =
            |n: usize, scale: f32| -> Vec<f32> { (0..n).map(|_| crate::nn::symmetric_f32(&mut r) * scale).collect() };
        for n in 0..=150 {
            for scale in [1.0f32, 1e-30, 1e30] {
                let rows = [v(n, scale), v(n, 1.0), v(n, scale), v(n, 3.0)];
                let x = v(n, 1.0);
                let b = [0.25, -1.5, 0.0, 1e-3];
                let r4 = [&rows[0][..], &rows[1][..], &rows[2][..], &rows[3][..]];
                // SAFETY: AVX2 is available (checked above).
                let got = unsafe { super::avx2::dot4_plus(r4, &x, b) }.unwrap();
                for k in 0..4 {
                    let want = arith::dot(&rows[k], &x) + b[k];
                    assert_eq!(got[k].to_bits(), want.to_bits(), "n {n} scale {scale} row {k}");
                }
            }
        }
        // Rows of another length than x are refused, not read out of bounds.
        let (a, x) = (v(9, 1.0), v(10, 1.0));
        // SAFETY: AVX2 is available.
        assert!(unsafe { super::avx2::dot4_plus([&x, &x, &a, &x], &x, [0.0; 4]) }.is_none());
    }
}
