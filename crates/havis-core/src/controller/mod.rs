//! The controller interface shared by the host simulation and the firmware sampling loop.
//!
//! # Design
//! One control period is split in two calls so that the actuator command can leave before
//! the (longer) learning step: [`Controller::compute`] maps the two accelerations sampled at
//! `t_k` to a command, and [`Controller::learn`] does whatever adaptation the controller has.
//! Both are `f32`, allocation-free and never panic. Inputs are m/s^2, outputs volts at the
//! actuator coil (after the amplifier).
//!
//! The controllers live beside the trait, each in the file of its mode: [`linear`]
//! (conditioning + eq. 23), [`hybrid_paper`] (the paper's hybrid: linear law + online
//! network), [`hybrid`] (the default hybrid: the compensated model feedforward with its base
//! gains re-estimated online), with their gains in [`gains`], and three baselines to compare
//! the hybrids with: [`skyhook`] (mass absolute-velocity feedback), [`feedforward`] (the
//! linear law with the base gains that null eq. (24)'s numerator on the model) and [`fxlms`]
//! (an adaptive FIR on the base acceleration, filtered-x LMS). [`Mode`] names them and
//! [`registry`] builds any of them from one resolved design.

pub mod excited;
pub mod feedforward;
pub mod ff_estimator;
pub mod front_end;
pub mod fxlms;
pub mod gains;
pub mod hybrid;
pub mod hybrid_paper;
pub mod linear;
pub mod registry;
pub mod secondary_path;
pub mod skyhook;

/// What a controller produced in one period, volts at the coil.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlOutput {
    /// Linear controller output V_L (eq. 23).
    pub v_l: f32,
    /// Neural network output V_N (0 for a purely linear controller).
    pub v_n: f32,
    /// Command V = V_L + V_N after saturation; always finite.
    pub v: f32,
    /// Health: number of faults handled so far (non-finite values, resets).
    pub faults: u32,
}

/// A sampled-data controller, stepped once per sample period.
pub trait Controller {
    /// Compute the command from the base and mass accelerations (m/s^2) sampled now.
    fn compute(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> ControlOutput;
    /// Adapt after the command was sent (no-op for a fixed controller).
    fn learn(&mut self) {}
    /// Return to the initial state (filters cleared, learning restarted).
    fn reset(&mut self);
}

/// The passive isolator: always 0 V.
#[derive(Clone, Copy, Debug, Default)]
pub struct Uncontrolled;

impl Controller for Uncontrolled {
    fn compute(&mut self, _acc_base_mps2: f32, _acc_mass_mps2: f32) -> ControlOutput {
        ControlOutput::default()
    }
    fn reset(&mut self) {}
}

/// The controllers havis runs, one name each: the scenario's `modes`, the CLI's `--mode`,
/// Python's `mode=`, the MCAP logs and the reports all use [`Mode::as_str`] and
/// [`Mode::from_name`] (and, with the `serde` feature, the same lowercase names).
///
/// A new controller is one variant here, its type in this module and its entries in the
/// [`registry`] (docs/adding-a-controller.md); every list of modes (help texts, validation
/// messages, Python, the plot palette, the QEMU bench) is derived from [`Mode::ALL`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "kebab-case"))]
pub enum Mode {
    /// No feedback: the passive isolator.
    Uncontrolled,
    /// The linear 7-signal controller alone, eq. (23).
    Linear,
    /// Skyhook: mass absolute-velocity (and optionally acceleration) feedback alone.
    Skyhook,
    /// The linear law's mass feedback plus the model-based base feedforward that nulls the
    /// numerator of eq. (24) on the controller's nominal model.
    Feedforward,
    /// The linear law's mass feedback plus an adaptive FIR on the base acceleration
    /// (filtered-x LMS).
    Fxlms,
    /// The paper's hybrid (section 3): the linear law plus the tanh network on the delay line,
    /// trained online from the law's output.
    HybridPaper,
    /// The default hybrid: the model's feedforward law, compensated for the conditioner and
    /// the command delay, with its base gains re-estimated online from the coil voltage and
    /// the accelerations (indirect adaptation).
    Hybrid,
    /// The default hybrid's compensated fixed law alone (no adaptation): the controller for a
    /// well-identified plant, and, designed on the simulated plant (`[design] model =
    /// "truth"`), the oracle every adaptive mode is measured against.
    HybridFixed,
}

impl Mode {
    /// Every mode, in the order reports list them.
    pub const ALL: [Mode; 8] = [
        Mode::Uncontrolled,
        Mode::Linear,
        Mode::Skyhook,
        Mode::Feedforward,
        Mode::Fxlms,
        Mode::HybridPaper,
        Mode::Hybrid,
        Mode::HybridFixed,
    ];

    /// The name in scenarios, on the command line, in Python and in logs (`"hybrid"`).
    pub const fn as_str(&self) -> &'static str {
        match self {
            Mode::Uncontrolled => "uncontrolled",
            Mode::Linear => "linear",
            Mode::Skyhook => "skyhook",
            Mode::Feedforward => "feedforward",
            Mode::Fxlms => "fxlms",
            Mode::HybridPaper => "hybrid-paper",
            Mode::Hybrid => "hybrid",
            Mode::HybridFixed => "hybrid-fixed",
        }
    }

    /// One line on what the mode is (CLI help).
    pub const fn summary(&self) -> &'static str {
        match self {
            Mode::Uncontrolled => "no feedback: the passive isolator",
            Mode::Linear => "the linear 7-signal law of eq. (23), gains tuned or given",
            Mode::Skyhook => "skyhook: mass absolute-velocity feedback (Kv, optionally Ka) alone",
            Mode::Feedforward => "mass feedback plus the model's base feedforward nulling eq. (24)'s numerator",
            Mode::Fxlms => "mass feedback plus an adaptive FIR on the base acceleration (filtered-x LMS)",
            Mode::HybridPaper => "the paper's hybrid: linear law plus the tanh network trained online from its output",
            Mode::Hybrid => "the compensated model feedforward with its base gains re-estimated online (self-tuning)",
            Mode::HybridFixed => "the default hybrid's compensated feedforward law alone, no adaptation",
        }
    }

    /// The mode of a name, as [`Mode::as_str`] writes it.
    pub fn from_name(name: &str) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.as_str() == name)
    }

    /// Whether the mode adapts (learns) online: its first seconds are a transient.
    pub const fn adapts(&self) -> bool {
        matches!(self, Mode::Hybrid | Mode::HybridPaper | Mode::Fxlms)
    }
}

impl core::fmt::Display for Mode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// No controller, no state.
impl crate::digest::DigestState for Uncontrolled {
    fn digest_state(&self, _h: &mut crate::digest::Fnv1a64) {}
}

#[cfg(test)]
mod mode_tests {
    use super::Mode;

    #[test]
    fn names_round_trip_and_are_unique() {
        for m in Mode::ALL {
            assert_eq!(Mode::from_name(m.as_str()), Some(m));
        }
        let mut names: std::vec::Vec<_> = Mode::ALL.iter().map(|m| m.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), Mode::ALL.len());
        assert_eq!(Mode::from_name("Hybrid"), None, "names are case-sensitive, as in TOML");
    }
}
