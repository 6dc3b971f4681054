//! `havis.identify`: `havis identify --record` on numpy arrays; `havis.read_identify_record`:
//! its record files (CSV, WAV, MCAP) read by the CLI's reader into those arrays.
//!
//! # Design
//! The arrays are copied into `havis_sim::identify::Channels` (the estimate reads them
//! several times), the very function of the CLI (`havis_sim::identify::identify`) runs with
//! the GIL released, and the result comes back in its serde form (the same as
//! `identify.json`) with the `[plant]` TOML beside it; `out_dir` also writes the three files.

use std::collections::HashMap;
use std::path::PathBuf;

use havis_sim::identify::{identify as run_identify, write_outputs, Channels, IdentifyOptions, Known, VoltageTiming};
use numpy::PyReadonlyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::plant::Plant;

fn array(name: &str, a: &PyReadonlyArray1<'_, f64>) -> PyResult<Vec<f64>> {
    a.as_slice()
        .map(|s| s.to_vec())
        .map_err(|_| PyValueError::new_err(format!("{name}: must be a contiguous 1-D float64 array")))
}

/// Identify the isolator from a record, as `havis identify --record` does.
///
/// Arguments:
///   fs_hz: sampling rate, Hz.
///   coil_v, base_accel_mps2, payload_accel_mps2: 1-D float64 arrays of equal length.
///   coil_a: optional coil current, A (then only the mass need be known).
///   excitation_v: optional excitation added to the law (the closed-loop instrument), V.
///   known: dict of the parameters the record does not determine, e.g.
///     {"mass_kg": 72, "resistance_ohm": 3} (or force_constant_n_per_a, inductance_h).
///   band_hz: (lo, hi) fitted band, Hz (default (1, 200)).
///   voltage: "command" (havis records), "held" or "sampled".
///   base_input: the base acceleration is the second input (else the coil path alone).
///   segment_len: Welch segment = the multisine's period, samples (default from the band).
///   rational_order: mechanical poles of the rational fit beside the physical one (2 for the
///     1-DOF model, 2 more per mode, at most 8); None: the smallest that explains every octave.
///   plant: havis.Plant template for what a record does not determine (geometry, limit).
///   out_dir: also write identify.{toml,json,png} there.
///   counter_emf: fit the coil's counter-EMF too ("fit" gets "counter_emf": delta_chi2,
///     shown, without_chi2, and a counter_emf_damping_n_s_per_m row); one known suffices
///     (none with coil_a).
///
/// Returns the identify.json content as a dict ("fit" with "params": rows of name, value,
/// std, ci95, source; "bands"; "rational": per path the order, coefficients, poles and
/// chi2/dof per octave; "frfs"; "warnings"; "plant") plus "toml": the [plant] text.
/// Raises ValueError naming the column or band of a bad record.
#[pyfunction]
#[pyo3(signature = (fs_hz, coil_v, base_accel_mps2, payload_accel_mps2, coil_a=None, excitation_v=None, known=None, band_hz=None, voltage="command", base_input=true, segment_len=None, rational_order=None, plant=None, out_dir=None, counter_emf=false))]
#[allow(clippy::too_many_arguments)]
pub fn identify<'py>(
    py: Python<'py>,
    fs_hz: f64,
    coil_v: PyReadonlyArray1<'py, f64>,
    base_accel_mps2: PyReadonlyArray1<'py, f64>,
    payload_accel_mps2: PyReadonlyArray1<'py, f64>,
    coil_a: Option<PyReadonlyArray1<'py, f64>>,
    excitation_v: Option<PyReadonlyArray1<'py, f64>>,
    known: Option<HashMap<String, f64>>,
    band_hz: Option<(f64, f64)>,
    voltage: &str,
    base_input: bool,
    segment_len: Option<usize>,
    rational_order: Option<usize>,
    plant: Option<Plant>,
    out_dir: Option<PathBuf>,
    counter_emf: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let ch = Channels {
        rate_hz: fs_hz,
        coil_v: array("coil_v", &coil_v)?,
        base_accel_mps2: array("base_accel_mps2", &base_accel_mps2)?,
        payload_accel_mps2: array("payload_accel_mps2", &payload_accel_mps2)?,
        coil_a: coil_a.as_ref().map(|a| array("coil_a", a)).transpose()?,
        excitation_v: excitation_v.as_ref().map(|a| array("excitation_v", a)).transpose()?,
    };
    let spec: Vec<String> = known.unwrap_or_default().iter().map(|(k, v)| format!("{k}={v}")).collect();
    let known = Known::parse(&spec.join(",")).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let timing = VoltageTiming::from_name(voltage).ok_or_else(|| {
        PyValueError::new_err(format!("voltage = '{voltage}': expected 'command', 'held' or 'sampled'"))
    })?;
    let mut opts =
        IdentifyOptions { segment_len, timing, base_input, known, rational_order, counter_emf, ..Default::default() };
    if let Some(b) = band_hz {
        opts.band_hz = b;
    }
    let template = plant.map(|p| p.0).unwrap_or_default();
    let (id, toml) = py
        .detach(move || {
            let id = run_identify(&ch, "arrays", &opts, &template)?;
            if let Some(d) = &out_dir {
                write_outputs(d, &id)?;
            }
            let toml = id.plant_toml()?;
            Ok::<_, havis_sim::identify::IdentifyError>((id, toml))
        })
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let d = pythonize::pythonize(py, &id).map_err(|e| PyValueError::new_err(format!("identify: {e}")))?;
    let d = d.cast_into::<PyDict>()?;
    d.set_item("toml", toml)?;
    Ok(d)
}

