//! # havis-core
//!
//! `no_std`, allocation-free control core of the havis hybrid active vibration isolator
//! (Ahn, Park, Jeong and Choi, J. Sound Vib. 192(4), 1996).
//!
//! # Design
//! - Plant physics and analysis run in `f64` (host and software-in-the-loop firmware).
//! - The per-sample controller path runs in `f32`, what a Cortex-M4F FPU executes.
//! - Every transcendental function comes from `libm`, so host and firmware give identical bits.
//! - Configuration (parameters, gains, filter coefficients, network sizes) is validated and
//!   built once; per-sample state is separate and only reads it.
//! - Shapes (network sizes, state dimensions) are const generics; values are run time.
//!
//! Sign convention (docs/conventions.md): `x0` base displacement, `x1` mass displacement,
//! `y = x1 - x0`, both positive up; a positive actuator voltage pushes the mass up.
#![cfg_attr(not(test), no_std)]
// `unsafe` only in `nn::kernel` (AVX2 detection and intrinsics, the M4F `asm!`), which allows it locally.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod analysis;
pub mod base_motion;
pub mod conditioning;
pub mod controller;
pub mod digest;
pub mod excitation;
pub mod io;
pub mod lti;
pub mod nn;
pub mod params;
pub mod plant;
pub mod reference;
pub mod rng;
pub mod sim;

pub use nalgebra::Complex;
