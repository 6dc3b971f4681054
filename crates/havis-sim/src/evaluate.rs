//! Broadband evaluation: every configured mode on every configured plant under the
//! scenario's base motion, measured as an isolation engineer measures a floor.
//!
//! # Design
//! One run per (mode, plant), in parallel (rayon): a fresh closed loop on a driven plant
//! ([`crate::setup::Setup::driven_loop`]) with the evaluation's sensors, fed by its own
//! source built from the same seed (every curve sees the same floor, sample for sample).
//! `settle_s` runs unmeasured (hybrid start, adaptation, filter transients); then, for
//! `duration_s` (a record: to its end), the two accelerometers as the controller reads them
//! (noise and ADC included, m/s^2) stream into a Welch estimator
//! ([`crate::estimate::welch`]: running sums, memory fixed whatever the duration). From it:
//! H1 = S_x0x1 / S_x0x0 and the coherence; the 1/3-octave rms velocity of base and payload
//! ([`crate::estimate::third_octave`]) and the VC class each meets ([`crate::estimate::vc`]).
//! The sensors' own floor is computed in the same units from their white noise and
//! quantisation, so every figure can be read against it.

use std::fs::File;
use std::io::BufWriter;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

use havis_core::controller::Mode;
use havis_core::params::PlantParams;
use rayon::prelude::*;
use serde::Serialize;

use crate::config::{Decimation, DesignModel, PlantVariant};
use crate::estimate::third_octave::{ThirdOctave, NOMINAL_HZ};
use crate::estimate::vc;
use crate::estimate::welch::{Welch, WelchResult};
use crate::mcap_log::{sim_time_ns, ControllerSample, ExcitationSample, LogWriter, PlantSample};
use crate::output::RunStatus;
use crate::setup::Setup;
use crate::source;
use crate::source::RecordInput;
use crate::sweep::log_messages;
use crate::Error;

/// One (mode, plant) curve of an evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct EvalCurve {
    /// Controller mode.
    pub mode: Mode,
    /// Plant variant.
    pub plant: PlantVariant,
    /// Frequencies of the spectral estimates, Hz.
    pub freq_hz: Vec<f64>,
    /// |H1| = |S_x0x1 / S_x0x0|, mass over base acceleration.
    pub h1_abs: Vec<f64>,
    /// Ordinary coherence between base and mass acceleration.
    pub coherence: Vec<f64>,
    /// Max |H1| over `[evaluate] h1_band_hz`.
    pub max_h1: f64,
    /// Where it occurs, Hz.
    pub max_h1_hz: f64,
    /// Payload rms velocity per 1/3-octave band, m/s (band centres in [`Evaluation::band_hz`]).
    pub payload_band_velocity_mps: Vec<f64>,
    /// Floor (base) rms velocity per band, m/s.
    pub floor_band_velocity_mps: Vec<f64>,
    /// Payload rms velocity over 1-80 Hz, m/s.
    pub payload_rms_velocity_mps: f64,
    /// Floor rms velocity over 1-80 Hz, m/s.
    pub floor_rms_velocity_mps: f64,
    /// Most stringent VC class the payload meets in every band, if any.
    pub payload_class: Option<&'static str>,
    /// Same for the floor.
    pub floor_class: Option<&'static str>,
    /// rms coil voltage while measured, V.
    pub coil_rms_v: f64,
    /// Controller faults counted over the run.
    pub faults: u32,
    /// Fraction of measured samples with the command at the coil's voltage limit (the
    /// actuator's authority: above a few percent every controller degrades).
    pub saturated_fraction: f64,
    /// Median |H1| in each of [`RATIO_BANDS_HZ`].
    pub band_median_h1: Vec<f64>,
    /// Why the curve measures nothing, where it does not: an accelerometer whose record spans
    /// fewer than [`MIN_CODE_SPAN`] ADC codes (a full scale too coarse for the motion). Its
    /// |H1| figures and that sensor's velocity and class (the payload's or the floor's) are
    /// then NaN / `None`. Absent from the JSON where the curve measured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unresolved: Option<String>,
    /// `band_median_h1` over the oracle's on the same plant (`hybrid-fixed` designed on the
    /// simulated plant), per band; empty when no oracle ran.
    pub oracle_ratio: Vec<f64>,
    /// `band_median_h1` over the fixed law's (`hybrid-fixed` on the design model) on the same
    /// plant, per band; empty when it did not run.
    pub fixed_ratio: Vec<f64>,
    /// Welch averages.
    pub averages: usize,
    /// Samples measured.
    pub samples: u64,
}

