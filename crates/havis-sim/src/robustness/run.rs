//! Running drawn plants: the verdict, then the `[sweep]` experiment, mode by mode; the oracle;
//! many plants in parallel.
//!
//! # Design
//! A mode on a drawn plant first gets the digital-loop verdict of its fixed law (the rule of
//! [`crate::sweep::run_verdict`]): an unstable or unsolvable loop is not simulated. A stable
//! one runs the sweep's measurement of a point ([`crate::sweep::measure`]) at every
//! `[uncertainty] freq_hz`, continuous or independent. `Err` is kept for what no plant
//! could change (a controller that cannot be built, a window that cannot be found); what a
//! plant causes is a [`Status`]. [`run_plants`] runs every (plant, mode) as one rayon job
//! and assembles finished plants on the calling thread.

use std::collections::BTreeMap;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

use havis_core::sim::{Sample, SensorConfig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::draw::{draw, Draw};
use crate::config::{DesignModel, Mode, SweepForm};
use crate::setup::Setup;
use crate::sweep::oracle_runs;
use crate::Error;

/// What happened to one mode on one plant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Stable, no fault, finite |T|: counted in the bands.
    Ok,
    /// The digital loop is unstable (not simulated).
    Unstable,
    /// The verdict could not be computed (not simulated).
    VerdictFailed,
    /// The controller counted faults, or |T| was not finite.
    Faulted,
    /// The drawn plant could not be built.
    PlantRefused,
}

impl Status {
    /// The report's name.
    pub fn as_str(&self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Unstable => "unstable",
            Status::VerdictFailed => "verdict_failed",
            Status::Faulted => "faulted",
            Status::PlantRefused => "plant_refused",
        }
    }
}

/// One mode on one plant.
#[derive(Clone, Debug, PartialEq)]
pub struct ModeRun {
    /// Status.
    pub status: Status,
    /// |T| at each of `[uncertainty] freq_hz` (empty when not simulated).
    pub transmissibility: Vec<f64>,
    /// Spectral radius of the digital loop (NaN when it could not be computed).
    pub spectral_radius: f64,
    /// Faults the controller counted.
    pub faults: u32,
    /// Closed-loop steps simulated.
    pub steps: u64,
    /// Why, when not `Ok`.
    pub detail: String,
}

/// Every mode on one plant.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantRun {
    /// Index in the population.
    pub index: u64,
    /// The drawn values.
    pub draw: Draw,
    /// One per `[sweep] modes`, in that order.
    pub modes: Vec<ModeRun>,
    /// The oracle on this plant: `hybrid-fixed` designed on the drawn plant itself
    /// ([`oracle_runs`]); `None` when it does not run.
    pub oracle: Option<ModeRun>,
}

/// The setup the oracle runs with: the scenario designed on the simulated plant.
pub fn oracle_setup(setup: &Setup) -> Result<Setup, Error> {
    setup.with_design(DesignModel::Truth)
}

/// One mode on one drawn plant. `Err` only for what no plant could change (a controller
/// that cannot be built, a window that cannot be found): the run stops.
pub fn run_mode(setup: &Setup, draw: &Draw, mode: Mode) -> Result<ModeRun, Error> {
    static NEVER: AtomicBool = AtomicBool::new(false);
    run_mode_until(setup, draw, mode, &NEVER)?
        .ok_or_else(|| Error::Invalid { key: "cancel".into(), message: "a run that cannot be cancelled was".into() })
}

