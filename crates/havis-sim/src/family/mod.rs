//! The floor family: which controller for which floor. Every mode on a family of drawn
//! floors and plants, each curve against the oracle, the fixed law and the plain feedforward.
//!
//! # Design
//! - **Floors** ([`floors`]): `floors_per_class` floors of each class (slope, tones, VC,
//!   NLNM- and NHNM-shaped), every value drawn from the family's seed, levels stratified over
//!   [`FamilyOptions::level_mps2`]; plus any records. Each floor is synthesised once, in its
//!   own task, for the whole run (`[evaluate] settle_s + duration_s`), and shared by all its
//!   curves as a record (the record path of [`crate::evaluate`]); memory is the floors in
//!   flight (one per worker, 2.4 MB per 150 s at 2 kHz).
//! - **Plants**: `[evaluate] plants` (nominal, drifted) and `population` plants of the
//!   `[uncertainty]` population ([`crate::robustness::draw`]: plant `i` depends only on
//!   `i`), of the scenario's plant model (`linear`, `nonlinear`, `rig`). The evaluation's
//!   sensors (`[evaluate] sensors`) everywhere: a drawn plant keeps its mechanics, not its
//!   drawn accelerometer noise.
//! - **Curves**: on each (floor, plant), every mode of [`FamilyOptions::modes`] designed on
//!   the `[design]` model, plus the **oracle**: `hybrid-fixed` designed on that plant
//!   (`[design] model = "truth"`; not run where the design already is that plant: there
//!   `hybrid-fixed` is the oracle). All curves of all floors run in parallel (rayon), each
//!   one settle + measure as [`crate::evaluate::run_curve_on`] does.
//! - **Figures** ([`mod@report`]): per curve the median |H1| per band (1-3 / 3-10 / 10-30 /
//!   30-50 Hz) and its ratio to the oracle, to the fixed law (`hybrid-fixed`) and to the
//!   plain feedforward on the same floor and plant; per (floor class, plant kind, mode) the
//!   worst and median band ratio. A (floor, plant) is **outside the limits** when one of
//!   its references (oracle, fixed law, feedforward) has the coil at its voltage limit in
//!   more than [`SATURATION_LIMIT`] of the samples (the actuator's authority) or counted a
//!   fault (a mode that clips where they do not fails on its own, and its ratios show it);
//!   a band is **noise-limited** for a curve when both its and the oracle's median coherence
//!   there are below [`COHERENCE_LIMIT`] (the payload's floor-driven motion is under the
//!   sensors' noise in both: the two H1 are noise estimates; a curve the sensors resolve is
//!   counted against an oracle they do not, whose H1 is unbiased if scattered). Worst and
//!   median are over the cases inside the limits and the bands not noise-limited; both
//!   counts are reported.
//! - **Transport** ([`run_floor`], [`encode_rows`], [`decode_rows`], [`report()`],
//!   [`report_of_encoded`]): one floor's rows depend only on (scenario, options, floor
//!   index), as bytes with every float as its IEEE bits, so a Dask cluster can run floors
//!   anywhere and the report is the same bits.

pub mod floors;
pub mod report;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use havis_core::controller::Mode;
use havis_core::params::PlantParams;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{DesignModel, PlantVariant, Scenario};
use crate::evaluate::{band_medians, run_curve_on, EvalOptions};
use crate::record::RecordView;
use crate::setup::Setup;
use crate::source::RecordInput;
use crate::Error;
pub use floors::{FloorClass, FloorSpec};
pub use report::{report, FamilyCase, FamilyReport, FamilySummary};

/// The modes a family runs by default: the default hybrid, its fixed law, the plain
/// feedforward, fxlms and the paper's hybrid.
pub const FAMILY_MODES: [Mode; 5] =
    [Mode::Hybrid, Mode::HybridFixed, Mode::Feedforward, Mode::Fxlms, Mode::HybridPaper];

/// A (floor, plant) with the coil at its limit in more than this fraction of the samples is
/// outside the actuator's authority (0.1 %: a clipped command adds broadband error that no
/// law removes; below it the clipping's error is under the estimates' 8 % scatter).
pub const SATURATION_LIMIT: f64 = 1e-3;

/// A band where both a curve's and the oracle's median coherence are below this is
/// noise-limited: H1's relative scatter per bin is `sqrt((1 - g) / (2 g n_avg))`, and at
/// g = 0.5 the payload's motion driven by the floor is as large as what the sensors add.
pub const COHERENCE_LIMIT: f64 = 0.5;

