//! `havis evaluate`: every configured mode on every configured plant under broadband base
//! motion (a VC-A floor by default), reported as H1 transmissibility and 1/3-octave payload
//! velocity against the VC curves.
//!
//! # Design
//! Same order of work as `havis sweep`: the scenario (embedded default or `--config`, then
//! `--excitation`/`--record`/`--duration`) and any record file are read and checked
//! completely, and `--out DIR` is probed (and this command's files of an earlier run removed
//! from it), before any simulation; then the runs go in parallel
//! ([`havis_sim::evaluate::evaluate`]) with a progress bar on a terminal; SIGINT, SIGTERM or
//! SIGHUP ([`crate::interrupt`]) stop them at the next sample and what was measured is still
//! written. Writes `evaluate.csv`, `evaluate.json`, `evaluate.png` as partial files (`evaluate.partial.csv` ...),
//! renamed to their final names when the run completed; an interrupted run leaves them
//! partial, its JSON with `"complete": false`, `interrupted_by`, `interrupted_at`.
//!
//! Exit status: 0 done, 128 + signal (130 SIGINT, 143 SIGTERM, 129 SIGHUP) interrupted, 2 bad
//! input.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use havis_sim::config::{Excitation, Scenario};
use havis_sim::evaluate::{evaluate, total_samples, EvalLog, EvalOptions, Evaluation};
use havis_sim::output::{write_json_with_status, OutputFiles, RunStatus};
use havis_sim::record::{scan_record, RecordFormat, RecordInfo};
use havis_sim::setup::Setup;
use havis_sim::source::RecordInput;

/// Arguments of `havis evaluate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); without it, the reference (`havis config --print-default`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override the base motion's kind with its defaults: `vc` (VC-A), `random` (flat
    /// 1-80 Hz, 0.01 m/s^2 rms); or `vc-a` ... `vc-g` for a class.
    #[arg(long, value_name = "KIND")]
    excitation: Option<String>,
    /// Drive the base with a recorded acceleration (CSV with `t_s` and `accel_mps2` columns,
    /// or WAV with `--wav-full-scale`).
    #[arg(long, value_name = "FILE", conflicts_with = "excitation")]
    record: Option<PathBuf>,
    /// WAV records: m/s^2 at digital full scale.
    #[arg(long, value_name = "MPS2", requires = "record")]
    wav_full_scale: Option<f64>,
    /// Override `evaluate.duration_s`.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Output directory for evaluate.csv, evaluate.json, evaluate.png, evaluate.mcap.
    #[arg(long, default_value = "out", value_name = "DIR")]
    out: PathBuf,
    /// Do not write the MCAP log.
    #[arg(long)]
    no_log: bool,
}

fn scenario(a: &Args) -> anyhow::Result<Scenario> {
    let mut s = match &a.config {
        Some(p) => Scenario::from_file(p).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?,
        None => Scenario::reference(),
    };
    if let Some(k) = &a.excitation {
        s.excitation = crate::names::excitation(k).map_err(|e| anyhow!(e))?;
    }
    if let Some(r) = &a.record {
        s.excitation = crate::names::record_excitation(r, a.wav_full_scale)?;
    }
    if let Some(d) = a.duration {
        s.evaluate.duration_s = d;
    }
    s.validate().map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    Ok(s)
}

/// The record of a `kind = "record"` scenario, checked whole (streamed, not loaded).
pub fn load_record(s: &Scenario) -> anyhow::Result<Option<RecordInfo>> {
    let Excitation::Record { file, time_column, accel_column, wav_full_scale_mps2 } = &s.excitation else {
        return Ok(None);
    };
    let fmt = RecordFormat {
        time_column,
        accel_column,
        wav_full_scale_mps2: *wav_full_scale_mps2,
        band_top_hz: s.evaluate.h1_band_hz[1].max(80.0),
        max_abs_mps2: s.sensors.adc_full_scale_mps2,
    };
    Ok(Some(scan_record(file, &fmt)?))
}

