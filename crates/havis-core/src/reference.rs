//! The reference scenario of the digest: rig, controller and plan, built here and only here.
//!
//! # Design
//! The scenario that `havis digest`, the QEMU images, the board image and
//! `havis live` all run, so that none of them re-implements it: the reference plant's exact
//! linear 1-DOF model (`PlantParams::REFERENCE`, `LinearPlant`) at [`REFERENCE_RATE_HZ`]; base
//! moved by `Excitation::reference(10 Hz)` (starting at the top of its stroke); the reference
//! sensors (`SensorConfig::REFERENCE`: 16-bit ADC with seeded noise, 16-bit DAC, amplifier
//! gain 2); the paper's hybrid at the reference size `<10, 70, 16>`
//! (`HybridPaperConfig::DEFAULT`: linear only for 1 s, then hybrid) whose linear law uses the mass feedback only,
//! [`REFERENCE_GAINS`]; 3 s, 6000 steps ([`RunPlan::REFERENCE`]).
//!
//! Every `Mode` has its controller in the same rig and plan, built from
//! [`ControllerDesign::reference`](crate::controller::registry::ControllerDesign::reference)
//! (the registry): `hybrid-paper` is
//! the reference controller itself; `hybrid` (the default hybrid) is `HybridConfig::DEFAULT`
//! (`hybrid-fixed` the same without adaptation); `linear` is [`REFERENCE_GAINS`]; `skyhook`
//! is `SkyhookConfig::DEFAULT` (Kv = 1000); `feedforward` is [`REFERENCE_GAINS`] with the
//! base gains of `ModelFeedforward` on `PlantParams::REFERENCE`; `fxlms` is
//! `FxlmsConfig::DEFAULT` (64 taps, on at 1 s like the hybrid) beside [`REFERENCE_GAINS`], its
//! secondary path from the reference 1-DOF model.
//!
//! Everything here is validated constants; what runs it (the firmware's sampling loop and
//! the digest over its commands) lives in `havis-firmware`.

use crate::conditioning::ConditionerConfig;
use crate::controller::gains::Gains;
use crate::controller::hybrid_paper::{HybridPaperConfig, HybridPaperController, ReferenceHybridPaper};
use crate::excitation::Excitation;
use crate::params::{ParamError, PlantParams};
use crate::plant::linear::LinearPlant;
use crate::sim::{SensorConfig, SilRig};

/// Sampling rate of the reference scenario, Hz (the firmware's `LoopConfig::REFERENCE`).
pub const REFERENCE_RATE_HZ: f32 = 2_000.0;

/// How long to run and where the bookkeeping windows are (step indices, 0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunPlan {
    /// Control steps.
    pub steps: u32,
    /// First step of the second timing phase (the hybrid start).
    pub phase_split: u32,
    /// First step of the window over which the runner measures the network's takeover (it
    /// runs to the end).
    pub takeover_from: u32,
}

impl RunPlan {
    /// The reference scenario: 3 s at 2 kHz; phases split at the hybrid start (1 s =
    /// 2000 samples, `HybridPaperConfig::DEFAULT`); takeover measured over 1.5-3 s (the paper's
    /// network has taken most of V within 0.5 s of the start).
    pub const REFERENCE: Self = Self { steps: REFERENCE_STEPS, phase_split: 2_000, takeover_from: 3_000 };
}

/// Samples in the reference digest scenario: 3 s at 2 kHz.
pub const REFERENCE_STEPS: u32 = 6_000;
/// Excitation frequency of the reference digest scenario, Hz.
pub const REFERENCE_FREQ_HZ: f64 = 10.0;

/// The gains of the hybrid's linear law: mass feedback only (velocity and acceleration of
/// the mass, the feedback part of the set the sweep tunes at 10 Hz). The lead's decision:
/// the network learns the base feedforward.
pub const REFERENCE_GAINS: Gains = Gains { kv: 1000.0, ka: 10.0, ..Gains::ZERO };

/// The neural part and mode timing of the digest scenario.
pub const REFERENCE_HYBRID_PAPER: HybridPaperConfig = HybridPaperConfig::DEFAULT;

/// The controller of the digest scenario: the paper's hybrid at the reference size `<10, 70, 16>`.
pub type ReferenceController = ReferenceHybridPaper;
/// The rig of the digest scenario.
pub type ReferenceRig = SilRig<LinearPlant>;

/// The digest scenario's rig at `fs_hz`: reference plant, 10 Hz reference
/// excitation, reference sensors (see the module doc).
pub fn reference_rig(fs_hz: f64) -> Result<ReferenceRig, ParamError> {
    SilRig::new(reference_plant(fs_hz)?, SensorConfig::REFERENCE)
}

/// The scenario's plant alone: the reference 1-DOF plant under the reference 10 Hz sine.
pub fn reference_plant(fs_hz: f64) -> Result<LinearPlant, ParamError> {
    LinearPlant::new(&PlantParams::REFERENCE, fs_hz, Excitation::reference(REFERENCE_FREQ_HZ))
}

/// The digest scenario's controller alone at `fs_hz` (the board image runs it too).
pub fn reference_controller(fs_hz: f64) -> Result<ReferenceController, ParamError> {
    hybrid_paper_controller(fs_hz)
}

/// The paper's hybrid of any size with the scenario's settings: reference conditioning at
/// `fs_hz`, [`REFERENCE_GAINS`], [`REFERENCE_HYBRID_PAPER`].
pub fn hybrid_paper_controller<const TAPS: usize, const INPUTS: usize, const HIDDEN: usize>(
    fs_hz: f64,
) -> Result<HybridPaperController<TAPS, INPUTS, HIDDEN>, ParamError> {
    let coeffs = ConditionerConfig::at_rate(fs_hz).coefficients()?;
    HybridPaperController::new(&REFERENCE_HYBRID_PAPER, coeffs, &REFERENCE_GAINS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_matches_the_hybrid_start() {
        let p = REFERENCE_HYBRID_PAPER.validate(REFERENCE_RATE_HZ as f64).unwrap();
        assert_eq!(RunPlan::REFERENCE.phase_split, p.hybrid_start_samples());
        assert_eq!(RunPlan::REFERENCE.takeover_from, 3 * p.hybrid_start_samples() / 2);
        // 3 s at the reference rate.
        assert_eq!(RunPlan::REFERENCE.steps as f32, 3.0 * REFERENCE_RATE_HZ);
    }
}