/// The bands of the per-band medians and ratios, Hz.
pub const RATIO_BANDS_HZ: [[f64; 2]; 4] = [[1.0, 3.0], [3.0, 10.0], [10.0, 30.0], [30.0, 50.0]];

/// Fewest ADC codes an accelerometer's measured record must span to be a measurement: a
/// record within 4 codes has an rms of at most 2 LSB, which the quantisation's own error
/// (`LSB / sqrt(12)`, 0.29 LSB) matches within a factor of 7, and a constant record (the
/// payload of a good isolator under a 1 000 m/s^2 full scale) gave |H1| = 0 and the payload
/// the best VC class.
pub const MIN_CODE_SPAN: i32 = 4;

/// Median |H1| of a curve in each of [`RATIO_BANDS_HZ`] (NaN for a band without bins).
pub fn band_medians(freq_hz: &[f64], h1_abs: &[f64]) -> Vec<f64> {
    RATIO_BANDS_HZ
        .iter()
        .map(|[lo, hi]| {
            let mut v: Vec<f64> =
                freq_hz.iter().zip(h1_abs).filter(|(f, _)| (*lo..*hi).contains(*f)).map(|(_, h)| *h).collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        })
        .collect()
}

/// A whole evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    /// The kind of base motion (`"vc"`, `"random"`, ...).
    pub excitation: String,
    /// Sampling rate, Hz.
    pub fs_hz: f64,
    /// Settling time, s.
    pub settle_s: f64,
    /// Measured time, s.
    pub duration_s: f64,
    /// 1/3-octave band centres, Hz (exact base-2 values).
    pub band_hz: Vec<f64>,
    /// Nominal band labels, Hz.
    pub band_label_hz: Vec<f64>,
    /// The sensors' noise floor as rms velocity per band, m/s (white noise plus
    /// quantisation, as the controller's accelerometers see it).
    pub sensor_floor_band_velocity_mps: Vec<f64>,
    /// The curves, in the order of `[evaluate] modes` x `plants`.
    pub curves: Vec<EvalCurve>,
    /// The oracle on each plant: `hybrid-fixed` designed on the simulated plant (`[design]
    /// model = "truth"`), run beside the curves when the scenario's design is not already the
    /// truth; every curve's `oracle_ratio` is against it.
    pub oracle: Vec<EvalCurve>,
    /// True when every curve ran to its end (false: interrupted).
    pub complete: bool,
}

/// Run settings of an evaluation.
pub struct EvalOptions<'a> {
    /// Samples done so far, over all curves (progress).
    pub progress: &'a AtomicU64,
    /// Set to stop early (Ctrl-C): runs end at their next sample.
    pub stop: &'a AtomicBool,
    /// Where the per-sample topics (decimated as `[logging] decimation`) and the `/evaluate`
    /// results go, if anywhere.
    pub log: Option<&'a EvalLog>,
}

/// The MCAP log of an evaluation, shared by the parallel runs. Run `r` (in the order of
/// `modes x plants`) occupies the time slot `[r S, (r + 1) S)`, `S` its settle + measure
/// time, so every curve's samples are apart in time; each run writes its decimated samples
/// in batches of [`LOG_BATCH`] (memory does not grow with the duration) and, at the end of
/// its slot, one `/evaluate` message with its figures.
pub struct EvalLog {
    writer: Mutex<LogWriter<BufWriter<File>>>,
    channel: u16,
    error: Mutex<Option<Error>>,
}

/// Logged samples a run buffers before it takes the log's lock.
pub const LOG_BATCH: usize = 1024;

