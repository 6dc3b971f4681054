//! `havis.robustness`, `havis.robustness_run`, `havis.robustness_aggregate`: the Monte Carlo
//! over plant uncertainty, locally or on a Dask cluster.
//!
//! # Design
//! The two halves of `havis_sim::robustness` are exposed as they are:
//! `robustness_run(start, stop, config)` runs plants `start..stop` and returns their results
//! as opaque bytes (floats as IEEE bits, tagged with the scenario's fingerprint), and
//! `robustness_aggregate(config, results)` turns any set of those into the report. A plant
//! depends only on its index and the aggregation only on the sorted per-plant results, so
//! splitting the indices cannot change a bit.
//!
//! `robustness(config, samples, client)` runs locally (rayon, GIL released) or, given a
//! `dask.distributed.Client`, maps chunks of indices to the workers with
//! `client.map(havis.robustness_run, starts, stops, config=<TOML>, threads=...)` and
//! `client.gather`, then aggregates here. The workers receive the resolved scenario as TOML
//! text and run the very same Rust function; Python does no arithmetic. The report is the
//! content of `robustness.json`, with every list of numbers as a numpy array.

use crate::args::sim_err;
use std::ops::Range;
use std::sync::atomic::AtomicBool;

use havis_sim::config::Scenario;
use havis_sim::robustness::{
    aggregate, aggregate_until, decode_runs, encode_runs, fingerprint, run_plants, scenario_toml, PlantRun,
    RobustnessReport, RunOptions,
};
use havis_sim::setup::Setup;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};
use serde_json::Value;

use crate::args;

/// Keys whose arrays hold objects (every other array of the report holds numbers).
const OBJECT_LISTS: [&str; 3] = ["parameters", "modes", "excluded"];

fn resolve(config: Option<&Bound<'_, PyAny>>, samples: Option<u64>) -> PyResult<Scenario> {
    let (mut s, _) = args::scenario(config)?;
    if let Some(n) = samples {
        s.uncertainty.samples = n;
        s.validate().map_err(|e| PyValueError::new_err(format!("samples = {n}: {e}")))?;
    }
    Ok(s)
}

fn threads_arg(threads: Option<i64>) -> PyResult<Option<usize>> {
    match threads {
        None => Ok(None),
        Some(n) if (1..=1024).contains(&n) => Ok(Some(n as usize)),
        Some(n) => Err(PyValueError::new_err(format!("threads = {n}: must be in [1, 1024] (or None: every core)"))),
    }
}

fn run_local(
    setup: &Setup,
    indices: Range<u64>,
    threads: Option<usize>,
    cancel: &AtomicBool,
) -> Result<Vec<PlantRun>, havis_sim::Error> {
    let mut progress = |_: usize, _: usize| {};
    Ok(run_plants(setup, indices, RunOptions { cancel, progress: &mut progress, threads })?.runs)
}

/// A JSON value as Python: objects as dicts, arrays of numbers as numpy arrays (float64,
/// NaN for null; int64 when every element is an integer), arrays of objects as lists.
fn to_py<'py>(py: Python<'py>, v: &Value, key: &str) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => match (n.as_u64(), n.as_i64()) {
            (Some(u), _) => u.into_pyobject(py)?.into_any(),
            (None, Some(i)) => i.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(a) if OBJECT_LISTS.contains(&key) => {
            let l = PyList::empty(py);
            for e in a {
                l.append(to_py(py, e, "")?)?;
            }
            l.into_any()
        }
        Value::Array(a) => {
            if !a.is_empty() && a.iter().all(|e| e.is_u64() || e.is_i64()) {
                PyArray1::from_vec(py, a.iter().map(|e| e.as_i64().unwrap_or(i64::MAX)).collect()).into_any()
            } else {
                PyArray1::from_vec(py, a.iter().map(|e| e.as_f64().unwrap_or(f64::NAN)).collect()).into_any()
            }
        }
        Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, e) in o {
                d.set_item(k, to_py(py, e, k)?)?;
            }
            d.into_any()
        }
    })
}

fn report_dict<'py>(py: Python<'py>, r: &RobustnessReport) -> PyResult<Bound<'py, PyAny>> {
    let v = serde_json::to_value(r).map_err(|e| PyValueError::new_err(e.to_string()))?;
    to_py(py, &v, "")
}

