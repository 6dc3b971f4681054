//! Monte Carlo over plant uncertainty: the stepped sine on a population of plants drawn from
//! `[uncertainty]`, against the controllers designed for the nominal plant.
//!
//! # Design
//! - **Drawing** ([`draw`]): parameter `k` of plant `i` comes from its own SplitMix64 seeded
//!   with a SplitMix64 hash of (`uncertainty.seed`, `i`, `k`), so a plant depends only on its
//!   index: the same plants whatever the number of threads, workers or chunks, and plant `i`
//!   can be re-run alone.
//! - **One plant** ([`run_plant`]): for each mode of `[sweep] modes`, first the digital-loop
//!   verdict of the mode's linear law on the drawn plant (the rule of
//!   [`crate::sweep::run_verdict`]); an unstable (or unsolvable) loop is not simulated. A
//!   stable one runs the `[sweep]` experiment (settle, lock-in over whole periods, the
//!   amplitude rule, continuous or independent form) exactly as [`crate::sweep::run_sweep`]
//!   does, at `[uncertainty] freq_hz`, with the drawn accelerometer noise (the noise sequence
//!   keeps the scenario's seed: common random numbers across plants). A controller that
//!   counted a fault, or a non-finite |T|, marks the run faulted. The verdict's gains are
//!   those of the controller that runs: designed on the `[design]` model of the drawn plant.
//! - **The oracle** ([`oracle_runs`]): with `[sweep] oracle` (the default), every plant also
//!   runs `hybrid-fixed` designed on that drawn plant ([`Setup::with_design`] with
//!   `DesignModel::Truth`, then the same run path), carried in [`PlantRun::oracle`]; when the
//!   design model already is the truth and `hybrid-fixed` is among the modes, that mode's run
//!   is the oracle and nothing more runs.
//! - **Many plants** ([`run_plants`]): every (plant, mode) in parallel (rayon, all cores or
//!   a given number of threads), finished plants sent to the calling thread (progress);
//!   cancellation is checked before every run and keeps the plants that finished.
//! - **Aggregation** ([`aggregate`]): a pure function of the per-plant results, sorted by
//!   index, so runs split over threads, chunks or Dask workers give the same bits. Per mode:
//!   the 5/50/95 % bands of |T| at each frequency and the distribution of max |T| over
//!   `spec_band_hz` over the plants whose loop was stable and unfaulted ("counted"), the
//!   fraction of all plants run that meet `max |T| <= spec_max_t` (an excluded plant never
//!   does), the worst counted plant and every excluded one with its full parameters; and
//!   against the oracle ([`OracleRatio`]): per plant where both runs are counted, the max
//!   over the frequencies of |T| / |T_oracle|, its percentiles and worst plant, the nominal
//!   plant's, and the bands of the ratio per frequency.
//!   Percentiles interpolate linearly between order statistics (numpy's default).
//! - **Transport** ([`encode_runs`], [`decode_runs`]): per-plant results as JSON with every
//!   float as its IEEE bits (exact through any process boundary), the oracle's run included,
//!   tagged with a fingerprint of the scenario so that results of a different scenario are
//!   refused.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

