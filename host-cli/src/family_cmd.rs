//! `havis family`: every mode on a drawn family of floors (slopes, levels, tones, VC classes,
//! NLNM/NHNM shapes, records) and plants, each curve against the oracle, its fixed law and
//! the plain feedforward: which controller for which floor.
//!
//! # Design
//! The scenario (embedded default or `--config`) gives the plant model, the design model,
//! `[evaluate]` (settling, duration, sensors, plants) and the `[uncertainty]` population;
//! the flags give the family ([`havis_sim::family::FamilyOptions`]). Options, records and
//! `--out` are checked before any simulation; then [`havis_sim::family::run_family`] runs every
//! curve in parallel with a progress bar; SIGINT, SIGTERM or SIGHUP stop it and the floors
//! that finished are reported. Writes `family.json`, `family.csv`, `family.png` as partial
//! files, renamed when the run completed (the output rule of every command).
//!
//! Exit status: 0 done, 128 + signal interrupted, 2 bad input.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use havis_sim::config::{Excitation, Mode, Scenario};
use havis_sim::family::{run_family, total_samples, FamilyOptions, FamilyReport, FamilyRun};
use havis_sim::output::{write_json_with_status, OutputFiles, RunStatus};
use havis_sim::record::{read_record, RecordData, RecordFormat};
use havis_sim::setup::Setup;

/// Arguments of `havis family`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); without it, the reference (`havis config --print-default`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Floors drawn per class (1..=64).
    #[arg(long, default_value_t = 2, value_name = "N")]
    floors: usize,
    /// Classes, comma-separated: slope, tones, vc, nlnm, nhnm (default: all).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    classes: Option<Vec<String>>,
    /// Drawn plants of the `[uncertainty]` population beside `[evaluate] plants`.
    #[arg(long, default_value_t = 0, value_name = "N")]
    population: u64,
    /// Seed of the floors' draws (default: the scenario's `seed`).
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Range of the broadband rms levels, m/s^2: LOW,HIGH.
    #[arg(long, value_delimiter = ',', value_name = "LOW,HIGH")]
    levels: Option<Vec<f64>>,
    /// Modes, comma-separated (default: hybrid, hybrid-fixed, feedforward, fxlms,
    /// hybrid-paper; hybrid-fixed and feedforward are always run: the references).
    #[arg(long, value_delimiter = ',', value_name = "LIST", value_parser = crate::names::mode_parser())]
    modes: Option<Vec<Mode>>,
    /// Add a recorded floor (CSV with `t_s` and `accel_mps2`, or a WAV with
    /// `--wav-full-scale`; repeatable).
    #[arg(long, value_name = "FILE")]
    record: Vec<PathBuf>,
    /// WAV records: m/s^2 at digital full scale.
    #[arg(long, value_name = "MPS2", requires = "record")]
    wav_full_scale: Option<f64>,
    /// Override `evaluate.settle_s` (the convergence time before measuring).
    #[arg(long, value_name = "S")]
    settle: Option<f64>,
    /// Override `evaluate.duration_s`.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Output directory for family.json, family.csv, family.png.
    #[arg(long, default_value = "out", value_name = "DIR")]
    out: PathBuf,
}

/// Every file `havis family` writes.
const FILES: [&str; 3] = ["family.json", "family.csv", "family.png"];

fn options(a: &Args, s: &Scenario) -> anyhow::Result<FamilyOptions> {
    let mut o = FamilyOptions::default_for(s);
    o.floors_per_class = a.floors;
    if let Some(c) = &a.classes {
        o.classes = c.clone();
    }
    o.population = a.population;
    if let Some(seed) = a.seed {
        o.seed = seed;
    }
    if let Some(l) = &a.levels {
        let [lo, hi] = l[..] else {
            return Err(anyhow!("--levels {l:?}: give two levels, LOW,HIGH (m/s^2 rms, 0 < LOW <= HIGH <= 100)"));
        };
        o.level_mps2 = [lo, hi];
    }
    if let Some(m) = &a.modes {
        o.modes = m.clone();
    }
    o.validate().map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    Ok(o)
}

