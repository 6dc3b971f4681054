//! The linear 7-signal controller of eq. (23), and the linear-only control loop.
//!
//! # Design
//! `V_L = -(Kp x1 + Kv x1' + Ka x1'' + Kj x1''') - (Kpb x0 + Kvb x0' + Kab x0'')`, volts at the
//! coil, `f32`, seven multiply-adds per sample on the conditioned signals of
//! [`crate::conditioning`]. [`LinearLoop`] is conditioning + this law + saturation, the
//! controller of the "linear" mode; the hybrid controller adds the network on top of the
//! same two pieces.

use crate::conditioning::{idx, Conditioner, ConditionerCoeffs, SIGNALS};
use crate::controller::gains::Gains;
use crate::controller::{ControlOutput, Controller};
use crate::params::{positive, ParamError};

/// Eq. (23) with `f32` gains, built once from [`Gains`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearController {
    /// Gains in signal order `[x0, x0', x0'', x1, x1', x1'', x1''']`, sign included
    /// (`V_L = sum k_i s_i`).
    k: [f32; SIGNALS],
}

impl LinearController {
    /// Build from validated gains.
    pub fn new(g: &Gains) -> Result<Self, ParamError> {
        g.validate()?;
        let mut k = [0.0f32; SIGNALS];
        k[idx::X0] = -g.kpb as f32;
        k[idx::X0_DOT] = -g.kvb as f32;
        k[idx::X0_DDOT] = -g.kab as f32;
        k[idx::X1] = -g.kp as f32;
        k[idx::X1_DOT] = -g.kv as f32;
        k[idx::X1_DDOT] = -g.ka as f32;
        k[idx::X1_DDDOT] = -g.kj as f32;
        Ok(Self { k })
    }

    /// `V_L` for the 7 signals, volts.
    #[inline]
    pub fn output(&self, s: &[f32; SIGNALS]) -> f32 {
        // Sequential sum in signal order (the order is part of the host == MCU bit-identity).
        let mut v = 0.0f32;
        for (k, x) in self.k.iter().zip(s) {
            v += k * x;
        }
        v
    }
}

/// Clamp to `+/- limit`, mapping a non-finite value to 0 (never a NaN on the DAC).
#[inline]
pub fn saturate(v: f32, limit: f32) -> f32 {
    if !v.is_finite() {
        0.0
    } else if v > limit {
        limit
    } else if v < -limit {
        -limit
    } else {
        v
    }
}

/// Conditioning + eq. (23) + saturation: the "linear" mode controller.
#[derive(Clone, Copy, Debug)]
pub struct LinearLoop {
    conditioner: Conditioner,
    law: LinearController,
    limit_v: f32,
    faults: u32,
}

impl LinearLoop {
    /// Build from conditioning coefficients, gains and the coil voltage limit.
    pub fn new(coeffs: ConditionerCoeffs, gains: &Gains, voltage_limit_v: f64) -> Result<Self, ParamError> {
        positive("voltage_limit_v", voltage_limit_v)?;
        Ok(Self {
            conditioner: Conditioner::new(coeffs),
            law: LinearController::new(gains)?,
            limit_v: voltage_limit_v as f32,
            faults: 0,
        })
    }
}

impl Controller for LinearLoop {
    fn compute(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> ControlOutput {
        let s = self.conditioner.step(acc_base_mps2, acc_mass_mps2);
        let v_l = self.law.output(&s);
        if !v_l.is_finite() {
            // A non-finite input poisons the filter states: count, clear, output 0 V.
            self.faults = self.faults.saturating_add(1);
            self.conditioner.reset();
            return ControlOutput { v_l: 0.0, v_n: 0.0, v: 0.0, faults: self.faults };
        }
        ControlOutput { v_l, v_n: 0.0, v: saturate(v_l, self.limit_v), faults: self.faults }
    }

    fn reset(&mut self) {
        self.conditioner.reset();
        self.faults = 0;
    }
}

/// The linear controller has no learned state: it adds nothing after the commands.
impl crate::digest::DigestState for LinearLoop {
    fn digest_state(&self, _h: &mut crate::digest::Fnv1a64) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conditioning::ConditionerConfig;

    #[test]
    fn law_is_eq_23() {
        let g = Gains { kp: 1.0, kv: 2.0, ka: 3.0, kj: 4.0, kpb: 5.0, kvb: 6.0, kab: 7.0 };
        let c = LinearController::new(&g).unwrap();
        // s = [x0, x0', x0'', x1, x1', x1'', x1''']
        let s = [1.0, 10.0, 100.0, 1000.0, 1e4, 1e5, 1e6];
        let expect = -(1.0 * 1000.0 + 2.0 * 1e4 + 3.0 * 1e5 + 4.0 * 1e6) - (5.0 * 1.0 + 6.0 * 10.0 + 7.0 * 100.0);
        assert_eq!(c.output(&s), expect as f32);
    }

    #[test]
    fn loop_saturates_and_survives_nan() {
        let coeffs = ConditionerConfig::REFERENCE.coefficients().unwrap();
        let g = Gains { ka: 1000.0, ..Gains::ZERO };
        let mut l = LinearLoop::new(coeffs, &g, 20.0).unwrap();
        assert_eq!(l.compute(0.0, 1.0).v, -20.0);
        let o = l.compute(f32::NAN, 0.0);
        assert_eq!((o.v, o.faults), (0.0, 1));
        let o = l.compute(0.0, -0.001);
        assert!(o.v.is_finite() && (o.v - 1.0).abs() < 1e-3, "{o:?}");
    }
}
