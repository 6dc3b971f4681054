//! The front end the adaptive controllers share: timing, hold-off, input guard, conditioning
//! and the fixed linear law.
//!
//! # Design
//! One [`FrontEnd::step`] per period, before the controller's adaptive part:
//! - whether the adaptive part is in the loop this period ([`Conditioned::active`]: past
//!   `start_samples` from construction or reset, and no hold-off left), decided *before* the
//!   counters advance, so that sample `k = start_samples` is the first adaptive one;
//! - the input guard: a non-finite acceleration is a fault and is not fed to the conditioner
//!   (its filter states stay clean);
//! - the 7 conditioned signals (SI units) and `V_L` of the fixed law (volts); a non-finite
//!   `V_L` (poisoned filters) clears the conditioner and is a fault.
//!
//! A fault (found here, or reported by the controller with [`FrontEnd::fault`]) is counted and
//! starts a hold-off of `hold_off_samples`, during which the fixed law runs alone. On a fault
//! found here [`FrontEnd::step`] returns `None` and the controller outputs
//! [`FrontEnd::zero_output`] after restarting its own adaptive state.
//!
//! Written once here too: the validation of the timing and limit every adaptive
//! configuration has ([`AdaptiveTiming::validate`]: start, hold-off, voltage limit) and the
//! output guard of the filtered-x paths ([`guard_output`]: non-finite output, clamp,
//! divergence).
//!
//! Used by the paper's hybrid ([`crate::controller::hybrid_paper`]), the default hybrid
//! ([`crate::controller::hybrid`]) and filtered-x LMS ([`crate::controller::fxlms`]); the
//! order of operations is part of the host == MCU bit-identity of each.

use crate::conditioning::{Conditioner, ConditionerCoeffs, SIGNALS};
use crate::controller::gains::Gains;
use crate::controller::linear::{saturate, LinearController};
use crate::controller::ControlOutput;
use crate::params::{in_range, ParamError};

/// The timing and limit every adaptive controller validates alike: the adaptive part's start
/// (named `start_field` in errors), the hold-off after a fault and the coil voltage limit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AdaptiveTiming {
    /// The start, samples from construction or reset.
    pub start_samples: u32,
    /// The hold-off after a fault, samples.
    pub hold_off_samples: u32,
}

impl AdaptiveTiming {
    /// Check `start_s` in [0, 3600] s, `hold_off_s` in [0, 60] s and `voltage_limit_v` in
    /// (0, 1000] V, in that order (the first bad one is named), and convert the times to
    /// samples at `fs_hz` (validated by the caller, <= 1 MHz): <= 3600 s * 1e6 Hz = 3.6e9 <
    /// u32::MAX = 4.29e9, so the casts cannot saturate.
    pub fn validate(
        start_field: &'static str,
        start_s: f32,
        hold_off_s: f32,
        voltage_limit_v: f32,
        fs_hz: f64,
    ) -> Result<Self, ParamError> {
        in_range(start_field, start_s as f64, 0.0, 3600.0, "finite and in [0, 3600] s")?;
        in_range("hold_off_s", hold_off_s as f64, 0.0, 60.0, "finite and in [0, 60] s")?;
        in_range("voltage_limit_v", voltage_limit_v as f64, f64::MIN_POSITIVE, 1000.0, "finite and in (0, 1000] V")?;
        let samples = |s: f32| libm::round(s as f64 * fs_hz) as u32;
        Ok(Self { start_samples: samples(start_s), hold_off_samples: samples(hold_off_s) })
    }
}

/// What [`guard_output`] made of an adaptive path's output in one period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Guarded {
    /// The output was not finite: a fault, the fixed law runs alone this period.
    NonFinite,
    /// The divergence guard tripped: a divergence and a fault, the fixed law alone.
    Diverged,
    /// The output in the loop.
    Out {
        /// The adaptive output after its clamp to the limit, V.
        v_n: f32,
        /// The command `V_L + v_n` after saturation, V.
        v: f32,
        /// The adaptive output or the command was clipped (no learning step: anti-windup).
        saturated: bool,
    },
}

/// The output guard of the filtered-x paths (fxlms and the default hybrid's residual): a
/// non-finite `y` is refused; else `y` is clamped to `+/- limit_v`, and "`y` or `V_L + y`
/// clipped" feeds `guard`, whose trip is a divergence.
#[inline]
pub fn guard_output(guard: &mut DivergenceGuard, v_l: f32, y: f32, limit_v: f32) -> Guarded {
    if !y.is_finite() {
        return Guarded::NonFinite;
    }
    let lim = limit_v;
    let clipped = !(-lim..=lim).contains(&y);
    let y = y.clamp(-lim, lim);
    let sum = v_l + y;
    let saturated = clipped || !(-lim..=lim).contains(&sum);
    if guard.diverged(saturated) {
        return Guarded::Diverged;
    }
    Guarded::Out { v_n: y, v: saturate(sum, lim), saturated }
}

/// The divergence guard of an adaptive path: an exponential average of "the adaptive output
/// or the command was clipped this period"; above one half (a sine beyond 1.41 times the
/// limit, held for about the averaging time) the path has diverged.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DivergenceGuard {
    alpha: f32,
    average: f32,
}

impl DivergenceGuard {
    /// A guard averaging with time constant `time_s` (> 0) at `fs_hz`: per-sample factor
    /// `1 - exp(-1 / (time_s fs_hz))`.
    pub fn new(time_s: f64, fs_hz: f64) -> Self {
        let alpha = 1.0 - libm::exp(-1.0 / (time_s * fs_hz));
        Self { alpha: alpha as f32, average: 0.0 }
    }

