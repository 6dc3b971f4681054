//! `havis.evaluate`: the broadband evaluation of `havis evaluate`, as numpy arrays.
//!
//! # Design
//! Resolves the scenario and its overrides while the GIL is held, then runs
//! `havis_sim::evaluate::evaluate` (rayon inside) with the GIL released: the same function
//! as the CLI. A `base_acceleration` array is borrowed for the run (no copy) and checked as a
//! record file is. Arrays come back as float64 numpy arrays.

use crate::args::sim_err;
use std::sync::atomic::{AtomicBool, AtomicU64};

use havis_sim::evaluate::{evaluate as run_evaluate, EvalOptions, Evaluation};
use havis_sim::setup::Setup;
use havis_sim::source::RecordInput;
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::args;
use crate::simulate::record_view;

/// Every configured mode on every configured plant under broadband base motion, estimated
/// as `havis evaluate` does: Welch H1 and coherence of mass over base acceleration, the
/// payload's and the floor's 1/3-octave rms velocity, the VC class each meets.
///
/// Arguments:
///   config: None (the reference scenario: a VC-A floor, seismic sensors, 30 s settling and
///     120 s measured), a TOML file path, or TOML text.
///   base_acceleration: optional 1-D float64 numpy array of base acceleration, m/s^2, at
///     fs_hz: replaces the scenario's [excitation] (its length sets the duration; borrowed,
///     not copied).
///   fs_hz: its sampling rate, Hz (>= 160 Hz: twice the 80 Hz band).
///   modes, plants: override evaluate.modes / evaluate.plants (lists of names).
///   duration_s: override evaluate.duration_s.
///
/// Returns a dict: "excitation", "fs_hz", "settle_s", "duration_s", "band_hz" (exact
/// 1/3-octave centres), "band_label_hz" (nominal), "sensor_floor_band_velocity_mps",
/// "complete", and "curves": a list of dicts with "mode", "plant", "freq_hz", "h1_abs",
/// "coherence", "payload_band_velocity_mps", "floor_band_velocity_mps" (arrays), "max_h1",
/// "max_h1_hz", "payload_rms_velocity_mps", "floor_rms_velocity_mps", "payload_class",
/// "floor_class" (str or None), "coil_rms_v", "faults", "saturated_fraction" (of the
/// measured samples at the coil's limit), "unresolved" (None, or why the curve measures
/// nothing: an accelerometer's record within a few ADC codes; its |H1| and payload figures
/// are then NaN / None), "band_median_h1", "oracle_ratio", "fixed_ratio"
/// (arrays over the bands 1-3 / 3-10 / 10-30 / 30-50 Hz: the median |H1|, and its ratio to
/// the oracle, `hybrid-fixed` designed on the simulated plant, and to the fixed law,
/// `hybrid-fixed`; empty where that reference did not run), "averages", "samples".
///
/// Ctrl-C (SIGINT) stops every run at its next sample and raises KeyboardInterrupt; its
/// `partial` attribute is the same dict for the samples run ("complete" False, each curve's
/// "samples" and "averages" what it measured; the references are not run), as the CLI's
/// evaluate.partial.json: `except KeyboardInterrupt as e: ev = e.partial`.
#[pyfunction]
#[pyo3(signature = (config=None, base_acceleration=None, fs_hz=None, modes=None, plants=None, duration_s=None))]
pub fn evaluate<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    base_acceleration: Option<PyReadonlyArray1<'py, f64>>,
    fs_hz: Option<f64>,
    modes: Option<&Bound<'py, PyAny>>,
    plants: Option<&Bound<'py, PyAny>>,
    duration_s: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let (mut scenario, _) = args::scenario(config)?;
    if let Some(m) = args::names(modes, "modes", args::mode)? {
        scenario.evaluate.modes = m;
    }
    if let Some(p) = args::names(plants, "plants", args::variant)? {
        scenario.evaluate.plants = p;
    }
    if let Some(d) = duration_s {
        scenario.evaluate.duration_s = d;
    }
    scenario.validate().map_err(|e| PyValueError::new_err(e.to_string()))?;
    let band_top = scenario.evaluate.h1_band_hz[1].max(80.0);
    let view = match (&base_acceleration, fs_hz) {
        (Some(a), Some(fs)) => Some(record_view(a, fs, band_top)?),
        (None, None) => None,
        _ => return Err(PyValueError::new_err("base_acceleration and fs_hz go together: give both or neither")),
    };
    // Ctrl-C stops the runs at their next sample and raises KeyboardInterrupt, whose
    // `partial` is the evaluation of the samples run ("complete" False), as the CLI's
    // `evaluate.partial.json`.
    let (ev, interrupt) =
        crate::args::interruptible_keep(py, move |stop: &AtomicBool| -> Result<Evaluation, havis_sim::Error> {
            let setup = Setup::new(&scenario)?;
            let p = AtomicU64::new(0);
            run_evaluate(&setup, view.map(RecordInput::Samples), &EvalOptions { progress: &p, stop, log: None })
        });
    if let Some(e) = interrupt {
        let partial = ev.map_err(sim_err).and_then(|ev| to_dict(py, ev)).map(Bound::into_any);
        return Err(crate::args::with_partial(py, e, partial));
    }
    to_dict(py, ev.map_err(sim_err)?)
}