/// What a family runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FamilyOptions {
    /// Floors drawn per class.
    pub floors_per_class: usize,
    /// The synthesised classes (names of [`FloorClass`]).
    pub classes: Vec<String>,
    /// Drawn plants of the `[uncertainty]` population, beside `[evaluate] plants`.
    pub population: u64,
    /// Seed of the floors' draws.
    pub seed: u64,
    /// Range of the broadband rms levels, m/s^2 (VC floors: their class's level).
    pub level_mps2: [f64; 2],
    /// Modes (`hybrid-fixed` and `feedforward` are added when missing: the references).
    pub modes: Vec<Mode>,
}

impl FamilyOptions {
    /// The default family of a scenario: two floors of each class, levels over 2.5 decades
    /// from 1e-3 m/s^2 (a quiet laboratory floor, VC-C-like) to 0.3 m/s^2 (beyond the coil's
    /// authority on steep spectra: the family shows where it saturates), the nominal and
    /// drifted plants, the scenario's seed.
    pub fn default_for(scenario: &Scenario) -> Self {
        Self {
            floors_per_class: 2,
            classes: FloorClass::SYNTHESISED.iter().map(|c| c.as_str().to_string()).collect(),
            population: 0,
            seed: scenario.seed,
            level_mps2: [1e-3, 0.3],
            modes: FAMILY_MODES.to_vec(),
        }
    }

    /// Check every field, naming it and its allowed range.
    pub fn validate(&self) -> Result<(), Error> {
        if !(1..=64).contains(&self.floors_per_class) {
            return Err(Error::invalid(
                "family.floors_per_class",
                format!("family.floors_per_class = {}: allowed 1..=64", self.floors_per_class),
            ));
        }
        for c in &self.classes {
            if FloorClass::parse(c).is_none() {
                let names: Vec<&str> = FloorClass::SYNTHESISED.iter().map(|c| c.as_str()).collect();
                return Err(Error::invalid(
                    "family.classes",
                    format!("family.classes: class {c:?}: allowed {}", names.join(", ")),
                ));
            }
        }
        if self.population > 10_000 {
            return Err(Error::invalid(
                "family.population",
                format!("family.population = {}: allowed 0..=10000", self.population),
            ));
        }
        let [lo, hi] = self.level_mps2;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= 100.0) {
            return Err(Error::invalid(
                "family.level_mps2",
                format!("family.level_mps2 = [{lo}, {hi}]: allowed 0 < low <= high <= 100 m/s^2"),
            ));
        }
        if self.modes.is_empty() {
            return Err(Error::invalid("family.modes", "family.modes = []: give at least one mode"));
        }
        Ok(())
    }

    /// The modes run: the options' with the references added.
    pub fn run_modes(&self) -> Vec<Mode> {
        let mut m = self.modes.clone();
        for r in [Mode::HybridFixed, Mode::Feedforward] {
            if !m.contains(&r) {
                m.push(r);
            }
        }
        m
    }

    /// The drawn floors, class by class.
    pub fn floors(&self) -> Vec<FloorSpec> {
        let n = self.floors_per_class;
        self.classes
            .iter()
            .filter_map(|c| FloorClass::parse(c))
            .flat_map(|c| (0..n).map(move |i| (c, i)))
            .map(|(c, i)| floors::draw(c, i, n, self.seed, self.level_mps2))
            .collect()
    }
}

/// A plant of the family.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FamilyPlant {
    /// `"nominal"`, `"drifted"` or `"draw 7"`.
    pub label: String,
    /// `"nominal"`, `"drifted"` or `"population"`.
    pub kind: &'static str,
    /// Its parameters.
    #[serde(skip)]
    pub params: PlantParams,
}

/// The plants of a family: `[evaluate] plants`, then the population's draws (a draw the
/// plant model refuses is left out and named in the returned notes).
pub fn plants(setup: &Setup, opts: &FamilyOptions) -> (Vec<FamilyPlant>, Vec<String>) {
    let scn = &setup.scenario;
    let mut out: Vec<FamilyPlant> = scn
        .evaluate
        .plants
        .iter()
        .map(|&v| FamilyPlant { label: v.as_str().into(), kind: v.as_str(), params: scn.plant.params_for(v) })
        .collect();
    let mut notes = Vec::new();
    for i in 0..opts.population {
        let (p, _) = crate::robustness::draw(scn, i).apply(scn);
        match p.validate() {
            Ok(()) => out.push(FamilyPlant { label: format!("draw {i}"), kind: "population", params: p }),
            Err(e) => notes.push(format!("draw {i} left out: plant.{e}")),
        }
    }
    (out, notes)
}

/// One curve's figures.
#[derive(Clone, Debug, PartialEq)]
pub struct FamilyRow {
    /// Floor index (in [`FamilyOptions::floors`], then the records).
    pub floor: usize,
    /// Plant index (in [`plants`]).
    pub plant: usize,
    /// The mode; the oracle is `hybrid-fixed` with `oracle` set.
    pub mode: Mode,
    /// The oracle's curve.
    pub oracle: bool,
    /// Median |H1| per band ([`crate::evaluate::RATIO_BANDS_HZ`]).
    pub band_median_h1: Vec<f64>,
    /// Median coherence per band.
    pub band_coherence: Vec<f64>,
    /// rms coil voltage, V.
    pub coil_rms_v: f64,
    /// Fraction of samples at the voltage limit.
    pub saturated_fraction: f64,
    /// Faults counted.
    pub faults: u32,
}

