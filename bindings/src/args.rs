//! Argument parsing shared by the Python functions: gains, modes, plants, scenarios.
//!
//! # Design
//! Names are matched against the Rust enums' own `as_str` names and `Gains::NAMES`, so the
//! Python spelling is the TOML/CLI spelling by construction. Every error names the argument
//! and lists what is allowed.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use havis_core::controller::gains::Gains;
use havis_sim::config::{Mode, PlantVariant, Scenario, SweepForm};
use pyo3::exceptions::{PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

/// A havis-sim error as a Python `ValueError`, with its cause chain (`context: cause`).
pub fn sim_err(e: havis_sim::Error) -> PyErr {
    PyValueError::new_err(havis_sim::error::chain(&e))
}

/// Every sweep form.
pub const FORMS: [SweepForm; 2] = [SweepForm::Continuous, SweepForm::Independent];

fn pick<T: Copy>(what: &str, name: &str, all: &[T], as_str: impl Fn(&T) -> &'static str) -> PyResult<T> {
    all.iter().copied().find(|v| as_str(v) == name).ok_or_else(|| {
        let allowed: Vec<String> = all.iter().map(|v| format!("'{}'", as_str(v))).collect();
        PyValueError::new_err(format!("{what} = '{name}': expected one of {}", allowed.join(", ")))
    })
}

/// A [`Mode`] name (`Mode::ALL`).
pub fn mode(name: &str) -> PyResult<Mode> {
    pick("mode", name, &Mode::ALL, Mode::as_str)
}

/// `"nominal" | "drifted"`.
pub fn variant(name: &str) -> PyResult<PlantVariant> {
    pick("plant", name, &PlantVariant::ALL, PlantVariant::as_str)
}

/// `"continuous" | "independent"`.
pub fn form(name: &str) -> PyResult<SweepForm> {
    pick("form", name, &FORMS, SweepForm::as_str)
}

/// A gains dict: keys the 7 names of eq. (23) (case-insensitive, each at most once), values
/// finite numbers; missing gains are 0 (the rules of the CLI's `--gains`).
pub fn gains(d: Option<&Bound<'_, PyDict>>) -> PyResult<Gains> {
    let mut g = Gains::ZERO;
    let Some(d) = d else { return Ok(g) };
    let mut seen = [false; 7];
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(|_| PyTypeError::new_err(format!("gain name {k}: must be a str")))?;
        let Some(i) = Gains::NAMES.iter().position(|n| n.eq_ignore_ascii_case(&key)) else {
            return Err(PyValueError::new_err(format!(
                "unknown gain '{key}': expected one of {}",
                Gains::NAMES.join(", ")
            )));
        };
        let name = Gains::NAMES[i];
        let value: f64 =
            v.extract().map_err(|_| PyTypeError::new_err(format!("gain {name} = {v}: must be a number")))?;
        if !value.is_finite() {
            return Err(PyValueError::new_err(format!("gain {name} = {value}: must be a finite number")));
        }
        if seen[i] {
            return Err(PyValueError::new_err(format!("gain {name} is given twice (names are case-insensitive)")));
        }
        seen[i] = true;
        g.set(name, value);
    }
    Ok(g)
}

/// The scenario of `config`: `None` is the reference scenario (`havis config
/// --print-default`); an `os.PathLike`, or a `str` without a newline or `=`, is a TOML file;
/// any other `str` is TOML text. Returns the scenario and its TOML text.
pub fn scenario(config: Option<&Bound<'_, PyAny>>) -> PyResult<(Scenario, String)> {
    let Some(c) = config else {
        return Ok((Scenario::reference(), havis_sim::config::DEFAULT_TOML.to_owned()));
    };
    if c.is_instance_of::<PyString>() {
        let s: String = c.extract()?;
        if s.contains('\n') || s.contains('=') {
            let sc = Scenario::from_toml(&s, Some("<config>")).map_err(|e| PyValueError::new_err(e.to_string()))?;
            return Ok((sc, s));
        }
    }
    let path: PathBuf = c
        .extract()
        .map_err(|_| PyTypeError::new_err("config: expected None, a path (str or os.PathLike) or TOML text (str)"))?;
    let text = havis_sim::input::read_text_capped(&path, havis_sim::input::MAX_SCENARIO_BYTES)
        .map_err(|e| PyOSError::new_err(format!("config {}: cannot read: {e}", path.display())))?;
    let name = path.display().to_string();
    let sc = Scenario::from_toml(&text, Some(&name)).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok((sc, text))
}