/// Read an identification record file as `havis identify --record` does: CSV (`columns`
/// renames roles, "coil_v=V1,t_s=time"), WAV (`.wav`; `channels` maps roles to channels,
/// "coil_v=0,base_accel_mps2=1,payload_accel_mps2=2" by default, and `wav_full_scale` is
/// required: a number for every channel, or "role=X,..." per channel) or an MCAP log
/// written by havis (`.mcap`: the "/identify" topic, or "/controller" v with "/plant"
/// x0_ddot, x1_ddot). `skip_s` drops the first seconds (the settling of `havis live
/// --identify`).
///
/// Returns {"fs_hz": float, "coil_v", "base_accel_mps2", "payload_accel_mps2": float64
/// arrays, and "coil_a", "excitation_v" where the record has them}: the arguments of
/// `havis.identify`. Raises ValueError naming the file, column or channel and the range.
#[pyfunction]
#[pyo3(signature = (path, columns=None, channels=None, wav_full_scale=None, skip_s=None))]
pub fn read_identify_record<'py>(
    py: Python<'py>,
    path: PathBuf,
    columns: Option<String>,
    channels: Option<String>,
    wav_full_scale: Option<String>,
    skip_s: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    use havis_sim::identify::formats::{read_record, RecordSpec};
    let spec = RecordSpec { columns, channels, wav_full_scale };
    let file = path.display().to_string();
    let ch = py
        .detach(move || {
            let ch = read_record(&path, &spec)?;
            match skip_s {
                Some(s) => ch.skip(s, &file),
                None => Ok(ch),
            }
        })
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let d = PyDict::new(py);
    d.set_item("fs_hz", ch.rate_hz)?;
    d.set_item("coil_v", numpy::PyArray1::from_vec(py, ch.coil_v))?;
    d.set_item("base_accel_mps2", numpy::PyArray1::from_vec(py, ch.base_accel_mps2))?;
    d.set_item("payload_accel_mps2", numpy::PyArray1::from_vec(py, ch.payload_accel_mps2))?;
    if let Some(a) = ch.coil_a {
        d.set_item("coil_a", numpy::PyArray1::from_vec(py, a))?;
    }
    if let Some(e) = ch.excitation_v {
        d.set_item("excitation_v", numpy::PyArray1::from_vec(py, e))?;
    }
    Ok(d)
}