/// Run `havis evaluate`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let scn = scenario(&a)?;
    let record = load_record(&scn)?;
    let stop = crate::interrupt::install();
    let files = OutputFiles::prepare(&a.out, &FILES).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let setup = Setup::new(&scn).map_err(|e| anyhow!(e))?;
    let total = total_samples(&setup, record.as_ref().map(RecordInput::File)).map_err(|e| anyhow!(e))?;
    let mut stdout = std::io::stdout().lock();
    for w in setup.instability_warnings() {
        writeln!(stdout, "!!! WARNING: {w}")?;
    }
    let log = if scn.logging.mcap && !a.no_log {
        let text = toml::to_string(&scn).context("scenario to TOML")?;
        let path = files.partial("evaluate.mcap");
        Some(EvalLog::create(&path, &text, scn.logging.decimation).map_err(|e| anyhow!(e))?)
    } else {
        None
    };
    let progress = AtomicU64::new(0);
    let t0 = Instant::now();
    let done = AtomicBool::new(false);
    let result = std::thread::scope(|sc| {
        if let Some(b) = crate::progress::bar(total, "{elapsed_precise} [{bar:40}] {percent}% ({eta} left)") {
            let (p, d) = (&progress, &done);
            sc.spawn(move || {
                while !d.load(Ordering::Relaxed) {
                    b.set_position(p.load(Ordering::Relaxed));
                    std::thread::sleep(Duration::from_millis(100));
                }
                b.finish_and_clear();
            });
        }
        let r = evaluate(
            &setup,
            record.as_ref().map(RecordInput::File),
            &EvalOptions { progress: &progress, stop, log: log.as_ref() },
        );
        done.store(true, Ordering::Relaxed);
        r
    });
    let wall = t0.elapsed().as_secs_f64();
    let status = match &result {
        Ok(ev) if ev.complete => RunStatus::complete(),
        _ => RunStatus::interrupted(
            crate::interrupt::signal_name(),
            format!("{} of {total} closed-loop steps", progress.load(Ordering::Relaxed)),
        ),
    };
    // The log is finished whatever happened, so the file has its summary and `run` record.
    if let Some(l) = log {
        l.finish(&status).context("evaluate.mcap")?;
    }
    let ev = match result {
        Ok(ev) => ev,
        Err(e) if stop.load(Ordering::SeqCst) => {
            // Stopped before any estimate could be formed: only the log, but it was a stop.
            writeln!(
                stdout,
                "INTERRUPTED ({}) after {wall:.1} s, before any estimate was possible ({e}); only the log was written",
                crate::interrupt::signal_name()
            )?;
            files.finish(&status).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
            return Ok(crate::interrupt::exit_code());
        }
        Err(e) => return Err(anyhow!(e)),
    };
    write_files(&files, &ev, &status)?;
    let written = files.finish(&status).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    print_table(&mut stdout, &ev)?;
    writeln!(
        stdout,
        "{} closed-loop steps in {wall:.1} s wall ({:.2} M steps/s)",
        progress.load(Ordering::Relaxed),
        progress.load(Ordering::Relaxed) as f64 / wall / 1e6
    )?;
    writeln!(stdout, "files: {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))?;
    if !ev.complete {
        writeln!(
            stdout,
            "INTERRUPTED ({}): the *.partial.* files hold the estimates over what was measured (\"complete\": false)",
            crate::interrupt::signal_name()
        )?;
        return Ok(crate::interrupt::exit_code());
    }
    Ok(ExitCode::SUCCESS)
}

/// Every file `havis evaluate` writes (removed at start when an earlier run left it).
const FILES: [&str; 4] = ["evaluate.csv", "evaluate.json", "evaluate.png", "evaluate.mcap"];

fn write_files(files: &OutputFiles, ev: &Evaluation, status: &RunStatus) -> anyhow::Result<()> {
    write_json_with_status(&files.partial("evaluate.json"), ev, status)
        .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let p = files.partial("evaluate.csv");
    std::fs::write(&p, havis_sim::evaluate::to_csv(ev)).with_context(|| format!("cannot write {}", p.display()))?;
    havis_sim::plot::evaluate_png(&files.partial("evaluate.png"), ev)
        .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    Ok(())
}

fn um(v: f64) -> f64 {
    v * 1e6
}

fn print_table(out: &mut impl Write, ev: &Evaluation) -> std::io::Result<()> {
    writeln!(
        out,
        "base motion: {}; {:.0} s measured after {:.0} s settling at {} Hz",
        ev.excitation, ev.duration_s, ev.settle_s, ev.fs_hz
    )?;
    writeln!(
        out,
        "{:<22} {:>10} {:>8} {:>14} {:>10} {:>14} {:>10} {:>7}",
        "curve", "max |H1|", "at [Hz]", "payload [um/s]", "payload VC", "floor [um/s]", "floor VC", "faults"
    )?;
    for c in &ev.curves {
        writeln!(
            out,
            "{:<22} {:>10.4} {:>8.2} {:>14.3} {:>10} {:>14.3} {:>10} {:>7}",
            format!("{}/{}", c.mode, c.plant.as_str()),
            c.max_h1,
            c.max_h1_hz,
            um(c.payload_rms_velocity_mps),
            c.payload_class.unwrap_or("none"),
            um(c.floor_rms_velocity_mps),
            c.floor_class.unwrap_or("none"),
            c.faults
        )?;
    }
    // Per band: the median |H1|, its ratio to the oracle (hybrid-fixed designed on the
    // simulated plant) and to the fixed law (hybrid-fixed), and the actuator's authority.
    writeln!(out, "\nmedian |H1| per band 1-3 / 3-10 / 10-30 / 30-50 Hz; x oracle; x fixed law; coil rms, at limit")?;
    let cells = |v: &[f64], digits: usize| -> String {
        if v.is_empty() {
            "-".into()
        } else {
            v.iter().map(|x| format!("{x:.digits$}")).collect::<Vec<_>>().join(" ")
        }
    };
    for c in &ev.curves {
        writeln!(
            out,
            "{:<22} {:<32} x{:<24} x{:<24} {:.2} V {:.1} %",
            format!("{}/{}", c.mode, c.plant.as_str()),
            c.band_median_h1.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(" "),
            cells(&c.oracle_ratio, 2),
            cells(&c.fixed_ratio, 2),
            c.coil_rms_v,
            100.0 * c.saturated_fraction
        )?;
    }
    let floor = ev.sensor_floor_band_velocity_mps.iter().cloned().fold(0.0, f64::max);
    writeln!(
        out,
        "sensor noise floor: <= {:.4} um/s rms per 1/3-octave band (1-80 Hz); payload velocities are rms over 1-80 Hz",
        um(floor)
    )?;
    for c in ev.curves.iter().chain(&ev.oracle) {
        if let Some(why) = &c.unresolved {
            writeln!(out, "!!! WARNING: {}/{} measures nothing: {why}", c.mode, c.plant.as_str())?;
        }
    }
    Ok(())
}
