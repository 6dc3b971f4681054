//! The leaf kernels: the network's arithmetic with the same values and bits as its
//! definition, fast on one target each. The only `unsafe` of the crate is here.
//!
//! # Design
//! - [`detect`]: run-time AVX2 detection on an x86-64 host built for the baseline ISA
//!   (CPUID, XCR0; no `std`), and the token [`detect::Avx2`] that proves it.
//! - [`avx2`]: `vpmaddwd` row sums, the masked dot product and the row quantisation in
//!   intrinsics, and the AVX2-enabled copy of a closure ([`avx2::Avx2::run`]).
//! - `m4`: hand-scheduled `asm!` kernels for the Cortex-M4F (`SMLAD` row pairs, `VLDM`
//!   chunks, the activation two units at a time, `VCVTR` + `SSAT` quantisation).
//!
//! Imports go one way: a kernel reads the definitions ([`crate::nn::arith`],
//! [`crate::nn::fixed`]: constants, and the portable code for the cases it hands back) and
//! knows nothing of the network; [`crate::nn::ops`] chooses the kernel for the target and
//! the network calls only `ops`. Every `unsafe` block carries a `// SAFETY:` line.
#![allow(unsafe_code)]

#[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
pub mod avx2;
#[cfg(all(target_arch = "x86_64", not(target_feature = "avx2")))]
pub mod detect;
#[cfg(all(target_arch = "arm", target_abi = "eabihf", target_os = "none"))]
pub mod m4;
