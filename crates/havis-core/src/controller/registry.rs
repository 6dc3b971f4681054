//! The controller registry: every mode's resolved design and its one dispatch enum.
//!
//! # Design
//! "The controllers resolved for a scenario" is one value, [`ControllerDesign`]: the
//! conditioning, the controllers' plant model and every mode's gains and configuration,
//! validated where they were resolved. Whoever resolves it (the host's `Setup` from a
//! scenario file, [`ControllerDesign::reference`] for the digest scenario) then builds any
//! [`Mode`]'s controller from it the same way:
//! - [`ControllerDesign::visit`] hands the mode's concrete controller to a generic
//!   [`WithController`] (monomorphised per mode: the MCU bench times each controller without
//!   a dispatch in its step);
//! - [`ControllerDesign::build`] puts it in [`AnyController`], the one enum that dispatches
//!   [`Controller`] and [`DigestState`] at run time (host sweeps, the digest over every
//!   mode, the live loop);
//! - [`ControllerDesign::fixed_law`] is the linear law the mode runs without its adaptive
//!   part (what the digital-loop verdict analyses) and [`ControllerDesign::fixed_law_name`]
//!   the name stability warnings give it (`None` for a law another mode already reports);
//! - [`ControllerDesign::section`] is the scenario section a build error is located in, and
//!   [`ModeSettings::check`] validates a mode's settings (the `[controller.*]` sections) with
//!   the constructor's own check, before anything is built.
//!
//! Each of these is one exhaustive `match` over [`Mode`] in this file, and [`AnyController`]
//! is generated from one list (the `any_controller!` macro): a new mode that misses one does not
//! compile. [`AnyController`] holds its controller inline (no allocator on the MCU); its
//! size is the paper's hybrid's, which the reference scenario holds anyway.

use crate::analysis::digital::LoopPlant;
use crate::conditioning::{ConditionerCoeffs, ConditionerConfig};
use crate::controller::feedforward::{Feedforward, ModelFeedforward};
use crate::controller::fxlms::{FxlmsConfig, ReferenceFxlms, REFERENCE_MAX_TAPS};
use crate::controller::gains::Gains;
use crate::controller::hybrid::{Adaptation, HybridConfig, HybridController};
use crate::controller::hybrid_paper::{HybridPaperConfig, ReferenceHybridPaper};
use crate::controller::linear::LinearLoop;
use crate::controller::skyhook::{Skyhook, SkyhookConfig};
use crate::controller::{ControlOutput, Controller, Mode, Uncontrolled};
use crate::digest::{DigestState, Fnv1a64};
use crate::params::{ParamError, PlantParams};

/// Every mode's resolved configuration and the model the controllers are designed on.
#[derive(Clone, Debug)]
pub struct ControllerDesign {
    /// Conditioning filter coefficients (every mode's front end).
    pub coeffs: ConditionerCoeffs,
    /// The controllers' plant model (its voltage limit is every fixed law's saturation; the
    /// feedforward and the default hybrid compute their base gains on it).
    pub plant: PlantParams,
    /// The same model of the configured kind (1-DOF or rig): the secondary path of the
    /// filtered-x learners is computed on it.
    pub model: LoopPlant,
    /// Gains of the `linear` mode.
    pub linear_gains: Gains,
    /// Gains of the paper's hybrid's linear law (`hybrid-paper`).
    pub hybrid_paper_gains: Gains,
    /// Gains of the `feedforward` mode: the mass feedback with the base gains of
    /// [`ModelFeedforward`] on [`ControllerDesign::plant`].
    pub feedforward_gains: Gains,
    /// The mass feedback of `fxlms` and of the default hybrid.
    pub fxlms_gains: Gains,
    /// The modes' own settings (a scenario's `[controller.*]` sections).
    pub settings: ModeSettings,
}

