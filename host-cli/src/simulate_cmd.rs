//! `havis simulate`: one closed-loop time trace, plotted like the paper's Figures 11/12.
//!
//! # Design
//! Runs one mode on one plant under a sine (optionally stepped in frequency) or a recorded
//! base acceleration (`--record FILE`, or a scenario whose `[excitation]` is
//! `kind = "record"`; the record's length sets the duration, the file is streamed). The
//! closed loop ([`havis_sim::trace::TraceRun`], the stepping `havis.simulate` runs too) goes
//! sample by sample into three sinks, none of which keeps the trace: the MCAP log
//! (`simulate.mcap`, every sample, same topics as a sweep), running RMS sums
//! ([`havis_sim::trace::WindowStats`]) for the printed figures, and a bounded plot buffer
//! ([`havis_sim::plot::VoltageEnvelope`]) for `simulate.png` (V_L, V_N and V against time,
//! the hybrid switch-on marked). Memory therefore does not grow with `--duration`. Prints the
//! RMS of V_L, V_N, V and the mass and base acceleration over the second half of the run, or
//! over `--window START:END` (seconds, inside the run and at least one period of the
//! excitation long; a window is known before the run starts, as the statistics stream). A
//! scenario whose linear loops are unstable is warned about before and after the run, with
//! the same lines and the same function as `havis sweep` (`Setup::instability_warnings`).
//!
//! Files as every command ([`havis_sim::output::OutputFiles`]): the earlier run's are removed
//! at start, the log is written as `simulate.partial.mcap` (a chunk closed every simulated
//! second, so a killed run loses at most that), both files are renamed when the run
//! completed. SIGINT, SIGTERM or SIGHUP ([`crate::interrupt`]) stop the run at the end of the
//! simulated second in progress: the log is closed (the `run` record says how far it got),
//! the plot drawn from what was simulated, both files left partial (`*.partial.*`), and the
//! exit status is 128 + signal.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Instant;

use anyhow::{anyhow, bail, Context};
use havis_sim::config::{Decimation, Mode, PlantVariant, Scenario};
use havis_sim::mcap_log::{sim_time_ns, LogWriter};
use havis_sim::output::{OutputFiles, RunStatus};
use havis_sim::plot::{envelope_png, VoltageEnvelope};
use havis_sim::setup::Setup;
use havis_sim::source::RecordInput;
use havis_sim::sweep::log_messages;
use havis_sim::trace::{TraceRun, TraceSpec, WindowStats};

/// Arguments of `havis simulate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Controller.
    #[arg(long, default_value = "hybrid", value_parser = crate::names::mode_parser())]
    mode: Mode,
    /// Plant variant.
    #[arg(long, default_value = "nominal", value_parser = crate::names::plant_parser())]
    plant: PlantVariant,
    /// Excitation frequency, Hz (amplitude from the sweep's rule) [default: 10].
    #[arg(long, conflicts_with = "record")]
    freq: Option<f64>,
    /// Duration, s [default: 3; with a record: its length].
    #[arg(long, conflicts_with = "record")]
    duration: Option<f64>,
    /// Step the excitation to this frequency (Hz) at `--step-at`.
    #[arg(long, requires = "step_at", conflicts_with = "record")]
    step_to: Option<f64>,
    /// Time of the frequency step, s.
    #[arg(long, requires = "step_to")]
    step_at: Option<f64>,
    /// Time window of the printed RMS figures, `START:END` in seconds [default: the second
    /// half of the run].
    #[arg(long, value_name = "START:END", value_parser = parse_window)]
    window: Option<(f64, f64)>,
    /// Drive the base with a recorded acceleration instead of the sine (CSV with `t_s` and
    /// `accel_mps2` columns, or WAV with `--wav-full-scale`); its length sets the duration.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// WAV records: m/s^2 at digital full scale.
    #[arg(long, value_name = "MPS2", requires = "record")]
    wav_full_scale: Option<f64>,
    /// Scenario file (TOML) for the plant, sensors and controller; default: the reference.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output directory for simulate.png and simulate.mcap.
    #[arg(long, default_value = "out", value_name = "DIR")]
    out: PathBuf,
}