/// Topic of the per-curve results.
pub const TOPIC_EVALUATE: &str = "/evaluate";

/// One `/evaluate` message.
#[derive(Clone, Debug, Serialize)]
struct EvalPoint<'a> {
    mode: &'static str,
    plant: &'static str,
    max_h1: f64,
    max_h1_hz: f64,
    payload_rms_velocity_mps: f64,
    floor_rms_velocity_mps: f64,
    payload_class: Option<&'a str>,
    floor_class: Option<&'a str>,
}

impl EvalLog {
    /// Create `path` with the scenario as metadata and the `/evaluate` topic.
    pub fn create(path: &std::path::Path, scenario_toml: &str, decimation: Decimation) -> Result<Self, Error> {
        let e = |source| Error::Log { path: Some(path.to_path_buf()), source };
        let mut w = LogWriter::create(path, scenario_toml, decimation).map_err(e)?;
        let s = |d: &str| serde_json::json!({ "type": "number", "description": d });
        let text = |d: &str| serde_json::json!({ "type": ["string", "null"], "description": d });
        let schema = serde_json::json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "havis.EvalCurve",
            "type": "object",
            "properties": {
                "mode": { "type": "string" },
                "plant": { "type": "string" },
                "max_h1": s("max |H1| over evaluate.h1_band_hz"),
                "max_h1_hz": s("where, Hz"),
                "payload_rms_velocity_mps": s("payload rms velocity 1-80 Hz, m/s"),
                "floor_rms_velocity_mps": s("floor rms velocity 1-80 Hz, m/s"),
                "payload_class": text("VC class the payload meets"),
                "floor_class": text("VC class the floor meets"),
            },
            "required": ["mode", "plant", "max_h1"],
        })
        .to_string();
        let channel = w.add_json_channel(TOPIC_EVALUATE, "havis.EvalCurve", &schema).map_err(e)?;
        Ok(Self { writer: Mutex::new(w), channel, error: Mutex::new(None) })
    }

    fn write(&self, f: impl FnOnce(&mut LogWriter<BufWriter<File>>) -> Result<(), crate::mcap_log::LogError>) {
        let mut w = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        if let Err(e) = f(&mut w) {
            self.error.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(Error::Log { path: None, source: e });
        }
    }

    fn samples(&self, batch: &mut Vec<(u64, PlantSample, ControllerSample, ExcitationSample)>) {
        self.write(|w| {
            for (ns, p, c, x) in batch.iter() {
                w.write_plant(*ns, p)?;
                w.write_controller(*ns, c)?;
                w.write_excitation(*ns, x)?;
            }
            Ok(())
        });
        batch.clear();
    }

    /// Write the `run` record (complete or interrupted), summary and footer; the first write
    /// error, if any, is reported here.
    pub fn finish(self, status: &RunStatus) -> Result<(), Error> {
        let w = self.writer.into_inner().unwrap_or_else(|p| p.into_inner());
        let first = self.error.into_inner().unwrap_or_else(|p| p.into_inner());
        w.finish_run(status).map_err(Error::log(None))?;
        first.map_or(Ok(()), Err)
    }
}

/// Samples to settle and to measure for a source of `len_periods` (records) or the
/// configured duration.
pub fn run_lengths(setup: &Setup, len_periods: Option<u64>) -> Result<(u64, u64), Error> {
    let e = &setup.scenario.evaluate;
    let settle = setup.samples(e.settle_s);
    let measure = match len_periods {
        Some(n) => n.checked_sub(settle).filter(|&m| m > 0).ok_or_else(|| {
            Error::invalid(
                "evaluate.settle_s",
                format!(
                    "the record lasts {:.3} s: must be longer than evaluate.settle_s ({} s)",
                    n as f64 / setup.fs_hz,
                    e.settle_s
                ),
            )
        })?,
        None => setup.samples(e.duration_s),
    };
    Ok((settle, measure))
}

