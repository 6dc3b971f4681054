//! The digest of a fixed scenario: one number that says host and firmware agree bit for bit.
//!
//! # Design
//! **Definition.** FNV-1a 64 (offset basis `0xcbf29ce484222325`, prime `0x100000001b3`) over
//! the byte stream:
//! 1. for every control step `k = 0 .. steps-1`, in order: the 4 little-endian bytes of
//!    `f32::to_bits(v_cmd_k)`, where `v_cmd_k` is the coil voltage the sampling loop
//!    commanded (after saturation and fault handling, i.e. what went to the DAC);
//! 2. then the controller's final state as written by its [`DigestState`] hook (for a
//!    network: every weight's `f32` bits, little-endian, in storage order).
//!
//! It is printed as one line, `digest: <16 lower-case hex digits>` ([`DigestLine`]).
//!
//! **One code path.** [`run`] is the only loop that produces a digest; the host CLI
//! (`havis digest`) and the QEMU image both call [`run_reference`], which builds the
//! scenario and the SIL HAL and hands them to [`run`]. Only the tick source differs (none on
//! the host, SysTick on the image), and ticks never feed the arithmetic.

use core::fmt;

use havis_core::controller::Controller;

use havis_core::conditioning::ConditionerConfig;
use havis_core::excitation::Excitation;
use havis_core::gains::Gains;
use havis_core::linear_controller::LinearLoop;
use havis_core::params::{ParamError, PlantParams};
use havis_core::plant::linear::LinearPlant;
use havis_core::sim::{SensorConfig, SilRig};

use crate::sampling::{LoopConfig, LoopStats, SamplingLoop};
use crate::sil::{SilHal, SilPlant};
use crate::timing::{StepMeter, TickSource};

/// FNV-1a 64 offset basis.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a 64 prime, 2^40 + 2^8 + 0xb3.
pub const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// An FNV-1a 64 hasher.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fnv1a64(u64);

impl Default for Fnv1a64 {
    fn default() -> Self {
        Self(FNV_OFFSET)
    }
}

impl Fnv1a64 {
    /// A fresh hasher.
    pub fn new() -> Self {
        Self::default()
    }
    /// Absorb bytes.
    pub fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= *b as u64;
            self.0 = self.0.wrapping_mul(FNV_PRIME);
        }
    }
    /// Absorb the 4 little-endian bytes of `x.to_bits()`.
    pub fn write_f32(&mut self, x: f32) {
        self.write(&x.to_bits().to_le_bytes());
    }
    /// The hash so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// A controller's contribution to the digest after the last step (its learned state).
pub trait DigestState {
    /// Absorb the final state (network weights, `f32` bits, storage order).
    fn digest_state(&self, h: &mut Fnv1a64);
}

/// The printed form: `digest: <16 hex digits>`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DigestLine(pub u64);

impl fmt::Display for DigestLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "digest: {:016x}", self.0)
    }
}

/// Result of a digest run.
#[derive(Clone, Copy, Debug)]
pub struct DigestRun {
    /// The digest.
    pub digest: u64,
    /// The loop's counters.
    pub stats: LoopStats,
    /// Control-step timing (all zero without a tick source).
    pub meter: StepMeter,
    /// The controller's fault count at the end.
    pub controller_faults: u32,
}

/// Run `steps` samples of `lp` against `hal` and digest them (see the module doc).
pub fn run<P, C, T>(hal: &mut SilHal<P, T>, lp: &mut SamplingLoop<C>, steps: u32) -> u64
where
    P: SilPlant,
    C: Controller + DigestState,
    T: TickSource,
{
    let mut h = Fnv1a64::new();
    for _ in 0..steps {
        let out = lp.step(hal);
        h.write_f32(out.v_cmd);
    }
    lp.controller().digest_state(&mut h);
    h.finish()
}

/// Samples in the reference digest scenario: 3 s at 2 kHz.
pub const REFERENCE_STEPS: u32 = 6_000;
/// Excitation frequency of the reference digest scenario, Hz.
pub const REFERENCE_FREQ_HZ: f64 = 10.0;

/// The digest scenario's gains: the paper's Figure 5 set without jerk feedback (Kj = 0), the
/// stable variant of DESIGN.md section 4 (the set with Kj = 50 is unstable on this plant).
pub const REFERENCE_GAINS: Gains = Gains { kj: 0.0, ..Gains::PAPER_FIG5 };

/// The controller of the digest scenario (interim: linear only, see [`reference_scenario`]).
pub type ReferenceController = LinearLoop;
/// The rig of the digest scenario.
pub type ReferenceRig = SilRig<LinearPlant>;