/// The curves of one (floor, plant): `(mode, oracle)`.
fn curves(setup: &Setup, opts: &FamilyOptions, plant: &FamilyPlant) -> Vec<(Mode, bool)> {
    let mut c: Vec<(Mode, bool)> = opts.run_modes().into_iter().map(|m| (m, false)).collect();
    let design_is_truth = match &setup.scenario.design.model {
        DesignModel::Truth => true,
        DesignModel::Nominal => plant.params == setup.scenario.plant.params(),
        DesignModel::File(_) => false,
    };
    if !design_is_truth {
        c.push((Mode::HybridFixed, true));
    }
    c
}

/// Run settings of a family.
pub struct FamilyRun<'a> {
    /// Samples done so far (progress).
    pub progress: &'a AtomicU64,
    /// Set to stop: runs end at their next sample.
    pub stop: &'a AtomicBool,
}

/// Total closed-loop samples of a family (for a progress bar), records included.
pub fn total_samples(setup: &Setup, opts: &FamilyOptions, records: &[RecordView<'_>]) -> u64 {
    let (ps, _) = plants(setup, opts);
    let per_floor: u64 = ps.iter().map(|p| curves(setup, opts, p).len() as u64).sum();
    let e = &setup.scenario.evaluate;
    let synth = setup.samples(e.settle_s + e.duration_s) * per_floor * opts.floors().len() as u64;
    let rec: u64 =
        records.iter().map(|r| (r.accel_mps2.len() as f64 * setup.fs_hz / r.rate_hz).round() as u64 * per_floor).sum();
    synth + rec
}

/// The rows of floor `index` (a synthesised floor, or record `index - floors` of `records`),
/// every curve in parallel.
pub fn run_floor(
    setup: &Setup,
    oracle: &Setup,
    opts: &FamilyOptions,
    index: usize,
    records: &[RecordView<'_>],
    run: &FamilyRun<'_>,
) -> Result<Vec<FamilyRow>, Error> {
    let specs = opts.floors();
    let e = &setup.scenario.evaluate;
    let synthesised;
    let view = match specs.get(index) {
        Some(spec) => {
            synthesised = floors::synthesise(spec, setup.fs_hz, e.settle_s + e.duration_s);
            RecordView { accel_mps2: &synthesised, rate_hz: setup.fs_hz }
        }
        None => *records.get(index - specs.len()).ok_or_else(|| {
            Error::invalid("family.floor", format!("floor {index}: the family has {}", specs.len() + records.len()))
        })?,
    };
    let (ps, _) = plants(setup, opts);
    let jobs: Vec<(usize, Mode, bool)> = ps
        .iter()
        .enumerate()
        .flat_map(|(i, p)| curves(setup, opts, p).into_iter().map(move |(m, o)| (i, m, o)))
        .collect();
    let eval = EvalOptions { progress: run.progress, stop: run.stop, log: None };
    jobs.par_iter()
        .enumerate()
        .map(|(k, &(pi, mode, is_oracle))| {
            let s = if is_oracle { oracle } else { setup };
            let label = if ps[pi].kind == "drifted" { PlantVariant::Drifted } else { PlantVariant::Nominal };
            let c = run_curve_on(s, (k, mode, label), &ps[pi].params, Some(RecordInput::Samples(view)), &eval)?;
            Ok(FamilyRow {
                floor: index,
                plant: pi,
                mode,
                oracle: is_oracle,
                band_coherence: band_medians(&c.freq_hz, &c.coherence),
                band_median_h1: c.band_median_h1,
                coil_rms_v: c.coil_rms_v,
                saturated_fraction: c.saturated_fraction,
                faults: c.faults,
            })
        })
        .collect()
}

/// The oracle's setup: the scenario designed on the simulated plant.
pub fn oracle_setup(setup: &Setup) -> Result<Setup, Error> {
    if setup.scenario.design.model == DesignModel::Truth {
        Ok(setup.clone())
    } else {
        setup.with_design(DesignModel::Truth)
    }
}

/// The whole family: every floor (synthesised, then `records`) in parallel, then the report.
/// A stop keeps the floors that finished (`complete: false`).
pub fn run_family(
    setup: &Setup,
    opts: &FamilyOptions,
    records: &[(String, RecordView<'_>)],
    run: &FamilyRun<'_>,
) -> Result<FamilyReport, Error> {
    opts.validate()?;
    let oracle = oracle_setup(setup)?;
    let views: Vec<RecordView<'_>> = records.iter().map(|r| r.1).collect();
    let n = opts.floors().len() + records.len();
    if n == 0 {
        return Err(Error::invalid("family.classes", "family.classes = [] and no records: the family has no floor"));
    }
    // A floor is whole when no stop was seen by its end; a cut one measured less than the
    // others and is dropped.
    let per_floor: Vec<(Result<Vec<FamilyRow>, Error>, bool)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let r = run_floor(setup, &oracle, opts, i, &views, run);
            (r, run.stop.load(Ordering::Relaxed))
        })
        .collect();
    let complete = !run.stop.load(Ordering::Relaxed);
    let mut rows = Vec::new();
    for (r, cut) in per_floor {
        match r {
            Ok(v) if !cut => rows.extend(v),
            Ok(_) => {}
            Err(_) if cut => {}
            Err(e) => return Err(e),
        }
    }
    let names: Vec<String> = records.iter().map(|r| r.0.clone()).collect();
    report(setup, opts, &rows, &names, complete)
}

/// Transport format of [`encode_rows`].
const WIRE_FORMAT: &str = "havis-family-rows/1";

#[derive(Serialize, Deserialize)]
struct WireRow {
    floor: usize,
    plant: usize,
    mode: Mode,
    oracle: bool,
    h1: Vec<u64>,
    coherence: Vec<u64>,
    coil: u64,
    saturated: u64,
    faults: u32,
}

#[derive(Serialize, Deserialize)]
struct Wire {
    format: String,
    fingerprint: u64,
    rows: Vec<WireRow>,
}

/// A fingerprint of what a family's rows depend on: the scenario and the options (FNV-1a of
/// their text).
fn fingerprint(scenario: &Scenario, opts: &FamilyOptions) -> u64 {
    let mut h = havis_core::digest::Fnv1a64::new();
    h.write(toml::to_string(scenario).unwrap_or_default().as_bytes());
    h.write(serde_json::to_string(opts).unwrap_or_default().as_bytes());
    h.finish()
}

/// The report of encoded rows ([`encode_rows`], from any workers, any order): complete when
/// every synthesised floor has rows.
pub fn report_of_encoded(setup: &Setup, opts: &FamilyOptions, chunks: &[Vec<u8>]) -> Result<FamilyReport, Error> {
    let mut rows = Vec::new();
    for c in chunks {
        rows.extend(decode_rows(&setup.scenario, opts, c)?);
    }
    let whole = (0..opts.floors().len()).all(|f| rows.iter().any(|r| r.floor == f));
    report(setup, opts, &rows, &[], whole)
}

/// Rows as bytes (JSON, floats as their IEEE bits): exact across processes.
pub fn encode_rows(scenario: &Scenario, opts: &FamilyOptions, rows: &[FamilyRow]) -> Vec<u8> {
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
    let wire = Wire {
        format: WIRE_FORMAT.into(),
        fingerprint: fingerprint(scenario, opts),
        rows: rows
            .iter()
            .map(|r| WireRow {
                floor: r.floor,
                plant: r.plant,
                mode: r.mode,
                oracle: r.oracle,
                h1: bits(&r.band_median_h1),
                coherence: bits(&r.band_coherence),
                coil: r.coil_rms_v.to_bits(),
                saturated: r.saturated_fraction.to_bits(),
                faults: r.faults,
            })
            .collect(),
    };
    serde_json::to_vec(&wire).unwrap_or_default()
}

/// [`encode_rows`] back; refuses another format, scenario or options.
pub fn decode_rows(scenario: &Scenario, opts: &FamilyOptions, bytes: &[u8]) -> Result<Vec<FamilyRow>, Error> {
    let wire: Wire = serde_json::from_slice(bytes).map_err(|e| Error::Transport(format!("not family rows: {e}")))?;
    if wire.format != WIRE_FORMAT {
        return Err(Error::Transport(format!("rows in format {:?}, expected {WIRE_FORMAT:?}", wire.format)));
    }
    if wire.fingerprint != fingerprint(scenario, opts) {
        return Err(Error::Transport(
            "rows of a different scenario or family (fingerprint differs): run and report with the same ones".into(),
        ));
    }
    let floats = |v: Vec<u64>| v.into_iter().map(f64::from_bits).collect::<Vec<f64>>();
    Ok(wire
        .rows
        .into_iter()
        .map(|r| FamilyRow {
            floor: r.floor,
            plant: r.plant,
            mode: r.mode,
            oracle: r.oracle,
            band_median_h1: floats(r.h1),
            band_coherence: floats(r.coherence),
            coil_rms_v: f64::from_bits(r.coil),
            saturated_fraction: f64::from_bits(r.saturated),
            faults: r.faults,
        })
        .collect())
}