/// Total samples an evaluation runs (for a progress bar).
pub fn total_samples(setup: &Setup, record: Option<RecordInput<'_>>) -> Result<u64, Error> {
    let src = source::build(&setup.scenario, setup.node_rate_hz(), record)?;
    let plant = setup.driven_plant(PlantVariant::Nominal, src)?;
    let (a, b) = run_lengths(setup, plant.len_periods())?;
    let e = &setup.scenario.evaluate;
    Ok((a + b) * (e.modes.len() * e.plants.len()) as u64)
}

/// Welch segment length for the configured resolution: the power of two at or above
/// `fs / df`, so the bins are at least as fine as asked (0.25 Hz at 2 kHz: 16 384 samples,
/// 0.122 Hz, two bins in the 1 Hz band).
pub fn segment_len(setup: &Setup) -> usize {
    let n = (setup.fs_hz / setup.scenario.evaluate.resolution_hz).ceil() as usize;
    n.next_power_of_two().clamp(16, 1 << 24)
}

/// Finest bin the band-level estimate needs, Hz: a third of the 0.1 Hz tone spacing of the
/// synthesised floors, so every tone is resolved (no beating inside a bin) and a Hann
/// window's +/- 2 bins stay inside the band (tones sit >= 0.05 Hz inside their edges).
pub const BAND_BIN_HZ: f64 = 0.035;

/// Segment length of the band-level estimate: the shortest power of two with bins of at most
/// [`BAND_BIN_HZ`] (65 536 samples at 2 kHz, 0.031 Hz), or all the measured samples' largest
/// power of two when the run is shorter. Band levels sum many bins, so few averages suffice.
pub fn band_segment_len(setup: &Setup, samples: u64) -> usize {
    let want = ((setup.fs_hz / BAND_BIN_HZ).ceil() as u64).next_power_of_two();
    let have = 1u64 << (63 - samples.max(16).leading_zeros());
    want.min(have).clamp(16, 1 << 24) as usize
}

/// One curve: settle, then measure.
pub fn run_curve(
    setup: &Setup,
    job: (usize, Mode, PlantVariant),
    record: Option<RecordInput<'_>>,
    opts: &EvalOptions<'_>,
) -> Result<EvalCurve, Error> {
    run_curve_on(setup, job, &setup.scenario.plant.params_for(job.2), record, opts)
}

