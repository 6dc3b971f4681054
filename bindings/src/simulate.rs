//! `havis.simulate`: one closed-loop time trace as numpy columns.
//!
//! # Design
//! Resolves the scenario (Python objects read while the GIL is held), then, with the GIL
//! released, builds `havis_sim::setup::Setup` and runs `havis_sim::trace::simulate_until` -- the
//! CLI's stepping (`trace::TraceRun`), keeping every sample where the CLI streams it. Each `Trace` column becomes a float64 array without a copy
//! (`PyArray1::from_vec` takes the `Vec`). `_simulate_bench` runs the same call and also
//! returns the time spent inside the Rust simulation alone, to measure the binding overhead.

use crate::args::sim_err;
use std::time::Instant;

use havis_sim::record::RecordView;
use havis_sim::setup::Setup;
use havis_sim::trace::{simulate_record_until, simulate_until, Trace, TraceSpec};
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args;

/// Python arguments resolved to Rust values (nothing borrowed from Python).
fn request(
    mode: &str,
    freq_hz: f64,
    duration_s: f64,
    plant: &str,
    config: Option<&Bound<'_, PyAny>>,
    freq_steps: Option<Vec<(f64, f64)>>,
) -> PyResult<(havis_sim::config::Scenario, TraceSpec)> {
    let spec = TraceSpec {
        mode: args::mode(mode)?,
        plant: args::variant(plant)?,
        freq_hz,
        duration_s,
        freq_steps: freq_steps.unwrap_or_default(),
    };
    let (scenario, _) = args::scenario(config)?;
    Ok((scenario, spec))
}

/// Setup and trace with the GIL released: `(trace, seconds inside trace::simulate)`.
/// Ctrl-C stops it: the `KeyboardInterrupt` then carries the samples run ([`interrupted`]).
fn run(py: Python<'_>, scenario: havis_sim::config::Scenario, spec: TraceSpec) -> PyResult<(Trace, f64)> {
    let (r, interrupt) = args::interruptible_keep(py, move |stop| -> Result<(Trace, f64), havis_sim::Error> {
        let setup = Setup::new(&scenario)?;
        let t0 = Instant::now();
        let trace = simulate_until(&setup, &spec, stop, |_| {})?;
        Ok((trace, t0.elapsed().as_secs_f64()))
    });
    match interrupt {
        None => r.map_err(sim_err),
        Some(e) => Err(interrupted(py, e, r.map(|(t, _)| t))),
    }
}

/// The `KeyboardInterrupt` `e` of a stopped trace, with the samples run as its `partial`.
fn interrupted(py: Python<'_>, e: PyErr, trace: Result<Trace, havis_sim::Error>) -> PyErr {
    let partial = trace.map_err(sim_err).and_then(|t| columns(py, t)).map(Bound::into_any);
    args::with_partial(py, e, partial)
}

fn columns<'py>(py: Python<'py>, trace: Trace) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, col) in trace.names.iter().zip(trace.columns) {
        d.set_item(*name, PyArray1::from_vec(py, col))?;
    }
    Ok(d)
}

