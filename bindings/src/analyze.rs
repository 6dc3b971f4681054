//! `havis.analyze`: poles, stability verdict and |T|(f) of one gain set.
//!
//! # Design
//! Calls `havis_sim::analysis_report::analyze`, the function behind `havis analyze`, and
//! returns its report as a dict of numpy arrays. The frequencies are checked there too
//! (finite, >= 0, below Nyquist for the digital loop), and so are the gains' plant-scaled
//! ranges and the digital loop's sampling-rate range: the rules and messages are the CLI's.

use crate::args::sim_err;
use havis_core::params::PlantParams;
use havis_sim::analysis_report::{analyze as report, digital_config, parse_freq_grid, LoopKind};
use numpy::{Complex64, PyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args;
use crate::plant::Plant;

/// The CLI's default grid, `--freqs 0.5:50:0.5`.
const DEFAULT_GRID: &str = "0.5:50:0.5";

fn frequencies(freq_hz: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<f64>> {
    let f: Vec<f64> = match freq_hz {
        Some(a) => {
            let f = args::vector(a, "freq_hz")?;
            if f.is_empty() {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "freq_hz: an empty array: give at least one frequency (or None for the default grid)",
                ));
            }
            f
        }
        None => parse_freq_grid(DEFAULT_GRID).map_err(sim_err)?.points(),
    };
    Ok(f)
}

/// Closed-loop transmissibility |x1/x0|, poles and stability verdict of the linear
/// controller of eq. (23) with `gains` on `plant` -- exactly what `havis analyze --json`
/// computes (same Rust function).
///
/// Arguments:
///   gains: dict of the gains Kp, Kv, Ka, Kj, Kpb, Kvb, Kab (names case-insensitive, missing
///     ones 0, values finite and within the plant-scaled range the error names, e.g.
///     |Kv| <= 6.58e13 V s/m on the reference plant); None = uncontrolled.
///   freq_hz: 1-D array of frequencies, Hz (finite, >= 0; < fs/2 for the digital loop);
///     None = 0.5, 1.0, ..., 50 Hz (the CLI default).
///   plant: havis.Plant (None = the reference plant).
///   loop: "analog" (the paper's eq. 24) or "digital" (conditioning filters, one-sample
///     delay and ZOH at the sampling rate fs).
///   fs: sampling rate of the digital loop, Hz (444.5 .. 100000 with the reference
///     conditioning).
///
/// Returns a dict: "stable" (bool), "poles" (complex array, rad/s; for the digital loop the
/// s-plane equivalents ln(z) fs), "freq_hz" and "transmissibility" (float arrays),
/// "peak_hz", "peak_transmissibility" (floats), "loop" (str), "gains" (dict by name).
/// Raises ValueError naming a bad gain (with its allowed range), frequency or fs (with its
/// range), or saying why the analysis has no result (no convergence, disagreeing verdicts).
#[pyfunction]
#[pyo3(signature = (gains=None, freq_hz=None, plant=None, r#loop="analog", fs=2000.0))]
pub fn analyze<'py>(
    py: Python<'py>,
    gains: Option<&Bound<'py, PyDict>>,
    freq_hz: Option<&Bound<'py, PyAny>>,
    plant: Option<Plant>,
    r#loop: &str,
    fs: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let g = args::gains(gains)?;
    let f = frequencies(freq_hz)?;
    let p = plant.map_or(PlantParams::REFERENCE, |p| p.0);
    let kind = match r#loop {
        "analog" => LoopKind::Analog,
        "digital" => LoopKind::Digital(digital_config(fs, "fs").map_err(sim_err)?),
        other => return Err(PyValueError::new_err(format!("loop = '{other}': expected 'analog' or 'digital'"))),
    };
    let r = report(&p, &g, &f, kind).map_err(sim_err)?;
    let d = PyDict::new(py);
    d.set_item("loop", r.loop_kind)?;
    d.set_item("stable", r.stable)?;
    let poles: Vec<Complex64> = r.poles.iter().map(|z| Complex64::new(z[0], z[1])).collect();
    d.set_item("poles", PyArray1::from_vec(py, poles))?;
    d.set_item("freq_hz", PyArray1::from_vec(py, r.freq_hz))?;
    d.set_item("transmissibility", PyArray1::from_vec(py, r.transmissibility))?;
    d.set_item("peak_hz", r.peak_hz)?;
    d.set_item("peak_transmissibility", r.peak_transmissibility)?;
    let gd = PyDict::new(py);
    for (k, v) in &r.gains {
        gd.set_item(*k, *v)?;
    }
    d.set_item("gains", gd)?;
    Ok(d)
}