use havis_core::analysis::digital::{DigitalLoop, LoopPlant};
use havis_core::excitation::Excitation;
use havis_core::params::PlantParams;
use havis_core::plant::{linear::LinearPlant, nonlinear::NonlinearPlant, rig::RigPlant, AnyPlant};
use havis_core::rng::SplitMix64;
use havis_core::sim::{ClosedLoop, Sample, SensorConfig, SilRig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{
    nominal_param, set_param, DesignModel, Dist, Mode, PlantModel, Scenario, SweepForm, UNCERTAIN_PARAMS,
};
use crate::output::OutputError;
use crate::setup::{AnyLoop, Setup};
use crate::Error;

/// Number of uncertain parameters.
pub const N_PARAMS: usize = UNCERTAIN_PARAMS.len();

/// Redraws of a truncated normal before its value is clamped to the truncation (with
/// truncation >= 1 sd a draw falls outside with probability <= 0.32: 64 misses in a row is
/// below 1e-31).
pub const MAX_REDRAWS: usize = 64;

/// The percentiles of the bands.
pub const PERCENTILES: [f64; 3] = [5.0, 50.0, 95.0];

/// SplitMix64's output for `state` (one step of the generator from that state).
fn mix(state: u64) -> u64 {
    SplitMix64::new(state).next_u64()
}

/// Seed of parameter `k` of plant `index`.
pub fn param_seed(seed: u64, index: u64, k: usize) -> u64 {
    mix(mix(mix(seed) ^ index) ^ k as u64)
}

/// One offset drawn from `d` with `rng`.
fn draw_offset(d: &Dist, rng: &mut SplitMix64) -> f64 {
    match *d {
        Dist::Fixed => 0.0,
        Dist::Uniform { low, high, .. } => {
            if low == high {
                low
            } else {
                low + (high - low) * rng.uniform()
            }
        }
        Dist::Normal { sd, mean, truncate_sd, .. } => {
            let mut z = 0.0;
            for _ in 0..MAX_REDRAWS {
                z = rng.normal();
                if z.abs() <= truncate_sd {
                    return mean + sd * z;
                }
            }
            mean + sd * z.clamp(-truncate_sd, truncate_sd)
        }
    }
}

/// A drawn plant: the values of [`UNCERTAIN_PARAMS`], in that order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Draw(pub [f64; N_PARAMS]);

impl Draw {
    /// The nominal plant's values.
    pub fn nominal(scenario: &Scenario) -> Self {
        let p = scenario.plant.params();
        let noise = scenario.sensors.noise_rms_mps2;
        Draw(UNCERTAIN_PARAMS.map(|n| nominal_param(&p, noise, n)))
    }

    /// The plant parameters and the accelerometer noise of this draw.
    pub fn apply(&self, scenario: &Scenario) -> (PlantParams, f64) {
        let mut p = scenario.plant.params();
        let mut noise = scenario.sensors.noise_rms_mps2;
        for (name, v) in UNCERTAIN_PARAMS.iter().zip(self.0) {
            set_param(&mut p, &mut noise, name, v);
        }
        (p, noise)
    }
}

/// Plant `index` of the scenario's population.
pub fn draw(scenario: &Scenario, index: u64) -> Draw {
    let u = &scenario.uncertainty;
    let nominal = Draw::nominal(scenario);
    let mut out = nominal;
    for (k, (_, d)) in u.dists().into_iter().enumerate() {
        let mut rng = SplitMix64::new(param_seed(u.seed, index, k));
        out.0[k] = d.value(nominal.0[k], draw_offset(d, &mut rng));
    }
    out
}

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

/// Whether the oracle runs as a run of its own on every plant: with `[sweep] oracle`, unless
/// the design model already is the truth and `hybrid-fixed` is among the modes (that mode's
/// run is then the oracle).
pub fn oracle_runs(scenario: &Scenario) -> bool {
    scenario.sweep.oracle && !own_oracle(scenario)
}

/// The index of the mode whose run is the oracle (`[sweep] oracle`, the design model the
/// truth, `hybrid-fixed` swept), if any.
fn own_oracle_mode(scenario: &Scenario) -> Option<usize> {
    (scenario.sweep.oracle && scenario.design.model == DesignModel::Truth)
        .then(|| scenario.sweep.modes.iter().position(|&m| m == Mode::HybridFixed))
        .flatten()
}

fn own_oracle(scenario: &Scenario) -> bool {
    own_oracle_mode(scenario).is_some()
}

/// The setup the oracle runs with: the scenario designed on the simulated plant.
pub fn oracle_setup(setup: &Setup) -> Result<Setup, Error> {
    setup.with_design(DesignModel::Truth)
}

/// The loop-analysis plant: the rig when the scenario simulates the rig, else the 1-DOF model.
fn loop_plant(scenario: &Scenario, p: PlantParams) -> LoopPlant {
    match scenario.plant.model {
        PlantModel::Rig => LoopPlant::Rig(p, scenario.plant.base),
        _ => LoopPlant::OneDof(p),
    }
}

/// A fresh plant of the configured model with parameters `p`.
fn plant(setup: &Setup, p: &PlantParams, e: Excitation) -> Result<AnyPlant, Error> {
    let fs = setup.fs_hz;
    let s = &setup.scenario;
    Ok(match s.plant.model {
        PlantModel::Linear => AnyPlant::Linear(LinearPlant::new(p, fs, e).map_err(Error::param("plant."))?),
        PlantModel::Nonlinear => AnyPlant::Nonlinear(NonlinearPlant::new(p, fs, e).map_err(Error::param("plant."))?),
        PlantModel::Rig => AnyPlant::Rig(RigPlant::new(p, &s.plant.base, fs, e).map_err(Error::param("plant."))?),
    })
}

/// A fresh closed loop on the drawn plant of the controller designed on the `[design]` model
/// (`design`, [`Setup::design_for`] of the drawn plant).
fn closed_loop(
    setup: &Setup,
    design: &Setup,
    mode: Mode,
    p: &PlantParams,
    sensors: SensorConfig,
    e: Excitation,
) -> Result<AnyLoop, Error> {
    let rig = SilRig::new(plant(setup, p, e)?, sensors).map_err(Error::param("sensors."))?;
    Ok(ClosedLoop::new(rig, crate::setup::for_sensors(design.controller(mode)?, &sensors)))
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
    match DigitalLoop::new(&loop_plant(scn, p), &design.controllers.coeffs, &design.controllers.fixed_law(mode))
        .and_then(|l| l.verdict())
    {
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
    let built = |f: f64| closed_loop(setup, &design, mode, &p, sensors, setup.excitation(f));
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

/// A plant's full parameters, as the scenario names them (the `[plant]` keys, i.e. the
/// core's `PlantParams` flattened, and `noise_rms_mps2`): enough to re-run it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantRecord {
    /// The plant's parameters (flattened: one JSON key per field).
    #[serde(flatten)]
    pub plant: PlantParams,
    /// Accelerometer noise, m/s^2 rms.
    pub noise_rms_mps2: f64,
    /// Total stiffness K = Keq + Ky, N/m (derived).
    pub stiffness_n_per_m: f64,
    /// Undamped natural frequency, Hz (derived).
    pub natural_frequency_hz: f64,
}

impl PlantRecord {
    /// The record of a drawn plant.
    pub fn of(scenario: &Scenario, d: &Draw) -> Self {
        let (p, noise) = d.apply(scenario);
        Self {
            plant: p,
            noise_rms_mps2: noise,
            stiffness_n_per_m: p.stiffness_n_per_m(),
            natural_frequency_hz: p.natural_frequency_hz(),
        }
    }
}

/// The plant with the largest max |T| of a mode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorstPlant {
    /// Index in the population (`havis robustness --plant INDEX` re-runs it).
    pub index: u64,
    /// Its max |T| over the spec band.
    pub max_t: f64,
    /// Where, Hz.
    pub at_hz: f64,
    /// Its |T| at every frequency.
    pub transmissibility: Vec<f64>,
    /// Its parameters.
    pub params: PlantRecord,
}

/// A plant left out of a mode's bands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Excluded {
    /// Index in the population.
    pub index: u64,
    /// `unstable`, `faulted`, `verdict_failed` or `plant_refused`.
    pub reason: String,
    /// In words.
    pub detail: String,
    /// Spectral radius of the digital loop (`null` when it could not be computed).
    pub spectral_radius: Option<f64>,
    /// Its parameters.
    pub params: PlantRecord,
}

/// Percentiles of a distribution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quantiles {
    /// 5 %.
    pub p5: f64,
    /// 50 % (median).
    pub p50: f64,
    /// 95 %.
    pub p95: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

/// The plant with the largest ratio of a mode to the oracle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorstRatio {
    /// Index in the population.
    pub index: u64,
    /// Its max over the frequencies of |T| / |T_oracle|.
    pub max_ratio: f64,
    /// Where, Hz.
    pub at_hz: f64,
    /// Its ratio at every frequency.
    pub ratio: Vec<f64>,
    /// Its parameters.
    pub params: PlantRecord,
}

/// A mode against the oracle over the population: per plant, its |T| over the oracle's on
/// the same plant (`hybrid-fixed` designed on that plant), the max over the frequencies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OracleRatio {
    /// Plants whose run of this mode and the oracle's are both counted, by index...
    pub index: Vec<u64>,
    /// ...and their max over `[uncertainty] freq_hz` of |T| / |T_oracle|.
    pub max_ratio: Vec<f64>,
    /// Its percentiles (`null` when no plant was counted).
    pub quantiles: Option<Quantiles>,
    /// The counted plant with the largest max ratio (lowest index on ties).
    pub worst: Option<WorstRatio>,
    /// The max ratio on the nominal plant.
    pub nominal_max_ratio: f64,
    /// 5 % band of the ratio at each frequency over the counted plants.
    pub p5: Option<Vec<f64>>,
    /// Median ratio at each frequency.
    pub p50: Option<Vec<f64>>,
    /// 95 % band of the ratio at each frequency.
    pub p95: Option<Vec<f64>>,
}

