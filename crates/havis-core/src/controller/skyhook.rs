//! Skyhook: the classic active isolator, absolute-velocity feedback of the payload.
//!
//! # Design
//! `V = -(Kv x1' + Ka x1'')`, volts at the coil: a "damper to the sky" (Karnopp), here with
//! the mass velocity integrated from the mass accelerometer by the same conditioning as the
//! linear law. It is a gain set of eq. (23) (`Kp = Kj = 0`, no base terms), so the controller
//! is a [`LinearLoop`] with [`SkyhookConfig::gains`], and everything that analyses a gain set
//! (the digital-loop stability verdict and transmissibility, [`crate::analysis::digital`])
//! applies to it unchanged. The optional `Ka` makes the payload look heavier (lower
//! resonance, less high-frequency gain in the loop).

use crate::conditioning::ConditionerCoeffs;
use crate::controller::gains::Gains;
use crate::controller::linear::LinearLoop;
use crate::controller::{ControlOutput, Controller};
use crate::params::ParamError;

/// The skyhook's two gains.
///
/// With the `serde` feature this is the scenario's `[controller.skyhook]` table, keys `Kv`
/// and `Ka` (as in `[controller.gains]`), a missing key from [`SkyhookConfig::DEFAULT`], an
/// unknown key refused.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct SkyhookConfig {
    /// Mass velocity gain Kv, V s/m.
    #[cfg_attr(feature = "serde", serde(rename = "Kv"))]
    pub kv: f64,
    /// Mass acceleration gain Ka, V s^2/m (0: pure velocity feedback).
    #[cfg_attr(feature = "serde", serde(rename = "Ka"))]
    pub ka: f64,
}

impl SkyhookConfig {
    /// Defaults: `Kv = 1000` V s/m, the velocity gain of the strongest tuned set (the mass
    /// feedback of the linear mode), without acceleration feedback: a force of
    /// `KE / R Kv = 8.6 kN s/m` on the mass velocity, 1.7 times the critical damping of the
    /// reference plant; stable on the nominal and drifted plants in the digital loop.
    pub const DEFAULT: Self = Self { kv: 1000.0, ka: 0.0 };

    /// The gain set of eq. (23) it is: `Kv`, `Ka`, every other gain 0.
    pub fn gains(&self) -> Gains {
        Gains { kv: self.kv, ka: self.ka, ..Gains::ZERO }
    }

    /// Both gains finite (their plant-scaled range is checked by [`Gains::check_range`]).
    pub fn validate(&self) -> Result<(), ParamError> {
        self.gains().validate()
    }
}

impl Default for SkyhookConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// The skyhook controller: conditioning + `-(Kv x1' + Ka x1'')` + saturation.
#[derive(Clone, Copy, Debug)]
pub struct Skyhook {
    inner: LinearLoop,
}

impl Skyhook {
    /// Build from the configuration, conditioning coefficients and the coil voltage limit.
    pub fn new(cfg: &SkyhookConfig, coeffs: ConditionerCoeffs, voltage_limit_v: f64) -> Result<Self, ParamError> {
        cfg.validate()?;
        Ok(Self { inner: LinearLoop::new(coeffs, &cfg.gains(), voltage_limit_v)? })
    }
}

impl Controller for Skyhook {
    fn compute(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> ControlOutput {
        self.inner.compute(acc_base_mps2, acc_mass_mps2)
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
}

/// A fixed gain set: no learned state.
impl crate::digest::DigestState for Skyhook {
    fn digest_state(&self, _h: &mut crate::digest::Fnv1a64) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conditioning::ConditionerConfig;

    #[test]
    fn is_the_linear_loop_of_its_gains_and_ignores_the_base() {
        let coeffs = ConditionerConfig::REFERENCE.coefficients().unwrap();
        let cfg = SkyhookConfig { kv: 800.0, ka: 3.0 };
        let mut s = Skyhook::new(&cfg, coeffs, 20.0).unwrap();
        let mut l = LinearLoop::new(coeffs, &cfg.gains(), 20.0).unwrap();
        let mut s2 = s;
        for k in 0..3000 {
            let t = k as f32 / 2000.0;
            let (a0, a1) = (0.5 * libm::sinf(60.0 * t), 0.1 * libm::sinf(40.0 * t + 1.0));
            let o = s.compute(a0, a1);
            assert_eq!(o.v.to_bits(), l.compute(a0, a1).v.to_bits());
            // No base term: another base motion gives the same command.
            assert_eq!(o.v.to_bits(), s2.compute(-3.0 * a0, a1).v.to_bits());
        }
        assert_eq!(cfg.gains().as_array(), [0.0, 800.0, 3.0, 0.0, 0.0, 0.0, 0.0]);
        let bad = SkyhookConfig { kv: f64::NAN, ..cfg };
        assert_eq!(Skyhook::new(&bad, coeffs, 20.0).unwrap_err().field, "Kv");
    }
}