/// [`run_curve`] on a plant of parameters `truth` (a drawn plant of `[uncertainty]`); `plant`
/// only labels the curve.
pub fn run_curve_on(
    setup: &Setup,
    (run, mode, plant): (usize, Mode, PlantVariant),
    truth: &PlantParams,
    record: Option<RecordInput<'_>>,
    opts: &EvalOptions<'_>,
) -> Result<EvalCurve, Error> {
    let src = source::build(&setup.scenario, setup.node_rate_hz(), record)?;
    let mut cl = setup.driven_loop_on(mode, truth, src, setup.evaluation_sensors())?;
    let (settle, measure) = run_lengths(setup, cl.rig.plant().len_periods())?;
    let sensors = setup.evaluation_sensors();
    let mut welch = Welch::new(segment_len(setup), setup.fs_hz)
        .map_err(|source| Error::Welch { context: "evaluate.resolution_hz".into(), source })?;
    let mut fine = Welch::new(band_segment_len(setup, measure), setup.fs_hz)
        .map_err(|source| Error::Welch { context: "1/3 octaves".into(), source })?;
    let (mut v2, mut faults, mut done) = (0.0, 0u32, 0u64);
    // The measured codes' [min, max] per accelerometer (base, payload).
    let mut codes = [[i32::MAX, i32::MIN]; 2];
    let mut at_limit = 0u64;
    let limit = setup.scenario.plant.params().voltage_limit_v;
    let slot_s = run as f64 * (settle + measure) as f64 / setup.fs_hz;
    let keep = setup.scenario.logging.decimation;
    let mut batch = Vec::with_capacity(if opts.log.is_some() { LOG_BATCH } else { 0 });
    for k in 0..settle + measure {
        if opts.stop.load(Ordering::Relaxed) {
            break;
        }
        let s = cl.step();
        if let Some(log) = opts.log {
            if keep.keeps(k) {
                let (p, c, x) = log_messages(&s);
                batch.push((sim_time_ns(slot_s + s.t_s), p, c, x));
                if batch.len() == LOG_BATCH {
                    log.samples(&mut batch);
                }
            }
        }
        faults = s.control.faults;
        if k >= settle {
            for (c, a) in codes.iter_mut().zip(&s.adc) {
                *c = [c[0].min(a.0), c[1].max(a.0)];
            }
            let a0 = sensors.accel_mps2(s.adc[0]) as f64;
            let a1 = sensors.accel_mps2(s.adc[1]) as f64;
            welch.push(a0, a1);
            fine.push(a0, a1);
            v2 += s.v_applied * s.v_applied;
            if s.v_applied.abs() >= 0.999 * limit {
                at_limit += 1;
            }
            done += 1;
        }
        if k % 4096 == 4095 {
            opts.progress.fetch_add(4096, Ordering::Relaxed);
        }
    }
    opts.progress.fetch_add((settle + measure) % 4096, Ordering::Relaxed);
    let what = |source| Error::Welch { context: format!("{} on the {} plant", mode, plant.as_str()), source };
    let (w, wf) = (welch.result().map_err(what)?, fine.result().map_err(what)?);
    let mut curve = curve_from(setup, mode, plant, w, wf, v2, faults, done)?;
    curve.saturated_fraction = if done > 0 { at_limit as f64 / done as f64 } else { 0.0 };
    if done > 0 {
        mark_unresolved(&mut curve, codes, sensors.accel.units_per_lsb());
    }
    if let Some(log) = opts.log {
        log.samples(&mut batch);
        let point = EvalPoint {
            mode: mode.as_str(),
            plant: plant.as_str(),
            max_h1: curve.max_h1,
            max_h1_hz: curve.max_h1_hz,
            payload_rms_velocity_mps: curve.payload_rms_velocity_mps,
            floor_rms_velocity_mps: curve.floor_rms_velocity_mps,
            payload_class: curve.payload_class,
            floor_class: curve.floor_class,
        };
        let end = sim_time_ns(slot_s + (settle + measure) as f64 / setup.fs_hz);
        log.write(|w| w.write_json(log.channel, end, &point));
    }
    Ok(curve)
}

#[allow(clippy::too_many_arguments)] // private: the pieces one run accumulated
fn curve_from(
    setup: &Setup,
    mode: Mode,
    plant: PlantVariant,
    w: WelchResult,
    fine: WelchResult,
    v2: f64,
    faults: u32,
    samples: u64,
) -> Result<EvalCurve, Error> {
    let (freq_hz, h1_abs, coherence) = (w.freqs_hz, w.h1_mag, w.coherence);
    let [lo, hi] = setup.scenario.evaluate.h1_band_hz;
    let (mut max_h1, mut max_h1_hz) = (0.0, f64::NAN);
    for (f, h) in freq_hz.iter().zip(&h1_abs) {
        if (lo..=hi).contains(f) && *h > max_h1 {
            (max_h1, max_h1_hz) = (*h, *f);
        }
    }
    let to = |psd: &[f64]| ThirdOctave::from_psd(psd, fine.resolution_hz).map_err(Error::ThirdOctave);
    let (floor, payload) = (to(&fine.sxx)?, to(&fine.syy)?);
    Ok(EvalCurve {
        mode,
        plant,
        max_h1,
        max_h1_hz,
        payload_rms_velocity_mps: payload.total_velocity_rms_mps,
        floor_rms_velocity_mps: floor.total_velocity_rms_mps,
        payload_class: vc::classify(&payload.velocity_rms_mps).map(|c| c.name),
        floor_class: vc::classify(&floor.velocity_rms_mps).map(|c| c.name),
        payload_band_velocity_mps: payload.velocity_rms_mps,
        floor_band_velocity_mps: floor.velocity_rms_mps,
        coil_rms_v: if samples > 0 { (v2 / samples as f64).sqrt() } else { 0.0 },
        faults,
        saturated_fraction: 0.0,
        band_median_h1: band_medians(&freq_hz, &h1_abs),
        unresolved: None,
        oracle_ratio: Vec::new(),
        fixed_ratio: Vec::new(),
        averages: w.averages,
        samples,
        freq_hz,
        h1_abs,
        coherence,
    })
}

