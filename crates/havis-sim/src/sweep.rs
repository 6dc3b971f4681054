//! The stepped-sine sweep of the reference experiment (paper section 6, docs/reference-experiment.md).
//!
//! # Design
//! A sweep is one run per (mode, plant variant) of the scenario:
//! - **continuous** (the paper's experiment): one closed loop per run; at each frequency it
//!   settles for `settle_s`, then measures over a window of whole periods; the next
//!   frequency starts at an upper turning point of the base
//!   ([`havis_core::sim::ClosedLoop::step_excitation`]), so the network learns on from step
//!   to step. Runs go in parallel (rayon).
//! - **independent**: every (run, frequency) from rest: settle, measure. Every point in
//!   parallel.
//!
//! Measurement: the lock-in (single-bin DFT) of the true `x1` and `x0` over the smallest
//! window of whole periods at least `window_s` long; `|T| = |X1| / |X0|`.
//!
//! Every curve carries `stable`, the digital-loop verdict ([`run_verdict`]) of its mode's
//! linear law on its plant, computed before any simulation: a verdict that cannot be
//! computed stops the sweep before it starts.
//!
//! Logging: workers send each finished point (its decimated samples and result) to the
//! calling thread, which writes them in (run, point) order so that log time only increases
//! through the file; run `r` occupies the time slot `[r S, (r+1) S)` with
//! `S = points * (settle + window + 2 / f_start)` (an upper bound of a run's length). After
//! each point the log is flushed (a complete chunk survives a crash). Cancellation (Ctrl-C)
//! is checked before every point; a cancelled sweep returns what it finished.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

use havis_core::analysis::abs;
use havis_core::analysis::digital::{DigitalLoop, LoopPlant};
use havis_core::analysis::lockin::LockIn;
use havis_core::analysis::Stability;
use havis_core::controller::gains::Gains;
use havis_core::plant::Plant;
use havis_core::sim::Sample;
use rayon::prelude::*;

use crate::config::{Mode, PlantModel, PlantVariant, SweepForm};
use crate::lockin::window_len;
use crate::mcap_log::{sim_time_ns, ControllerSample, ExcitationSample, LogWriter, PlantSample, SweepPoint};
use crate::output::{SweepCurve, SweepResult};
use crate::setup::{AnyLoop, Setup};
use crate::Error;

/// One logged sample: local time and the three per-sample messages.
pub type LoggedSample = (f64, PlantSample, ControllerSample, ExcitationSample);

/// Convert a simulation sample to the log's messages.
pub fn log_messages(s: &Sample) -> (PlantSample, ControllerSample, ExcitationSample) {
    let p = &s.plant;
    (
        PlantSample { x0: p.x0, x0_dot: p.x0_dot, x0_ddot: p.x0_ddot, x1: p.x1, x1_dot: p.x1_dot, x1_ddot: p.x1_ddot },
        ControllerSample {
            v_l: s.control.v_l as f64,
            v_n: s.control.v_n as f64,
            v: s.control.v as f64,
            health: s.control.faults,
        },
        ExcitationSample { kind: s.base_kind, freq_hz: s.excitation_freq_hz, amplitude_m: s.excitation_amplitude_m },
    )
}

/// What a sweep produced.
#[derive(Clone, Debug)]
pub struct SweepOutcome {
    /// |T| per (mode, plant); NaN where a point was not reached.
    pub result: SweepResult,
    /// `false` when cancelled before the end.
    pub completed: bool,
    /// Points finished.
    pub points_done: usize,
    /// Points in the sweep.
    pub points_total: usize,
    /// Closed-loop steps simulated.
    pub steps: u64,
}

/// Options of a sweep run.
pub struct SweepOptions<'a> {
    /// Set to stop after the points in progress.
    pub cancel: &'a AtomicBool,
    /// Called on the calling thread after every finished point with (done, total).
    pub progress: &'a mut dyn FnMut(usize, usize),
}