fn to_dict(py: Python<'_>, ev: Evaluation) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("excitation", ev.excitation)?;
    d.set_item("fs_hz", ev.fs_hz)?;
    d.set_item("settle_s", ev.settle_s)?;
    d.set_item("duration_s", ev.duration_s)?;
    d.set_item("band_hz", PyArray1::from_vec(py, ev.band_hz))?;
    d.set_item("band_label_hz", PyArray1::from_vec(py, ev.band_label_hz))?;
    d.set_item("sensor_floor_band_velocity_mps", PyArray1::from_vec(py, ev.sensor_floor_band_velocity_mps))?;
    d.set_item("complete", ev.complete)?;
    let curves = PyList::empty(py);
    for c in ev.curves {
        let e = PyDict::new(py);
        e.set_item("mode", c.mode.as_str())?;
        e.set_item("plant", c.plant.as_str())?;
        e.set_item("freq_hz", PyArray1::from_vec(py, c.freq_hz))?;
        e.set_item("h1_abs", PyArray1::from_vec(py, c.h1_abs))?;
        e.set_item("coherence", PyArray1::from_vec(py, c.coherence))?;
        e.set_item("payload_band_velocity_mps", PyArray1::from_vec(py, c.payload_band_velocity_mps))?;
        e.set_item("floor_band_velocity_mps", PyArray1::from_vec(py, c.floor_band_velocity_mps))?;
        e.set_item("max_h1", c.max_h1)?;
        e.set_item("max_h1_hz", c.max_h1_hz)?;
        e.set_item("payload_rms_velocity_mps", c.payload_rms_velocity_mps)?;
        e.set_item("floor_rms_velocity_mps", c.floor_rms_velocity_mps)?;
        e.set_item("payload_class", c.payload_class)?;
        e.set_item("floor_class", c.floor_class)?;
        e.set_item("coil_rms_v", c.coil_rms_v)?;
        e.set_item("faults", c.faults)?;
        e.set_item("saturated_fraction", c.saturated_fraction)?;
        e.set_item("unresolved", c.unresolved)?;
        e.set_item("band_median_h1", PyArray1::from_vec(py, c.band_median_h1))?;
        e.set_item("oracle_ratio", PyArray1::from_vec(py, c.oracle_ratio))?;
        e.set_item("fixed_ratio", PyArray1::from_vec(py, c.fixed_ratio))?;
        e.set_item("averages", c.averages)?;
        e.set_item("samples", c.samples)?;
        curves.append(e)?;
    }
    d.set_item("curves", curves)?;
    Ok(d)
}
