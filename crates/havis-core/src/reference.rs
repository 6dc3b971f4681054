//! The reference scenario of the digest: rig, controller and plan, built here and only here.
//!
//! # Design
//! The scenario that `havis digest`, the QEMU images, the board image and
//! `havis live` all run, so that none of them re-implements it: the reference plant's exact
//! linear 1-DOF model (`PlantParams::REFERENCE`, `LinearPlant`) at [`REFERENCE_RATE_HZ`]; base
//! moved by `Excitation::reference(10 Hz)` (starting at the top of its stroke); the reference
//! sensors (`SensorConfig::REFERENCE`: 16-bit ADC with seeded noise, 16-bit DAC, amplifier
//! gain 2); the reference hybrid controller `<10, 70, 16>` (`HybridConfig::DEFAULT`: linear
//! only for 1 s, then hybrid) whose linear law uses the mass feedback only,
//! [`REFERENCE_GAINS`]; 3 s, 6000 steps ([`RunPlan::REFERENCE`]).
//!
//! Every [`Mode`] has its controller in the same rig and plan ([`mode_controller`]):
//! `hybrid-paper` is the reference controller itself; `hybrid` (the default hybrid) is
//! [`residual_controller`] (`hybrid-fixed` the same without adaptation); `linear` is [`linear_controller`];
//! `skyhook` is `SkyhookConfig::DEFAULT` (Kv = 1000); `feedforward` is [`REFERENCE_GAINS`]
//! with the base gains of `ModelFeedforward` on `PlantParams::REFERENCE`; `fxlms` is
//! `FxlmsConfig::DEFAULT` (64 taps, on at 1 s like the hybrid) beside [`REFERENCE_GAINS`], its
//! secondary path from the reference 1-DOF model.
//!
//! Everything here is validated constants; what runs it (the firmware's sampling loop and
//! the digest over its commands) lives in `havis-firmware`.

use crate::analysis::digital::LoopPlant;
use crate::conditioning::ConditionerConfig;
use crate::controller::feedforward::Feedforward;
use crate::controller::fxlms::{FxlmsConfig, FxlmsController, ReferenceFxlms};
use crate::controller::gains::Gains;
use crate::controller::hybrid::{HybridConfig, HybridController, ReferenceHybrid};
use crate::controller::linear::LinearLoop;
use crate::controller::residual::{Adaptation, ResidualConfig, ResidualHybrid};
use crate::controller::skyhook::{Skyhook, SkyhookConfig};
use crate::controller::{ControlOutput, Controller, Mode, Uncontrolled};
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
    /// 2000 samples, `HybridConfig::DEFAULT`); takeover measured over 1.5-3 s (the paper's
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
pub const REFERENCE_HYBRID: HybridConfig = HybridConfig::DEFAULT;

/// The controller of the digest scenario: the reference-size hybrid `<10, 70, 16>`.
pub type ReferenceController = ReferenceHybrid;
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
    hybrid_controller(fs_hz)
}

/// A hybrid controller of any size with the scenario's settings: reference conditioning at
/// `fs_hz`, [`REFERENCE_GAINS`], [`REFERENCE_HYBRID`].
pub fn hybrid_controller<const TAPS: usize, const INPUTS: usize, const HIDDEN: usize>(
    fs_hz: f64,
) -> Result<HybridController<TAPS, INPUTS, HIDDEN>, ParamError> {
    let coeffs = ConditionerConfig::at_rate(fs_hz).coefficients()?;
    HybridController::new(&REFERENCE_HYBRID, coeffs, &REFERENCE_GAINS)
}

/// The linear loop alone with the scenario's gains and conditioning (the cost baseline).
pub fn linear_controller(fs_hz: f64) -> Result<LinearLoop, ParamError> {
    let coeffs = ConditionerConfig::at_rate(fs_hz).coefficients()?;
    LinearLoop::new(coeffs, &REFERENCE_GAINS, PlantParams::REFERENCE.voltage_limit_v)
}

/// The skyhook with `SkyhookConfig::DEFAULT` and the scenario's conditioning.
pub fn skyhook_controller(fs_hz: f64) -> Result<Skyhook, ParamError> {
    let coeffs = ConditionerConfig::at_rate(fs_hz).coefficients()?;
    Skyhook::new(&SkyhookConfig::DEFAULT, coeffs, PlantParams::REFERENCE.voltage_limit_v)
}

/// [`REFERENCE_GAINS`] plus the base feedforward of the reference plant model.
pub fn feedforward_controller(fs_hz: f64) -> Result<Feedforward, ParamError> {
    let coeffs = ConditionerConfig::at_rate(fs_hz).coefficients()?;
    let p = PlantParams::REFERENCE;
    Feedforward::new(&p, &REFERENCE_GAINS, coeffs, p.voltage_limit_v)
}

/// `FxlmsConfig::DEFAULT` beside [`REFERENCE_GAINS`], secondary path from the reference
/// 1-DOF model; any capacity `MAX_TAPS` >= its 64 taps.
pub fn fxlms_controller<const MAX_TAPS: usize>(fs_hz: f64) -> Result<FxlmsController<MAX_TAPS>, ParamError> {
    let coeffs = ConditionerConfig::at_rate(fs_hz).coefficients()?;
    let p = PlantParams::REFERENCE;
    let fx = FxlmsConfig { voltage_limit_v: p.voltage_limit_v as f32, ..FxlmsConfig::DEFAULT };
    FxlmsController::new(&fx, coeffs, &REFERENCE_GAINS, &LoopPlant::OneDof(p))
}