/// The oracle's own runs over the population.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OracleReport {
    /// The mode that is the oracle (`hybrid-fixed`) and its design model (`truth`).
    pub mode: String,
    /// Plants where the oracle's run is counted (stable, unfaulted).
    pub counted: u64,
    /// |T| of the oracle on the nominal plant.
    pub nominal_transmissibility: Vec<f64>,
    /// Plants where it is not, with the reason (no ratio for them).
    pub excluded: Vec<Excluded>,
}

/// One mode over the population.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModeReport {
    /// `uncontrolled`, `linear` or `hybrid`.
    pub mode: String,
    /// |T| of the nominal plant at each frequency.
    pub nominal_transmissibility: Vec<f64>,
    /// Max |T| of the nominal plant over the spec band.
    pub nominal_max_t: f64,
    /// Plants in the bands: stable and unfaulted.
    pub counted: u64,
    /// 5 % band of |T| at each frequency (`null` when no plant was counted).
    pub p5: Option<Vec<f64>>,
    /// Median |T| at each frequency.
    pub p50: Option<Vec<f64>>,
    /// 95 % band of |T| at each frequency.
    pub p95: Option<Vec<f64>>,
    /// The distribution of max |T| over the spec band: indices of the counted plants...
    pub max_t_index: Vec<u64>,
    /// ...and their max |T|.
    pub max_t: Vec<f64>,
    /// Its percentiles (`null` when no plant was counted).
    pub max_t_quantiles: Option<Quantiles>,
    /// Plants that meet the spec.
    pub passed: u64,
    /// `passed / plants_done` (an excluded plant fails).
    pub pass_fraction: f64,
    /// The counted plant with the largest max |T| (lowest index on ties).
    pub worst: Option<WorstPlant>,
    /// Plants left out, by index.
    pub excluded: Vec<Excluded>,
    /// Against the oracle (`null` with `[sweep] oracle = false`).
    pub oracle_ratio: Option<OracleRatio>,
}

/// One uncertain parameter as the run used it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamSpread {
    /// `[uncertainty]` key.
    pub name: String,
    /// `fixed`, `uniform` or `normal`.
    pub dist: String,
    /// Nominal value.
    pub nominal: f64,
    /// Smallest and largest value its distribution can give.
    pub range: [f64; 2],
}

/// The whole Monte Carlo: `robustness.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobustnessReport {
    /// `uncertainty.seed`.
    pub seed: u64,
    /// First plant index.
    pub first_index: u64,
    /// Plants asked for (indices `first_index ..first_index + samples`).
    pub samples: u64,
    /// Plants finished.
    pub plants_done: u64,
    /// `plants_done == samples`.
    pub completed: bool,
    /// `[sweep] form`.
    pub form: String,
    /// Frequencies, Hz.
    pub freq_hz: Vec<f64>,
    /// `uncertainty.spec_max_t`.
    pub spec_max_t: f64,
    /// `uncertainty.spec_band_hz`.
    pub spec_band_hz: [f64; 2],
    /// The distributions.
    pub parameters: Vec<ParamSpread>,
    /// The nominal plant.
    pub nominal: PlantRecord,
    /// One per `[sweep] modes`.
    pub modes: Vec<ModeReport>,
    /// The oracle's runs (`null` with `[sweep] oracle = false`).
    pub oracle: Option<OracleReport>,
}

/// Percentile `p` (0..=100) of sorted finite `x` by linear interpolation between order
/// statistics (numpy's default, "type 7").
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = (n - 1) as f64 * p / 100.0;
            let i = (h.floor() as usize).min(n - 1);
            if i + 1 >= n {
                sorted[n - 1]
            } else {
                sorted[i] + (h - i as f64) * (sorted[i + 1] - sorted[i])
            }
        }
    }
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// The percentiles of `x` (`None` when empty).
fn quantiles_of(x: &[f64]) -> Option<Quantiles> {
    (!x.is_empty()).then(|| {
        let s = sorted(x.to_vec());
        Quantiles {
            p5: percentile(&s, 5.0),
            p50: percentile(&s, 50.0),
            p95: percentile(&s, 95.0),
            min: s[0],
            max: s[s.len() - 1],
        }
    })
}

/// `t / reference` per frequency.
fn ratio(t: &[f64], reference: &[f64]) -> Vec<f64> {
    t.iter().zip(reference).map(|(a, b)| a / b).collect()
}

/// Max of `t` over the indices in `band` with its index (first on ties).
fn band_max(t: &[f64], band: &[usize]) -> (f64, usize) {
    band.iter().fold((f64::NEG_INFINITY, 0), |best, &i| if t[i] > best.0 { (t[i], i) } else { best })
}

/// Aggregate per-plant results of plants `indices` (any order, each at most once) into the
/// report. Runs the nominal plant itself (the curve drawn on top of the bands).
pub fn aggregate(setup: &Setup, runs: &[PlantRun], indices: Range<u64>) -> Result<RobustnessReport, Error> {
    static NEVER: AtomicBool = AtomicBool::new(false);
    aggregate_until(setup, runs, indices, &NEVER)
}

