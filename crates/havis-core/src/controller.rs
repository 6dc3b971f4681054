//! The controller interface shared by the host simulation and the firmware sampling loop.
//!
//! # Design
//! One control period is split in two calls so that the actuator command can leave before
//! the (longer) learning step: [`Controller::compute`] maps the two accelerations sampled at
//! `t_k` to a command, and [`Controller::learn`] does whatever adaptation the controller has.
//! Both are `f32`, allocation-free and never panic. Inputs are m/s^2, outputs volts at the
//! actuator coil (after the amplifier).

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
