//! Hand-scheduled Cortex-M4F kernels of the network's arithmetic (ARM hard-float, bare metal).
//!
//! # Design
//! The row-pair kernels of [`crate::nn::arith`] on the Cortex-M4F (ARM hard-float, bare
//! metal), with the same bits, scheduled by hand: LLVM's generic ARM target turns
//! `s += a * b` into `VMLA.F32` (chained, so the same rounding, but 3 cycles against 1 + 1 for
//! `VMUL` + `VADD`) and interleaves single `VLDR`s with it, so no load pipelines with another
//! (2 cycles each). Here each chunk of eight is one `VLDM` (1 + 8 cycles), eight `VMUL` and
//! eight `VADD` into registers that the next instruction does not read (no result stall).
//! The forward kernel does a row pair whole (zeroed lanes, chunks, the partial last chunk
//! with pipelined single `VLDR`s, both lane trees), so no lane sum goes through memory;
//! the update kernel leaves the partial chunk to Rust. The activation has its own kernel
//! (two elements at a time, `tanh_in_place`).
//!
//! Each kernel gives the values and bits of its definition ([`crate::nn::arith`],
//! [`crate::nn::fixed`]; the QEMU digest equals the host's, and the bench image checks the
//! activation and the quantisation kernels value by value) and knows nothing of the network.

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
        3 => {
            sumsq_kernel!(xp, n8, [("s16", "s24", "#0", "s0"), ("s17", "s25", "#4", "s1"), ("s18", "s26", "#8", "s2")])
        }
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