/// [`aggregate`], whose runs of the nominal plant stop within
/// [`crate::sweep::STOP_CHECK_SAMPLES`] samples of `cancel` being set (the nominal |T| is
/// then NaN: an interrupted run's report).
pub fn aggregate_until(
    setup: &Setup,
    runs: &[PlantRun],
    indices: Range<u64>,
    cancel: &AtomicBool,
) -> Result<RobustnessReport, Error> {
    let scn = &setup.scenario;
    let u = &scn.uncertainty;
    let mut runs: Vec<&PlantRun> = runs.iter().collect();
    runs.sort_by_key(|r| r.index);
    if let Some(w) = runs.windows(2).find(|w| w[0].index == w[1].index) {
        return Err(Error::Transport(format!("plant {} is in the results twice", w[0].index)));
    }
    if let Some(r) = runs.iter().find(|r| !indices.contains(&r.index)) {
        return Err(Error::Transport(format!(
            "plant {} is outside the indices {}..{}",
            r.index, indices.start, indices.end
        )));
    }
    let modes = &scn.sweep.modes;
    if let Some(r) = runs.iter().find(|r| r.modes.len() != modes.len()) {
        return Err(Error::Transport(format!(
            "plant {} has {} modes, the scenario {}",
            r.index,
            r.modes.len(),
            modes.len()
        )));
    }
    let own_run = oracle_runs(scn);
    if let Some(r) = runs.iter().find(|r| r.oracle.is_some() != own_run) {
        return Err(Error::Transport(format!(
            "plant {} {} an oracle run, the scenario {}",
            r.index,
            if r.oracle.is_some() { "has" } else { "has no" },
            if own_run { "runs one" } else { "does not" }
        )));
    }
    let nf = u.freq_hz.len();
    let [lo, hi] = u.spec_band_hz;
    let band: Vec<usize> = (0..nf).filter(|&i| (lo..=hi).contains(&u.freq_hz[i])).collect();
    let nominal_draw = Draw::nominal(scn);
    let done = runs.len() as u64;
    let full = |run: Option<ModeRun>| match run {
        Some(n) if n.transmissibility.len() == nf => n.transmissibility,
        _ => vec![f64::NAN; nf],
    };
    // The oracle's run on a plant: its own, or the mode that is the oracle; and on the
    // nominal plant, run here as the modes' are.
    let own_mode = own_oracle_mode(scn);
    let oracle_of =
        |r: &PlantRun| -> Option<ModeRun> { r.oracle.clone().or_else(|| own_mode.map(|k| r.modes[k].clone())) };
    let oracle_nominal: Option<Vec<f64>> = match (own_run, own_mode) {
        (true, _) => Some(full(run_mode_until(&oracle_setup(setup)?, &nominal_draw, Mode::HybridFixed, cancel)?)),
        (false, Some(k)) => Some(full(run_mode_until(setup, &nominal_draw, modes[k], cancel)?)),
        (false, None) => None,
    };
    let counted_oracle =
        |r: &PlantRun| oracle_of(r).filter(|o| o.status == Status::Ok && o.transmissibility.len() == nf);
    let mut reports = Vec::new();
    for (m, &mode) in modes.iter().enumerate() {
        let nominal_t = full(run_mode_until(setup, &nominal_draw, mode, cancel)?);
        let counted: Vec<&PlantRun> = runs
            .iter()
            .copied()
            .filter(|r| r.modes[m].status == Status::Ok && r.modes[m].transmissibility.len() == nf)
            .collect();
        let bands = if counted.is_empty() {
            [None, None, None]
        } else {
            let columns: Vec<Vec<f64>> =
                (0..nf).map(|i| sorted(counted.iter().map(|r| r.modes[m].transmissibility[i]).collect())).collect();
            PERCENTILES.map(|p| Some(columns.iter().map(|c| percentile(c, p)).collect::<Vec<f64>>()))
        };
        let maxima: Vec<(f64, usize)> = counted.iter().map(|r| band_max(&r.modes[m].transmissibility, &band)).collect();
        let max_t: Vec<f64> = maxima.iter().map(|x| x.0).collect();
        let quantiles = quantiles_of(&max_t);
        let passed = max_t.iter().filter(|&&t| t <= u.spec_max_t).count() as u64;
        let worst = maxima.iter().enumerate().fold(None::<(usize, f64, usize)>, |best, (k, &(t, i))| match best {
            Some((_, b, _)) if b >= t => best,
            _ => Some((k, t, i)),
        });
        let worst = worst.map(|(k, t, i)| WorstPlant {
            index: counted[k].index,
            max_t: t,
            at_hz: u.freq_hz[i],
            transmissibility: counted[k].modes[m].transmissibility.clone(),
            params: PlantRecord::of(scn, &counted[k].draw),
        });
        let excluded = runs
            .iter()
            .filter(|r| r.modes[m].status != Status::Ok)
            .map(|r| {
                let mr = &r.modes[m];
                Excluded {
                    index: r.index,
                    reason: mr.status.as_str().into(),
                    detail: mr.detail.clone(),
                    spectral_radius: mr.spectral_radius.is_finite().then_some(mr.spectral_radius),
                    params: PlantRecord::of(scn, &r.draw),
                }
            })
            .collect();
        let [p5, p50, p95] = bands;
        let oracle_ratio = oracle_nominal.as_ref().map(|on| {
            let per_plant: Vec<(u64, Vec<f64>, &PlantRun)> = counted
                .iter()
                .filter_map(|r| {
                    counted_oracle(r).map(|o| (r.index, ratio(&r.modes[m].transmissibility, &o.transmissibility), *r))
                })
                .collect();
            let all: Vec<usize> = (0..nf).collect();
            let maxima: Vec<(f64, usize)> = per_plant.iter().map(|(_, q, _)| band_max(q, &all)).collect();
            let max_ratio: Vec<f64> = maxima.iter().map(|x| x.0).collect();
            let worst = maxima.iter().enumerate().fold(None::<(usize, f64, usize)>, |best, (k, &(t, i))| match best {
                Some((_, b, _)) if b >= t => best,
                _ => Some((k, t, i)),
            });
            let bands = if per_plant.is_empty() {
                [None, None, None]
            } else {
                let columns: Vec<Vec<f64>> =
                    (0..nf).map(|i| sorted(per_plant.iter().map(|p| p.1[i]).collect())).collect();
                PERCENTILES.map(|p| Some(columns.iter().map(|c| percentile(c, p)).collect::<Vec<f64>>()))
            };
            let [p5, p50, p95] = bands;
            OracleRatio {
                index: per_plant.iter().map(|p| p.0).collect(),
                quantiles: quantiles_of(&max_ratio),
                worst: worst.map(|(k, t, i)| WorstRatio {
                    index: per_plant[k].0,
                    max_ratio: t,
                    at_hz: u.freq_hz[i],
                    ratio: per_plant[k].1.clone(),
                    params: PlantRecord::of(scn, &per_plant[k].2.draw),
                }),
                max_ratio,
                nominal_max_ratio: band_max(&ratio(&nominal_t, on), &all).0,
                p5,
                p50,
                p95,
            }
        });
        reports.push(ModeReport {
            mode: mode.as_str().into(),
            nominal_max_t: band_max(&nominal_t, &band).0,
            nominal_transmissibility: nominal_t,
            counted: counted.len() as u64,
            p5,
            p50,
            p95,
            max_t_index: counted.iter().map(|r| r.index).collect(),
            max_t,
            max_t_quantiles: quantiles,
            passed,
            pass_fraction: if done > 0 { passed as f64 / done as f64 } else { 0.0 },
            worst,
            excluded,
            oracle_ratio,
        });
    }
    let oracle = oracle_nominal.map(|on| OracleReport {
        mode: format!("{} designed on {}", Mode::HybridFixed.as_str(), DesignModel::Truth.as_str()),
        counted: runs.iter().filter(|r| counted_oracle(r).is_some()).count() as u64,
        nominal_transmissibility: on,
        excluded: runs
            .iter()
            .filter_map(|r| oracle_of(r).filter(|o| o.status != Status::Ok).map(|o| (r, o)))
            .map(|(r, o)| Excluded {
                index: r.index,
                reason: o.status.as_str().into(),
                detail: o.detail.clone(),
                spectral_radius: o.spectral_radius.is_finite().then_some(o.spectral_radius),
                params: PlantRecord::of(scn, &r.draw),
            })
            .collect(),
    });
    let p = scn.plant.params();
    let noise = scn.sensors.noise_rms_mps2;
    let parameters = u
        .dists()
        .into_iter()
        .map(|(name, d)| {
            let nominal = nominal_param(&p, noise, name);
            let (a, b) = d.value_range(nominal);
            ParamSpread { name: name.into(), dist: d.kind().into(), nominal, range: [a, b] }
        })
        .collect();
    let samples = indices.end.saturating_sub(indices.start);
    Ok(RobustnessReport {
        seed: u.seed,
        first_index: indices.start,
        samples,
        plants_done: done,
        completed: done == samples,
        form: scn.sweep.form.as_str().into(),
        freq_hz: u.freq_hz.clone(),
        spec_max_t: u.spec_max_t,
        spec_band_hz: u.spec_band_hz,
        parameters,
        nominal: PlantRecord::of(scn, &nominal_draw),
        modes: reports,
        oracle,
    })
}

