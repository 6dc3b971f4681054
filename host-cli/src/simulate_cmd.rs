//! `havis simulate`: one closed-loop time trace, plotted like the paper's Figures 11/12.
//!
//! # Design
//! Runs [`havis_sim::trace::simulate`] for one mode, plant and excitation, logs every
//! sample to `simulate.mcap` (same topics as a sweep) and draws `simulate.png` (V_L, V_N and
//! V against time, the hybrid switch-on marked). Prints the RMS of V_L, V_N and the mass
//! acceleration over the second half of the run, or over `--window`. A scenario whose linear
//! loops are unstable is warned about before and after the run, with the same lines and the
//! same function as `havis sweep` (`Setup::instability_warnings`).
//!
//! Files as every command ([`havis_sim::output::OutputFiles`]): the earlier run's are removed
//! at start, the log is written as `simulate.partial.mcap` (a chunk closed every simulated
//! second, so a killed run loses at most that), both files are renamed when the run
//! completed. SIGINT, SIGTERM or SIGHUP ([`crate::interrupt`]) stop the run: the simulation
//! goes on a worker thread that cannot be cancelled mid-trace, so the main thread closes the
//! log at once (the `run` record says how far it got), draws the plot from the log, leaves
//! both files partial (`*.partial.*`) and exits 128 + signal; the worker ends with the process.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use anyhow::{anyhow, Context};
use havis_sim::config::{Decimation, Mode, PlantVariant, Scenario};
use havis_sim::mcap_log::{read_log_file, sim_time_ns, LogError, LogWriter, TOPIC_CONTROLLER, TOPIC_PLANT};
use havis_sim::output::{OutputFiles, RunStatus};
use havis_sim::plot::{trace_png, VoltageTrace};
use havis_sim::setup::Setup;
use havis_sim::sweep::log_messages;
use havis_sim::trace::{simulate, Trace, TraceSpec};

/// Arguments of `havis simulate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Controller.
    #[arg(long, default_value = "hybrid", value_parser = crate::names::mode_parser())]
    mode: Mode,
    /// Plant variant.
    #[arg(long, default_value = "nominal", value_parser = crate::names::plant_parser())]
    plant: PlantVariant,
    /// Excitation frequency, Hz (amplitude from the sweep's rule).
    #[arg(long, default_value_t = 10.0)]
    freq: f64,
    /// Duration, s.
    #[arg(long, default_value_t = 3.0)]
    duration: f64,
    /// Step the excitation to this frequency (Hz) at `--step-at`.
    #[arg(long, requires = "step_at")]
    step_to: Option<f64>,
    /// Time of the frequency step, s.
    #[arg(long, requires = "step_to")]
    step_at: Option<f64>,
    /// Scenario file (TOML) for the plant, sensors and controller; default: the reference.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output directory for simulate.png and simulate.mcap.
    #[arg(long, default_value = "out", value_name = "DIR")]
    out: PathBuf,
}

/// Every file `havis simulate` writes (removed at start when an earlier run left it).
const FILES: [&str; 2] = ["simulate.png", "simulate.mcap"];

/// The log shared by the simulating thread (which writes) and the main thread (which closes
/// it on a signal); `None` once closed.
struct Shared {
    log: Option<LogWriter<BufWriter<File>>>,
    error: Option<LogError>,
    t_s: f64,
}

