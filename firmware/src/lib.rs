//! # havis-firmware
//!
//! HAL traits, the sampling loop and the Cortex-M4F images of the havis controller.
//!
//! # Design
//! - [`hal`]: three small traits of our own (two-channel ADC, DAC, sample clock), small
//!   enough for a real board, a simulated plant and an inter-process transport to implement.
//! - [`sampling`]: the per-sample path `read ADC -> m/s^2 -> compute -> saturate -> DAC ->
//!   learn`, generic over the HAL and over [`havis_core::controller::Controller`], with
//!   overrun counting and sensor-fault handling. No heap, no panics, no unbounded loops.
//! - [`timing`]: step timing from a free-running tick counter (SysTick on the MCU).
//! - [`sil`]: the software-in-the-loop HAL wrapping a plant model (the core's `SilRig`).
//! - [`digest`]: the reference scenario (`havis_core::reference`) run on the sampling loop
//!   and hashed (`havis_core::digest`); one function for host and image.
//! - MCU-only code (`semihosting`, `mps2`, `stm32f407`) is behind `target_os = "none"`; the
//!   rest builds and is unit-tested on the host.
#![no_std]
#![cfg_attr(not(target_os = "none"), forbid(unsafe_code))]
#![cfg_attr(target_os = "none", deny(unsafe_code))]
#![warn(missing_docs)]

pub mod digest;
pub mod hal;
pub mod sampling;
pub mod sil;
pub mod timing;

#[cfg(target_os = "none")]
pub mod mps2;
#[cfg(target_os = "none")]
pub mod semihosting;
#[cfg(target_os = "none")]
pub mod stm32f407;