fn io_err<'a>(path: &'a Path, action: &'static str) -> impl FnOnce(std::io::Error) -> OutputError + 'a {
    move |source| OutputError { path: path.to_path_buf(), action, source }
}

impl RobustnessReport {
    /// The report of `mode`, if run.
    pub fn mode(&self, mode: &str) -> Option<&ModeReport> {
        self.modes.iter().find(|m| m.mode == mode)
    }

    /// Pretty JSON (NaN, which only a nominal loop that could not be simulated gives, is `null`).
    pub fn to_json(&self) -> Result<String, Error> {
        serde_json::to_string_pretty(self)
            .map_err(|e| Error::Encode { what: "the robustness report", source: e.into() })
    }

    /// The CSV: one row per frequency; per mode `p5_<mode>`, `p50_<mode>`, `p95_<mode>`,
    /// `nominal_<mode>` (empty cells where a mode had no counted plant); then, when the
    /// oracle ran, `nominal_oracle` and per mode the bands of the ratio to the oracle,
    /// `oracle_ratio_p5_<mode>`, `oracle_ratio_p50_<mode>`, `oracle_ratio_p95_<mode>`.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("freq_hz");
        for m in &self.modes {
            for c in ["p5", "p50", "p95", "nominal"] {
                s.push_str(&format!(",{c}_{}", m.mode));
            }
        }
        if self.oracle.is_some() {
            s.push_str(",nominal_oracle");
        }
        let ratios: Vec<(&str, &OracleRatio)> =
            self.modes.iter().filter_map(|m| m.oracle_ratio.as_ref().map(|o| (m.mode.as_str(), o))).collect();
        for (name, _) in &ratios {
            for c in ["p5", "p50", "p95"] {
                s.push_str(&format!(",oracle_ratio_{c}_{name}"));
            }
        }
        s.push('\n');
        let cell = |v: Option<&Vec<f64>>, i: usize| v.and_then(|v| v.get(i)).map_or(String::new(), |x| x.to_string());
        for (i, f) in self.freq_hz.iter().enumerate() {
            s.push_str(&f.to_string());
            for m in &self.modes {
                for v in [m.p5.as_ref(), m.p50.as_ref(), m.p95.as_ref(), Some(&m.nominal_transmissibility)] {
                    s.push(',');
                    s.push_str(&cell(v, i));
                }
            }
            if let Some(o) = &self.oracle {
                s.push(',');
                s.push_str(&cell(Some(&o.nominal_transmissibility), i));
            }
            for (_, o) in &ratios {
                for v in [o.p5.as_ref(), o.p50.as_ref(), o.p95.as_ref()] {
                    s.push(',');
                    s.push_str(&cell(v, i));
                }
            }
            s.push('\n');
        }
        s
    }

    /// Write `robustness.json` (or any path).
    pub fn write_json(&self, path: &Path) -> Result<(), OutputError> {
        let text = self.to_json().map_err(|e| OutputError {
            path: path.to_path_buf(),
            action: "encode JSON for",
            source: std::io::Error::other(e),
        })?;
        std::fs::write(path, text + "\n").map_err(io_err(path, "write"))
    }

    /// Write `robustness.csv` (or any path).
    pub fn write_csv(&self, path: &Path) -> Result<(), OutputError> {
        std::fs::write(path, self.to_csv()).map_err(io_err(path, "write"))
    }
}

/// Fingerprint of everything a plant's results depend on: the scenario without
/// `uncertainty.samples` and the spec (FNV-1a 64 of its TOML), so that results can be
/// aggregated again against another spec without running them again.
pub fn fingerprint(scenario: &Scenario) -> u64 {
    let mut s = scenario.clone();
    s.uncertainty.samples = 1;
    s.uncertainty.spec_max_t = 1.0;
    s.uncertainty.spec_band_hz = [0.0, 0.0];
    let mut h = havis_core::digest::Fnv1a64::new();
    h.write(toml::to_string(&s).unwrap_or_default().as_bytes());
    h.finish()
}

/// The scenario as TOML text (what a Dask worker receives).
pub fn scenario_toml(scenario: &Scenario) -> Result<String, Error> {
    toml::to_string(scenario).map_err(|e| Error::Encode { what: "the scenario", source: e.into() })
}

#[derive(Serialize, Deserialize)]
struct WireMode {
    status: Status,
    t: Vec<u64>,
    radius: u64,
    faults: u32,
    steps: u64,
    detail: String,
}

impl WireMode {
    fn of(m: &ModeRun) -> Self {
        Self {
            status: m.status.clone(),
            t: m.transmissibility.iter().map(|x| x.to_bits()).collect(),
            radius: m.spectral_radius.to_bits(),
            faults: m.faults,
            steps: m.steps,
            detail: m.detail.clone(),
        }
    }

    fn run(self) -> ModeRun {
        ModeRun {
            status: self.status,
            transmissibility: self.t.into_iter().map(f64::from_bits).collect(),
            spectral_radius: f64::from_bits(self.radius),
            faults: self.faults,
            steps: self.steps,
            detail: self.detail,
        }
    }
}

#[derive(Serialize, Deserialize)]
struct WirePlant {
    index: u64,
    draw: Vec<u64>,
    modes: Vec<WireMode>,
    oracle: Option<WireMode>,
}

