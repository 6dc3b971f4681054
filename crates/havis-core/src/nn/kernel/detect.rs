//! Run-time detection of AVX2 on an x86-64 host built for the baseline ISA, without `std`.
//!
//! # Design
//! CPUID leaf 1 (OSXSAVE, AVX) and leaf 7 (AVX2), and XCR0 (the OS saves the YMM state),
//! once, cached in an atomic. [`Avx2`] is the proof of a positive answer: the kernels of
//! [`super::avx2`] are methods of it, so none can be called on a machine without AVX2.

use core::sync::atomic::{AtomicU8, Ordering};

/// 0: not yet checked, 1: no AVX2, 2: AVX2.
static STATE: AtomicU8 = AtomicU8::new(0);

// `__cpuid` and `__cpuid_count` are safe functions in newer Rust than the MSRV (1.89), where
// they are `unsafe`: their blocks are for the MSRV, hence `unused_unsafe` allowed.
#[allow(unused_unsafe)]
fn probe() -> bool {
    use core::arch::x86_64::{__cpuid, __cpuid_count, _xgetbv};
    // SAFETY: CPUID exists on every x86-64 CPU; leaf 1 and leaf 0 always.
    let (l1, max_leaf) = unsafe { (__cpuid(1), __cpuid(0).eax) };
    let osxsave = l1.ecx & (1 << 27) != 0;
    let avx = l1.ecx & (1 << 28) != 0;
    if !(osxsave && avx) || max_leaf < 7 {
        return false;
    }
    // SAFETY: XGETBV is available: CPUID.1:ECX.OSXSAVE (bit 27) is set, checked above.
    let xcr0 = unsafe { _xgetbv(0) };
    let ymm_saved = xcr0 & 0b110 == 0b110; // SSE and AVX state enabled by the OS
                                           // SAFETY: leaf 7 exists (the maximum leaf is >= 7, checked above).
    let l7 = unsafe { __cpuid_count(7, 0) };
    ymm_saved && l7.ebx & (1 << 5) != 0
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

/// Proof that this CPU and its OS run AVX2 code: only [`Avx2::detect`] makes one.
#[derive(Clone, Copy, Debug)]
pub struct Avx2(());

impl Avx2 {
    /// `Some` when this machine runs AVX2 (checked once, then an atomic load).
    #[inline(always)]
    pub fn detect() -> Option<Self> {
        avx2().then_some(Avx2(()))
    }
}