/// The configuration of every mode that has one: what a scenario's `[controller.*]` sections
/// give, validated by [`ModeSettings::check`] before anything is built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModeSettings {
    /// Network configuration of the paper's hybrid (`[controller.hybrid_paper]`).
    pub hybrid_paper: HybridPaperConfig,
    /// The default hybrid's adaptive residual (`hybrid`; `hybrid-fixed` runs it with
    /// [`Adaptation::Off`]); its fixed law is the feedforward mode's.
    pub hybrid: HybridConfig,
    /// The skyhook's gains.
    pub skyhook: SkyhookConfig,
    /// The fxlms mode's adaptive FIR.
    pub fxlms: FxlmsConfig,
}

impl ModeSettings {
    /// Validate `mode`'s settings at `fs_hz` (the constructor's own check, without building):
    /// the first bad field, named as in the settings (located by
    /// [`ControllerDesign::section`], or the plant's `voltage_limit_v`).
    pub fn check(&self, mode: Mode, fs_hz: f64) -> Result<(), ParamError> {
        match mode {
            Mode::Uncontrolled | Mode::Linear | Mode::Feedforward => Ok(()),
            Mode::Skyhook => self.skyhook.validate(),
            Mode::Fxlms => self.fxlms.validate(fs_hz, REFERENCE_MAX_TAPS).map(drop),
            Mode::HybridPaper => self.hybrid_paper.validate(fs_hz).map(drop),
            Mode::Hybrid | Mode::HybridFixed => self.hybrid.validate(fs_hz).map(drop),
        }
    }
}

/// What to do with one mode's concrete controller ([`ControllerDesign::visit`]).
pub trait WithController {
    /// What it gives.
    type Output;
    /// Use the controller `c`.
    fn with<C: Controller + DigestState + Clone + Into<AnyController>>(self, c: C) -> Self::Output;
}

impl ControllerDesign {
    /// The digest scenario's design at `fs_hz`: reference conditioning, the reference 1-DOF
    /// model (`PlantParams::REFERENCE`), every linear law from
    /// [`REFERENCE_GAINS`](crate::reference::REFERENCE_GAINS) (mass feedback only), the
    /// reference network (`HybridPaperConfig::DEFAULT`), `SkyhookConfig::DEFAULT`,
    /// `FxlmsConfig::DEFAULT` and `HybridConfig::DEFAULT` at the model's voltage limit.
    pub fn reference(fs_hz: f64) -> Result<Self, ParamError> {
        use crate::reference::{REFERENCE_GAINS, REFERENCE_HYBRID_PAPER};
        let p = PlantParams::REFERENCE;
        let limit = p.voltage_limit_v as f32;
        Ok(Self {
            coeffs: ConditionerConfig::at_rate(fs_hz).coefficients()?,
            plant: p,
            model: LoopPlant::OneDof(p),
            linear_gains: REFERENCE_GAINS,
            hybrid_paper_gains: REFERENCE_GAINS,
            feedforward_gains: ModelFeedforward::for_plant(&p)?.with_mass_feedback(&REFERENCE_GAINS),
            fxlms_gains: REFERENCE_GAINS,
            settings: ModeSettings {
                hybrid_paper: REFERENCE_HYBRID_PAPER,
                hybrid: HybridConfig { voltage_limit_v: limit, ..HybridConfig::DEFAULT },
                skyhook: SkyhookConfig::DEFAULT,
                fxlms: FxlmsConfig { voltage_limit_v: limit, ..FxlmsConfig::DEFAULT },
            },
        })
    }

    /// Build `mode`'s controller and hand it to `v`. Errors are the constructor's (located
    /// in [`ControllerDesign::section`]).
    pub fn visit<V: WithController>(&self, mode: Mode, v: V) -> Result<V::Output, ParamError> {
        let (limit, m) = (self.plant.voltage_limit_v, &self.settings);
        Ok(match mode {
            Mode::Uncontrolled => v.with(Uncontrolled),
            Mode::Linear => v.with(LinearLoop::new(self.coeffs, &self.linear_gains, limit)?),
            Mode::Skyhook => v.with(Skyhook::new(&m.skyhook, self.coeffs, limit)?),
            Mode::Feedforward => v.with(Feedforward::new(&self.plant, &self.feedforward_gains, self.coeffs, limit)?),
            Mode::Fxlms => v.with(ReferenceFxlms::new(&m.fxlms, self.coeffs, &self.fxlms_gains, &self.model)?),
            Mode::HybridPaper => {
                v.with(ReferenceHybridPaper::new(&m.hybrid_paper, self.coeffs, &self.hybrid_paper_gains)?)
            }
            Mode::Hybrid => v.with(self.hybrid_controller(m.hybrid)?),
            Mode::HybridFixed => {
                v.with(self.hybrid_controller(HybridConfig { adaptation: Adaptation::Off, ..m.hybrid })?)
            }
        })
    }