/// Every file `havis simulate` writes (removed at start when an earlier run left it).
const FILES: [&str; 2] = ["simulate.png", "simulate.mcap"];

/// The columns whose RMS is printed, in order.
const RMS_COLUMNS: [&str; 5] = ["v_l", "v_n", "v", "x1_ddot", "x0_ddot"];

/// `START:END` (seconds) as two numbers; the range is checked against the run later.
fn parse_window(s: &str) -> Result<(f64, f64), String> {
    let bad = || format!("'{s}': expected START:END in seconds, e.g. 1.5:3");
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let num = |x: &str| x.trim().parse::<f64>().map_err(|_| bad());
    Ok((num(a)?, num(b)?))
}

/// The RMS window, checked: inside `[0, duration_s]` and at least `min_len_s` long.
fn window(w: Option<(f64, f64)>, duration_s: f64, min_len_s: f64, why: &str) -> anyhow::Result<(f64, f64)> {
    let Some((t0, t1)) = w else { return Ok((duration_s / 2.0, duration_s)) };
    let ok = t0.is_finite() && t1.is_finite() && 0.0 <= t0 && t1 <= duration_s && t1 - t0 >= min_len_s;
    if !ok {
        let n = havis_sim::config::num;
        bail!(
            "--window {}:{}: must satisfy 0 <= START, START + {} <= END <= {} s (inside the run, at least {why})",
            n(t0),
            n(t1),
            n(min_len_s),
            n(duration_s)
        );
    }
    Ok((t0, t1))
}

