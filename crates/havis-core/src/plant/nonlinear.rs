//! Nonlinear 1-DOF plant: the adiabatic air spring of eq. (6), not linearised.
//!
//! # Design
//! `f_p = C0 y' + K0 y + P_R [1 - (V_R / (V_R + A_Veq y))^m] A_Req` (eq. 6), plus the actuator's
//! displacement stiffness `Ky y` and current force `KE i_a` (eq. 11), with `L i_a' = v - R i_a`.
//! The coil voltage is clamped to the amplifier's rails. The base follows the excitation
//! analytically. Integration: classical RK4 with [`NonlinearPlant::SUBSTEPS`] sub-steps per
//! sample period. The spring volume is floored at [`MIN_VOLUME_FRACTION`] of `V_R` (the bellows
//! bottoming out) so that no stroke gives a non-finite force.

use crate::excitation::Excitation;
use crate::params::{ParamError, PlantParams};
use crate::plant::{clamp_voltage, validate_fs, Plant, PlantOutputs};

/// Smallest spring volume, as a fraction of `V_R`: at the reference plant this is reached at
/// `y = -0.95 V_R / A_Veq = -20 mm`, beyond any stroke the sweep produces.
pub const MIN_VOLUME_FRACTION: f64 = 0.05;

/// The nonlinear plant.
#[derive(Clone, Debug)]
pub struct NonlinearPlant {
    p: PlantParams,
    period_s: f64,
    excitation: Excitation,
    /// `[x1, x1', i_a]`, `x1` about the excitation's centre (see `offset_m`).
    x: [f64; 3],
    /// Where the excitation's centre sits, m: a change of amplitude keeps the base where it is
    /// (see [`crate::plant::SinePlant::set_excitation`]), so the new sine is centred on
    /// the old position less the new sine's own. Added to `x0` and `x1` in the outputs.
    offset_m: f64,
    steps: u64,
}

impl NonlinearPlant {
    /// RK4 sub-steps per sample: at 2 kHz the step is 125 us, i.e. 0.06 times the electrical
    /// time constant L/R = 2 ms, where RK4's local error is ~1e-8 of the state.
    pub const SUBSTEPS: u32 = 4;

    /// Build for parameters, sampling rate and base excitation.
    pub fn new(p: &PlantParams, fs_hz: f64, excitation: Excitation) -> Result<Self, ParamError> {
        let fs = validate_fs(fs_hz)?;
        p.validate()?;
        let mut plant = Self { p: *p, period_s: 1.0 / fs, excitation, x: [0.0; 3], offset_m: 0.0, steps: 0 };
        plant.start_with_the_base();
        Ok(plant)
    }

    /// The mass starts where the base's sine puts the base at t = 0, with its velocity (see
    /// [`crate::plant::ExoPlant`]'s start): no spring or damper sees a displacement that no
    /// accelerometer saw arrive.
    fn start_with_the_base(&mut self) {
        let [x0, x0d, _] = self.excitation.at(0.0);
        self.x = [x0, x0d, 0.0];
    }

    /// The plant's parameters.
    pub fn params(&self) -> &PlantParams {
        &self.p
    }

    /// Passive plus actuator displacement force on the mass for relative motion `y`, `y'`
    /// (positive pulls the mass down, as `f_p + Ky y` in eqs. 1, 6, 11), N.
    pub fn spring_force_n(&self, y: f64, y_dot: f64) -> f64 {
        let p = &self.p;
        let a = p.equivalent_area_m2();
        let vol = libm::fmax(p.volume_m3 + a * y, MIN_VOLUME_FRACTION * p.volume_m3);
        let air = p.pressure_pa * (1.0 - libm::pow(p.volume_m3 / vol, p.heat_ratio)) * a;
        p.damping_n_s_per_m * y_dot + p.bellows_stiffness_n_per_m * y + air + p.actuator_stiffness_n_per_m * y
    }

    fn deriv(&self, t: f64, x: &[f64; 3], v: f64) -> [f64; 3] {
        let [x0, x0d, _] = self.excitation.at(t);
        let f = self.spring_force_n(x[0] - x0, x[1] - x0d);
        let p = &self.p;
        [x[1], (-f + p.force_constant_n_per_a * x[2]) / p.mass_kg, (v - p.resistance_ohm * x[2]) / p.inductance_h]
    }
}

fn axpy(x: &[f64; 3], h: f64, k: &[f64; 3]) -> [f64; 3] {
    [x[0] + h * k[0], x[1] + h * k[1], x[2] + h * k[2]]
}

impl crate::plant::SinePlant for NonlinearPlant {
    fn set_excitation(&mut self, excitation: Excitation) {
        // Keep the phase continuous at the current time.
        let t = self.time_s();
        let [x, v, _] = self.excitation.at(t);
        let mut e = excitation;
        if let Some(theta) = crate::excitation::phase_of(x, v, &self.excitation) {
            e.phase_rad = theta - e.omega() * t;
        }
        self.excitation = e;
        // The base holds its position: the sine's centre moves by the jump of the sine's own
        // displacement, and the mass's coordinate (about that centre) with it.
        let jump = e.at(t)[0] - x;
        self.offset_m -= jump;
        self.x[0] += jump;
    }
}

impl Plant for NonlinearPlant {
    fn step(&mut self, v_volts: f64) {
        let v = clamp_voltage(v_volts, self.p.voltage_limit_v);
        let h = self.period_s / Self::SUBSTEPS as f64;
        let t0 = self.time_s();
        let mut x = self.x;
        for i in 0..Self::SUBSTEPS {
            let t = t0 + i as f64 * h;
            let k1 = self.deriv(t, &x, v);
            let k2 = self.deriv(t + 0.5 * h, &axpy(&x, 0.5 * h, &k1), v);
            let k3 = self.deriv(t + 0.5 * h, &axpy(&x, 0.5 * h, &k2), v);
            let k4 = self.deriv(t + h, &axpy(&x, h, &k3), v);
            for j in 0..3 {
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
        }
        self.x = x;
        self.steps += 1;
    }

    fn outputs(&self) -> PlantOutputs {
        let t = self.time_s();
        let [x0, x0d, x0dd] = self.excitation.at(t);
        let d = self.deriv(t, &self.x, 0.0);
        PlantOutputs {
            x0: x0 + self.offset_m,
            x0_dot: x0d,
            x0_ddot: x0dd,
            x1: self.x[0] + self.offset_m,
            x1_dot: self.x[1],
            x1_ddot: d[1],
            current_a: self.x[2],
        }
    }

    fn excitation(&self) -> Excitation {
        self.excitation
    }

    fn time_s(&self) -> f64 {
        self.steps as f64 * self.period_s
    }

    fn sample_period_s(&self) -> f64 {
        self.period_s
    }

    fn reset(&mut self) {
        self.offset_m = 0.0;
        self.steps = 0;
        self.start_with_the_base();
    }
}
