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
use havis_core::params::PlantParams;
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
            "no gain set tuned at {} Hz meets the margins ({})",
            havis_core::params::Compact(target_hz),
            summarise(&reasons)
        ),
    ))
}

/// The candidates' reasons, counted by kind, with the first of each kind: twelve reasons in
/// full were a paragraph in which the cause was lost.
fn summarise(reasons: &[String]) -> String {
    let margin = reasons.iter().filter(|r| r.ends_with("gain margin")).count();
    let voltage: Vec<&String> = reasons.iter().filter(|r| r.contains(": command ")).collect();
    let other: Vec<&String> =
        reasons.iter().filter(|r| !r.ends_with("gain margin") && !r.contains(": command ")).collect();
    let mut parts = vec![format!("{} candidates", reasons.len())];
    if margin > 0 {
        parts.push(format!("{margin} without a {GAIN_MARGIN}x gain margin"));
    }
    if let Some(first) = voltage.first() {
        parts.push(format!("{} with the command over its limit, the first {first}", voltage.len()));
    }
    if let Some(first) = other.first() {
        parts.push(format!("{} otherwise, the first {first}", other.len()));
    }
    parts.join("; ")
}

/// Ratio beyond which a plant key counts as far from the reference plant's (either way).
pub const FAR_FROM_REFERENCE: f64 = 10.0;

