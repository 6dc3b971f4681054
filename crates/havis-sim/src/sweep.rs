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
//! References ([`sweep_runs`]): with `[sweep] oracle` (the default) the oracle,
//! `hybrid-fixed` designed on the simulated plant (`[design] model = "truth"`,
//! [`Setup::with_design`]), runs on every plant as one more run of the same kind, after the
//! curves; when the design model already is the truth and `hybrid-fixed` is swept, that
//! curve is the oracle and nothing more runs. Every curve gets |T| / |T_oracle| per
//! frequency and its summary ([`ratio_to`]: the max and where, the ratio of the band
//! medians over `havis evaluate`'s bands), and the same against `hybrid-fixed` on the design
//! model where that curve was swept. The oracle's points count in the progress
//! ([`points_total`]) but are not logged: the log's runs and slots are the curves', and
//! [`SweepOutcome`] counts them apart. An oracle that cannot be designed or built (gains
//! that leave the model's loop unsolvable) is left out with a note, not an error.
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
use havis_core::analysis::lockin::LockIn;
use havis_core::analysis::Stability;
use havis_core::plant::Plant;
use havis_core::sim::Sample;
use rayon::prelude::*;

use crate::config::{DesignModel, Mode, PlantVariant, Scenario, SweepForm};
use crate::evaluate::band_medians;
use crate::lockin::window_len;
use crate::mcap_log::{sim_time_ns, ControllerSample, ExcitationSample, LogWriter, PlantSample, SweepPoint};
use crate::output::{RatioSummary, SweepCurve, SweepResult};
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
    /// Points of the curves finished.
    pub points_done: usize,
    /// Points of the curves.
    pub points_total: usize,
    /// Closed-loop steps the curves simulated (what the log's samples come from).
    pub steps: u64,
    /// Points of the oracle finished.
    pub oracle_points_done: usize,
    /// Points of the oracle (0 when it does not run).
    pub oracle_points_total: usize,
    /// Closed-loop steps the oracle simulated.
    pub oracle_steps: u64,
}

/// Options of a sweep run.
pub struct SweepOptions<'a> {
    /// Set to stop after the points in progress.
    pub cancel: &'a AtomicBool,
    /// Called on the calling thread after every finished point with (done, total), the
    /// oracle's points included.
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

/// The digital-loop verdict of a run: the mode's fixed law on the plant variant
/// ([`Setup::fixed_law_loop`]: the rig when the scenario simulates the rig and the 1-DOF model
/// otherwise, through the conditioning the controller runs with). The gains are those of the
/// controller that runs there: designed on the `[design]` model ([`Setup::design_for`] the
/// variant's plant).
pub fn run_verdict(setup: &Setup, mode: Mode, variant: PlantVariant) -> Result<Stability, Error> {
    let p = setup.scenario.plant.params_for(variant);
    let design = setup.design_for(&p)?;
    let what = format!("stability of the {} loop on the {} plant", mode.as_str(), variant.as_str());
    setup.fixed_law_loop(&design, mode, p).and_then(|l| l.verdict()).map_err(Error::analysis(what))
}

/// One run of a sweep: a (mode, plant) curve, or the oracle on a plant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SweepRun {
    /// Controller mode (`hybrid-fixed` for the oracle).
    pub mode: Mode,
    /// Plant variant.
    pub plant: PlantVariant,
    /// The oracle's run: designed on the simulated plant, not a curve of the log.
    pub oracle: bool,
}

/// The runs of `setup`'s sweep: every (mode, plant) of `[sweep]` in that order, then, when
/// `[sweep] oracle`, the oracle on every plant, unless the design model is already the truth
/// and `hybrid-fixed` is swept (that curve is then the oracle).
pub fn sweep_runs(setup: &Setup) -> Vec<SweepRun> {
    let sw = &setup.scenario.sweep;
    let mut runs: Vec<SweepRun> = sw
        .modes
        .iter()
        .flat_map(|&mode| sw.plants.iter().map(move |&plant| SweepRun { mode, plant, oracle: false }))
        .collect();
    if oracle_runs(&setup.scenario) {
        runs.extend(sw.plants.iter().map(|&plant| SweepRun { mode: Mode::HybridFixed, plant, oracle: true }));
    }
    runs
}

