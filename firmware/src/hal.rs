//! Hardware abstraction: two-channel ADC, DAC and sample clock.
//!
//! # Design
//! embedded-hal 1.0 has no ADC or DAC traits, so these are the project's own. They carry raw
//! converter codes ([`AdcCode`], [`DacCode`]); scaling to physical units is the sampling
//! loop's job, from a [`havis_core::io::ConverterScale`] built once. Each trait has one
//! method so that a real board, a simulated plant and (later) an inter-process transport can
//! each implement it without ceremony. One object usually implements all three (a board owns
//! its ADC, DAC and timer; a simulated plant couples them), hence the [`Hal`] umbrella.
//!
//! Timing contract: [`SampleClock::wait_next`] returns when sample `k` has been taken (the
//! ADC pair latched at `t_k`); the caller must have written its DAC code before `t_{k+1}`.
//! An implementation reports `overrun` when it sees that `t_{k+1}` had already passed when
//! it was called, i.e. the previous step missed its deadline.

pub use havis_core::io::{AdcCode, DacCode};

/// Why a two-channel read produced no sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdcError {
    /// The converter signalled a data overrun (a conversion was lost).
    Overrun,
    /// No conversion completed in the time allowed.
    Timeout,
    /// A transport (simulator link, IPC) failed or delivered a malformed sample.
    Transport,
}

/// Channel order of [`AdcPair::read`].
pub const CH_BASE: usize = 0;
/// Channel order of [`AdcPair::read`].
pub const CH_MASS: usize = 1;

/// The two accelerometer channels, sampled together at `t_k`.
pub trait AdcPair {
    /// The latest pair of raw codes, `[base, mass]` (see [`CH_BASE`], [`CH_MASS`]).
    fn read(&mut self) -> Result<[AdcCode; 2], AdcError>;
}

/// The actuator command, a raw code of the DAC that drives the power amplifier.
pub trait Dac {
    /// Output `code` (it holds until the next write).
    fn write(&mut self, code: DacCode);
}

/// What the sample clock saw when it was asked for the next sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Tick {
    /// The previous step ended after its deadline (the next sample instant had passed).
    pub overrun: bool,
}

/// The sample trigger: one call per sample period.
pub trait SampleClock {
    /// Block until the next sample has been taken; report a missed deadline.
    fn wait_next(&mut self) -> Tick;
}

/// Everything the sampling loop needs from a platform.
pub trait Hal: AdcPair + Dac + SampleClock {}
impl<T: AdcPair + Dac + SampleClock> Hal for T {}