/// Run `havis family`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let mut scn = match &a.config {
        Some(p) => Scenario::from_file(p).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?,
        None => Scenario::reference(),
    };
    if let Some(v) = a.settle {
        scn.evaluate.settle_s = v;
    }
    if let Some(v) = a.duration {
        scn.evaluate.duration_s = v;
    }
    scn.validate().map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let opts = options(&a, &scn)?;
    let records: Vec<(String, RecordData)> = a
        .record
        .iter()
        .map(|p| {
            // The rules of `evaluate --record`: a full scale for WAV files only.
            let wav_full_scale_mps2 = match crate::names::record_excitation(p, a.wav_full_scale)? {
                Excitation::Record { wav_full_scale_mps2, .. } => wav_full_scale_mps2,
                _ => None,
            };
            let fmt = RecordFormat {
                time_column: "t_s",
                accel_column: "accel_mps2",
                wav_full_scale_mps2,
                band_top_hz: scn.evaluate.h1_band_hz[1].max(80.0),
                max_abs_mps2: scn.sensors.adc_full_scale_mps2,
            };
            read_record(p, &fmt).map(|r| (p.display().to_string(), r)).map_err(|e| anyhow!(havis_sim::error::chain(&e)))
        })
        .collect::<anyhow::Result<_>>()?;
    let stop = crate::interrupt::install();
    let files = OutputFiles::prepare(&a.out, &FILES).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let setup = Setup::new(&scn).map_err(|e| anyhow!(e))?;
    let views: Vec<(String, _)> = records.iter().map(|(n, r)| (n.clone(), r.view())).collect();
    let plain: Vec<_> = views.iter().map(|v| v.1).collect();
    let total = total_samples(&setup, &opts, &plain);
    let mut stdout = std::io::stdout().lock();
    writeln!(
        stdout,
        "{} floors x {} plants, {} M closed-loop steps",
        opts.floors().len() + records.len(),
        havis_sim::family::plants(&setup, &opts).0.len(),
        total / 1_000_000
    )?;
    let progress = AtomicU64::new(0);
    let done = AtomicBool::new(false);
    let t0 = Instant::now();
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
        let r = run_family(&setup, &opts, &views, &FamilyRun { progress: &progress, stop });
        done.store(true, Ordering::Relaxed);
        r
    });
    let wall = t0.elapsed().as_secs_f64();
    let report = result.map_err(|e| anyhow!(e))?;
    let status = if report.complete {
        RunStatus::complete()
    } else {
        RunStatus::interrupted(
            crate::interrupt::signal_name(),
            format!("{} of {total} closed-loop steps", progress.load(Ordering::Relaxed)),
        )
    };
    write_files(&files, &report, &status)?;
    let written = files.finish(&status).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    write!(stdout, "{}", report.to_text())?;
    let steps = progress.load(Ordering::Relaxed);
    writeln!(
        stdout,
        "{steps} closed-loop steps in {wall:.1} s wall on {} threads ({:.2} M steps/s)",
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        steps as f64 / wall / 1e6
    )?;
    writeln!(stdout, "files: {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))?;
    if !report.complete {
        writeln!(
            stdout,
            "INTERRUPTED ({}): the *.partial.* files hold the floors that finished (\"complete\": false)",
            crate::interrupt::signal_name()
        )?;
        return Ok(crate::interrupt::exit_code());
    }
    Ok(ExitCode::SUCCESS)
}

fn write_files(files: &OutputFiles, r: &FamilyReport, status: &RunStatus) -> anyhow::Result<()> {
    write_json_with_status(&files.partial("family.json"), r, status)
        .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let p = files.partial("family.csv");
    std::fs::write(&p, r.to_csv()).with_context(|| format!("cannot write {}", p.display()))?;
    havis_sim::plot::family_png(&files.partial("family.png"), r).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    Ok(())
}