/// Build the reference digest scenario: the reference plant's exact linear 1-DOF model at
/// 2 kHz, base moved by [`Excitation::reference`] at 10 Hz, the reference sensors (16-bit
/// ADC with seeded noise, 16-bit DAC, amplifier gain 2) in the core's `SilRig`, and the
/// reference conditioning with [`REFERENCE_GAINS`].
///
/// Interim: linear controller only. When the core's hybrid controller lands, this becomes
/// "linear for 1 s, then hybrid", and the network weights enter the digest through
/// [`DigestState`].
pub fn reference_scenario() -> Result<(ReferenceRig, ReferenceController, LoopConfig), ParamError> {
    let cfg = LoopConfig::REFERENCE;
    let fs = cfg.sample_rate_hz as f64;
    let p = PlantParams::REFERENCE;
    let plant = LinearPlant::new(&p, fs, Excitation::reference(REFERENCE_FREQ_HZ))?;
    let rig = SilRig::new(plant, SensorConfig::REFERENCE)?;
    let ctrl = reference_controller(&cfg)?;
    Ok((rig, ctrl, cfg))
}

/// The digest scenario's controller alone, for the loop configuration `cfg` (the board image
/// runs it too): reference conditioning at `cfg`'s rate, [`REFERENCE_GAINS`], the reference
/// plant's voltage limit.
pub fn reference_controller(cfg: &LoopConfig) -> Result<ReferenceController, ParamError> {
    let coeffs = ConditionerConfig::at_rate(cfg.sample_rate_hz as f64).coefficients()?;
    LinearLoop::new(coeffs, &REFERENCE_GAINS, PlantParams::REFERENCE.voltage_limit_v)
}

/// The linear controller has no learned state: it adds nothing after the commands.
impl DigestState for LinearLoop {
    fn digest_state(&self, _h: &mut Fnv1a64) {}
}

/// The reference digest scenario, timed by `timer` (deadline `deadline_ticks` per step).
/// A scenario that fails to build (it is made of validated constants) gives digest 0.
pub fn run_reference<T: TickSource>(timer: T, deadline_ticks: u32) -> DigestRun {
    let empty = DigestRun { digest: 0, stats: LoopStats::default(), meter: StepMeter::default(), controller_faults: 0 };
    let Ok((rig, ctrl, cfg)) = reference_scenario() else { return empty };
    let mut hal = SilHal::with_timer(rig, timer, deadline_ticks);
    let Ok(mut lp) = SamplingLoop::new(ctrl, cfg) else { return empty };
    let digest = run(&mut hal, &mut lp, REFERENCE_STEPS);
    DigestRun { digest, stats: *lp.stats(), meter: *hal.meter(), controller_faults: lp.stats().controller_faults }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_known_vectors() {
        // Published FNV-1a 64 test vectors.
        let mut h = Fnv1a64::new();
        assert_eq!(h.finish(), 0xcbf29ce484222325);
        h.write(b"a");
        assert_eq!(h.finish(), 0xaf63dc4c8601ec8c);
        let mut h = Fnv1a64::new();
        h.write(b"foobar");
        assert_eq!(h.finish(), 0x85944171f73967e8);
    }

    #[test]
    fn line_format() {
        extern crate std;
        use std::string::ToString;
        assert_eq!(DigestLine(0xab).to_string(), "digest: 00000000000000ab");
    }

    #[test]
    fn standin_pair_digest_is_repeatable() {
        use crate::standin::{StandinController, StandinPlant};
        let go = || {
            let cfg = LoopConfig::REFERENCE;
            let mut hal = SilHal::new(StandinPlant::new(10.0, 2000.0, 7));
            let mut lp = SamplingLoop::new(StandinController::new(2000.0), cfg).unwrap();
            (run(&mut hal, &mut lp, 2000), lp.controller().weight())
        };
        let (a, w) = go();
        assert_eq!(a, go().0);
        assert!(w != 0.0, "the adaptive weight learned something");
    }

    #[test]
    fn sampling_loop_matches_core_closed_loop() {
        // The firmware loop and the core's ClosedLoop must command the same codes.
        extern crate std;
        let (rig, ctrl, cfg) = reference_scenario().unwrap();
        let mut cl = havis_core::sim::ClosedLoop::new(rig.clone(), ctrl);
        let mut hal = SilHal::new(rig);
        let mut lp = SamplingLoop::new(ctrl, cfg).unwrap();
        for k in 0..4000 {
            let s = cl.step();
            let o = lp.step(&mut hal);
            assert_eq!(o.code, s.dac, "sample {k}");
            assert_eq!(o.v_cmd.to_bits(), s.control.v.to_bits(), "sample {k}");
        }
    }

    #[test]
    fn reference_run_is_repeatable_and_healthy() {
        let a = run_reference(crate::timing::NoTicks, u32::MAX);
        let b = run_reference(crate::timing::NoTicks, u32::MAX);
        assert_eq!(a.digest, b.digest);
        assert_ne!(a.digest, 0);
        assert_eq!(a.stats.steps, REFERENCE_STEPS);
        assert_eq!(a.stats.overruns, 0);
        assert_eq!(a.stats.sensor_fault_events, 0);
        assert_eq!(a.stats.nonfinite_commands, 0);
    }
}