/// Where an accelerometer's record spans fewer than [`MIN_CODE_SPAN`] codes: the curve's
/// |H1| figures and that sensor's velocity and class are not measured (NaN / `None`), and
/// `unresolved` says which sensor, its span and what to change.
fn mark_unresolved(curve: &mut EvalCurve, codes: [[i32; 2]; 2], lsb_mps2: f64) {
    let span = |c: [i32; 2]| (c[1] as i64 - c[0] as i64).max(0);
    let Some((name, c)) =
        [("base", codes[0]), ("payload", codes[1])].into_iter().find(|(_, c)| span(*c) < MIN_CODE_SPAN as i64)
    else {
        return;
    };
    let who = if name == "base" { "floor" } else { "payload" };
    curve.unresolved = Some(format!(
        "the {name} accelerometer's record spans {} ADC codes (LSB {} m/s^2), fewer than {MIN_CODE_SPAN}: \
         below its resolution, so no |H1| and no {who} velocity or class; lower \
         sensors.adc_full_scale_mps2 or raise sensors.adc_bits (or evaluate with sensors = \"seismic\")",
        span(c),
        crate::config::num4(lsb_mps2)
    ));
    let nan = |v: &mut Vec<f64>| v.iter_mut().for_each(|x| *x = f64::NAN);
    curve.max_h1 = f64::NAN;
    curve.max_h1_hz = f64::NAN;
    nan(&mut curve.h1_abs);
    nan(&mut curve.band_median_h1);
    if name == "base" {
        nan(&mut curve.floor_band_velocity_mps);
        curve.floor_rms_velocity_mps = f64::NAN;
        curve.floor_class = None;
    } else {
        nan(&mut curve.payload_band_velocity_mps);
        curve.payload_rms_velocity_mps = f64::NAN;
        curve.payload_class = None;
    }
}

/// The sensors' floor as rms velocity per band: white noise of the configured rms over the
/// Nyquist band plus the ADC's quantisation (LSB^2 / 12), both flat one-sided densities
/// `2 sigma^2 / fs`.
pub fn sensor_floor(setup: &Setup) -> Vec<f64> {
    let s = setup.evaluation_sensors();
    let lsb = s.accel.units_per_lsb();
    let var = s.noise_rms_mps2 * s.noise_rms_mps2 + lsb * lsb / 12.0;
    let density = 2.0 * var / setup.fs_hz;
    // A flat PSD on a 0.05 Hz grid up to 100 Hz (above the 80 Hz band's upper edge).
    let df = 0.05;
    let psd = vec![density; 2001];
    ThirdOctave::from_psd(&psd, df).map(|t| t.velocity_rms_mps).unwrap_or_default()
}

