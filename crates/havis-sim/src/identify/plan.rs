//! The identification experiment: the coil multisine, its predicted FRF variance, and a
//! simulated run of it that writes a record.
//!
//! # Design
//! [`plan`] chooses the excitation from the scenario: a Schroeder multisine
//! (`havis_core::controller::excited`) whose period is one Welch segment (lines on every
//! third bin of the band, each alone in its Hann bin), its peak a fraction of the amplifier's limit (the rest is left
//! to the stabilising law), and the duration that brings the coil path's predicted relative
//! standard deviation per bin down to the target in every octave of the band (bounded by
//! `max_duration_s`, at least [`super::frf::MIN_AVERAGES`] averages). The prediction is the
//! open-loop one on the scenario's nominal plant: `var G_v = S_nn / (K_e S_vv)` with
//! `S_vv = A^2 / (2 ENBW)` a line of amplitude `A` in a Hann bin (ENBW = 1.5 bins) and `S_nn`
//! the payload accelerometer's white noise plus the ADC's quantisation, `2 (s_n^2 + q^2 / 12)
//! / fs`. The base path's variance depends on the floor, which the experiment does not
//! choose: it is not predicted.
//!
//! [`run`] runs it on the scenario's plant model: the law of `mode` (uncontrolled: open loop)
//! with the table added ([`havis_core::controller::excited::Excited`]), the floor of
//! `[excitation]` (a VC-A floor when that is the stepped sine), one period of settling
//! dropped, then the record: the command as the DAC latched it (`coil_v`, timing `command`),
//! both ADC readings, the true coil current and the excitation.

use havis_core::controller::excited::{schroeder_multisine, Excited};
use havis_core::params::PlantParams;
use havis_core::sim::{ClosedLoop, SensorConfig, SilRig};

use crate::config::{Excitation, Mode, PlantVariant, Scenario};
use crate::setup::Setup;

use super::frf::MIN_AVERAGES;
use super::model::{coil_paths, Theta, VoltageTiming};
use super::record::Channels;
use super::IdentifyError;

/// Welch's variance factor for Hann at 50 % overlap (`1 + 2 rho^2`, `rho = 1/6`, see
/// [`crate::estimate::welch::psd_rel_std`]): `K_e = K / 1.056`.
const OVERLAP_FACTOR: f64 = 1.0 + 2.0 / 36.0;
/// Bins between multisine lines: 3, so that a Hann bin holds one line alone (see
/// `havis_core::controller::excited`) and the line bins' estimates are independent.
pub const LINE_STEP: usize = 3;

/// Experiment settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PlanOptions {
    /// Excited band, Hz.
    pub band_hz: (f64, f64),
    /// Peak of the excitation as a fraction of the amplifier's limit.
    pub peak_fraction: f64,
    /// Wanted relative standard deviation of the coil path per bin.
    pub target_rel_std: f64,
    /// Longest run, s.
    pub max_duration_s: f64,
}

impl Default for PlanOptions {
    /// 1-200 Hz (the payload mode at 5.6 Hz and the coil's pole at 80 Hz with an octave
    /// either side), half the limit (10 V of 20), 1 % per bin, at most 10 minutes.
    fn default() -> Self {
        Self { band_hz: (1.0, 200.0), peak_fraction: 0.5, target_rel_std: 0.01, max_duration_s: 600.0 }
    }
}

/// The planned excitation.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Plan {
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Period of the multisine = Welch segment, samples.
    pub segment_len: usize,
    /// First and last excited bins (lines every [`LINE_STEP`] bins).
    pub bins: (usize, usize),
    /// Number of lines.
    pub lines: usize,
    /// Excited band, Hz (the bins' frequencies).
    pub band_hz: (f64, f64),
    /// Amplitude of every line, V.
    pub line_amplitude_v: f64,
    /// Peak of the table, V.
    pub peak_v: f64,
    /// rms of the table, V.
    pub rms_v: f64,
    /// Crest factor peak / rms.
    pub crest_factor: f64,
    /// Bound on the payload stroke from the excitation (sum of line amplitudes), m.
    pub stroke_bound_m: f64,
    /// Record length (after one period of settling), s.
    pub duration_s: f64,
    /// Welch averages of that record.
    pub averages: usize,
    /// Predicted relative standard deviation of the coil path, worst bin of each octave:
    /// `(lo_hz, hi_hz, rel_std)`.
    pub predicted_rel_std: Vec<(f64, f64, f64)>,
    /// Whether the target is met within `max_duration_s`.
    pub meets_target: bool,
    /// The table, V (one period).
    #[serde(skip)]
    pub table: Vec<f32>,
}

