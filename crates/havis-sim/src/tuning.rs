//! Linear gain tuning at a target frequency through the real digital loop.
//!
//! # Design
//! The paper's experiment uses "the fixed gain tuned at 10 Hz". Here the tuning is exact
//! and explainable, on [`DigitalLoop`] (conditioning filters, one-sample delay, ZOH):
//! 1. the mass gains `(Kp, Kv, Ka)` come from a short list of candidates
//!    ([`MASS_CANDIDATES`], strongest damping first; `Kj = 0`, since mass jerk feedback above
//!    0.06 V s^3/m destabilises this plant);
//! 2. for each, two base gains are solved in closed form so that `X1 = 0` at the target
//!    frequency: the command that cancels the base's path to the mass is
//!    `V* = -Y_e,x1 / P_x1`, and the controller must produce it from the measured
//!    accelerations, which fixes the complex base-path gain `Cb`; its real and imaginary
//!    parts give the pair through the filters' responses. The pair `(Kab, Kvb)` is tried
//!    first, then `(Kpb, Kvb)` ([`BASE_PAIRS`]): on the 2-DOF rig the actuator's reaction
//!    makes base displacement feedback a positive feedback on the base (Kpb KE / R against
//!    the base's own 14 kN/m), which leaves the Kpb solution only a 1.3x gain margin there;
//! 3. a candidate is accepted when the loop is stable with a gain margin of
//!    [`GAIN_MARGIN`] (stable for every gain set scaled by 1/2 .. 2, checked on a grid) and
//!    the command at the target frequency and the reference amplitude stays within
//!    [`VOLTAGE_FRACTION`] of the voltage limit. The first accepted candidate wins.
//!
//! Tuning runs once, before a sweep; it is deterministic. The search is finite by
//! construction (at most `MASS_CANDIDATES x BASE_PAIRS` candidates, each checked at
//! `MARGIN_GRID` scalings); a candidate whose solved gains are not finite or out of their
//! range, or whose stability cannot be computed, is skipped with its reason, and the reasons
//! are the error when no candidate is accepted.

use crate::Error;
use havis_core::analysis::abs;
use havis_core::analysis::digital::{DigitalLoop, LoopPlant};
use havis_core::conditioning::ConditionerConfig;
use havis_core::controller::gains::Gains;
use havis_core::excitation::Excitation;
use havis_core::Complex;
use serde::Serialize;

/// Candidate mass gains `(Kp, Kv, Ka)`, strongest first. Kv sets the resonance damping
/// (Kv = 500 already keeps |T| < 1 everywhere in the analog loop, Figure 3b); Ka shapes the
/// high-frequency loop (positive Ka makes the mass look heavier).
pub const MASS_CANDIDATES: [(f64, f64, f64); 6] =
    [(0.0, 1000.0, 10.0), (0.0, 700.0, 5.0), (0.0, 500.0, 5.0), (0.0, 300.0, 2.0), (0.0, 150.0, 1.0), (0.0, 50.0, 0.0)];

/// The base-gain pairs solved for, in order of preference: indices into
/// `[Kp, Kv, Ka, Kj, Kpb, Kvb, Kab]`.
pub const BASE_PAIRS: [(usize, usize); 2] = [(6, 5), (4, 5)];

/// Required gain margin: the loop stays stable with all gains scaled by 1/2 .. 2 (6 dB).
pub const GAIN_MARGIN: f64 = 2.0;
/// Largest command amplitude at the target, as a fraction of the voltage limit (room for
/// noise and transients).
pub const VOLTAGE_FRACTION: f64 = 0.5;
/// Scalings checked for the gain margin (log-spaced over 1/2 .. 2).
const MARGIN_GRID: usize = 13;

/// The result of a tuning, printed and saved with the sweep.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TunedGains {
    /// The gains.
    #[serde(skip)]
    pub gains: Gains,
    /// The gains by name.
    pub by_name: std::collections::BTreeMap<&'static str, f64>,
    /// Target frequency, Hz.
    pub target_hz: f64,
    /// `|T|` of the tuned digital loop at the target (0 up to rounding).
    pub transmissibility_at_target: f64,
    /// Command amplitude at the target for the reference excitation, V.
    pub command_amplitude_v: f64,
    /// Spectral radius of the nominal tuned loop.
    pub spectral_radius: f64,
    /// Index into [`MASS_CANDIDATES`] that was accepted.
    pub candidate: usize,
}