/// Run `havis simulate`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let scn = match &a.config {
        Some(p) => Scenario::from_file(p).map_err(|e| anyhow!("{e}"))?,
        None => Scenario::reference(),
    };
    let setup = Setup::new(&scn).map_err(|e| anyhow!(e))?;
    let (mode, plant) = (a.mode, a.plant);
    let freq_steps = match (a.step_at, a.step_to) {
        (Some(t), Some(f)) => vec![(t, f)],
        _ => vec![],
    };
    let spec = TraceSpec { mode, plant, freq_hz: a.freq, duration_s: a.duration, freq_steps };
    havis_sim::trace::validate(&setup, &spec).map_err(|e| anyhow!(e))?;
    let stop = crate::interrupt::install();
    let files = OutputFiles::prepare(&a.out, &FILES).map_err(|e| anyhow!("{e}"))?;
    let warnings = setup.instability_warnings();
    for w in &warnings {
        writeln!(std::io::stdout(), "!!! WARNING: {w}")?;
        eprintln!("!!! WARNING: {w}");
    }
    let text = toml::to_string(&scn).context("scenario to TOML")?;
    let mcap_path = files.partial("simulate.mcap");
    let log =
        LogWriter::create(&mcap_path, &text, Decimation::Full).map_err(|e| anyhow!("{}: {e}", mcap_path.display()))?;
    let shared = Arc::new(Mutex::new(Shared { log: Some(log), error: None, t_s: 0.0 }));
    let (tx, rx) = mpsc::channel::<Result<Trace, havis_sim::Error>>();
    {
        let (shared, setup, spec) = (shared.clone(), setup.clone(), spec.clone());
        let per_chunk = setup.samples(1.0).max(1);
        std::thread::spawn(move || {
            let mut index = 0u64;
            let r = simulate(&setup, &spec, |s| {
                let (p, c, e) = log_messages(s);
                let mut g = shared.lock().unwrap_or_else(|p| p.into_inner());
                let sh = &mut *g;
                if let Some(log) = sh.log.as_mut() {
                    let mut r = log.sample(index, sim_time_ns(s.t_s), &p, &c, &e).map(|_| ());
                    if r.is_ok() && (index + 1).is_multiple_of(per_chunk) {
                        r = log.flush();
                    }
                    if let Err(e) = r {
                        sh.error.get_or_insert(e);
                    }
                    sh.t_s = s.t_s;
                }
                index += 1;
            });
            let _ = tx.send(r);
        });
    }
    let trace = loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(r) => break Some(r.map_err(|e| anyhow!(e))?),
            Err(mpsc::RecvTimeoutError::Timeout) if stop.load(std::sync::atomic::Ordering::SeqCst) => break None,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => return Err(anyhow!("the simulation thread failed")),
        }
    };
    let (log, error, t_reached) = {
        let mut g = shared.lock().unwrap_or_else(|p| p.into_inner());
        (g.log.take(), g.error.take(), g.t_s)
    };
    if let Some(e) = error {
        return Err(anyhow!("{}: {e}", mcap_path.display()));
    }
    let status = match trace {
        Some(_) => RunStatus::complete(),
        None => {
            RunStatus::interrupted(crate::interrupt::signal_name(), format!("t = {t_reached:.4} s of {} s", a.duration))
        }
    };
    if let Some(log) = log {
        log.finish_run(&status).map_err(|e| anyhow!("{}: {e}", mcap_path.display()))?;
    }
    let vt = match &trace {
        Some(trace) => {
            let col = |n: &str| trace.column(n).map(<[f64]>::to_vec).unwrap_or_default();
            VoltageTrace { t_s: col("t"), v_l: col("v_l"), v_n: col("v_n"), v: col("v") }
        }
        None => {
            // Interrupted: what was simulated is in the log just closed.
            let d = read_log_file(&mcap_path).map_err(|e| anyhow!("{}: {e}", mcap_path.display()))?;
            let col = |n: &str| d.column(TOPIC_CONTROLLER, n).to_vec();
            let t = d.log_time_ns.get(TOPIC_CONTROLLER).map(|t| t.iter().map(|ns| *ns as f64 * 1e-9).collect());
            let n = d.count(TOPIC_PLANT).min(d.count(TOPIC_CONTROLLER));
            let mut vt = VoltageTrace { t_s: t.unwrap_or_default(), v_l: col("v_l"), v_n: col("v_n"), v: col("v") };
            for c in [&mut vt.t_s, &mut vt.v_l, &mut vt.v_n, &mut vt.v] {
                c.truncate(n);
            }
            vt
        }
    };
    let switch = mode.adapts().then_some(setup.hybrid.hybrid_start_s as f64);
    let title =
        format!("havis simulate: {} on the {} plant, {} Hz (cf. paper Figs. 11/12)", a.mode, a.plant.as_str(), a.freq);
    if vt.t_s.len() >= 2 {
        trace_png(&files.partial("simulate.png"), &vt, &title, switch).map_err(|e| anyhow!("{e}"))?;
    }
    let written = files.finish(&status).map_err(|e| anyhow!("{e}"))?;
    let mut o = std::io::stdout().lock();
    let paths = written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    let Some(trace) = trace else {
        writeln!(o, "{} samples, 0 to {t_reached:.3} s of {} s", vt.t_s.len(), a.duration)?;
        writeln!(o, "files: {paths}")?;
        writeln!(
            o,
            "INTERRUPTED ({}) at t = {t_reached:.3} s; the *.partial.* files hold what was simulated",
            crate::interrupt::signal_name()
        )?;
        return Ok(crate::interrupt::exit_code());
    };
    let (t0, t1) = (a.duration / 2.0, a.duration);
    writeln!(o, "{} samples, {} to {:.3} s", trace.len(), 0.0, a.duration)?;
    writeln!(
        o,
        "RMS over {t0:.2}-{t1:.2} s: V_L {:.4} V, V_N {:.4} V, V {:.4} V, mass acceleration {:.5} m/s^2, base {:.5} m/s^2",
        trace.rms("v_l", t0, t1),
        trace.rms("v_n", t0, t1),
        trace.rms("v", t0, t1),
        trace.rms("x1_ddot", t0, t1),
        trace.rms("x0_ddot", t0, t1)
    )?;
    writeln!(o, "files: {paths}")?;
    for w in &warnings {
        writeln!(o, "!!! WARNING: {w}")?;
    }
    Ok(ExitCode::SUCCESS)
}