/// Default segment: eight bins below the band's bottom (`df <= f_lo / 8`), a power of two.
pub fn segment_for(rate_hz: f64, f_lo_hz: f64) -> usize {
    ((8.0 * rate_hz / f_lo_hz).ceil() as usize).next_power_of_two().max(64)
}

/// Identifiable parameters of a plant.
pub fn theta_of(p: &PlantParams) -> Theta {
    let m = p.mass_kg;
    Theta {
        k: p.stiffness_n_per_m() / m,
        c: p.damping_n_s_per_m / m,
        alpha: p.force_constant_n_per_a / (m * p.resistance_ohm),
        tau: p.inductance_h / p.resistance_ohm,
        r: Some(p.resistance_ohm),
        e: 0.0,
    }
}

/// Plan the experiment for `plant` sampled at `rate_hz` with `sensors`.
pub fn plan(plant: &PlantParams, sensors: &SensorConfig, rate_hz: f64, o: &PlanOptions) -> Result<Plan, IdentifyError> {
    let (lo, hi) = o.band_hz;
    if !(lo > 0.0 && hi > lo && hi <= 0.45 * rate_hz) {
        return Err(IdentifyError::new(format!(
            "band {}-{} Hz: must satisfy 0 < lo < hi <= 0.45 fs = {} Hz",
            crate::config::num(lo),
            crate::config::num(hi),
            crate::config::num(0.45 * rate_hz)
        ))
        .in_band((lo, hi)));
    }
    if !(o.peak_fraction > 0.0 && o.peak_fraction <= 1.0) {
        return Err(IdentifyError::new(format!(
            "peak fraction {}: must be in (0, 1]",
            crate::config::num(o.peak_fraction)
        )));
    }
    if !(o.target_rel_std > 0.0 && o.max_duration_s > 0.0) {
        return Err(IdentifyError::new("target relative std and max duration must be > 0"));
    }
    let n = segment_for(rate_hz, lo);
    let df = rate_hz / n as f64;
    let (k_lo, k_hi) = ((lo / df).ceil() as usize, (hi / df).floor() as usize);
    let mut table = vec![0.0f32; n];
    let peak = (o.peak_fraction * plant.voltage_limit_v) as f32;
    let a = schroeder_multisine(&mut table, k_lo, k_hi, LINE_STEP, peak)
        .map_err(|e| IdentifyError::new(format!("excitation: {e}")).in_band((lo, hi)))?;
    let rms = (table.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / n as f64).sqrt();
    // Payload noise PSD: white sensor noise and the ADC's quantisation, one-sided.
    let q = sensors.accel.units_per_lsb();
    let snn = 2.0 * (sensors.noise_rms_mps2.powi(2) + q * q / 12.0) / rate_hz;
    let svv = a * a / 2.0 / (1.5 * df);
    let f: Vec<f64> = (k_lo..=k_hi).step_by(LINE_STEP).map(|k| k as f64 * df).collect();
    let t = theta_of(plant);
    let (g, _) = coil_paths(&t, &f, rate_hz, VoltageTiming::Command);
    // Relative variance per bin with one effective average.
    let rel1: Vec<f64> = g.iter().map(|g| snn / (svv * g.norm_sqr())).collect();
    let worst1 = rel1.iter().fold(0.0f64, |m, v| m.max(*v));
    let k_eff_needed = worst1 / o.target_rel_std.powi(2);
    let k_needed = ((k_eff_needed * OVERLAP_FACTOR).ceil() as usize).max(MIN_AVERAGES + 2);
    let k_max = ((2.0 * o.max_duration_s * rate_hz / n as f64) as usize).saturating_sub(1);
    let mut k = k_needed.min(k_max.max(MIN_AVERAGES + 2));
    k += k % 2;
    let duration_s = ((k + 1) * n / 2) as f64 / rate_hz;
    let k_eff = k as f64 / OVERLAP_FACTOR;
    let predicted: Vec<(f64, f64, f64)> = super::fit::octave_bands((lo, hi))
        .into_iter()
        .map(|(a_lo, a_hi)| {
            let w = f.iter().zip(&rel1).filter(|(x, _)| **x >= a_lo && **x <= a_hi).fold(0.0f64, |m, (_, v)| m.max(*v));
            (a_lo, a_hi, (w / k_eff).sqrt())
        })
        .collect();
    let stroke: f64 = f.iter().zip(&g).map(|(f, g)| a * g.norm() / (2.0 * std::f64::consts::PI * f).powi(2)).sum();
    Ok(Plan {
        rate_hz,
        segment_len: n,
        bins: (k_lo, k_hi),
        lines: f.len(),
        band_hz: (k_lo as f64 * df, k_hi as f64 * df),
        line_amplitude_v: a,
        peak_v: peak as f64,
        rms_v: rms,
        crest_factor: peak as f64 / rms,
        stroke_bound_m: stroke,
        duration_s,
        averages: k,
        meets_target: k >= k_needed,
        predicted_rel_std: predicted,
        table,
    })
}