#[derive(Serialize, Deserialize)]
struct Wire {
    format: String,
    fingerprint: u64,
    plants: Vec<WirePlant>,
}

const WIRE_FORMAT: &str = "havis-robustness-runs/2";

/// Per-plant results as bytes (JSON, floats as their IEEE bits): exact across processes.
pub fn encode_runs(scenario: &Scenario, runs: &[PlantRun]) -> Vec<u8> {
    let wire = Wire {
        format: WIRE_FORMAT.into(),
        fingerprint: fingerprint(scenario),
        plants: runs
            .iter()
            .map(|r| WirePlant {
                index: r.index,
                draw: r.draw.0.iter().map(|x| x.to_bits()).collect(),
                modes: r.modes.iter().map(WireMode::of).collect(),
                oracle: r.oracle.as_ref().map(WireMode::of),
            })
            .collect(),
    };
    serde_json::to_vec(&wire).unwrap_or_default()
}

/// [`encode_runs`] back; refuses bytes of another format or another scenario.
pub fn decode_runs(scenario: &Scenario, bytes: &[u8]) -> Result<Vec<PlantRun>, Error> {
    let wire: Wire =
        serde_json::from_slice(bytes).map_err(|e| Error::Transport(format!("not robustness results: {e}")))?;
    if wire.format != WIRE_FORMAT {
        return Err(Error::Transport(format!("results in format {:?}, expected {WIRE_FORMAT:?}", wire.format)));
    }
    if wire.fingerprint != fingerprint(scenario) {
        return Err(Error::Transport(
            "results of a different scenario (fingerprint differs): run and aggregate with the same config".into(),
        ));
    }
    wire.plants
        .into_iter()
        .map(|p| {
            let draw: [f64; N_PARAMS] =
                p.draw.iter().map(|b| f64::from_bits(*b)).collect::<Vec<_>>().try_into().map_err(|_| {
                    Error::Transport(format!("plant {}: {} parameters, expected {N_PARAMS}", p.index, p.draw.len()))
                })?;
            Ok(PlantRun {
                index: p.index,
                draw: Draw(draw),
                modes: p.modes.into_iter().map(WireMode::run).collect(),
                oracle: p.oracle.map(WireMode::run),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap_log::LogWriter;
    use crate::sweep::{run_sweep, SweepOptions};

    /// Two frequencies, 1 s settle and 1 s window: milliseconds a plant.
    const SMALL: &str = r#"
[sweep]
start_hz = 5.0
stop_hz = 10.0
step_hz = 5.0
settle_s = 1.0
window_s = 1.0
modes = ["uncontrolled", "linear", "hybrid"]
plants = ["nominal"]
[uncertainty]
samples = 6
freq_hz = [5.0, 10.0]
spec_band_hz = [5.0, 10.0]
"#;

    const ZERO_WIDTH: &str = r#"
mass_kg = { dist = "uniform", low = 0.0, high = 0.0 }
pressure_pa = { dist = "normal", sd = 0.0 }
volume_m3 = { dist = "uniform", low = 0.0, high = 0.0, unit = "absolute" }
bellows_stiffness_n_per_m = { dist = "fixed" }
damping_n_s_per_m = { dist = "normal", sd = 0.0, unit = "absolute" }
force_constant_n_per_a = { dist = "uniform", low = 0.0, high = 0.0 }
resistance_ohm = { dist = "uniform", low = 0.0, high = 0.0 }
inductance_h = { dist = "normal", sd = 0.0 }
noise_rms_mps2 = { dist = "uniform", low = 0.0, high = 0.0 }
"#;

    fn scenario(extra: &str) -> Scenario {
        Scenario::from_toml(&format!("{SMALL}{extra}"), Some("t.toml")).unwrap()
    }

    fn run(setup: &Setup, range: Range<u64>, threads: Option<usize>) -> RunOutcome {
        let cancel = AtomicBool::new(false);
        let mut progress = |_: usize, _: usize| {};
        run_plants(setup, range, RunOptions { cancel: &cancel, progress: &mut progress, threads }).unwrap()
    }

    #[test]
    fn a_plant_depends_only_on_its_index() {
        let scn = Scenario::default();
        assert_eq!(draw(&scn, 7), draw(&scn, 7));
        assert_ne!(draw(&scn, 7), draw(&scn, 8));
        let nominal = Draw::nominal(&scn);
        for i in 0..2000 {
            let d = draw(&scn, i);
            for (k, (name, dist)) in scn.uncertainty.dists().into_iter().enumerate() {
                let (lo, hi) = dist.value_range(nominal.0[k]);
                assert!(d.0[k] >= lo && d.0[k] <= hi, "plant {i} {name} = {} outside [{lo}, {hi}]", d.0[k]);
            }
            d.apply(&scn).0.validate().unwrap();
        }
        // Another parameter's distribution does not move this one's draws.
        let mut other = scn.clone();
        other.uncertainty.volume_m3 = Dist::uniform_pct(-5.0, 5.0);
        assert_eq!(draw(&other, 3).0[0], draw(&scn, 3).0[0]);
        assert_ne!(draw(&other, 3).0[2], draw(&scn, 3).0[2]);
        // Another seed is another population.
        other.uncertainty.seed = 2;
        assert_ne!(draw(&other, 3).0[0], draw(&scn, 3).0[0]);
        // Uniform -20/+50 %: the mean of 2000 draws within 4 standard errors of +15 %.
        let mean: f64 = (0..2000).map(|i| draw(&scn, i).0[0] / 72.0 - 1.0).sum::<f64>() / 2000.0;
        assert!((mean - 0.15).abs() < 4.0 * 0.70 / 12f64.sqrt() / 2000f64.sqrt(), "{mean}");
    }

    #[test]
    fn zero_width_distributions_give_exactly_the_nominal_sweep() {
        for form in [SweepForm::Continuous, SweepForm::Independent] {
            let mut scn = scenario(ZERO_WIDTH);
            scn.sweep.form = form;
            let setup = Setup::new(&scn).unwrap();
            let cancel = AtomicBool::new(false);
            let mut progress = |_: usize, _: usize| {};
            let sweep = run_sweep(
                &setup,
                SweepOptions { cancel: &cancel, progress: &mut progress },
                None::<&mut LogWriter<std::fs::File>>,
            )
            .unwrap();
            assert_eq!(sweep.result.freq_hz, scn.uncertainty.freq_hz);
            let out = run(&setup, 0..3, None);
            assert!(out.completed);
            let report = aggregate(&setup, &out.runs, 0..3).unwrap();
            // The oracle on the nominal draw is the sweep's oracle on the nominal plant.
            let oracle = &sweep.result.oracle[0].transmissibility;
            for r in &out.runs {
                assert_eq!(&r.oracle.as_ref().unwrap().transmissibility, oracle, "{form:?} plant {}", r.index);
            }
            assert_eq!(&report.oracle.as_ref().unwrap().nominal_transmissibility, oracle);
            for (m, &mode) in scn.sweep.modes.iter().enumerate() {
                let nominal = &sweep.result.curve(mode.as_str(), "nominal").unwrap().transmissibility;
                for r in &out.runs {
                    assert_eq!(r.draw, Draw::nominal(&scn));
                    assert_eq!(r.modes[m].status, Status::Ok, "{:?}", r.modes[m]);
                    assert_eq!(&r.modes[m].transmissibility, nominal, "{form:?} {mode:?} plant {}", r.index);
                }
                let mr = &report.modes[m];
                assert_eq!(&mr.nominal_transmissibility, nominal);
                for band in [&mr.p5, &mr.p50, &mr.p95] {
                    assert_eq!(band.as_ref().unwrap(), nominal, "{form:?} {mode:?}");
                }
                assert_eq!(mr.counted, 3);
                assert!(mr.max_t.iter().all(|&t| t == mr.nominal_max_t));
            }
        }
    }

    #[test]
    fn threads_and_chunks_give_the_same_bits() {
        let scn = scenario("");
        let setup = Setup::new(&scn).unwrap();
        let one = run(&setup, 0..6, Some(1));
        let all = run(&setup, 0..6, None);
        // Chunks through the byte encoding, out of order, as from Dask workers.
        let mut chunks = Vec::new();
        for r in [4..6, 0..1, 1..4] {
            chunks.extend(decode_runs(&scn, &encode_runs(&scn, &run(&setup, r, Some(2)).runs)).unwrap());
        }
        assert_eq!(one.runs, all.runs);
        // The byte encoding keeps every run exactly, the oracle's included.
        assert!(one.runs.iter().all(|r| r.oracle.as_ref().is_some_and(|o| o.status == Status::Ok)));
        assert_eq!(decode_runs(&scn, &encode_runs(&scn, &one.runs)).unwrap(), one.runs);
        let a = aggregate(&setup, &one.runs, 0..6).unwrap().to_json().unwrap();
        let b = aggregate(&setup, &all.runs, 0..6).unwrap().to_json().unwrap();
        let c = aggregate(&setup, &chunks, 0..6).unwrap().to_json().unwrap();
        assert_eq!(a, b);
        assert_eq!(a, c);
        let r = aggregate(&setup, &chunks, 0..6).unwrap();
        assert!(r.completed && r.plants_done == 6);
        // The default spread moves |T|: the bands are not one curve.
        let h = r.mode("hybrid").unwrap();
        assert!(h.p95.as_ref().unwrap()[0] > h.p5.as_ref().unwrap()[0]);
        // Results of another scenario, or twice the same plant, are refused.
        let mut other = scn.clone();
        other.uncertainty.seed = 9;
        assert!(decode_runs(&other, &encode_runs(&scn, &one.runs))
            .unwrap_err()
            .to_string()
            .contains("different scenario"));
        let twice: Vec<PlantRun> = one.runs.iter().chain(&one.runs[..1]).cloned().collect();
        assert!(aggregate(&setup, &twice, 0..6).unwrap_err().to_string().contains("twice"));
        // Another spec aggregates the same results (nothing to run again).
        let mut strict = scn.clone();
        // Below what any plant reaches at 10 Hz (the sensors' noise alone leaves about 6e-5).
        strict.uncertainty.spec_max_t = 1e-6;
        strict.uncertainty.spec_band_hz = [10.0, 10.0];
        let again = decode_runs(&strict, &encode_runs(&scn, &one.runs)).unwrap();
        let s = aggregate(&Setup::new(&strict).unwrap(), &again, 0..6).unwrap();
        assert_eq!(s.mode("hybrid").unwrap().passed, 0);
        assert_eq!(s.mode("hybrid").unwrap().p50, h.p50);
        // Missing plants: an incomplete report over the others.
        let part = aggregate(&setup, &one.runs[..4], 0..6).unwrap();
        assert!(!part.completed && part.plants_done == 4);
    }

    #[test]
    fn the_oracle_is_hybrid_fixed_designed_on_each_drawn_plant() {
        let modes = "[sweep]\nmodes = [\"hybrid\", \"hybrid-fixed\"]\n";
        let text = |extra: &str| {
            format!(
                "{}{extra}",
                SMALL.replace("[sweep]\n", modes).replace("modes = [\"uncontrolled\", \"linear\", \"hybrid\"]\n", "")
            )
        };
        // Draws equal to the nominal plant: the nominal design is the truth, so hybrid-fixed
        // is its own oracle, bit for bit: ratio exactly 1 on every plant.
        let scn = Scenario::from_toml(&format!("{}{ZERO_WIDTH}", text("")), None).unwrap();
        let setup = Setup::new(&scn).unwrap();
        let out = run(&setup, 0..3, None);
        let r = aggregate(&setup, &out.runs, 0..3).unwrap();
        let fixed = r.mode("hybrid-fixed").unwrap().oracle_ratio.clone().unwrap();
        assert_eq!(fixed.max_ratio, vec![1.0; 3]);
        assert_eq!(fixed.nominal_max_ratio, 1.0);
        assert_eq!(fixed.p50.unwrap(), vec![1.0; 2]);
        // The default spread: the oracle is hybrid-fixed run on a `[design] model = "truth"`
        // scenario, plant by plant (the same run path), and there that mode is the oracle.
        let scn = Scenario::from_toml(&text(""), None).unwrap();
        let truth = Scenario::from_toml(&text("[design]\nmodel = \"truth\"\n"), None).unwrap();
        let (setup, truth_setup) = (Setup::new(&scn).unwrap(), Setup::new(&truth).unwrap());
        assert!(oracle_runs(&scn) && !oracle_runs(&truth));
        let (a, b) = (run(&setup, 0..4, None), run(&truth_setup, 0..4, None));
        for (x, y) in a.runs.iter().zip(&b.runs) {
            assert_eq!(x.oracle.as_ref(), Some(&y.modes[1]), "plant {}", x.index);
            assert!(y.oracle.is_none());
        }
        let (ra, rb) = (aggregate(&setup, &a.runs, 0..4).unwrap(), aggregate(&truth_setup, &b.runs, 0..4).unwrap());
        let own = rb.mode("hybrid-fixed").unwrap().oracle_ratio.clone().unwrap();
        assert_eq!(own.max_ratio, vec![1.0; 4]);
        // Against it, the law designed on the nominal model differs on every drawn plant (the
        // draws move M by -20/+50 %, K, C0 ...): measured 1.03-2.06x at 5 and 10 Hz here (two
        // frequencies, 1 s settling; the reference grid gives 18-411x, `havis robustness`).
        // An oracle designed on the nominal model instead would give exactly 1.
        let nominal_law = ra.mode("hybrid-fixed").unwrap().oracle_ratio.clone().unwrap();
        assert_eq!(nominal_law.index, vec![0, 1, 2, 3]);
        assert!(nominal_law.max_ratio.iter().all(|&x| x != 1.0), "{:?}", nominal_law.max_ratio);
        let q = nominal_law.quantiles.unwrap();
        assert!(q.max > 1.5, "{q:?}");
        assert_eq!(q.max, nominal_law.worst.as_ref().unwrap().max_ratio);
        assert!(q.p5 <= q.p50 && q.p50 <= q.p95 && q.p95 <= q.max);
        // Results with and without an oracle run do not mix.
        assert!(aggregate(&truth_setup, &a.runs, 0..4).unwrap_err().to_string().contains("oracle"));
        // `[sweep] oracle = false`: no oracle run, no ratio, whatever the design model.
        for extra in ["", "[design]\nmodel = \"truth\"\n"] {
            let off =
                Scenario::from_toml(&text(extra).replace("[sweep]\n", "[sweep]\noracle = false\n"), None).unwrap();
            let setup = Setup::new(&off).unwrap();
            let out = run(&setup, 0..2, None);
            assert!(out.runs.iter().all(|r| r.oracle.is_none()));
            let r = aggregate(&setup, &out.runs, 0..2).unwrap();
            assert!(r.oracle.is_none() && r.modes.iter().all(|m| m.oracle_ratio.is_none()), "{extra}");
        }
    }

    #[test]
    fn unstable_plants_are_reported_and_not_averaged() {
        // The tuned loop loses stability between 3x and 5x the nominal force constant.
        let scn = scenario("force_constant_n_per_a = { dist = \"uniform\", low = 0.0, high = 500.0 }\n");
        let setup = Setup::new(&scn).unwrap();
        let out = run(&setup, 0..6, None);
        let report = aggregate(&setup, &out.runs, 0..6).unwrap();
        let lin = scn.sweep.modes.iter().position(|&m| m == Mode::Linear).unwrap();
        let mut unstable = Vec::new();
        for r in &out.runs {
            let (p, _) = r.draw.apply(&scn);
            let st =
                DigitalLoop::new(&LoopPlant::OneDof(p), &setup.controllers.coeffs, &setup.controllers.linear_gains)
                    .unwrap()
                    .verdict()
                    .unwrap();
            assert_eq!(st.stable, r.modes[lin].status == Status::Ok, "plant {}: {:?}", r.index, r.modes[lin]);
            if !st.stable {
                unstable.push(r.index);
                assert_eq!(r.modes[lin].status, Status::Unstable);
                assert!(r.modes[lin].transmissibility.is_empty(), "not simulated");
            }
        }
        assert!(!unstable.is_empty() && unstable.len() < 6, "{unstable:?}");
        let m = report.mode("linear").unwrap();
        assert_eq!(m.excluded.iter().map(|e| e.index).collect::<Vec<_>>(), unstable);
        assert!(m.excluded.iter().all(|e| e.reason == "unstable" && e.spectral_radius.unwrap() > 1.0));
        assert_eq!(m.counted as usize, 6 - unstable.len());
        assert!(m.max_t_index.iter().all(|i| !unstable.contains(i)));
        // The bands are the percentiles of the stable plants alone.
        for i in 0..2 {
            let col = sorted(
                out.runs
                    .iter()
                    .filter(|r| !unstable.contains(&r.index))
                    .map(|r| r.modes[lin].transmissibility[i])
                    .collect(),
            );
            assert_eq!(m.p50.as_ref().unwrap()[i], percentile(&col, 50.0));
            assert_eq!(m.p95.as_ref().unwrap()[i], percentile(&col, 95.0));
        }
        // An unstable plant fails the spec.
        assert!(m.passed as usize <= 6 - unstable.len());
        // No NaN anywhere (it would be a JSON null): the unstable plants are listed, not measured.
        assert!(!report.to_json().unwrap().contains("null"));
        // The uncontrolled (passive) plant is stable whatever KE: every plant counted.
        assert_eq!(report.mode("uncontrolled").unwrap().counted, 6);
    }

    #[test]
    fn percentiles_interpolate_between_order_statistics() {
        let x = [1.0, 2.0, 4.0, 8.0, 16.0];
        assert_eq!(percentile(&x, 0.0), 1.0);
        assert_eq!(percentile(&x, 50.0), 4.0);
        assert_eq!(percentile(&x, 100.0), 16.0);
        // numpy.percentile([1, 2, 4, 8, 16], 95) = 8 + 0.8 * 8.
        assert!((percentile(&x, 95.0) - 14.4).abs() < 1e-12);
        assert_eq!(percentile(&[3.0], 5.0), 3.0);
        assert!(percentile(&[], 5.0).is_nan());
    }

    /// The JSON of a plant record keeps one key per `[plant]` key (what the Python tests
    /// feed back into `havis.Plant.from_dict`), plus the noise and the two derived values,
    /// and reads back to the same record.
    #[test]
    fn plant_record_json_has_the_plant_keys() {
        let s = scenario("mass_kg = { dist = \"uniform\", low = 10.0, high = 20.0 }\n");
        let rec = PlantRecord::of(&s, &draw(&s, 3));
        assert!(rec.plant.mass_kg >= 1.1 * 72.0 - 1e-9 && rec.plant.mass_kg <= 1.2 * 72.0 + 1e-9, "{rec:?}");
        let v = serde_json::to_value(&rec).unwrap();
        let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        let plant = serde_json::to_value(PlantParams::REFERENCE).unwrap();
        let mut want: Vec<&str> = plant.as_object().unwrap().keys().map(String::as_str).collect();
        want.extend(["natural_frequency_hz", "noise_rms_mps2", "stiffness_n_per_m"]);
        want.sort_unstable();
        assert_eq!(keys, want);
        assert_eq!(keys.len(), 16);
        assert_eq!(v["mass_kg"], rec.plant.mass_kg);
        assert_eq!(serde_json::from_value::<PlantRecord>(v).unwrap(), rec);
    }
}
