//! `havis.sweep`: the stepped-sine sweep of the reference experiment (Figure 10).
//!
//! # Design
//! The scenario is resolved and overridden (form, modes, plants) while the GIL is held;
//! then `Setup::new` (gain tuning) and `havis_sim::sweep::run_sweep` (rayon inside) run with
//! the GIL released, without a log. Defaults are the CLI's: `sweep()` is `havis sweep`.
//! No cancellation from Python: the cancel flag stays clear (a KeyboardInterrupt is seen when
//! the call returns).

use crate::args::sim_err;
use std::sync::atomic::AtomicBool;

use havis_sim::evaluate::RATIO_BANDS_HZ;
use havis_sim::mcap_log::LogWriter;
use havis_sim::output::{RatioSummary, SweepCurve};
use havis_sim::setup::Setup;
use havis_sim::sweep::{run_sweep, SweepOptions, SweepOutcome};
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args;

/// Run the stepped-sine sweep of a scenario, as `havis sweep` does (without writing files):
/// 0.5..50 Hz in 0.5 Hz steps, every mode on every plant, settle 5 s, lock-in over 2 s, by
/// default. The GIL is released while it runs (it uses every core through rayon).
///
/// Arguments:
///   config: None (the reference scenario), a TOML file path, or TOML text.
///   form: override sweep.form: "continuous" (one run per mode and plant, the network
///     learning on from step to step; the paper's experiment) or "independent".
///   modes: override sweep.modes, a list of mode names (of havis.MODES).
///   plants: override sweep.plants, a list of "nominal", "drifted".
///
/// Returns a dict: "freq_hz" (array, Hz), "curves" (dict "<mode>_<plant>" -> |X1/X0|
/// array; NaN where a point was not reached), "oracle" (dict "<plant>" -> the oracle's
/// |X1/X0|: hybrid-fixed designed on that plant; empty with sweep.oracle = false or when
/// the design model is the truth and hybrid-fixed was swept), "oracle_ratio" and
/// "fixed_ratio" (dict "<mode>_<plant>" -> |T| over the oracle's, over hybrid-fixed's on the
/// design model, per frequency; only the curves that have that reference),
/// "oracle_summary" and "fixed_summary" (dict "<mode>_<plant>" -> {"max", "max_hz",
/// "band_ratio": the ratio of the band medians over "ratio_bands_hz"}), "ratio_bands_hz"
/// (the bands of havis evaluate's ratios, Hz), "tuned_gains" (dict by gain name, or None
/// when the scenario gives fixed gains), "completed" (bool), "points_done", "points_total",
/// "steps" (closed-loop steps simulated), the same of the oracle ("oracle_points_done",
/// "oracle_points_total", "oracle_steps"), and "oracle_notes" (why an oracle did not run
/// where it should have). Raises ValueError for a bad scenario or override.
#[pyfunction]
#[pyo3(signature = (config=None, form=None, modes=None, plants=None))]
pub fn sweep<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    form: Option<&str>,
    modes: Option<&Bound<'py, PyAny>>,
    plants: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let (mut scenario, _) = args::scenario(config)?;
    if let Some(f) = form {
        scenario.sweep.form = args::form(f)?;
    }
    if let Some(m) = args::names(modes, "modes", args::mode)? {
        scenario.sweep.modes = m;
    }
    if let Some(p) = args::names(plants, "plants", args::variant)? {
        scenario.sweep.plants = p;
    }
    scenario.validate().map_err(|e| PyValueError::new_err(e.to_string()))?;
    let (setup, outcome) = py
        .detach(move || -> Result<(Setup, SweepOutcome), havis_sim::Error> {
            let setup = Setup::new(&scenario)?;
            let cancel = AtomicBool::new(false);
            let mut progress = |_: usize, _: usize| {};
            let opts = SweepOptions { cancel: &cancel, progress: &mut progress };
            let outcome = run_sweep(&setup, opts, None::<&mut LogWriter<std::fs::File>>)?;
            Ok((setup, outcome))
        })
        .map_err(sim_err)?;
    let d = PyDict::new(py);
    d.set_item("freq_hz", PyArray1::from_vec(py, outcome.result.freq_hz.clone()))?;
    let curves = PyDict::new(py);
    for c in &outcome.result.curves {
        curves.set_item(c.name(), PyArray1::from_slice(py, &c.transmissibility))?;
    }
    d.set_item("curves", curves)?;
    // The references (the same Rust result as `havis sweep`'s JSON): the oracle's |T| per
    // plant, and per curve its ratios per frequency and their summaries.
    let oracle = PyDict::new(py);
    for o in &outcome.result.oracle {
        oracle.set_item(&o.plant, PyArray1::from_slice(py, &o.transmissibility))?;
    }
    d.set_item("oracle", oracle)?;
    let (r, m) = references(py, &outcome.result.curves, |c| (&c.oracle_ratio, c.oracle_summary.as_ref()))?;
    d.set_item("oracle_ratio", r)?;
    d.set_item("oracle_summary", m)?;
    let (r, m) = references(py, &outcome.result.curves, |c| (&c.fixed_ratio, c.fixed_summary.as_ref()))?;
    d.set_item("fixed_ratio", r)?;
    d.set_item("fixed_summary", m)?;
    let bands: Vec<Vec<f64>> = RATIO_BANDS_HZ.iter().map(|b| b.to_vec()).collect();
    d.set_item("ratio_bands_hz", bands)?;
    match &setup.tuned {
        Some(t) => {
            let g = PyDict::new(py);
            for (k, v) in &t.by_name {
                g.set_item(*k, *v)?;
            }
            d.set_item("tuned_gains", g)?;
        }
        None => d.set_item("tuned_gains", py.None())?,
    }
    d.set_item("completed", outcome.completed)?;
    d.set_item("points_done", outcome.points_done)?;
    d.set_item("points_total", outcome.points_total)?;
    d.set_item("steps", outcome.steps)?;
    d.set_item("oracle_points_done", outcome.oracle_points_done)?;
    d.set_item("oracle_points_total", outcome.oracle_points_total)?;
    d.set_item("oracle_steps", outcome.oracle_steps)?;
    d.set_item("oracle_notes", outcome.result.oracle_notes.clone())?;
    Ok(d)
}

/// The ratios of the curves that have a reference (`pick`: the ratio per frequency and its
/// summary) as two dicts by curve name: the arrays, and {"max", "max_hz", "band_ratio"}.
fn references<'py>(
    py: Python<'py>,
    curves: &[SweepCurve],
    pick: impl Fn(&SweepCurve) -> (&Vec<f64>, Option<&RatioSummary>),
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
    let (ratios, summaries) = (PyDict::new(py), PyDict::new(py));
    for c in curves {
        if let (ratio, Some(s)) = pick(c) {
            ratios.set_item(c.name(), PyArray1::from_slice(py, ratio))?;
            let e = PyDict::new(py);
            e.set_item("max", s.max)?;
            e.set_item("max_hz", s.max_hz)?;
            e.set_item("band_ratio", PyArray1::from_slice(py, &s.band_ratio))?;
            summaries.set_item(c.name(), e)?;
        }
    }
    Ok((ratios, summaries))
}