    /// Record one period; `true` when the average says the path diverged (the average then
    /// restarts from zero).
    #[inline]
    pub fn diverged(&mut self, clipped: bool) -> bool {
        let hit = if clipped { 1.0 } else { 0.0 };
        self.average += self.alpha * (hit - self.average);
        let out = self.average > 0.5;
        if out {
            self.average = 0.0;
        }
        out
    }

    /// Forget the history.
    pub fn clear(&mut self) {
        self.average = 0.0;
    }
}

/// What [`FrontEnd::step`] gives a controller for one period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conditioned {
    /// `[x0, x0', x0'', x1, x1', x1'', x1''']`, SI units.
    pub signals: [f32; SIGNALS],
    /// The fixed law's output, volts (finite).
    pub v_l: f32,
    /// Is the adaptive part in the loop this period?
    pub active: bool,
}

/// Conditioner, fixed law, sample counter, hold-off and fault counter.
#[derive(Clone, Copy, Debug)]
pub struct FrontEnd {
    conditioner: Conditioner,
    law: LinearController,
    start_samples: u32,
    hold_off_samples: u32,
    /// Index of the next sample (saturating; stays >= the start once reached).
    k: u32,
    hold_off_left: u32,
    faults: u32,
}

impl FrontEnd {
    /// The front end of a controller whose fixed law has `gains`, on the conditioning
    /// `coeffs`, with its adaptive part from `start_samples` on and `hold_off_samples` of
    /// fixed law after a fault.
    pub fn new(
        coeffs: ConditionerCoeffs,
        gains: &Gains,
        start_samples: u32,
        hold_off_samples: u32,
    ) -> Result<Self, ParamError> {
        Ok(Self {
            conditioner: Conditioner::new(coeffs),
            law: LinearController::new(gains)?,
            start_samples,
            hold_off_samples,
            k: 0,
            hold_off_left: 0,
            faults: 0,
        })
    }

    /// Is the adaptive part in the loop for the next period (past the start, no hold-off)?
    pub fn active(&self) -> bool {
        self.k >= self.start_samples && self.hold_off_left == 0
    }

    /// One period: the signals and `V_L`, or `None` after a fault found here (counted, hold-off
    /// started).
    // Always inlined: as a call, the 36-byte `Option<Conditioned>` went through the stack and
    // cost the paper's hybrid 30 instructions a step on the M4F (QEMU bench: 450 against 420
    // in its linear phase); inlined it costs nothing.
    #[inline(always)]
    pub fn step(&mut self, acc_base_mps2: f32, acc_mass_mps2: f32) -> Option<Conditioned> {
        let active = self.active();
        self.k = self.k.saturating_add(1);
        self.hold_off_left = self.hold_off_left.saturating_sub(1);
        if !(acc_base_mps2.is_finite() && acc_mass_mps2.is_finite()) {
            self.fault();
            return None;
        }
        let signals = self.conditioner.step(acc_base_mps2, acc_mass_mps2);
        let v_l = self.law.output(&signals);
        if !v_l.is_finite() {
            self.conditioner.reset();
            self.fault();
            return None;
        }
        Some(Conditioned { signals, v_l, active })
    }

    /// Count a fault and start the hold-off.
    pub fn fault(&mut self) {
        self.faults = self.faults.saturating_add(1);
        self.hold_off_left = self.hold_off_samples;
    }

    /// Faults since construction or reset.
    pub fn faults(&self) -> u32 {
        self.faults
    }

    /// Fixed-law-only samples left after the last fault.
    pub fn hold_off_remaining(&self) -> u32 {
        self.hold_off_left
    }

    /// The output of a faulted period: 0 V, the fault count.
    pub fn zero_output(&self) -> ControlOutput {
        ControlOutput { v_l: 0.0, v_n: 0.0, v: 0.0, faults: self.faults }
    }

    /// Back to the state after construction.
    pub fn reset(&mut self) {
        self.conditioner.reset();
        self.k = 0;
        self.hold_off_left = 0;
        self.faults = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conditioning::ConditionerConfig;

    fn front(start: u32, hold: u32) -> FrontEnd {
        let c = ConditionerConfig::REFERENCE.coefficients().unwrap();
        FrontEnd::new(c, &Gains { kv: 1000.0, ..Gains::ZERO }, start, hold).unwrap()
    }

    #[test]
    fn the_start_sample_is_the_first_active_one_and_a_fault_holds_off() {
        let mut f = front(3, 2);
        let active: [bool; 4] = core::array::from_fn(|_| f.step(0.1, 0.1).unwrap().active);
        assert_eq!(active, [false, false, false, true]);
        assert!(f.step(f32::NAN, 0.0).is_none());
        assert_eq!((f.faults(), f.hold_off_remaining()), (1, 2));
        let after: [bool; 3] = core::array::from_fn(|_| f.step(0.1, 0.1).unwrap().active);
        assert_eq!(after, [false, false, true]);
        f.reset();
        assert_eq!((f.faults(), f.active()), (0, false));
    }

    #[test]
    fn a_poisoned_law_clears_the_conditioner() {
        let mut f = front(0, 0);
        // 3e38 m/s^2 integrates to +inf within a few samples: V_L = -Kv v is then non-finite.
        let mut faulted = false;
        for _ in 0..64 {
            if f.step(0.0, 3.0e38).is_none() {
                faulted = true;
                break;
            }
        }
        assert!(faulted && f.faults() == 1);
        // The conditioner was cleared: a zero input gives exactly zero signals again.
        let c = f.step(0.0, 0.0).unwrap();
        assert_eq!(c.signals, [0.0; SIGNALS]);
        assert_eq!(c.v_l, 0.0);
    }
}