    fn hybrid_controller(&self, cfg: HybridConfig) -> Result<HybridController, ParamError> {
        HybridController::new(&cfg, self.coeffs, &self.fxlms_gains, &self.plant, &self.model)
    }

    /// A fresh controller of `mode`.
    pub fn build(&self, mode: Mode) -> Result<AnyController, ParamError> {
        struct Wrap;
        impl WithController for Wrap {
            type Output = AnyController;
            fn with<C: Controller + DigestState + Clone + Into<AnyController>>(self, c: C) -> AnyController {
                c.into()
            }
        }
        self.visit(mode, Wrap)
    }

    /// The linear law `mode` runs: none for `uncontrolled`, the linear gains, the skyhook's
    /// `Kv`/`Ka`, the feedforward's gains, the mass feedback beside the fxlms FIR, the
    /// paper's hybrid's linear law, or the default hybrid's (the feedforward's gains). For an
    /// adaptive mode it is the loop without its adaptive part (the FIR and the network start
    /// at zero output).
    pub fn fixed_law(&self, mode: Mode) -> Gains {
        match mode {
            Mode::Uncontrolled => Gains::ZERO,
            Mode::Linear => self.linear_gains,
            Mode::Skyhook => self.settings.skyhook.gains(),
            Mode::Feedforward => self.feedforward_gains,
            Mode::Fxlms => self.fxlms_gains,
            Mode::HybridPaper => self.hybrid_paper_gains,
            Mode::Hybrid | Mode::HybridFixed => self.feedforward_gains,
        }
    }

    /// The name of `mode`'s [`fixed_law`](ControllerDesign::fixed_law) in stability
    /// warnings; `None` where there is no law (`uncontrolled`) or another mode's warning
    /// already covers it (the default hybrid's law is the feedforward's: its compensations do
    /// not move a pole).
    pub const fn fixed_law_name(mode: Mode) -> Option<&'static str> {
        match mode {
            Mode::Uncontrolled | Mode::Hybrid | Mode::HybridFixed => None,
            Mode::Linear => Some("linear"),
            Mode::Skyhook => Some("skyhook"),
            Mode::Feedforward => Some("feedforward"),
            Mode::Fxlms => Some("fxlms's mass feedback"),
            Mode::HybridPaper => Some("hybrid-paper's linear law"),
        }
    }

    /// The scenario section (with its trailing dot) of the settings a build error of `mode`
    /// is about (`"controller.fxlms."`).
    pub const fn section(mode: Mode) -> &'static str {
        match mode {
            Mode::Uncontrolled | Mode::Linear | Mode::Feedforward => "controller.gains.",
            Mode::Skyhook => "controller.skyhook.",
            Mode::Fxlms => "controller.fxlms.",
            Mode::HybridPaper => "controller.hybrid_paper.",
            Mode::Hybrid | Mode::HybridFixed => "controller.hybrid.",
        }
    }
}