/// One closed-loop run of the scenario's plant and controller, sampled at the scenario's
/// rate (2 kHz by default), under a sinusoidal base excitation (amplitude from the sweep's
/// rule, min(1 mm, 0.5 m/s^2 / w^2)) or under your own recorded base acceleration. The GIL
/// is released while it runs.
///
/// Arguments:
///   mode: a controller mode name (one of havis.MODES; the adaptive modes run their fixed
///     law alone until their start: controller.hybrid_paper.hybrid_start_s for the paper's
///     hybrid, controller.hybrid.start_s for the default one).
///   freq_hz: excitation frequency at the start, Hz (0 < f < fs/2).
///   duration_s: length, s (0 < duration <= 3600).
///   plant: "nominal" or "drifted" (payload +25 %, stiffness -15 %, damping -30 %).
///   config: None (the reference scenario), a TOML file path, or TOML text.
///   freq_steps: list of (time_s, freq_hz): step the excitation frequency at these times
///     (at the next upper turning point of the base), times increasing.
///   base_acceleration: a 1-D float64 numpy array of base acceleration, m/s^2, sampled at
///     fs_hz: drives the base instead of the sine (freq_hz, duration_s and freq_steps are
///     then not used: the record's length sets the duration). Borrowed, not copied: writing
///     into the array while simulate runs (another thread) changes the result, so pass
///     a.copy() if that may happen. Played onto the plant by linear interpolation with its
///     mean removed.
///   fs_hz: the record's sampling rate, Hz (with base_acceleration); the rule of `havis
///     simulate --record`: at least 2x the top of the evaluated band (evaluate.h1_band_hz,
///     80 Hz at least), at most the record player's maximum.
///
/// Returns one float64 array per column, one value per sample: t (s), x0, x0_dot,
/// x0_ddot (base, m, m/s, m/s^2), x1, x1_dot, x1_ddot (mass), v_l, v_n, v (linear, network
/// and commanded voltage, V), health (fault count), freq_hz, amplitude_m (excitation; 0 for
/// a record), v_applied (coil voltage after the DAC and amplifier, V), current_a (coil
/// current, A). Raises ValueError for a bad mode, plant, frequency, duration, record or
/// scenario.
///
/// Ctrl-C (SIGINT) stops the run within 4096 samples (milliseconds) and raises
/// KeyboardInterrupt; its `partial` attribute is the same dict of columns for the samples
/// run so far (a prefix of the trace): `except KeyboardInterrupt as e: tr = e.partial`.
#[pyfunction]
#[pyo3(signature = (mode="hybrid", freq_hz=10.0, duration_s=3.0, plant="nominal", config=None, freq_steps=None, base_acceleration=None, fs_hz=None))]
#[allow(clippy::too_many_arguments)] // the Python keyword signature
pub fn simulate<'py>(
    py: Python<'py>,
    mode: &str,
    freq_hz: f64,
    duration_s: f64,
    plant: &str,
    config: Option<&Bound<'py, PyAny>>,
    freq_steps: Option<Vec<(f64, f64)>>,
    base_acceleration: Option<PyReadonlyArray1<'py, f64>>,
    fs_hz: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let Some(acc) = base_acceleration else {
        if fs_hz.is_some() {
            return Err(PyValueError::new_err("fs_hz is the rate of base_acceleration: give both or neither"));
        }
        let (scenario, spec) = request(mode, freq_hz, duration_s, plant, config, freq_steps)?;
        let (trace, _) = run(py, scenario, spec)?;
        return columns(py, trace);
    };
    if freq_steps.is_some() {
        return Err(PyValueError::new_err("freq_steps step a sine: not with base_acceleration"));
    }
    let fs = fs_hz.ok_or_else(|| PyValueError::new_err("base_acceleration needs fs_hz, its sampling rate in Hz"))?;
    let (mode, plant) = (args::mode(mode)?, args::variant(plant)?);
    let (scenario, _) = args::scenario(config)?;
    // The rate rule of `havis simulate --record`: >= 2x the top of the evaluated band.
    let view = record_view(&acc, fs, scenario.evaluate.h1_band_hz[1].max(80.0))?;
    let (trace, interrupt) = args::interruptible_keep(py, move |stop| -> Result<Trace, havis_sim::Error> {
        let setup = Setup::new(&scenario)?;
        simulate_record_until(&setup, mode, plant, view, stop, |_| {})
    });
    if let Some(e) = interrupt {
        return Err(interrupted(py, e, trace));
    }
    columns(py, trace.map_err(sim_err)?)
}

/// A numpy array as a record view (no copy), checked as a record file is.
pub fn record_view<'a>(acc: &'a PyReadonlyArray1<'_, f64>, fs_hz: f64, band_top_hz: f64) -> PyResult<RecordView<'a>> {
    let samples = acc.as_slice().map_err(|_| {
        PyValueError::new_err(
            "base_acceleration: must be a contiguous 1-D float64 array (np.ascontiguousarray(a, float))",
        )
    })?;
    let view = RecordView { accel_mps2: samples, rate_hz: fs_hz };
    view.check("base_acceleration", band_top_hz).map_err(sim_err)?;
    Ok(view)
}

/// Same arguments as simulate(); returns (the same dict, seconds): simulate() plus the wall time, s, spent inside the Rust trace::simulate call alone (no
/// argument parsing, setup, GIL hand-over or array conversion): the binding overhead is the
/// Python-side wall time of this call minus that figure. For benchmarks; not a stable API.
#[pyfunction(name = "_simulate_bench")]
#[pyo3(signature = (mode="hybrid", freq_hz=10.0, duration_s=3.0, plant="nominal", config=None, freq_steps=None))]
pub fn simulate_bench<'py>(
    py: Python<'py>,
    mode: &str,
    freq_hz: f64,
    duration_s: f64,
    plant: &str,
    config: Option<&Bound<'py, PyAny>>,
    freq_steps: Option<Vec<(f64, f64)>>,
) -> PyResult<(Bound<'py, PyDict>, f64)> {
    let (scenario, spec) = request(mode, freq_hz, duration_s, plant, config, freq_steps)?;
    let (trace, secs) = run(py, scenario, spec)?;
    Ok((columns(py, trace)?, secs))
}