struct PointMsg {
    run: usize,
    point: usize,
    t_end_s: f64,
    transmissibility: f64,
    steps: u64,
    samples: Vec<LoggedSample>,
}

/// Sample logger of one run: keeps every `decimation`-th sample, with local time.
struct Collector {
    keep: bool,
    decimation: crate::config::Decimation,
    index: u64,
    out: Vec<LoggedSample>,
}

impl Collector {
    fn push(&mut self, s: &Sample) {
        if self.keep && self.decimation.keeps(self.index) {
            let (p, c, e) = log_messages(s);
            self.out.push((s.t_s, p, c, e));
        }
        self.index += 1;
    }
}

/// The linear law a mode runs: none for `uncontrolled`, the linear gains, the skyhook's
/// `Kv`/`Ka`, the feedforward's gains (mass feedback + the model's base gains), the mass
/// feedback beside the fxlms FIR, the paper's hybrid's linear law, or the default hybrid's
/// (the feedforward's gains). For the adaptive modes this is
/// the loop without its adaptive part (the FIR and the network start at zero output).
pub fn mode_gains(setup: &Setup, mode: Mode) -> Gains {
    match mode {
        Mode::Uncontrolled => Gains::ZERO,
        Mode::Linear => setup.linear_gains,
        Mode::Skyhook => setup.skyhook.gains(),
        Mode::Feedforward => setup.feedforward_gains,
        Mode::Fxlms => setup.fxlms_gains,
        Mode::HybridPaper => setup.hybrid_gains,
        Mode::Hybrid | Mode::HybridFixed => setup.feedforward_gains,
    }
}

/// The digital-loop verdict of a run: [`mode_gains`] on the plant variant, the rig when the
/// scenario simulates the rig and the 1-DOF model otherwise (the rule of
/// `Setup::instability_warnings`), through the conditioning the controller runs with.
pub fn run_verdict(setup: &Setup, mode: Mode, variant: PlantVariant) -> Result<Stability, Error> {
    let p = setup.scenario.plant.params_for(variant);
    let plant = match setup.scenario.plant.model {
        PlantModel::Rig => LoopPlant::Rig(p, setup.scenario.plant.base),
        _ => LoopPlant::OneDof(p),
    };
    let what = || format!("stability of the {} loop on the {} plant", mode.as_str(), variant.as_str());
    let l =
        DigitalLoop::new(&plant, &setup.coeffs, &mode_gains(setup, mode)).map_err(|e| Error::analysis(what())(e))?;
    l.verdict().map_err(|e| Error::analysis(what())(e))
}

/// Samples simulated between two looks at the stop flag inside a settling or a window:
/// 4096, 2 s of simulated time at 2 kHz and a few ms of wall time at the loop's speed
/// (0.3-3 M steps/s), so a stop is honoured within milliseconds whatever `settle_s` is.
pub const STOP_CHECK_SAMPLES: u64 = 4096;

/// `cl.run(n, sink)` in blocks of [`STOP_CHECK_SAMPLES`]; `false` if `cancel` was set
/// before all `n` samples ran.
pub fn run_until(cl: &mut AnyLoop, n: u64, cancel: &AtomicBool, mut sink: impl FnMut(&Sample)) -> bool {
    let mut left = n;
    while left > 0 {
        if cancel.load(Ordering::Relaxed) {
            return false;
        }
        let k = left.min(STOP_CHECK_SAMPLES);
        cl.run(k, &mut sink);
        left -= k;
    }
    true
}