/// Generates [`AnyController`] from `Variant(Type)` pairs: the enum, a `From` for each type
/// and the dispatch of [`Controller`] and [`DigestState`].
macro_rules! any_controller {
    ($($(#[$doc:meta])* $variant:ident($ty:ty),)+) => {
        /// A controller of any mode, chosen at run time ([`ControllerDesign::build`]).
        // No allocator on the MCU: the enum holds its controller inline.
        #[allow(clippy::large_enum_variant)]
        #[derive(Clone, Debug)]
        pub enum AnyController {
            $($(#[$doc])* $variant($ty),)+
        }

        $(impl From<$ty> for AnyController {
            fn from(c: $ty) -> Self {
                AnyController::$variant(c)
            }
        })+

        impl Controller for AnyController {
            fn compute(&mut self, a0: f32, a1: f32) -> ControlOutput {
                match self {
                    $(AnyController::$variant(c) => c.compute(a0, a1),)+
                }
            }
            fn learn(&mut self) {
                match self {
                    $(AnyController::$variant(c) => c.learn(),)+
                }
            }
            fn reset(&mut self) {
                match self {
                    $(AnyController::$variant(c) => c.reset(),)+
                }
            }
        }

        impl DigestState for AnyController {
            fn digest_state(&self, h: &mut Fnv1a64) {
                match self {
                    $(AnyController::$variant(c) => c.digest_state(h),)+
                }
            }
        }
    };
}

any_controller! {
    /// 0 V.
    Uncontrolled(Uncontrolled),
    /// Conditioning + eq. (23).
    Linear(LinearLoop),
    /// Mass absolute-velocity feedback.
    Skyhook(Skyhook),
    /// Mass feedback + the model's base feedforward.
    Feedforward(Feedforward),
    /// Mass feedback + filtered-x LMS FIR at the reference capacity.
    Fxlms(ReferenceFxlms),
    /// The paper's linear + network, reference size.
    HybridPaper(ReferenceHybridPaper),
    /// Model feedforward + adaptive residual (and, without adaptation, `hybrid-fixed`).
    Hybrid(HybridController),
}

impl AnyController {
    /// Tell the controller the sensors it runs with: the default hybrid's estimator removes
    /// the expected products of their noise
    /// ([`SensorConfig::accel_noise_rms_mps2`](crate::sim::SensorConfig::accel_noise_rms_mps2))
    /// and regresses the voltage their DAC puts out; the other modes do not use them.
    pub fn set_sensors(&mut self, sensors: &crate::sim::SensorConfig) {
        if let AnyController::Hybrid(h) = self {
            h.set_sensors(sensors);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::{reference_controller, REFERENCE_RATE_HZ};

    #[test]
    fn every_mode_builds_and_hybrid_paper_is_the_reference_controller() {
        let d = ControllerDesign::reference(REFERENCE_RATE_HZ as f64).unwrap();
        for mode in Mode::ALL {
            let c = d.build(mode).unwrap();
            assert_eq!(matches!(c, AnyController::HybridPaper(_)), mode == Mode::HybridPaper, "{mode}");
        }
        let AnyController::HybridPaper(h) = d.build(Mode::HybridPaper).unwrap() else { unreachable!() };
        let r = reference_controller(REFERENCE_RATE_HZ as f64).unwrap();
        assert_eq!(
            h.network().weights_flat().collect::<std::vec::Vec<f32>>(),
            r.network().weights_flat().collect::<std::vec::Vec<f32>>()
        );
    }

    #[test]
    fn fixed_laws_are_what_the_controllers_run() {
        // The feedforward controller reports the gains it runs with: they must be the law the
        // verdict analyses (its base gains from the model, its mass feedback from the design).
        let d = ControllerDesign::reference(REFERENCE_RATE_HZ as f64).unwrap();
        let AnyController::Feedforward(f) = d.build(Mode::Feedforward).unwrap() else { unreachable!() };
        assert_eq!(*f.gains(), d.fixed_law(Mode::Feedforward));
        assert_eq!(d.fixed_law(Mode::Uncontrolled), Gains::ZERO);
        // Every mode with a law that is not named shares a named one (or has none).
        for mode in Mode::ALL {
            if ControllerDesign::fixed_law_name(mode).is_none() {
                let g = d.fixed_law(mode);
                let shared = g == Gains::ZERO
                    || Mode::ALL
                        .into_iter()
                        .any(|m| ControllerDesign::fixed_law_name(m).is_some() && d.fixed_law(m) == g);
                assert!(shared, "{mode}: its fixed law is in no stability warning");
            }
        }
    }
}