/// The error of a failed tuning, blamed on the plant where the plant is the cause: when some
/// `[plant]` keys are more than [`FAR_FROM_REFERENCE`] from the reference plant's, the error
/// names the farthest (`plant.KEY`) and lists them with the plant's natural frequency and
/// damping ratio beside the reference's; otherwise `controller.gains.tune_at_hz`. Either way
/// the message says how to run without tuning (gains by name).
pub fn blame(plant: &PlantParams, target_hz: f64, e: Error) -> Error {
    let r = PlantParams::REFERENCE;
    // How far, as a factor >= 1 (a sign change or a zero counts as infinitely far).
    let far = |v: f64, re: f64| {
        let q = v / re;
        if q > 0.0 {
            q.max(1.0 / q)
        } else {
            f64::INFINITY
        }
    };
    let mut suspects: Vec<(String, f64, f64, f64)> = crate::config::plant_keys(plant)
        .into_iter()
        .map(|(k, v, re)| (k, v, re, far(v, re)))
        .filter(|s| s.3 > FAR_FROM_REFERENCE)
        .collect();
    suspects.sort_by(|a, b| b.3.total_cmp(&a.3));
    let cause = e.to_string();
    let cause = cause.strip_prefix("target_hz: ").unwrap_or(&cause);
    let gains = "give the gains by name in [controller.gains] to run without tuning";
    let Some(first) = suspects.first() else {
        let key = "controller.gains.tune_at_hz";
        return Error::invalid(key, format!("{key}: {cause}; choose another frequency or {gains}"));
    };
    use crate::config::num4;
    use havis_core::params::Compact;
    let list: Vec<String> =
        suspects.iter().map(|s| format!("{} = {} (the reference's {})", s.0, Compact(s.1), Compact(s.2))).collect();
    let key = format!("plant.{}", first.0);
    Error::invalid(
        key.clone(),
        format!(
            "{key}: the gains cannot be tuned at {} Hz for this plant: natural frequency {} Hz, damping ratio {} \
             (the reference plant's {} Hz, {}); far from the reference plant (beyond {}x): {}; {cause}; \
             check [plant], or {gains}",
            Compact(target_hz),
            num4(plant.natural_frequency_hz()),
            num4(plant.damping_ratio()),
            num4(r.natural_frequency_hz()),
            num4(r.damping_ratio()),
            FAR_FROM_REFERENCE,
            list.join(", ")
        ),
    )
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
    fn a_plant_that_cannot_be_tuned_is_blamed_on_its_far_keys() {
        // Plants drawn here: one key of the reference scaled by a factor drawn in 30..3000
        // either way. Where the tuning fails (the class: a plant so stiff, soft or weak that no
        // candidate is stable with margin or within the voltage), the error names that key,
        // not tune_at_hz, and says the plant's natural frequency and how to run untuned.
        // Where it does not fail, nothing to blame. At least a quarter of the draws fail.
        use crate::config::Scenario;
        let keys = [
            "mass_kg",
            "spring_area_m2",
            "pressure_pa",
            "bellows_stiffness_n_per_m",
            "volume_m3",
            "damping_n_s_per_m",
            "resistance_ohm",
            "force_constant_n_per_a",
        ];
        let mut rng = havis_core::rng::SplitMix64::new(25);
        let (mut failed, n) = (0, 24);
        for i in 0..n {
            let key = keys[i % keys.len()];
            let factor = 30.0 * 100f64.powf(rng.uniform());
            let factor = if rng.uniform() < 0.5 { factor } else { 1.0 / factor };
            let mut s = Scenario::reference();
            let p = &mut s.plant.params;
            let v = match key {
                "mass_kg" => &mut p.mass_kg,
                "spring_area_m2" => &mut p.spring_area_m2,
                "pressure_pa" => &mut p.pressure_pa,
                "bellows_stiffness_n_per_m" => &mut p.bellows_stiffness_n_per_m,
                "volume_m3" => &mut p.volume_m3,
                "damping_n_s_per_m" => &mut p.damping_n_s_per_m,
                "resistance_ohm" => &mut p.resistance_ohm,
                _ => &mut p.force_constant_n_per_a,
            };
            *v *= factor;
            if s.validate().is_err() {
                continue;
            }
            let Err(e) = crate::setup::Setup::new(&s) else { continue };
            let text = crate::error::chain(&e);
            if !text.contains("cannot be tuned") && !text.contains("meets the margins") {
                continue;
            }
            failed += 1;
            println!("{key} x {factor:.3e}: {text}");
            let want = format!("plant.{key}");
            assert_eq!(e.key().as_deref(), Some(want.as_str()), "{key} x {factor:.3e}: {text}");
            assert!(text.starts_with(&want) && text.contains("natural frequency"), "{text}");
            assert!(text.contains("[controller.gains]"), "{text}");
        }
        println!("{failed} of {n} draws failed to tune");
        assert!(failed >= n / 4, "{failed} of {n} draws failed to tune");
    }

    #[test]
    fn a_target_the_reference_plant_cannot_be_tuned_at_is_blamed_on_tune_at_hz() {
        let plant = PlantParams::REFERENCE;
        let cfg = ConditionerConfig::REFERENCE;
        // The first target on a log grid the reference plant cannot be tuned at.
        let f = (0..60)
            .map(|i| 0.3 * 1.1f64.powi(i))
            .find(|&f| tune(&LoopPlant::OneDof(plant), &cfg, f, plant.voltage_limit_v).is_err())
            .expect("some target fails on the reference plant");
        let e = blame(&plant, f, tune(&LoopPlant::OneDof(plant), &cfg, f, plant.voltage_limit_v).unwrap_err());
        assert_eq!(e.key().as_deref(), Some("controller.gains.tune_at_hz"), "{e}");
        let text = e.to_string();
        assert!(text.contains("candidates") && text.contains("[controller.gains]"), "{f} Hz: {text}");
        println!("{f} Hz: {text}");
        assert!(text.len() < 400, "a summary, not every candidate: {text}");
    }

    #[test]
    fn bad_target_is_refused() {
        let e =
            tune(&LoopPlant::OneDof(PlantParams::REFERENCE), &ConditionerConfig::REFERENCE, 1500.0, 20.0).unwrap_err();
        assert_eq!(e.key().as_deref(), Some("target_hz"));
        assert!(e.to_string().contains("target_hz"));
    }
}