/// Run the Monte Carlo over plant uncertainty of a scenario's `[uncertainty]`, as
/// `havis robustness` does (without writing files), locally or on a Dask cluster.
///
/// Arguments:
///   config: None (the reference scenario), a TOML file path, or TOML text.
///   samples: override uncertainty.samples (the number of plants, 1..=1000000).
///   client: None (run here, on every core, GIL released) or a dask.distributed.Client:
///     chunks of plant indices are mapped to its workers, each running
///     havis.robustness_run on its range, and the results are gathered and aggregated
///     here. Same seed and samples give the same result, bit for bit, either way.
///   chunk_size: plants per Dask task (default: samples / (4 x the cluster's threads),
///     at least 1). Ignored without a client.
///   threads: without a client, the worker threads (default every core); with a client,
///     the threads each task uses (default 1: Dask runs one task per worker thread).
///
/// Returns the content of robustness.json as a dict, lists of numbers as numpy arrays:
/// "freq_hz", "samples", "plants_done", "completed", "spec_max_t", "spec_band_hz",
/// "parameters", "nominal" (the nominal plant), and "modes": one dict per mode with
/// "mode", "nominal_transmissibility", "p5", "p50", "p95" (bands of |T| per frequency over
/// the counted plants), "counted", "max_t_index" and "max_t" (max |T| over spec_band_hz of
/// each counted plant), "max_t_quantiles", "passed", "pass_fraction", "worst",
/// "excluded" (unstable or faulted plants, with their parameters) and "oracle_ratio" (None
/// with sweep.oracle = false): per plant counted for the mode and the oracle ("index"), the
/// max over the frequencies of |T| / |T_oracle| ("max_ratio"), its "quantiles", "worst",
/// "nominal_max_ratio", and "p5" / "p50" / "p95" of the ratio per frequency; and "oracle"
/// (hybrid-fixed designed on each drawn plant: "counted", "excluded",
/// "nominal_transmissibility"). Raises ValueError for a
/// bad scenario or argument; a worker's error is raised by client.gather.
///
/// Ctrl-C (SIGINT) while it runs locally stops the plants in progress within milliseconds
/// and raises KeyboardInterrupt; its `partial` attribute is the report of the plants that
/// had finished (the same dict, "completed" False, "plants_done" their number, the nominal
/// curve NaN where its run was cut): `except KeyboardInterrupt as e: r = e.partial`, or in
/// a notebook `sys.last_value.partial` after the cell stopped.
#[pyfunction]
#[pyo3(signature = (config=None, samples=None, client=None, chunk_size=None, threads=None))]
pub fn robustness<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    samples: Option<u64>,
    client: Option<&Bound<'py, PyAny>>,
    chunk_size: Option<u64>,
    threads: Option<i64>,
) -> PyResult<Bound<'py, PyAny>> {
    let scenario = resolve(config, samples)?;
    let threads = threads_arg(threads)?;
    let n = scenario.uncertainty.samples;
    let report = match client {
        // Ctrl-C stops the plants in progress within a few ms and raises KeyboardInterrupt,
        // whose `partial` is the report of the plants that finished.
        None => {
            let (report, interrupt) =
                args::interruptible_keep(py, move |cancel| -> Result<RobustnessReport, havis_sim::Error> {
                    let setup = Setup::new(&scenario)?;
                    let runs = run_local(&setup, 0..n, threads, cancel)?;
                    aggregate_until(&setup, &runs, 0..n, cancel)
                });
            if let Some(e) = interrupt {
                let partial = report.map_err(sim_err).and_then(|r| report_dict(py, &r));
                return Err(args::with_partial(py, e, partial));
            }
            report.map_err(sim_err)?
        }
        Some(client) => {
            args::check_client(client, &["map", "gather", "nthreads"])?;
            let text = scenario_toml(&scenario).map_err(sim_err)?;
            let chunk = match chunk_size {
                Some(0) => return Err(PyValueError::new_err("chunk_size = 0: must be >= 1 (or None)")),
                Some(c) => c,
                None => {
                    let nthreads: u64 = client
                        .call_method0("nthreads")?
                        .call_method0("values")?
                        .try_iter()?
                        .map(|v| v.and_then(|v| v.extract::<u64>()))
                        .sum::<PyResult<u64>>()?;
                    n.div_ceil(4 * nthreads.max(1)).max(1)
                }
            };
            let starts: Vec<u64> = (0..n).step_by(chunk as usize).collect();
            let stops: Vec<u64> = starts.iter().map(|s| (s + chunk).min(n)).collect();
            let fp = fingerprint(&scenario);
            let keys: Vec<String> =
                starts.iter().zip(&stops).map(|(a, b)| format!("havis-robustness-{fp:016x}-{a}-{b}")).collect();
            let func = py.import("havis")?.getattr("robustness_run")?;
            let kwargs = PyDict::new(py);
            kwargs.set_item("config", &text)?;
            kwargs.set_item("threads", threads.unwrap_or(1))?;
            kwargs.set_item("key", keys)?;
            let futures = client.call_method("map", (func, starts, stops), Some(&kwargs))?;
            let chunks = args::byte_chunks(&client.call_method1("gather", (futures,))?, "robustness_run")?;
            py.detach(move || -> Result<RobustnessReport, havis_sim::Error> {
                let setup = Setup::new(&scenario)?;
                let mut runs = Vec::new();
                for c in &chunks {
                    runs.extend(decode_runs(&scenario, c)?);
                }
                aggregate(&setup, &runs, 0..n)
            })
            .map_err(sim_err)?
        }
    };
    report_dict(py, &report)
}

