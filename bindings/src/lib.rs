//! # havis (Python module)
//!
//! Thin pyo3 bindings of havis: the plant parameters, the closed-form analysis, time traces,
//! sweeps, MCAP logs and the fixed-size network, with numpy arrays in and out.
//!
//! # Design
//! Every function converts its Python arguments, calls the very function the `havis` CLI
//! calls (`havis_sim::analysis_report::analyze`, `havis_sim::trace::simulate`,
//! `havis_sim::sweep::run_sweep`, `havis_sim::mcap_log::read_log_file`, `havis_core::nn::Mlp`)
//! and converts the result back; no maths is re-implemented here. Long runs (`simulate`,
//! `sweep`) release the GIL (`Python::detach`), so Python threads run them concurrently.
//! Bad arguments raise `ValueError`/`TypeError`/`OSError` naming the culprit; nothing panics
//! across the boundary.
//!
//! One file per Python name: [`plant`], [`analyze`], [`simulate`], [`sweep`], [`evaluate`], [`mcap`],
//! [`mlp`], [`robustness`] and [`family`] (each with its two Dask halves); [`args`] holds the shared argument
//! parsing (gains, modes, scenarios).
#![forbid(unsafe_code)]

use pyo3::prelude::*;

mod analyze;
mod args;
mod evaluate;
mod family;
mod identify;
mod mcap;
mod mlp;
mod plant;
mod robustness;
mod simulate;
mod sweep;

/// havis: hybrid active vibration isolation (Ahn et al., J. Sound Vib. 192(4), 1996).
///
/// Plant(**params), analyze(gains, freq_hz, ...), simulate(mode, freq_hz, duration_s, ...),
/// sweep(config, form, modes, plants), evaluate(config, base_acceleration, fs_hz, ...),
/// robustness(config, samples, client), family(config, floors, population, client), read_mcap(path), Mlp(inputs, hidden, seed).
/// Arrays are numpy; units are SI (m, s, kg, N, V, Hz).
#[pymodule]
fn havis(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // Every mode's name, in `Mode::ALL` order (the stub's `Mode` literal is checked against it).
    m.add("MODES", pyo3::types::PyTuple::new(m.py(), havis_core::controller::Mode::ALL.map(|mode| mode.as_str()))?)?;
    // Load numpy's C API now: loaded lazily, its first use could come while a Ctrl-C is
    // pending, and then the import fails inside numpy's bindings as a panic.
    drop(numpy::PyArray1::<f64>::zeros(m.py(), 0, false));
    m.add_class::<plant::Plant>()?;
    m.add_class::<mlp::Mlp>()?;
    m.add_function(wrap_pyfunction!(analyze::analyze, m)?)?;
    m.add_function(wrap_pyfunction!(simulate::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(simulate::simulate_bench, m)?)?;
    m.add_function(wrap_pyfunction!(sweep::sweep, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(identify::identify, m)?)?;
    m.add_function(wrap_pyfunction!(identify::read_identify_record, m)?)?;
    m.add_function(wrap_pyfunction!(family::family, m)?)?;
    m.add_function(wrap_pyfunction!(family::family_run, m)?)?;
    m.add_function(wrap_pyfunction!(family::family_report, m)?)?;
    m.add_function(wrap_pyfunction!(mcap::read_mcap, m)?)?;
    m.add_function(wrap_pyfunction!(robustness::robustness, m)?)?;
    m.add_function(wrap_pyfunction!(robustness::robustness_run, m)?)?;
    m.add_function(wrap_pyfunction!(robustness::robustness_aggregate, m)?)?;
    Ok(())
}
