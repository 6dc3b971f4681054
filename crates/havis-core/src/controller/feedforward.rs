//! Model-based feedforward: the linear law's mass feedback plus the base gains that null the
//! numerator of eq. (24) on the controller's plant model.
//!
//! # Design
//! With the law of eq. (23) the numerator of eq. (24) is
//! `(L s + R)(C0 s + K) - KE (Kab s^2 + Kvb s + Kpb)`; it vanishes identically for
//!
//! `Kpb = K R / KE`, `Kvb = (C0 R + L K) / KE`, `Kab = C0 L / KE`
//!
//! (10 284 V/m, 95.53 V s/m, 0.150 V s^2/m on the reference plant): the command then
//! produces exactly the force the springs and the damper pass from the base, through the
//! coil's own lag. [`ModelFeedforward::for_plant`] computes them once from the controller's
//! (nominal) model; on a drifted plant the controller keeps the nominal numbers, which is
//! where a fixed model-based law loses. The mass-feedback gains (`Kp`, `Kv`, `Ka`, `Kj`) come
//! from the scenario and keep the loop stable; the base terms are pure feedforward on the
//! 1-DOF plant.
//!
//! It is a gain set of eq. (23), so the controller is a [`LinearLoop`] and the digital-loop
//! analysis ([`crate::analysis::digital`]) gives its verdict and its closed-form |T|. In the
//! sampled loop the numerator does not vanish exactly (one sample of command delay, the
//! conditioning filters' corners): what is left is what the closed form of the same gains
//! predicts.

use crate::conditioning::ConditionerCoeffs;
use crate::controller::gains::Gains;
use crate::controller::linear::LinearLoop;
use crate::controller::{ControlOutput, Controller};
use crate::params::{ParamError, PlantParams};

/// The base gains that null eq. (24)'s numerator on a plant model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelFeedforward {
    /// Base displacement gain `K R / KE`, V/m.
    pub kpb: f64,
    /// Base velocity gain `(C0 R + L K) / KE`, V s/m.
    pub kvb: f64,
    /// Base acceleration gain `C0 L / KE`, V s^2/m.
    pub kab: f64,
}

impl ModelFeedforward {
    /// The gains for the (validated) plant model `p`.
    pub fn for_plant(p: &PlantParams) -> Result<Self, ParamError> {
        p.validate()?;
        let (k, c0) = (p.stiffness_n_per_m(), p.damping_n_s_per_m);
        let (ke, r, l) = (p.force_constant_n_per_a, p.resistance_ohm, p.inductance_h);
        Ok(Self { kpb: k * r / ke, kvb: (c0 * r + l * k) / ke, kab: c0 * l / ke })
    }

    /// `mass`'s mass-feedback gains (`Kp`, `Kv`, `Ka`, `Kj`) with these base gains (the
    /// base gains of `mass` are replaced).
    pub fn with_mass_feedback(&self, mass: &Gains) -> Gains {
        Gains { kpb: self.kpb, kvb: self.kvb, kab: self.kab, ..*mass }
    }
}

/// The feedforward controller: conditioning + eq. (23) with [`ModelFeedforward`]'s base gains
/// + saturation.
#[derive(Clone, Copy, Debug)]
pub struct Feedforward {
    inner: LinearLoop,
    gains: Gains,
}

impl Feedforward {
    /// Build from the controller's plant model, the mass-feedback gains (their base gains are
    /// ignored), the conditioning coefficients and the coil voltage limit.
    pub fn new(
        model: &PlantParams,
        mass_feedback: &Gains,
        coeffs: ConditionerCoeffs,
        voltage_limit_v: f64,
    ) -> Result<Self, ParamError> {
        let gains = ModelFeedforward::for_plant(model)?.with_mass_feedback(mass_feedback);
        Ok(Self { inner: LinearLoop::new(coeffs, &gains, voltage_limit_v)?, gains })
    }

    /// The seven gains it runs with.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }
}

impl Controller for Feedforward {
    fn compute(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> ControlOutput {
        self.inner.compute(acc_base_mps2, acc_mass_mps2)
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
}

/// A fixed gain set: no learned state.
impl crate::digest::DigestState for Feedforward {
    fn digest_state(&self, _h: &mut crate::digest::Fnv1a64) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::continuous::ContinuousLoop;
    use crate::conditioning::ConditionerConfig;

    #[test]
    fn reference_numbers_and_a_vanishing_numerator() {
        let p = PlantParams::REFERENCE;
        let f = ModelFeedforward::for_plant(&p).unwrap();
        // docs/plant.md: 10 284, 95.53, 0.150.
        assert!((f.kpb - 10_284.0).abs() < 1.0, "{}", f.kpb);
        assert!((f.kvb - 95.53).abs() < 0.01, "{}", f.kvb);
        assert!((f.kab - 0.150).abs() < 0.0005, "{}", f.kab);
        assert_eq!(f.kpb, p.cancelling_kpb());
        let mass = Gains { kv: 1000.0, ka: 10.0, kpb: 1.0, kvb: 2.0, kab: 3.0, ..Gains::ZERO };
        let g = f.with_mass_feedback(&mass);
        assert_eq!((g.kv, g.ka, g.kpb, g.kvb, g.kab), (1000.0, 10.0, f.kpb, f.kvb, f.kab));
        // Eq. (24)'s numerator, relative to its uncontrolled size.
        let num = ContinuousLoop::new(&p, &g).unwrap().numerator();
        let open = ContinuousLoop::new(&p, &Gains::ZERO).unwrap().numerator();
        for (n, o) in num.iter().zip(open) {
            assert!(n.abs() <= 1e-12 * o.abs(), "{num:?} vs {open:?}");
        }
        // The drifted plant has other numbers; the controller is built with whichever model
        // it is given.
        let d = ModelFeedforward::for_plant(&p.drifted()).unwrap();
        assert!((d.kpb / f.kpb - 0.85).abs() < 1e-9);
        let c = Feedforward::new(&p, &mass, ConditionerConfig::REFERENCE.coefficients().unwrap(), 20.0).unwrap();
        assert_eq!(c.gains(), &g);
    }
}