/// Run `havis simulate`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let mut scn = match &a.config {
        Some(p) => Scenario::from_file(p).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?,
        None => Scenario::reference(),
    };
    if let Some(r) = &a.record {
        scn.excitation = crate::names::record_excitation(r, a.wav_full_scale)?;
        scn.validate().map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    }
    let record = crate::evaluate_cmd::load_record(&scn)?;
    let setup = Setup::new(&scn).map_err(|e| anyhow!(e))?;
    let (mode, plant) = (a.mode, a.plant);
    let (mut run, duration_s, what, (t0, t1)) = match &record {
        Some(info) => {
            if a.freq.is_some() || a.duration.is_some() || a.step_to.is_some() {
                bail!(
                    "--freq, --duration and --step-to drive the sine; the scenario's [excitation] is \
                     kind = \"record\" ({}), whose length sets the duration",
                    info.path.display()
                );
            }
            let run = TraceRun::record(&setup, mode, plant, RecordInput::File(info)).map_err(|e| anyhow!(e))?;
            let d = run.len() as f64 / setup.fs_hz;
            let w = window(a.window, d, 1.0 / setup.fs_hz, "one sample period")?;
            (run, d, format!("the record {}", info.path.display()), w)
        }
        None => {
            let freq_hz = a.freq.unwrap_or(10.0);
            // A frequency too low for any allowed duration: say so, not an empty range.
            let min = havis_sim::trace::min_duration_s(freq_hz);
            if freq_hz > 0.0 && min > havis_sim::trace::MAX_DURATION_S {
                let n = havis_sim::config::num;
                bail!(
                    "--freq {}: two periods take {} s, more than the {} s a run may last: give --freq >= {} Hz",
                    n(freq_hz),
                    n(min),
                    havis_sim::trace::MAX_DURATION_S,
                    n(2.0 / havis_sim::trace::MAX_DURATION_S)
                );
            }
            let freq_steps = match (a.step_at, a.step_to) {
                (Some(t), Some(f)) => vec![(t, f)],
                _ => vec![],
            };
            let spec = TraceSpec { mode, plant, freq_hz, duration_s: a.duration.unwrap_or(3.0), freq_steps };
            let run = TraceRun::sine(&setup, &spec).map_err(|e| anyhow!(e))?;
            let why = format!("one period of the excitation, 1/{freq_hz} Hz");
            let w = window(a.window, spec.duration_s, 1.0 / freq_hz, &why)?;
            (run, spec.duration_s, format!("{freq_hz} Hz (cf. paper Figs. 11/12)"), w)
        }
    };
    let stop = crate::interrupt::install();
    let files = OutputFiles::prepare(&a.out, &FILES).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let warnings = setup.instability_warnings();
    for w in &warnings {
        writeln!(std::io::stdout(), "!!! WARNING: {w}")?;
        eprintln!("!!! WARNING: {w}");
    }
    let text = toml::to_string(&scn).context("scenario to TOML")?;
    let mcap_path = files.partial("simulate.mcap");
    let log_err = |e| anyhow!("{}: {e}", mcap_path.display());
    let mut log = LogWriter::create(&mcap_path, &text, Decimation::Full).map_err(log_err)?;
    let mut stats = WindowStats::new(&RMS_COLUMNS, t0, t1).map_err(|e| anyhow!(e))?;
    let mut plot = VoltageEnvelope::default();
    let (mut index, mut t_reached, mut error) = (0u64, 0.0, None);
    let wall = Instant::now();
    // One simulated second per chunk: the stop flag is looked at and the log's chunk closed
    // between chunks.
    let chunk = setup.samples(1.0).max(1);
    while !run.finished() && !stop.load(Ordering::SeqCst) {
        run.run(chunk, |s| {
            if error.is_none() {
                let (p, c, e) = log_messages(s);
                error = log.sample(index, sim_time_ns(s.t_s), &p, &c, &e).err();
            }
            stats.push(s);
            plot.push(s.t_s, [s.control.v_l, s.control.v_n, s.control.v].map(f64::from));
            (index, t_reached) = (index + 1, s.t_s);
        });
        if let Some(e) = error.take().or_else(|| log.flush().err()) {
            return Err(log_err(e));
        }
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let mut status = if run.finished() {
        RunStatus::complete()
    } else {
        RunStatus::interrupted(crate::interrupt::signal_name(), format!("t = {t_reached:.4} s of {duration_s} s"))
    };
    // A result that is not a number is a failed run, not a complete one (a record of two
    // samples leaves no sample in the RMS window).
    let broken = RMS_COLUMNS.iter().find(|n| !stats.rms(n).is_finite()).map(|&n| {
        format!("the RMS of {n} over {t0:.4}-{t1:.4} s is {} ({index} samples simulated): no result", stats.rms(n))
    });
    if let (Some(b), true) = (&broken, status.complete) {
        status = RunStatus { complete: false, interrupted_by: None, interrupted_at: Some(format!("error: {b}")) };
    }
    log.finish_run(&status).map_err(log_err)?;
    let switch = mode.adapts().then_some(setup.controllers.settings.hybrid_paper.hybrid_start_s as f64);
    let title = format!("havis simulate: {mode} on the {} plant, {what}", plant.as_str());
    if plot.samples() >= 2 {
        envelope_png(&files.partial("simulate.png"), &plot, &title, switch)
            .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    }
    let written = files.finish(&status).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let mut o = std::io::stdout().lock();
    let paths = written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    if let (Some(b), None) = (&broken, &status.interrupted_by) {
        bail!("simulate: {b}; files left partial: {paths}");
    }
    if !status.complete {
        writeln!(o, "{index} samples, 0 to {t_reached:.3} s of {duration_s} s")?;
        writeln!(o, "files: {paths}")?;
        writeln!(
            o,
            "INTERRUPTED ({}) at t = {t_reached:.3} s; the *.partial.* files hold what was simulated",
            crate::interrupt::signal_name()
        )?;
        return Ok(crate::interrupt::exit_code());
    }
    writeln!(o, "{index} samples, 0 to {duration_s:.3} s, in {wall_s:.1} s wall")?;
    let r = |n| stats.rms(n);
    writeln!(
        o,
        "RMS over {t0:.2}-{t1:.2} s: V_L {:.4} V, V_N {:.4} V, V {:.4} V, mass acceleration {:.5} m/s^2, base {:.5} m/s^2",
        r("v_l"),
        r("v_n"),
        r("v"),
        r("x1_ddot"),
        r("x0_ddot")
    )?;
    writeln!(o, "files: {paths}")?;
    for w in &warnings {
        writeln!(o, "!!! WARNING: {w}")?;
    }
    Ok(ExitCode::SUCCESS)
}