/// [`run_mode`], stopped within [`crate::sweep::STOP_CHECK_SAMPLES`] samples of `cancel`
/// being set (`Ok(None)`: cancelled, nothing kept of this run).
pub fn run_mode_until(setup: &Setup, draw: &Draw, mode: Mode, cancel: &AtomicBool) -> Result<Option<ModeRun>, Error> {
    let scn = &setup.scenario;
    let (p, noise) = draw.apply(scn);
    let mut run = ModeRun {
        status: Status::Ok,
        transmissibility: Vec::new(),
        spectral_radius: f64::NAN,
        faults: 0,
        steps: 0,
        detail: String::new(),
    };
    if let Err(e) = p.validate() {
        run.status = Status::PlantRefused;
        run.detail = format!("plant.{e}");
        return Ok(Some(run));
    }
    // The controller that runs on this plant, and its gains for the verdict.
    let design = match setup.design_for(&p) {
        Ok(d) => d,
        Err(e) => return Ok(Some(refused(run, crate::error::chain(&e)))),
    };
    match setup.fixed_law_loop(&design, mode, p).and_then(|l| l.verdict()) {
        Ok(st) => {
            run.spectral_radius = 1.0 + st.margin;
            if !st.stable {
                run.status = Status::Unstable;
                run.detail = format!("the {} loop is unstable (spectral radius {:.6})", mode.as_str(), 1.0 + st.margin);
                return Ok(Some(run));
            }
        }
        Err(e) => {
            run.status = Status::VerdictFailed;
            run.detail = format!("stability of the {} loop: {e}", mode.as_str());
            return Ok(Some(run));
        }
    }
    let sensors = SensorConfig { noise_rms_mps2: noise, ..setup.sensors };
    let freqs = &scn.uncertainty.freq_hz;
    let mut faults = 0u32;
    let built = |f: f64| setup.closed_loop_on(&design, mode, &p, sensors, setup.excitation(f));
    match scn.sweep.form {
        SweepForm::Continuous => {
            let mut cl = match built(freqs[0]) {
                Ok(cl) => cl,
                Err(e) => return Ok(Some(refused(run, crate::error::chain(&e)))),
            };
            let mut sink = |s: &Sample| faults = faults.max(s.control.faults);
            for (i, &f) in freqs.iter().enumerate() {
                if i > 0 {
                    run.steps += cl.step_excitation(setup.excitation(f), &mut sink);
                }
                let Some((t, n)) = crate::sweep::measure(setup, &mut cl, f, &mut sink, cancel)? else {
                    return Ok(None);
                };
                run.transmissibility.push(t);
                run.steps += n;
            }
        }
        SweepForm::Independent => {
            for &f in freqs {
                let mut cl = match built(f) {
                    Ok(cl) => cl,
                    Err(e) => return Ok(Some(refused(run, crate::error::chain(&e)))),
                };
                let mut point_faults = 0u32;
                let mut sink = |s: &Sample| point_faults = point_faults.max(s.control.faults);
                let Some((t, n)) = crate::sweep::measure(setup, &mut cl, f, &mut sink, cancel)? else {
                    return Ok(None);
                };
                faults = faults.saturating_add(point_faults);
                run.transmissibility.push(t);
                run.steps += n;
            }
        }
    }
    run.faults = faults;
    if faults > 0 {
        run.status = Status::Faulted;
        run.detail = format!("the {} controller counted {faults} fault(s)", mode.as_str());
    } else if let Some(i) = run.transmissibility.iter().position(|t| !t.is_finite()) {
        run.status = Status::Faulted;
        run.detail = format!("|T| = {} at {} Hz", run.transmissibility[i], freqs[i]);
    }
    Ok(Some(run))
}

fn refused(mut run: ModeRun, e: String) -> ModeRun {
    run.status = Status::PlantRefused;
    run.detail = e;
    run.transmissibility.clear();
    run
}

/// Every mode on plant `index`.
pub fn run_plant(setup: &Setup, index: u64) -> Result<PlantRun, Error> {
    let d = draw(&setup.scenario, index);
    let modes = setup.scenario.sweep.modes.iter().map(|&m| run_mode(setup, &d, m)).collect::<Result<_, _>>()?;
    let oracle = match oracle_runs(&setup.scenario) {
        true => Some(run_mode(&oracle_setup(setup)?, &d, Mode::HybridFixed)?),
        false => None,
    };
    Ok(PlantRun { index, draw: d, modes, oracle })
}