/// Run every configured (mode, plant) in parallel.
pub fn evaluate(setup: &Setup, record: Option<RecordInput<'_>>, opts: &EvalOptions<'_>) -> Result<Evaluation, Error> {
    let e = &setup.scenario.evaluate;
    let jobs: Vec<(usize, Mode, PlantVariant)> = e
        .modes
        .iter()
        .flat_map(|&m| e.plants.iter().map(move |&p| (m, p)))
        .enumerate()
        .map(|(i, (m, p))| (i, m, p))
        .collect();
    let curves: Result<Vec<EvalCurve>, Error> =
        jobs.par_iter().map(|&job| run_curve(setup, job, record, opts)).collect();
    let mut curves = curves?;
    // The references: the oracle on every plant (unless the design already is the truth, when
    // `hybrid-fixed` itself is the oracle), and the fixed law's curve where it ran.
    let truth_design = setup.scenario.design.model == DesignModel::Truth;
    let oracle: Vec<EvalCurve> = if truth_design || opts.stop.load(Ordering::Relaxed) {
        Vec::new()
    } else {
        let oracle_setup = setup.with_design(DesignModel::Truth)?;
        // The references are not curves of the log (its slots and results are the curves').
        // Nor of the progress, whose total counts the curves.
        let done = AtomicU64::new(0);
        let unlogged = EvalOptions { log: None, progress: &done, stop: opts.stop };
        let n = jobs.len();
        let o: Result<Vec<EvalCurve>, Error> = e
            .plants
            .par_iter()
            .enumerate()
            .map(|(i, &p)| run_curve(&oracle_setup, (n + i, Mode::HybridFixed, p), record, &unlogged))
            .collect();
        o?
    };
    let reference = |m: Mode, p: PlantVariant, pool: &[EvalCurve]| {
        pool.iter().find(|c| c.mode == m && c.plant == p).map(|c| c.band_median_h1.clone())
    };
    let fixed: Vec<Option<Vec<f64>>> = curves.iter().map(|c| reference(Mode::HybridFixed, c.plant, &curves)).collect();
    for (c, f) in curves.iter_mut().zip(fixed) {
        let o = if truth_design { f.clone() } else { reference(Mode::HybridFixed, c.plant, &oracle) };
        let ratio = |r: &[f64]| c.band_median_h1.iter().zip(r).map(|(a, b)| a / b).collect::<Vec<f64>>();
        c.oracle_ratio = o.map(|r| ratio(&r)).unwrap_or_default();
        c.fixed_ratio = f.map(|r| ratio(&r)).unwrap_or_default();
    }
    let bands = ThirdOctave::from_psd(&[0.0; 2001], 0.05).map_err(Error::ThirdOctave)?;
    let measured = curves.first().map_or(0, |c| c.samples);
    Ok(Evaluation {
        excitation: if record.is_some() { "record" } else { setup.scenario.excitation.kind() }.to_string(),
        fs_hz: setup.fs_hz,
        settle_s: e.settle_s,
        duration_s: measured as f64 / setup.fs_hz,
        band_hz: bands.centre_hz,
        band_label_hz: NOMINAL_HZ.to_vec(),
        sensor_floor_band_velocity_mps: sensor_floor(setup),
        complete: !opts.stop.load(Ordering::Relaxed),
        curves,
        oracle,
    })
}

/// The evaluation as CSV: one row per frequency bin (|H1| and coherence of every curve),
/// then one row per 1/3-octave band (payload velocity of every curve, floor, sensor floor).
/// `v[i]`, NaN where a column is shorter (a table never panics on a short column).
fn at(v: &[f64], i: usize) -> f64 {
    v.get(i).copied().unwrap_or(f64::NAN)
}

/// A first comment line says whether the run completed.
pub fn to_csv(ev: &Evaluation) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "# havis evaluate, base motion {}, complete = {}", ev.excitation, ev.complete);
    let names: Vec<String> = ev.curves.iter().map(|c| format!("{}/{}", c.mode, c.plant.as_str())).collect();
    let _ = write!(s, "freq_hz");
    for n in &names {
        let _ = write!(s, ",h1_abs[{n}],coherence[{n}]");
    }
    s.push('\n');
    if let Some(first) = ev.curves.first() {
        for (k, f) in first.freq_hz.iter().enumerate() {
            let _ = write!(s, "{f}");
            for c in &ev.curves {
                let _ = write!(s, ",{},{}", at(&c.h1_abs, k), at(&c.coherence, k));
            }
            s.push('\n');
        }
    }
    let _ = write!(s, "\nband_hz,band_label_hz,sensor_floor_velocity_mps");
    for n in &names {
        let _ = write!(s, ",payload_velocity_mps[{n}],floor_velocity_mps[{n}]");
    }
    s.push('\n');
    for (b, f) in ev.band_hz.iter().enumerate() {
        let _ = write!(s, "{f},{},{}", at(&ev.band_label_hz, b), at(&ev.sensor_floor_band_velocity_mps, b));
        for c in &ev.curves {
            let _ = write!(s, ",{},{}", at(&c.payload_band_velocity_mps, b), at(&c.floor_band_velocity_mps, b));
        }
        s.push('\n');
    }
    s
}
