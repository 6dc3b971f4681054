//! `havis.family`, `havis.family_run`, `havis.family_report`: the floor family, locally or on
//! a Dask cluster.
//!
//! # Design
//! The halves of `havis_sim::family` as they are: `family_run(floor, config, options)` runs
//! one floor's curves and returns its rows as bytes (floats as IEEE bits, tagged with a
//! fingerprint of scenario and options), `family_report(config, options, results)` turns
//! rows into the report. A floor depends only on (scenario, options, index) and the report
//! only on the sorted rows, so running floors on any workers gives the same bits.
//! `family(...)` runs every floor here (rayon, GIL released, Ctrl-C stops it) or, given a
//! `dask.distributed.Client`, maps the floors over the workers with `client.map`. The
//! options travel as JSON text; the report comes back as `family.json`'s content (a dict of
//! lists, read by Python's `json`): the same Rust functions as `havis family`.

use std::sync::atomic::AtomicU64;

use havis_sim::config::Scenario;
use havis_sim::family::{
    encode_rows, oracle_setup, report_of_encoded, run_family, run_floor, FamilyOptions, FamilyReport, FamilyRun,
};
use havis_sim::setup::Setup;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::args::{self, sim_err};

/// The family's options from the keyword arguments (each checked, naming it).
#[allow(clippy::too_many_arguments)] // the Python keywords, one each
fn options(
    s: &Scenario,
    floors: Option<usize>,
    classes: Option<Vec<String>>,
    population: Option<u64>,
    seed: Option<u64>,
    levels_mps2: Option<(f64, f64)>,
    modes: Option<&Bound<'_, PyAny>>,
) -> PyResult<FamilyOptions> {
    let mut o = FamilyOptions::default_for(s);
    if let Some(n) = floors {
        o.floors_per_class = n;
    }
    if let Some(c) = classes {
        o.classes = c;
    }
    if let Some(p) = population {
        o.population = p;
    }
    if let Some(v) = seed {
        o.seed = v;
    }
    if let Some((lo, hi)) = levels_mps2 {
        o.level_mps2 = [lo, hi];
    }
    if let Some(m) = args::names(modes, "modes", args::mode)? {
        o.modes = m;
    }
    o.validate().map_err(sim_err)?;
    Ok(o)
}

fn parse_options(text: &str) -> PyResult<FamilyOptions> {
    let o: FamilyOptions =
        serde_json::from_str(text).map_err(|e| PyValueError::new_err(format!("options: not family options: {e}")))?;
    o.validate().map_err(sim_err)?;
    Ok(o)
}

fn report_dict<'py>(py: Python<'py>, r: &FamilyReport) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(r).map_err(|e| PyValueError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// Every mode on a drawn family of floors and plants, each curve against the oracle
/// (`hybrid-fixed` designed on the simulated plant), its fixed law (`hybrid-fixed`) and the
/// plain feedforward, as `havis family` does (without writing files).
///
/// Arguments:
///   config: None (the reference scenario), a TOML file path, or TOML text: the plant model,
///     `[design]`, `[evaluate]` (settle_s, duration_s, sensors, plants), `[uncertainty]`.
///   floors: floors drawn per class (1..=64, default 2).
///   classes: list of "slope", "tones", "vc", "nlnm", "nhnm" (default all).
///   population: drawn plants of `[uncertainty]` beside `[evaluate] plants` (default 0).
///   seed: seed of the floors' draws (default the scenario's).
///   levels_mps2: (low, high) range of the broadband rms levels, m/s^2 (default (1e-3, 0.3)).
///   modes: list of modes (default hybrid, hybrid-fixed, feedforward, fxlms, hybrid-paper).
///   settle_s, duration_s: override evaluate.settle_s / evaluate.duration_s.
///   client: None (run here, every core, GIL released; Ctrl-C stops it) or a
///     dask.distributed.Client: one task per floor (havis.family_run), gathered and
///     reported here.
///
/// Returns family.json's content as a dict: "floors", "plants", "cases" (per floor, plant and
/// mode: "band_median_h1", "oracle_ratio", "fixed_ratio", "feedforward_ratio",
/// "noise_limited", "coil_rms_v", "saturated_fraction", "inside_limits"), "summary" (worst
/// and median band ratio per floor class, plant kind and mode), "criteria", "complete".
#[pyfunction]
#[pyo3(signature = (config=None, floors=None, classes=None, population=None, seed=None, levels_mps2=None,
    modes=None, settle_s=None, duration_s=None, client=None))]