/// Tune at `target_hz` for `plant` with conditioning `cfg`, voltage limit `limit_v`.
pub fn tune(plant: &LoopPlant, cfg: &ConditionerConfig, target_hz: f64, limit_v: f64) -> Result<TunedGains, Error> {
    let coeffs = cfg.coefficients().map_err(Error::param("controller.conditioning."))?;
    if !(target_hz > 0.0 && target_hz < cfg.fs_hz / 2.0) {
        return Err(Error::invalid(
            "target_hz",
            format!("target_hz = {target_hz}: must be in (0, fs/2 = {}) Hz", cfg.fs_hz / 2.0),
        ));
    }
    let mut reasons = Vec::new();
    for (i, &(kp, kv, ka)) in MASS_CANDIDATES.iter().enumerate() {
        let mass = Gains { kp, kv, ka, ..Gains::ZERO };
        let base = DigitalLoop::new(plant, &coeffs, &mass).map_err(Error::analysis("the mass-feedback loop"))?;
        let Some((v_star, a0, a1)) = base.cancelling_command(target_hz) else {
            reasons.push(format!("Kv={kv}, Ka={ka}: singular loop at the target"));
            continue;
        };
        if ![v_star, a0, a1].iter().all(|z| z.re.is_finite() && z.im.is_finite()) || abs(a0) == 0.0 {
            reasons.push(format!("Kv={kv}, Ka={ka}: no finite cancelling command at the target"));
            continue;
        }
        // V* = -z^-1 (Cm A1 + Cb A0)  =>  Cb = (-V* z - Cm A1) / A0
        let th = 2.0 * std::f64::consts::PI * target_hz / cfg.fs_hz;
        let z = Complex::new(th.cos(), th.sin());
        let hv = coeffs.velocity_response(target_hz);
        let hx = coeffs.displacement_response(target_hz);
        let cm = hx * kp + hv * kv + ka;
        let cb = (-(v_star * z) - cm * a1) / a0;
        // Response of each base gain's path: Kpb -> Hx, Kvb -> Hv, Kab -> 1.
        let path = |k: usize| match k {
            4 => hx,
            5 => hv,
            _ => Complex::new(1.0, 0.0),
        };
        for &(ka_i, kb_i) in &BASE_PAIRS {
            // g_a path_a + g_b path_b = cb with real g: a 2x2 real system.
            let (pa, pb) = (path(ka_i), path(kb_i));
            let det = pa.re * pb.im - pb.re * pa.im;
            if det.abs() < 1e-300 {
                continue;
            }
            let mut arr = mass.as_array();
            arr[ka_i] = (cb.re * pb.im - pb.re * cb.im) / det;
            arr[kb_i] = (pa.re * cb.im - cb.re * pa.im) / det;
            let gains = Gains::from_array(arr);
            let names = (Gains::NAMES[ka_i], Gains::NAMES[kb_i]);
            // Solved gains out of range (or not finite), or a loop whose verdict fails: skip.
            let tuned = match DigitalLoop::new(plant, &coeffs, &gains) {
                Ok(l) => l,
                Err(e) => {
                    reasons.push(format!("Kv={kv}, Ka={ka} with {names:?}: {e}"));
                    continue;
                }
            };
            let st = match tuned.verdict() {
                Ok(st) => st,
                Err(e) => {
                    reasons.push(format!("Kv={kv}, Ka={ka} with {names:?}: {e}"));
                    continue;
                }
            };
            let margin_ok = (0..MARGIN_GRID).all(|j| {
                let s = GAIN_MARGIN.powf(2.0 * j as f64 / (MARGIN_GRID - 1) as f64 - 1.0);
                let g = Gains::from_array(gains.as_array().map(|x| x * s));
                DigitalLoop::new(plant, &coeffs, &g).is_ok_and(|l| l.verdict().is_ok_and(|v| v.stable))
            });
            let amp = Excitation::reference(target_hz).amplitude_m;
            let v_amp = abs(v_star) * amp;
            if !st.stable || !margin_ok {
                reasons.push(format!("Kv={kv}, Ka={ka} with {names:?}: no {GAIN_MARGIN}x gain margin"));
                continue;
            }
            if v_amp > VOLTAGE_FRACTION * limit_v {
                reasons.push(format!("Kv={kv}, Ka={ka}: command {v_amp:.2} V above {VOLTAGE_FRACTION} x {limit_v} V"));
                continue;
            }
            return Ok(TunedGains {
                by_name: Gains::NAMES.iter().copied().zip(gains.as_array()).collect(),
                gains,
                target_hz,
                transmissibility_at_target: tuned.transmissibility(target_hz),
                command_amplitude_v: v_amp,
                spectral_radius: 1.0 + st.margin,
                candidate: i,
            });
        }
    }
    Err(Error::invalid(
        "target_hz",
        format!(
            "no gain set tuned at {} Hz meets the margins: {}",
            havis_core::params::Compact(target_hz),
            reasons.join("; ")
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use havis_core::params::{BaseParams, PlantParams};

    #[test]
    fn tuned_loop_nulls_the_target_and_is_robust() {
        let cfg = ConditionerConfig::REFERENCE;
        for plant in
            [LoopPlant::OneDof(PlantParams::REFERENCE), LoopPlant::Rig(PlantParams::REFERENCE, BaseParams::REFERENCE)]
        {
            let t = tune(&plant, &cfg, 10.0, 20.0).unwrap();
            assert!(t.transmissibility_at_target < 1e-6, "{t:?}");
            assert!(t.spectral_radius < 1.0);
            assert!(t.command_amplitude_v <= 10.0);
            // Away from the target the tuned set is an ordinary feedback loop: a notch, so
            // |T| rises on both sides of 10 Hz.
            let l = DigitalLoop::new(&plant, &cfg.coefficients().unwrap(), &t.gains).unwrap();
            assert!(l.transmissibility(8.0) > 1e-3 && l.transmissibility(12.0) > 1e-3);
        }
    }

    #[test]
    fn bad_target_is_refused() {
        let e =
            tune(&LoopPlant::OneDof(PlantParams::REFERENCE), &ConditionerConfig::REFERENCE, 1500.0, 20.0).unwrap_err();
        assert_eq!(e.key().as_deref(), Some("target_hz"));
        assert!(e.to_string().contains("target_hz"));
    }
}