/// Run plants start..stop of a scenario's population (every mode of each) and return their
/// results as bytes for havis.robustness_aggregate: the task a Dask worker runs (the indices
/// come first, for client.map). Plant i depends only on (config, i), so any split of the
/// indices gives the same plants.
///
/// Arguments:
///   start, stop: plant indices (stop > start).
///   config: None, a TOML file path, or TOML text (the scenario the results belong to).
///   threads: worker threads (default every core).
#[pyfunction]
#[pyo3(signature = (start, stop, config=None, threads=None))]
pub fn robustness_run<'py>(
    py: Python<'py>,
    start: u64,
    stop: u64,
    config: Option<&Bound<'py, PyAny>>,
    threads: Option<i64>,
) -> PyResult<Bound<'py, PyBytes>> {
    if stop <= start {
        return Err(PyValueError::new_err(format!("start = {start}, stop = {stop}: must have stop > start")));
    }
    let scenario = resolve(config, None)?;
    let threads = threads_arg(threads)?;
    let bytes = py
        .detach(move || -> Result<Vec<u8>, havis_sim::Error> {
            let setup = Setup::new(&scenario)?;
            let runs = run_local(&setup, start..stop, threads, &AtomicBool::new(false))?;
            Ok(encode_runs(&scenario, &runs))
        })
        .map_err(sim_err)?;
    Ok(PyBytes::new(py, &bytes))
}

/// Aggregate the results of havis.robustness_run (a list of bytes, any order, each plant at
/// most once) into the report of havis.robustness over plants 0..samples. The config may
/// differ from the run's in samples and in the spec (spec_max_t, spec_band_hz): results are
/// aggregated again against another spec without running anything. Results of another
/// scenario are refused (ValueError); missing plants give "completed" False.
///
/// Arguments:
///   config: the scenario the results were run with.
///   results: a list of bytes from havis.robustness_run.
///   samples: override uncertainty.samples (the plants the report is over).
#[pyfunction]
#[pyo3(signature = (config, results, samples=None))]
pub fn robustness_aggregate<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    results: &Bound<'py, PyAny>,
    samples: Option<u64>,
) -> PyResult<Bound<'py, PyAny>> {
    let scenario = resolve(config, samples)?;
    let chunks = args::byte_chunks(results, "robustness_run")?;
    let n = scenario.uncertainty.samples;
    let report = py
        .detach(move || -> Result<RobustnessReport, havis_sim::Error> {
            let setup = Setup::new(&scenario)?;
            let mut runs = Vec::new();
            for c in &chunks {
                runs.extend(decode_runs(&scenario, c)?);
            }
            aggregate(&setup, &runs, 0..n)
        })
        .map_err(sim_err)?;
    report_dict(py, &report)
}