#[allow(clippy::too_many_arguments)] // the Python keywords, one each
pub fn family<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    floors: Option<usize>,
    classes: Option<Vec<String>>,
    population: Option<u64>,
    seed: Option<u64>,
    levels_mps2: Option<(f64, f64)>,
    modes: Option<&Bound<'py, PyAny>>,
    settle_s: Option<f64>,
    duration_s: Option<f64>,
    client: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let (mut scenario, _) = args::scenario(config)?;
    if let Some(v) = settle_s {
        scenario.evaluate.settle_s = v;
    }
    if let Some(v) = duration_s {
        scenario.evaluate.duration_s = v;
    }
    scenario.validate().map_err(|e| PyValueError::new_err(e.to_string()))?;
    let opts = options(&scenario, floors, classes, population, seed, levels_mps2, modes)?;
    let report = match client {
        None => args::interruptible(py, |cancel| -> Result<FamilyReport, havis_sim::Error> {
            let setup = Setup::new(&scenario)?;
            let progress = AtomicU64::new(0);
            run_family(&setup, &opts, &[], &FamilyRun { progress: &progress, stop: cancel })
        })?
        .map_err(sim_err)?,
        Some(client) => {
            args::check_client(client, &["map", "gather"])?;
            let text = havis_sim::robustness::scenario_toml(&scenario).map_err(sim_err)?;
            let opts_text = serde_json::to_string(&opts).map_err(|e| PyValueError::new_err(e.to_string()))?;
            let indices: Vec<usize> = (0..opts.floors().len()).collect();
            let func = py.import("havis")?.getattr("family_run")?;
            let kwargs = PyDict::new(py);
            kwargs.set_item("config", &text)?;
            kwargs.set_item("options", &opts_text)?;
            kwargs.set_item("pure", true)?;
            let futures = client.call_method("map", (func, indices), Some(&kwargs))?;
            let chunks = args::byte_chunks(&client.call_method1("gather", (futures,))?, "family_run")?;
            py.detach(|| report_of_encoded(&Setup::new(&scenario)?, &opts, &chunks)).map_err(sim_err)?
        }
    };
    report_dict(py, &report)
}

/// Run floor `floor` of a family and return its rows as bytes for havis.family_report: the
/// task a Dask worker runs (the index first, for client.map).
///
/// Arguments:
///   floor: the floor's index (0 .. floors per class x classes).
///   config: None, a TOML file path, or TOML text.
///   options: the family's options as JSON text (what havis.family sends).
#[pyfunction]
#[pyo3(signature = (floor, config=None, options=None))]
pub fn family_run<'py>(
    py: Python<'py>,
    floor: usize,
    config: Option<&Bound<'py, PyAny>>,
    options: Option<&str>,
) -> PyResult<Bound<'py, PyBytes>> {
    let (scenario, _) = args::scenario(config)?;
    let opts = match options {
        Some(t) => parse_options(t)?,
        None => FamilyOptions::default_for(&scenario),
    };
    let n = opts.floors().len();
    if floor >= n {
        return Err(PyValueError::new_err(format!("floor = {floor}: the family has floors 0..{n}")));
    }
    let bytes = py
        .detach(|| -> Result<Vec<u8>, havis_sim::Error> {
            let setup = Setup::new(&scenario)?;
            let oracle = oracle_setup(&setup)?;
            let (progress, stop) = (AtomicU64::new(0), std::sync::atomic::AtomicBool::new(false));
            let rows = run_floor(&setup, &oracle, &opts, floor, &[], &FamilyRun { progress: &progress, stop: &stop })?;
            Ok(encode_rows(&scenario, &opts, &rows))
        })
        .map_err(sim_err)?;
    Ok(PyBytes::new(py, &bytes))
}

/// The report of havis.family_run's results (a list of bytes, any order): the dict of
/// havis.family. Results of another scenario or other options are refused (ValueError).
#[pyfunction]
#[pyo3(signature = (config, options, results))]
pub fn family_report<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    options: &str,
    results: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let (scenario, _) = args::scenario(config)?;
    let opts = parse_options(options)?;
    let chunks = args::byte_chunks(results, "family_run")?;
    let r = py.detach(|| report_of_encoded(&Setup::new(&scenario)?, &opts, &chunks)).map_err(sim_err)?;
    report_dict(py, &r)
}