/// A list of names (`what` = "modes", "plants") parsed with `one`, or `None`. A bare `str`
/// is refused (it would otherwise be read as a list of letters or fail obscurely).
pub fn names<T>(
    list: Option<&Bound<'_, PyAny>>,
    what: &str,
    one: impl Fn(&str) -> PyResult<T>,
) -> PyResult<Option<Vec<T>>> {
    let Some(list) = list else { return Ok(None) };
    let example = if what == "modes" { "['hybrid']" } else { "['nominal']" };
    if list.is_instance_of::<PyString>() {
        return Err(PyTypeError::new_err(format!("{what}: expected a list of names, e.g. {example}, not a str")));
    }
    let v: Vec<String> = list
        .extract()
        .map_err(|_| PyTypeError::new_err(format!("{what}: expected a list of names, e.g. {example}")))?;
    v.iter().map(|s| one(s)).collect::<PyResult<Vec<T>>>().map(Some)
}

/// A 1-D array-like of numbers (numpy array, list, tuple) as a `Vec`, converted to `T`
/// (float32 or float64); any other shape or content is a `ValueError` naming `what`.
pub fn vector<'py, T>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<Vec<T>>
where
    T: numpy::Element + Copy + 'py,
    Vec<T>: for<'a> FromPyObject<'a, 'py>,
{
    let a: numpy::PyArrayLike1<'py, T, numpy::AllowTypeChange> = obj.extract().map_err(|e: PyErr| {
        PyValueError::new_err(format!("{what}: expected a 1-D array of numbers ({})", e.value(obj.py())))
    })?;
    Ok(a.as_array().iter().copied().collect())
}

/// How often a long call looks at Python's signals: 20 ms, well under the 0.1 s a user
/// notices, and 50 cheap `PyErr_CheckSignals` calls a second.
const SIGNAL_POLL: Duration = Duration::from_millis(20);

/// Run `work` on a thread of its own with the GIL released, while this thread looks at
/// Python's signals every [`SIGNAL_POLL`]: Ctrl-C (a `KeyboardInterrupt`, or any exception a
/// signal handler raises) sets the flag `work` is given, and once `work` has returned (it
/// stops at its next check of the flag) the exception is raised. A panic in `work` is
/// re-raised here.
pub fn interruptible<T: Send>(py: Python<'_>, work: impl FnOnce(&AtomicBool) -> T + Send) -> PyResult<T> {
    match interruptible_keep(py, work) {
        (v, None) => Ok(v),
        (_, Some(e)) => Err(e),
    }
}

/// [`interruptible`] that also hands back what `work` returned when a signal stopped it:
/// `(value, None)` for a call that ran to its end, `(value so far, Some(exception))` for one
/// a signal stopped, so the caller can attach the finished part to the exception
/// ([`with_partial`]).
pub fn interruptible_keep<T: Send>(py: Python<'_>, work: impl FnOnce(&AtomicBool) -> T + Send) -> (T, Option<PyErr>) {
    let cancel = AtomicBool::new(false);
    let mut pending: Option<PyErr> = None;
    let joined = std::thread::scope(|s| {
        let h = s.spawn(|| work(&cancel));
        while !h.is_finished() {
            if pending.is_none() {
                if let Err(e) = py.check_signals() {
                    pending = Some(e);
                    cancel.store(true, Ordering::SeqCst);
                }
            }
            py.detach(|| std::thread::sleep(SIGNAL_POLL));
        }
        h.join()
    });
    let out = match joined {
        Ok(v) => v,
        Err(p) => std::panic::resume_unwind(p),
    };
    (out, pending)
}

/// `err` (the `KeyboardInterrupt` of a stopped call) with `partial` as its `partial`
/// attribute: what the call finished before the signal, as the call would have returned it.
/// An exception that takes no attributes is returned unchanged.
pub fn with_partial(py: Python<'_>, err: PyErr, partial: PyResult<Bound<'_, PyAny>>) -> PyErr {
    match partial {
        Ok(p) => {
            let _ = err.value(py).setattr("partial", p);
            err
        }
        Err(_) => err,
    }
}

/// A list of `bytes` (what a Dask task of `producer` returned), copied out; anything else is a
/// `ValueError` naming `producer`.
pub fn byte_chunks(results: &Bound<'_, PyAny>, producer: &str) -> PyResult<Vec<Vec<u8>>> {
    let mut chunks = Vec::new();
    for item in results.try_iter()? {
        let item = item?;
        let b: &[u8] = item
            .extract()
            .map_err(|_| PyValueError::new_err(format!("results: expected a list of bytes from havis.{producer}")))?;
        chunks.push(b.to_vec());
    }
    Ok(chunks)
}

/// `client` has every method of `methods` (a `dask.distributed.Client`), or a `TypeError`
/// naming the first one missing.
pub fn check_client(client: &Bound<'_, PyAny>, methods: &[&str]) -> PyResult<()> {
    for m in methods {
        if !client.hasattr(*m)? {
            return Err(PyTypeError::new_err(format!(
                "client: expected None or a dask.distributed.Client (with .{m}()), got {}",
                client.get_type().name()?
            )));
        }
    }
    Ok(())
}