/// `ResidualConfig::DEFAULT`: the feedforward law of [`REFERENCE_GAINS`]' mass terms on the
/// reference plant model, the adaptive residual's path from the same 1-DOF model.
pub fn residual_controller(fs_hz: f64) -> Result<ResidualHybrid, ParamError> {
    residual_controller_with(fs_hz, ResidualConfig::DEFAULT.adaptation)
}

/// [`residual_controller`] with another adaptation (`Adaptation::Off`: the `hybrid-fixed`
/// mode).
pub fn residual_controller_with(fs_hz: f64, adaptation: Adaptation) -> Result<ResidualHybrid, ParamError> {
    let coeffs = ConditionerConfig::at_rate(fs_hz).coefficients()?;
    let p = PlantParams::REFERENCE;
    let rc = ResidualConfig { voltage_limit_v: p.voltage_limit_v as f32, adaptation, ..ResidualConfig::DEFAULT };
    ResidualHybrid::new(&rc, coeffs, &REFERENCE_GAINS, &p, &LoopPlant::OneDof(p))
}

/// Any mode's controller with the scenario's settings (see the module doc).
// No allocator on the MCU: the enum holds its controller inline, and its size is the
// hybrid's, which the reference scenario holds anyway.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum ModeController {
    /// 0 V.
    Uncontrolled(Uncontrolled),
    /// [`linear_controller`].
    Linear(LinearLoop),
    /// [`skyhook_controller`].
    Skyhook(Skyhook),
    /// [`feedforward_controller`].
    Feedforward(Feedforward),
    /// [`fxlms_controller`] at the reference capacity.
    Fxlms(ReferenceFxlms),
    /// [`reference_controller`]: the paper's hybrid.
    HybridPaper(ReferenceController),
    /// [`residual_controller`]: the default hybrid (and, without adaptation, `hybrid-fixed`).
    Hybrid(ResidualHybrid),
}

/// The controller of `mode` in the digest scenario.
pub fn mode_controller(mode: Mode, fs_hz: f64) -> Result<ModeController, ParamError> {
    Ok(match mode {
        Mode::Uncontrolled => ModeController::Uncontrolled(Uncontrolled),
        Mode::Linear => ModeController::Linear(linear_controller(fs_hz)?),
        Mode::Skyhook => ModeController::Skyhook(skyhook_controller(fs_hz)?),
        Mode::Feedforward => ModeController::Feedforward(feedforward_controller(fs_hz)?),
        Mode::Fxlms => ModeController::Fxlms(fxlms_controller(fs_hz)?),
        Mode::HybridPaper => ModeController::HybridPaper(reference_controller(fs_hz)?),
        Mode::Hybrid => ModeController::Hybrid(residual_controller(fs_hz)?),
        Mode::HybridFixed => ModeController::Hybrid(residual_controller_with(fs_hz, Adaptation::Off)?),
    })
}

impl Controller for ModeController {
    fn compute(&mut self, a0: f32, a1: f32) -> ControlOutput {
        match self {
            ModeController::Uncontrolled(c) => c.compute(a0, a1),
            ModeController::Linear(c) => c.compute(a0, a1),
            ModeController::Skyhook(c) => c.compute(a0, a1),
            ModeController::Feedforward(c) => c.compute(a0, a1),
            ModeController::Fxlms(c) => c.compute(a0, a1),
            ModeController::HybridPaper(c) => c.compute(a0, a1),
            ModeController::Hybrid(c) => c.compute(a0, a1),
        }
    }
    fn learn(&mut self) {
        match self {
            ModeController::Fxlms(c) => c.learn(),
            ModeController::HybridPaper(c) => c.learn(),
            ModeController::Hybrid(c) => c.learn(),
            _ => {}
        }
    }
    fn reset(&mut self) {
        match self {
            ModeController::Uncontrolled(c) => c.reset(),
            ModeController::Linear(c) => c.reset(),
            ModeController::Skyhook(c) => c.reset(),
            ModeController::Feedforward(c) => c.reset(),
            ModeController::Fxlms(c) => c.reset(),
            ModeController::HybridPaper(c) => c.reset(),
            ModeController::Hybrid(c) => c.reset(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_matches_the_hybrid_start() {
        let p = REFERENCE_HYBRID.validate(REFERENCE_RATE_HZ as f64).unwrap();
        assert_eq!(RunPlan::REFERENCE.phase_split, p.hybrid_start_samples());
        assert_eq!(RunPlan::REFERENCE.takeover_from, 3 * p.hybrid_start_samples() / 2);
        // 3 s at the reference rate.
        assert_eq!(RunPlan::REFERENCE.steps as f32, 3.0 * REFERENCE_RATE_HZ);
    }

    #[test]
    fn every_mode_builds_and_hybrid_paper_is_the_reference_controller() {
        let fs = REFERENCE_RATE_HZ as f64;
        for mode in Mode::ALL {
            let c = mode_controller(mode, fs).unwrap();
            assert_eq!(matches!(c, ModeController::HybridPaper(_)), mode == Mode::HybridPaper, "{mode}");
        }
        let ModeController::HybridPaper(h) = mode_controller(Mode::HybridPaper, fs).unwrap() else { unreachable!() };
        let r = reference_controller(fs).unwrap();
        assert_eq!(
            h.network().weights_flat().collect::<std::vec::Vec<f32>>(),
            r.network().weights_flat().collect::<std::vec::Vec<f32>>()
        );
    }
}