/// Settle, then lock in over whole periods: `(|T|, steps)`; `None` if cancelled.
fn measure(
    setup: &Setup,
    cl: &mut AnyLoop,
    f_hz: f64,
    col: &mut Collector,
    cancel: &AtomicBool,
) -> Result<Option<(f64, u64)>, Error> {
    let settle = setup.samples(setup.scenario.sweep.settle_s);
    if !run_until(cl, settle, cancel, |s| col.push(s)) {
        return Ok(None);
    }
    let n = window_len(setup.samples(setup.scenario.sweep.window_s) as usize, f_hz, setup.fs_hz)
        .map_err(|source| Error::LockIn { freq_hz: f_hz, source })?;
    let (mut l0, mut l1) = (LockIn::new(f_hz, setup.fs_hz), LockIn::new(f_hz, setup.fs_hz));
    let whole = run_until(cl, n as u64, cancel, |s| {
        col.push(s);
        l0.push(s.plant.x0);
        l1.push(s.plant.x1);
    });
    Ok(whole.then(|| (abs(l1.amplitude()) / abs(l0.amplitude()), settle + n as u64)))
}

/// Run the sweep of `setup`'s scenario, logging to `log` if given.
pub fn run_sweep<W: std::io::Write + std::io::Seek>(
    setup: &Setup,
    opts: SweepOptions<'_>,
    mut log: Option<&mut LogWriter<W>>,
) -> Result<SweepOutcome, Error> {
    let sw = &setup.scenario.sweep;
    let freqs = sw.frequencies_hz();
    let runs: Vec<(Mode, PlantVariant)> =
        sw.modes.iter().flat_map(|&m| sw.plants.iter().map(move |&p| (m, p))).collect();
    let total = runs.len() * freqs.len();
    let stable: Vec<bool> =
        runs.iter().map(|&(m, v)| run_verdict(setup, m, v).map(|st| st.stable)).collect::<Result<_, _>>()?;
    let keep = log.is_some();
    let decimation = setup.scenario.logging.decimation;
    let point_s = sw.settle_s + sw.window_s;
    let slot_s = freqs.len() as f64 * (point_s + 2.0 / sw.start_hz.max(1e-3));
    let cancel = opts.cancel;
    let (tx, rx) = mpsc::channel::<Result<PointMsg, Error>>();

    let mut t = vec![vec![f64::NAN; freqs.len()]; runs.len()];
    let mut done = 0usize;
    let mut steps_total = 0u64;
    let mut first_error: Option<Error> = None;
    std::thread::scope(|scope| {
        let freqs = &freqs;
        let runs = &runs;
        scope.spawn(move || match sw.form {
            SweepForm::Continuous => runs.par_iter().enumerate().for_each_with(tx, |tx, (r, &(mode, variant))| {
                let res = (|| -> Result<(), Error> {
                    let mut cl = setup.closed_loop(mode, variant, setup.excitation(freqs[0]))?;
                    let mut col = Collector { keep, decimation, index: 0, out: Vec::new() };
                    for (i, &f) in freqs.iter().enumerate() {
                        if cancel.load(Ordering::Relaxed) {
                            return Ok(());
                        }
                        let mut steps = 0;
                        if i > 0 {
                            steps += cl.step_excitation(setup.excitation(f), |s| col.push(s));
                        }
                        let Some((tr, n)) = measure(setup, &mut cl, f, &mut col, cancel)? else {
                            return Ok(());
                        };
                        steps += n;
                        let samples = std::mem::take(&mut col.out);
                        let t_end_s = cl.rig.plant().time_s();
                        let msg = PointMsg { run: r, point: i, t_end_s, transmissibility: tr, steps, samples };
                        if tx.send(Ok(msg)).is_err() {
                            return Ok(());
                        }
                    }
                    Ok(())
                })();
                if let Err(e) = res {
                    let _ = tx.send(Err(e));
                }
            }),
            SweepForm::Independent => {
                let jobs: Vec<(usize, usize)> =
                    (0..runs.len()).flat_map(|r| (0..freqs.len()).map(move |i| (r, i))).collect();
                jobs.par_iter().for_each_with(tx, |tx, &(r, i)| {
                    if cancel.load(Ordering::Relaxed) {
                        return;
                    }
                    let (mode, variant) = runs[r];
                    let f = freqs[i];
                    let res = (|| -> Result<Option<PointMsg>, Error> {
                        let mut cl = setup.closed_loop(mode, variant, setup.excitation(f))?;
                        let mut col = Collector { keep, decimation, index: 0, out: Vec::new() };
                        let Some((tr, steps)) = measure(setup, &mut cl, f, &mut col, cancel)? else {
                            return Ok(None);
                        };
                        let t_end_s = cl.rig.plant().time_s();
                        Ok(Some(PointMsg { run: r, point: i, t_end_s, transmissibility: tr, steps, samples: col.out }))
                    })();
                    if let Some(res) = res.transpose() {
                        let _ = tx.send(res);
                    }
                });
            }
        });

        // Write in (run, point) order as points arrive.
        let mut pending: BTreeMap<(usize, usize), PointMsg> = BTreeMap::new();
        let mut next = (0usize, 0usize);
        for msg in rx {
            let msg = match msg {
                Ok(m) => m,
                Err(e) => {
                    first_error.get_or_insert(e);
                    cancel.store(true, Ordering::Relaxed);
                    continue;
                }
            };
            t[msg.run][msg.point] = msg.transmissibility;
            steps_total += msg.steps;
            done += 1;
            (opts.progress)(done, total);
            pending.insert((msg.run, msg.point), msg);
            while let Some(m) = pending.remove(&next) {
                if let Some(w) = log.as_deref_mut() {
                    if let Err(e) = write_point(w, setup, runs[m.run], &m, slot_s, point_s, freqs[m.point]) {
                        first_error.get_or_insert(e);
                        cancel.store(true, Ordering::Relaxed);
                    }
                }
                next = if next.1 + 1 < freqs.len() { (next.0, next.1 + 1) } else { (next.0 + 1, 0) };
            }
        }
        // Cancelled: log what arrived out of order too (still in increasing time).
        for m in pending.into_values() {
            if let Some(w) = log.as_deref_mut() {
                let _ = write_point(w, setup, runs[m.run], &m, slot_s, point_s, freqs[m.point]);
            }
        }
    });
    if let Some(e) = first_error {
        return Err(e);
    }
    let curves = runs
        .iter()
        .zip(t)
        .zip(stable)
        .map(|((&(m, p), tr), stable)| SweepCurve {
            mode: m.as_str().into(),
            plant: p.as_str().into(),
            transmissibility: tr,
            stable,
        })
        .collect();
    Ok(SweepOutcome {
        result: SweepResult { freq_hz: freqs, curves },
        completed: done == total,
        points_done: done,
        points_total: total,
        steps: steps_total,
    })
}

fn write_point<W: std::io::Write + std::io::Seek>(
    w: &mut LogWriter<W>,
    setup: &Setup,
    (mode, variant): (Mode, PlantVariant),
    m: &PointMsg,
    slot_s: f64,
    point_s: f64,
    f_hz: f64,
) -> Result<(), Error> {
    let offset = m.run as f64 * slot_s
        + match setup.scenario.sweep.form {
            SweepForm::Continuous => 0.0,
            SweepForm::Independent => m.point as f64 * point_s,
        };
    let e = |source| Error::Log { path: None, source };
    for (t, p, c, x) in &m.samples {
        let ns = sim_time_ns(offset + t);
        w.write_plant(ns, p).map_err(e)?;
        w.write_controller(ns, c).map_err(e)?;
        w.write_excitation(ns, x).map_err(e)?;
    }
    let point = SweepPoint {
        mode: mode.as_str().into(),
        plant: variant.as_str().into(),
        freq_hz: f_hz,
        transmissibility: m.transmissibility,
    };
    w.write_sweep_point(sim_time_ns(offset + m.t_end_s), &point).map_err(e)?;
    w.flush().map_err(e)
}