/// Whether the oracle runs as a run of its own (on every plant of the sweep, on every drawn
/// plant of `havis robustness`): with `[sweep] oracle`, unless the design model already is the
/// truth and `hybrid-fixed` is among the modes (that mode's run is then the oracle,
/// [`own_oracle_mode`]).
pub fn oracle_runs(scenario: &Scenario) -> bool {
    scenario.sweep.oracle && own_oracle_mode(scenario).is_none()
}

/// The index in `[sweep] modes` of the mode whose run is the oracle (`[sweep] oracle`, the
/// design model the truth, `hybrid-fixed` swept), if any.
pub fn own_oracle_mode(scenario: &Scenario) -> Option<usize> {
    (scenario.sweep.oracle && scenario.design.model == DesignModel::Truth)
        .then(|| scenario.sweep.modes.iter().position(|&m| m == Mode::HybridFixed))
        .flatten()
}

/// Points a sweep runs: [`sweep_runs`] x frequencies (the oracle's included: the progress
/// total, unless an oracle cannot be built, which [`run_sweep`] then leaves out).
pub fn points_total(setup: &Setup) -> usize {
    sweep_runs(setup).len() * setup.scenario.sweep.point_count()
}

/// A curve over a reference curve on the same plant: the ratio per frequency and its
/// summary (max and where; the ratio of the band medians over
/// [`crate::evaluate::RATIO_BANDS_HZ`]).
pub fn ratio_to(freq_hz: &[f64], t: &[f64], reference: &[f64]) -> (Vec<f64>, RatioSummary) {
    let ratio: Vec<f64> = t.iter().zip(reference).map(|(a, b)| a / b).collect();
    let (mut max, mut max_hz) = (f64::NAN, f64::NAN);
    for (r, f) in ratio.iter().zip(freq_hz) {
        // The first largest: NaN points skipped, `max` NaN until the first number.
        if !r.is_nan() && (max.is_nan() || *r > max) {
            (max, max_hz) = (*r, *f);
        }
    }
    let (a, b) = (band_medians(freq_hz, t), band_medians(freq_hz, reference));
    let band_ratio = a.iter().zip(&b).map(|(x, y)| x / y).collect();
    (ratio, RatioSummary { max, max_hz, band_ratio })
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

/// Settle, then lock in over whole periods: `(|T|, steps)`; `None` if cancelled. Every
/// sample goes to `sink` (the log's collector, a robustness check). Shared by the sweep and
/// `havis robustness`.
///
/// `|T|` is the ratio of the true base and payload *accelerations* at the frequency, as an
/// accelerometer pair at a bench measures it. For a steady tone it is the displacement ratio,
/// but the payload carries a slow drift below the band after a start or a frequency step
/// (the conditioner's high-passed integrators settle with their corner, and the compensated
/// law's leaky integral with its own), and a rectangular window passes a slow component
/// about `1 / (2 pi f T)` times its change over the window. Displacement sees that drift
/// `(f / f_drift)^2` larger than acceleration does: locked in on displacements, the reference
/// sweep read the fixed law 10-100x above its steady-state value at 10-50 Hz (0.057 against
/// 6e-4 at 39.5 Hz, every point from rest, noise off; the velocity, between the two, still
/// read it 2x high at 4.5 Hz). The sampled acceleration carries the held voltage's images,
/// which the sampled displacement shows `(f / fs)^2` less: the closed form the sweep is
/// checked against is [`havis_core::analysis::digital::DigitalLoop::acceleration_transmissibility`]
/// (`tests/tests/sweep_vs_analysis.rs`, where the continuous and the independent sweeps of the
/// fixed laws are also checked to agree).
pub(crate) fn measure(
    setup: &Setup,
    cl: &mut AnyLoop,
    f_hz: f64,
    mut sink: impl FnMut(&Sample),
    cancel: &AtomicBool,
) -> Result<Option<(f64, u64)>, Error> {
    let sw = &setup.scenario.sweep;
    let settle = setup.samples(sw.settle_s);
    if !run_until(cl, settle, cancel, &mut sink) {
        return Ok(None);
    }
    let n = window_len(setup.samples(sw.window_s) as usize, f_hz, setup.fs_hz)
        .map_err(|source| Error::LockIn { freq_hz: f_hz, source })?;
    let (mut l0, mut l1) = (LockIn::new(f_hz, setup.fs_hz), LockIn::new(f_hz, setup.fs_hz));
    let whole = run_until(cl, n as u64, cancel, |s| {
        sink(s);
        l0.push(s.plant.x0_ddot);
        l1.push(s.plant.x1_ddot);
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
    let mut runs = sweep_runs(setup);
    // The oracle's runs follow the curves' and are designed on the simulated plant. A
    // reference, not a curve: one that cannot be designed or built is left out with a note
    // (a scenario whose own gains make the model's loop unsolvable still sweeps its curves).
    let curves_n = runs.iter().filter(|r| !r.oracle).count();
    let mut oracle_notes = Vec::new();
    let oracle_setup = match runs.len() > curves_n {
        false => None,
        true => match setup.with_design(DesignModel::Truth) {
            Ok(o) => Some(o),
            Err(e) => {
                oracle_notes.push(format!("the oracle cannot be designed: {}", crate::error::chain(&e)));
                None
            }
        },
    };
    runs.retain(|r| {
        let Some(o) = oracle_setup.as_ref().filter(|_| r.oracle) else { return !r.oracle };
        let built =
            o.closed_loop(r.mode, r.plant, setup.excitation(freqs[0])).and_then(|_| run_verdict(o, r.mode, r.plant));
        if let Err(e) = &built {
            oracle_notes.push(format!("no oracle on the {} plant: {}", r.plant.as_str(), crate::error::chain(e)));
        }
        built.is_ok()
    });
    let setup_of = |r: &SweepRun| if r.oracle { oracle_setup.as_ref().unwrap_or(setup) } else { setup };
    let total = runs.len() * freqs.len();
    let stable: Vec<bool> =
        runs.iter().map(|r| run_verdict(setup_of(r), r.mode, r.plant).map(|st| st.stable)).collect::<Result<_, _>>()?;
    let keep = log.is_some();
    let decimation = setup.scenario.logging.decimation;
    let point_s = sw.settle_s + sw.window_s;
    let slot_s = freqs.len() as f64 * (point_s + 2.0 / sw.start_hz.max(1e-3));
    let cancel = opts.cancel;
    let (tx, rx) = mpsc::channel::<Result<PointMsg, Error>>();

    let mut t = vec![vec![f64::NAN; freqs.len()]; runs.len()];
    let mut done = 0usize;
    let mut steps_total = 0u64;
    let (mut oracle_done, mut oracle_steps) = (0usize, 0u64);
    let mut first_error: Option<Error> = None;
    std::thread::scope(|scope| {
        let freqs = &freqs;
        let runs = &runs;
        let setup_of = &setup_of;
        scope.spawn(move || match sw.form {
            SweepForm::Continuous => runs.par_iter().enumerate().for_each_with(tx, |tx, (r, run)| {
                let res = (|| -> Result<(), Error> {
                    let mut cl = setup_of(run).closed_loop(run.mode, run.plant, setup.excitation(freqs[0]))?;
                    let mut col = Collector { keep, decimation, index: 0, out: Vec::new() };
                    for (i, &f) in freqs.iter().enumerate() {
                        if cancel.load(Ordering::Relaxed) {
                            return Ok(());
                        }
                        let mut steps = 0;
                        if i > 0 {
                            steps += cl.step_excitation(setup.excitation(f), |s| col.push(s));
                        }
                        let Some((tr, n)) = measure(setup, &mut cl, f, |s| col.push(s), cancel)? else {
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
                    let run = &runs[r];
                    let f = freqs[i];
                    let res = (|| -> Result<Option<PointMsg>, Error> {
                        let mut cl = setup_of(run).closed_loop(run.mode, run.plant, setup.excitation(f))?;
                        let mut col = Collector { keep, decimation, index: 0, out: Vec::new() };
                        let Some((tr, steps)) = measure(setup, &mut cl, f, |s| col.push(s), cancel)? else {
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
            if runs[msg.run].oracle {
                (oracle_done, oracle_steps) = (oracle_done + 1, oracle_steps + msg.steps);
            } else {
                (done, steps_total) = (done + 1, steps_total + msg.steps);
            }
            (opts.progress)(done + oracle_done, total);
            pending.insert((msg.run, msg.point), msg);
            while let Some(m) = pending.remove(&next) {
                // The oracle is not a curve of the log (its runs come last: nothing waits on them).
                if let Some(w) = log.as_deref_mut().filter(|_| !runs[m.run].oracle) {
                    if let Err(e) = write_point(w, setup, &runs[m.run], &m, slot_s, point_s, freqs[m.point]) {
                        first_error.get_or_insert(e);
                        cancel.store(true, Ordering::Relaxed);
                    }
                }
                next = if next.1 + 1 < freqs.len() { (next.0, next.1 + 1) } else { (next.0 + 1, 0) };
            }
        }
        // Cancelled: log what arrived out of order too (still in increasing time).
        for m in pending.into_values() {
            if let Some(w) = log.as_deref_mut().filter(|_| !runs[m.run].oracle) {
                let _ = write_point(w, setup, &runs[m.run], &m, slot_s, point_s, freqs[m.point]);
            }
        }
    });
    if let Some(e) = first_error {
        return Err(e);
    }
    let all: Vec<SweepCurve> = runs
        .iter()
        .zip(t)
        .zip(stable)
        .map(|((r, tr), stable)| SweepCurve {
            mode: r.mode.as_str().into(),
            plant: r.plant.as_str().into(),
            transmissibility: tr,
            stable,
            ..Default::default()
        })
        .collect();
    let (mut curves, oracle) = (all[..curves_n].to_vec(), all[curves_n..].to_vec());
    // The references: the oracle's curve on the plant (hybrid-fixed's own when the design is
    // the truth), and the fixed law's where it was swept.
    let truth_design = setup.scenario.design.model == DesignModel::Truth;
    let swept = curves.clone();
    let fixed_on = |plant: &str| {
        swept.iter().find(|c| c.mode == Mode::HybridFixed.as_str() && c.plant == plant).map(|c| &c.transmissibility)
    };
    for c in curves.iter_mut() {
        let own = oracle.iter().find(|o| o.plant == c.plant).map(|o| &o.transmissibility);
        let o = if truth_design && sw.oracle { own.or_else(|| fixed_on(&c.plant)) } else { own };
        if let Some(o) = o {
            let (r, s) = ratio_to(&freqs, &c.transmissibility, o);
            (c.oracle_ratio, c.oracle_summary) = (r, Some(s));
        }
        if let Some(f) = fixed_on(&c.plant) {
            let (r, s) = ratio_to(&freqs, &c.transmissibility, f);
            (c.fixed_ratio, c.fixed_summary) = (r, Some(s));
        }
    }
    let curve_points = curves_n * freqs.len();
    Ok(SweepOutcome {
        result: SweepResult { freq_hz: freqs, curves, oracle, oracle_notes },
        completed: done + oracle_done == total,
        points_done: done,
        points_total: curve_points,
        steps: steps_total,
        oracle_points_done: oracle_done,
        oracle_points_total: total - curve_points,
        oracle_steps,
    })
}

fn write_point<W: std::io::Write + std::io::Seek>(
    w: &mut LogWriter<W>,
    setup: &Setup,
    run: &SweepRun,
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
        mode: run.mode.as_str().into(),
        plant: run.plant.as_str().into(),
        freq_hz: f_hz,
        transmissibility: m.transmissibility,
    };
    w.write_sweep_point(sim_time_ns(offset + m.t_end_s), &point).map_err(e)?;
    w.flush().map_err(e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Scenario;
    use crate::mcap_log::{read_log, TOPIC_SWEEP};
    use crate::output::RunStatus;
    use std::io::Cursor;

    /// 21 points 2-42 Hz (every ratio band holds at least one) with the reference settling
    /// and window (a shorter settling leaves transients in the oracle's small |T|, which the
    /// ratio divides by): 147 s simulated a run, 0.5 s of wall time for the six runs.
    const SMALL: &str = r#"
[sweep]
start_hz = 2.0
stop_hz = 42.0
step_hz = 2.0
settle_s = 5.0
window_s = 2.0
modes = ["hybrid", "hybrid-fixed"]
plants = ["nominal", "drifted"]
[logging]
decimation = 50
"#;

    fn sweep(extra: &str) -> (SweepOutcome, Vec<u8>) {
        let scn = Scenario::from_toml(&format!("{SMALL}{extra}"), Some("t.toml")).unwrap();
        let setup = Setup::new(&scn).unwrap();
        let cancel = AtomicBool::new(false);
        let mut progress = |_: usize, _: usize| {};
        let mut log = LogWriter::new(Cursor::new(Vec::new()), "", scn.logging.decimation).unwrap();
        let o = run_sweep(&setup, SweepOptions { cancel: &cancel, progress: &mut progress }, Some(&mut log)).unwrap();
        (o, log.finish_run(&RunStatus::complete()).unwrap().into_inner())
    }

    fn t(r: &SweepResult, mode: &str, plant: &str) -> Vec<f64> {
        r.curve(mode, plant).unwrap().transmissibility.clone()
    }

    #[test]
    fn every_curve_carries_its_ratio_to_the_oracle_which_is_not_logged() {
        let (o, log) = sweep("");
        let r = &o.result;
        assert!(o.completed);
        // Four curves and the oracle on two plants, 21 points each, counted apart.
        assert_eq!((o.points_done, o.points_total, o.oracle_points_done, o.oracle_points_total), (84, 84, 42, 42));
        assert!(o.oracle_steps > 0 && o.result.oracle_notes.is_empty());
        let names: Vec<String> = r.oracle.iter().map(|c| c.name()).collect();
        assert_eq!(names, ["hybrid-fixed_nominal", "hybrid-fixed_drifted"]);
        assert!(r.oracle.iter().all(|c| c.stable && c.oracle_ratio.is_empty()));
        // On the nominal plant the nominal design is the truth: the oracle is hybrid-fixed
        // run twice, from the same seeds, bit for bit.
        let fixed_nominal = r.curve("hybrid-fixed", "nominal").unwrap();
        assert_eq!(r.oracle[0].transmissibility, fixed_nominal.transmissibility);
        assert!(fixed_nominal.oracle_ratio.iter().all(|&x| x == 1.0), "{:?}", fixed_nominal.oracle_ratio);
        let s = fixed_nominal.oracle_summary.as_ref().unwrap();
        assert_eq!((s.max, s.band_ratio.clone()), (1.0, vec![1.0; 4]));
        // The fixed law against itself: 1 at every point, on both plants.
        for p in ["nominal", "drifted"] {
            assert!(r.curve("hybrid-fixed", p).unwrap().fixed_ratio.iter().all(|&x| x == 1.0));
        }
        // The ratio is the quotient of the two curves, and its summary the max of it.
        for c in &r.curves {
            let oracle = &r.oracle.iter().find(|o| o.plant == c.plant).unwrap().transmissibility;
            for ((x, a), b) in c.oracle_ratio.iter().zip(&c.transmissibility).zip(oracle) {
                assert_eq!(*x, a / b);
            }
            let s = c.oracle_summary.as_ref().unwrap();
            let i = r.freq_hz.iter().position(|&f| f == s.max_hz).unwrap();
            assert_eq!(s.max, c.oracle_ratio[i]);
            assert!(c.oracle_ratio.iter().all(|&x| x <= s.max), "{}", c.name());
        }
        // On the drifted plant the law designed on the nominal model is far from the one
        // designed on the plant (asserted > 10x somewhere, > 3x in the two lower bands; 17 /
        // 283 / 92 / 18 on the reference grid). The adaptive hybrid re-designs its law from its
        // estimate and comes near the oracle: band ratios 0.89 / 1.70 / 1.00 / 1.09 on the
        // drifted plant here (max 1.77 at 8 Hz, 21 s into the run: this grid's 2 Hz steps
        // give it less time per band than the reference's), 1.02 / 1.08 / 1.00 / 1.38 on the
        // reference grid. Asserted < 2, the issue's goal; a learner that does not converge
        // stays at the fixed law's 17-283x.
        let drifted = r.curve("hybrid-fixed", "drifted").unwrap().oracle_summary.clone().unwrap();
        assert!(drifted.max > 10.0, "{drifted:?}");
        assert!(drifted.band_ratio[..2].iter().all(|&b| b > 3.0), "{drifted:?}");
        for p in ["nominal", "drifted"] {
            let h = r.curve("hybrid", p).unwrap().oracle_summary.clone().unwrap();
            assert!(h.band_ratio.iter().all(|&b| b < 2.0), "hybrid on the {p} plant: {h:?}");
        }
        // The log holds the curves' points only (the oracle is a reference, not a curve).
        let data = read_log(&log).unwrap();
        assert_eq!(data.count(TOPIC_SWEEP), 4 * 21);
    }

    #[test]
    fn the_oracle_is_hybrid_fixed_designed_on_the_truth() {
        let (nominal_design, _) = sweep("");
        let (truth, _) = sweep("[design]\nmodel = \"truth\"\n");
        let (n, tr) = (&nominal_design.result, &truth.result);
        // Designed on the truth, hybrid-fixed is the oracle: nothing more runs.
        assert!(tr.oracle.is_empty());
        assert_eq!((truth.points_total, truth.oracle_points_total), (84, 0));
        for (o, p) in n.oracle.iter().zip(["nominal", "drifted"]) {
            assert_eq!(o.transmissibility, t(tr, "hybrid-fixed", p), "{p}");
            assert!(tr.curve("hybrid-fixed", p).unwrap().oracle_ratio.iter().all(|&x| x == 1.0));
        }
        // Without the oracle: no ratio to it, the fixed law's kept.
        let scn = Scenario::from_toml(&SMALL.replace("[sweep]\n", "[sweep]\noracle = false\n"), None).unwrap();
        let setup = Setup::new(&scn).unwrap();
        assert_eq!(points_total(&setup), 84);
        let cancel = AtomicBool::new(false);
        let mut progress = |_: usize, _: usize| {};
        let o = run_sweep(
            &setup,
            SweepOptions { cancel: &cancel, progress: &mut progress },
            None::<&mut LogWriter<Cursor<Vec<u8>>>>,
        )
        .unwrap();
        assert!(o.result.oracle.is_empty());
        assert!(o.result.curves.iter().all(|c| c.oracle_ratio.is_empty() && c.oracle_summary.is_none()));
        assert!(o.result.curves.iter().all(|c| c.fixed_ratio.len() == 21));
        assert_eq!(t(&o.result, "hybrid", "drifted"), t(n, "hybrid", "drifted"), "the oracle changes no curve");
    }
}