/// Options of [`run_plants`].
pub struct RunOptions<'a> {
    /// Set to stop after the runs in progress.
    pub cancel: &'a AtomicBool,
    /// Called on the calling thread after every finished plant with (done, total).
    pub progress: &'a mut dyn FnMut(usize, usize),
    /// Worker threads (`None`: rayon's global pool, every core).
    pub threads: Option<usize>,
}

/// What [`run_plants`] produced.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    /// The finished plants, by index.
    pub runs: Vec<PlantRun>,
    /// `false` when cancelled before the end.
    pub completed: bool,
    /// Closed-loop steps simulated.
    pub steps: u64,
}

/// Plants `indices` (every mode of each), in parallel.
pub fn run_plants(setup: &Setup, indices: Range<u64>, opts: RunOptions<'_>) -> Result<RunOutcome, Error> {
    let modes = setup.scenario.sweep.modes.clone();
    // The oracle is one more job per plant (slot `modes.len()`), with its own setup.
    let oracle = if oracle_runs(&setup.scenario) { Some(oracle_setup(setup)?) } else { None };
    let slots = modes.len() + usize::from(oracle.is_some());
    let jobs: Vec<(u64, usize)> = indices.clone().flat_map(|i| (0..slots).map(move |m| (i, m))).collect();
    let total = (indices.end.saturating_sub(indices.start)) as usize;
    let pool = match opts.threads {
        Some(n) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n.max(1))
                .build()
                .map_err(|e| Error::Threads(format!("cannot start {n} threads: {e}")))?,
        ),
        None => None,
    };
    let cancel = opts.cancel;
    let (tx, rx) = mpsc::channel::<Result<(u64, usize, Draw, ModeRun), Error>>();
    let mut pending: BTreeMap<u64, (Draw, Vec<Option<ModeRun>>)> = BTreeMap::new();
    let mut done: Vec<PlantRun> = Vec::new();
    let mut first_error = None;
    let mut steps = 0u64;
    std::thread::scope(|scope| {
        let (jobs, modes, pool, oracle) = (&jobs, &modes, &pool, &oracle);
        scope.spawn(move || {
            let work = move || {
                jobs.par_iter().for_each_with(tx, |tx, &(i, m)| {
                    if cancel.load(Ordering::Relaxed) {
                        return;
                    }
                    let d = draw(&setup.scenario, i);
                    let (s, mode) = match (modes.get(m), oracle) {
                        (Some(&mode), _) => (setup, mode),
                        (None, Some(o)) => (o, Mode::HybridFixed),
                        (None, None) => return,
                    };
                    // A run cut by the stop is dropped: its plant is not among the finished.
                    if let Some(res) = run_mode_until(s, &d, mode, cancel).transpose() {
                        let _ = tx.send(res.map(|r| (i, m, d, r)));
                    }
                })
            };
            match pool {
                Some(p) => p.install(work),
                None => work(),
            }
        });
        for msg in rx {
            match msg {
                Ok((i, m, d, r)) => {
                    steps += r.steps;
                    let e = pending.entry(i).or_insert_with(|| (d, vec![None; slots]));
                    e.1[m] = Some(r);
                    if e.1.iter().all(Option::is_some) {
                        if let Some((d, mut rs)) = pending.remove(&i) {
                            let oracle = if rs.len() > modes.len() { rs.pop().flatten() } else { None };
                            let modes = rs.into_iter().flatten().collect();
                            done.push(PlantRun { index: i, draw: d, modes, oracle });
                            (opts.progress)(done.len(), total);
                        }
                    }
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                    cancel.store(true, Ordering::Relaxed);
                }
            }
        }
    });
    if let Some(e) = first_error {
        return Err(e);
    }
    done.sort_by_key(|r| r.index);
    Ok(RunOutcome { completed: done.len() == total, runs: done, steps })
}