/// Run the plan on the scenario's plant (see the module doc); `duration_s` overrides the
/// plan's.
pub fn run(
    setup: &Setup,
    plan: &Plan,
    mode: Mode,
    variant: PlantVariant,
    duration_s: Option<f64>,
) -> Result<Channels, IdentifyError> {
    let scn: Scenario = if matches!(setup.scenario.excitation, Excitation::SteppedSine) {
        let mut s = setup.scenario.clone();
        s.excitation = Excitation::Vc { class: "VC-A".into() };
        s
    } else {
        setup.scenario.clone()
    };
    let ie = |e: crate::Error| IdentifyError::new(format!("experiment: {e}"));
    let source = crate::source::build(&scn, setup.node_rate_hz(), None).map_err(ie)?;
    let plant = setup.driven_plant(variant, source).map_err(ie)?;
    let rig = SilRig::new(plant, setup.sensors).map_err(|e| IdentifyError::new(format!("experiment: sensors.{e}")))?;
    let limit = setup.scenario.plant.params().voltage_limit_v as f32;
    let c = crate::setup::for_sensors(setup.controller(mode).map_err(ie)?, &setup.sensors);
    let ctrl =
        Excited::new(c, plan.table.clone(), limit).map_err(|e| IdentifyError::new(format!("experiment: {e}")))?;
    let mut cl = ClosedLoop::new(rig, ctrl);
    let n = plan.segment_len as u64;
    cl.run(n, |_| {});
    let samples = (duration_s.unwrap_or(plan.duration_s) * plan.rate_hz).round() as usize;
    let s = setup.sensors;
    let mut ch = Channels {
        rate_hz: plan.rate_hz,
        coil_v: Vec::with_capacity(samples),
        base_accel_mps2: Vec::with_capacity(samples),
        payload_accel_mps2: Vec::with_capacity(samples),
        coil_a: Some(Vec::with_capacity(samples)),
        excitation_v: Some(Vec::with_capacity(samples)),
    };
    for _ in 0..samples {
        let x = cl.step();
        ch.coil_v.push(s.coil_volts(x.dac));
        ch.base_accel_mps2.push(s.accel_mps2(x.adc[0]) as f64);
        ch.payload_accel_mps2.push(s.accel_mps2(x.adc[1]) as f64);
        if let Some(i) = ch.coil_a.as_mut() {
            i.push(x.plant.current_a);
        }
        if let Some(e) = ch.excitation_v.as_mut() {
            e.push(cl.controller.last_excitation_v() as f64);
        }
    }
    Ok(ch)
}

/// A record as CSV text (`t_s, coil_v, base_accel_mps2, payload_accel_mps2[, coil_a][, excitation_v]`).
pub fn to_csv(ch: &Channels) -> String {
    let mut s = String::from("t_s,coil_v,base_accel_mps2,payload_accel_mps2");
    if ch.coil_a.is_some() {
        s.push_str(",coil_a");
    }
    if ch.excitation_v.is_some() {
        s.push_str(",excitation_v");
    }
    s.push('\n');
    for i in 0..ch.len() {
        use std::fmt::Write;
        let _ = write!(
            s,
            "{},{},{},{}",
            i as f64 / ch.rate_hz,
            ch.coil_v[i],
            ch.base_accel_mps2[i],
            ch.payload_accel_mps2[i]
        );
        if let Some(a) = &ch.coil_a {
            let _ = write!(s, ",{}", a[i]);
        }
        if let Some(e) = &ch.excitation_v {
            let _ = write!(s, ",{}", e[i]);
        }
        s.push('\n');
    }
    s
}
