//! `havis sweep`: the reference experiment (paper section 6, docs/reference-experiment.md).
//!
//! # Design
//! Order of work, so that nothing is lost and bad input costs nothing:
//! 1. the scenario (embedded default, or `--config FILE`, then the command-line overrides)
//!    is read and validated completely, and `--out DIR` is created and probed for writing;
//!    then this command's files of an earlier run are removed from it;
//! 2. the linear gains are tuned (printed, and saved to `tuned_gains.json`);
//! 3. the sweep runs ([`havis_sim::sweep::run_sweep`]), with a progress bar on a terminal
//!    and none otherwise, logging to `sweep.partial.mcap`; SIGINT, SIGTERM or SIGHUP
//!    ([`crate::interrupt`]) stop it after the points in progress;
//! 4. the MCAP log is finished (the `run` record, summary and footer, also when
//!    interrupted), then `sweep.csv`, `sweep.json` and `sweep.png` are written, all as
//!    partial files (`sweep.partial.csv` ...); a complete sweep renames them to their final names, an interrupted one
//!    leaves them partial (with `"complete": false`, `interrupted_by`, `interrupted_at` in
//!    the JSON and the log). The table and one summary line per curve are printed, then,
//!    in blocks of their own, every curve's ratio to the oracle and to the fixed law (max,
//!    where, per band).
//!
//! Exit status: 0 done, 128 + signal (130 SIGINT, 143 SIGTERM, 129 SIGHUP) interrupted (the
//! files hold what was finished), 2 bad input.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{anyhow, Context};
use havis_sim::config::{Decimation, Scenario, SweepForm};
use havis_sim::evaluate::RATIO_BANDS_HZ;
use havis_sim::mcap_log::LogWriter;
use havis_sim::output::{OutputFiles, RatioSummary, RunStatus, SweepCurve, SweepResult};
use havis_sim::setup::Setup;
use havis_sim::sweep::{run_sweep, SweepOptions};

/// Arguments of `havis sweep`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); without it, the reference experiment (`havis config --print-default`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output directory for sweep.csv, sweep.json, sweep.png, sweep.mcap, tuned_gains.json.
    #[arg(long, default_value = "out", value_name = "DIR")]
    out: PathBuf,
    /// Override `sweep.form`: continuous (the paper's experiment) or independent.
    #[arg(long, value_parser = ["continuous", "independent"])]
    form: Option<String>,
    /// Override `logging.decimation`: `full` (every sample) or keep every N-th sample.
    #[arg(long, value_name = "full|N", conflicts_with = "no_log")]
    log_rate: Option<String>,
    /// Do not write the MCAP log.
    #[arg(long)]
    no_log: bool,
    /// Override `sweep.oracle` to false: do not run the oracle (hybrid-fixed designed on the
    /// simulated plant), so no curve gets its ratio to it.
    #[arg(long)]
    no_oracle: bool,
}

/// Load and validate the scenario with the command-line overrides applied.
fn scenario(a: &Args) -> anyhow::Result<(Scenario, String)> {
    let (mut s, text) = match &a.config {
        Some(p) => {
            let text = havis_sim::input::read_text_capped(p, havis_sim::input::MAX_SCENARIO_BYTES)
                .with_context(|| format!("cannot read --config {}", p.display()))?;
            (
                Scenario::from_toml(&text, Some(&p.display().to_string()))
                    .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?,
                text,
            )
        }
        None => (Scenario::reference(), havis_sim::config::DEFAULT_TOML.to_string()),
    };
    if let Some(f) = &a.form {
        s.sweep.form = if f == "independent" { SweepForm::Independent } else { SweepForm::Continuous };
    }
    if let Some(r) = &a.log_rate {
        s.logging.decimation = if r == "full" {
            Decimation::Full
        } else {
            let n: u32 = r.parse().map_err(|_| anyhow!("--log-rate '{r}': expected `full` or a whole number >= 1"))?;
            if n == 0 {
                return Err(anyhow!("--log-rate 0: expected `full` or a whole number >= 1"));
            }
            Decimation::Every(n)
        };
    }
    if a.no_log {
        s.logging.mcap = false;
    }
    if a.no_oracle {
        s.sweep.oracle = false;
    }
    s.validate().map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    Ok((s, text))
}

/// Run `havis sweep`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let (scn, text) = scenario(&a)?;
    let stop = crate::interrupt::install();
    let files = OutputFiles::prepare(&a.out, &FILES).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let setup = Setup::new(&scn).map_err(|e| anyhow!(e))?;
    let mut stdout = std::io::stdout().lock();
    if let Some(t) = &setup.tuned {
        let g: Vec<String> = t.by_name.iter().map(|(k, v)| format!("{k}={v:.6}")).collect();
        writeln!(stdout, "linear gains tuned at {} Hz: {}", t.target_hz, g.join(", "))?;
        // Renamed with the other files, and only when the sweep completes (the one rule).
        let part = files.partial("tuned_gains.json");
        std::fs::write(&part, serde_json::to_string_pretty(t)?)
            .with_context(|| format!("cannot write {}", part.display()))?;
    }
    let hg: Vec<String> = havis_core::controller::gains::Gains::NAMES
        .iter()
        .zip(setup.controllers.hybrid_paper_gains.as_array())
        .filter(|(_, v)| *v != 0.0)
        .map(|(k, v)| format!("{k}={v:.6}"))
        .collect();
    writeln!(stdout, "hybrid linear law: {}", hg.join(", "))?;
    let warnings = setup.instability_warnings();
    for w in &warnings {
        writeln!(stdout, "!!! WARNING: {w}")?;
        eprintln!("!!! WARNING: {w}");
    }

    let mut log = if scn.logging.mcap {
        let path = files.partial("sweep.mcap");
        Some(LogWriter::create(&path, &text, scn.logging.decimation).map_err(|e| anyhow!("{}: {e}", path.display()))?)
    } else {
        None
    };
    // The oracle's points included (one more run per plant): the bar ends when the work does.
    let total = havis_sim::sweep::points_total(&setup);
    let bar = crate::progress::bar(total as u64, "{elapsed_precise} [{bar:40}] {pos}/{len} points ({eta} left)");
    let mut progress = |done: usize, total: usize| {
        if let Some(b) = &bar {
            b.set_length(total as u64);
            b.set_position(done as u64);
        }
    };
    let t0 = Instant::now();
    let outcome = run_sweep(&setup, SweepOptions { cancel: stop, progress: &mut progress }, log.as_mut());
    let wall = t0.elapsed().as_secs_f64();
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let status = match &outcome {
        Ok(o) if o.completed => RunStatus::complete(),
        Ok(o) => RunStatus::interrupted(
            crate::interrupt::signal_name(),
            format!("{} of {} points", o.points_done, o.points_total),
        ),
        Err(e) => RunStatus { complete: false, interrupted_by: None, interrupted_at: Some(format!("error: {e}")) },
    };
    // Finish the log whatever happened, so the file has its summary.
    if let Some(l) = log {
        l.finish_run(&status).map_err(|e| anyhow!("sweep.mcap: {e}"))?;
    }
    let outcome = outcome.map_err(|e| anyhow!(e))?;
    let r = &outcome.result;
    write_results(&files, r, &status)?;
    let written = files.finish(&status).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    print_table(&mut stdout, r)?;
    let all_steps = outcome.steps + outcome.oracle_steps;
    writeln!(
        stdout,
        "{} of {} points, {} closed-loop steps in {:.1} s wall ({:.2} M steps/s, the oracle's included)",
        outcome.points_done,
        outcome.points_total,
        outcome.steps,
        wall,
        all_steps as f64 / wall / 1e6
    )?;
    if outcome.oracle_points_total > 0 {
        writeln!(
            stdout,
            "the oracle: {} of {} points, {} closed-loop steps",
            outcome.oracle_points_done, outcome.oracle_points_total, outcome.oracle_steps
        )?;
    }
    for n in &r.oracle_notes {
        writeln!(stdout, "!!! {n}")?;
    }
    for w in &warnings {
        writeln!(stdout, "!!! WARNING: {w}")?;
    }
    writeln!(
        stdout,
        "files: {}",
        written.iter().filter(|p| !is_tuned(p)).map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )?;
    if !outcome.completed {
        writeln!(
            stdout,
            "INTERRUPTED ({}) after {} of {} points; the *.partial.* files hold what was finished",
            crate::interrupt::signal_name(),
            outcome.points_done,
            outcome.points_total
        )?;
        return Ok(crate::interrupt::exit_code());
    }
    Ok(ExitCode::SUCCESS)
}

/// Every file `havis sweep` may write (removed at start when an earlier run left it).
const FILES: [&str; 5] = ["sweep.csv", "sweep.json", "sweep.png", "sweep.mcap", "tuned_gains.json"];

fn is_tuned(p: &Path) -> bool {
    p.file_name().is_some_and(|n| n == "tuned_gains.json")
}

fn write_results(files: &OutputFiles, r: &SweepResult, status: &RunStatus) -> anyhow::Result<()> {
    r.write_csv(&files.partial("sweep.csv")).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    r.write_json_with_status(&files.partial("sweep.json"), status).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    havis_sim::plot::sweep_png(&files.partial("sweep.png"), r, "havis: transmissibility |X1/X0| (cf. paper Fig. 10)")
        .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    Ok(())
}

/// The frequencies of the terminal table: the sweep's points nearest to these, at most one
/// each (a decade in 1-2-5 steps over the paper's 0.5-50 Hz; the full grid is in the files).
const TABLE_HZ: [f64; 7] = [0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0];

/// Terminal width the table keeps within.
const TABLE_WIDTH: usize = 100;

/// |T| per curve at a few frequencies (rows: curves), then the summary per curve. Fits
/// [`TABLE_WIDTH`] columns whatever the number of curves; every point is in sweep.csv/json.
fn print_table(out: &mut impl Write, r: &SweepResult) -> std::io::Result<()> {
    let mut cols: Vec<usize> = Vec::new();
    for target in TABLE_HZ {
        let nearest = (0..r.freq_hz.len())
            .min_by(|&i, &j| (r.freq_hz[i] - target).abs().total_cmp(&(r.freq_hz[j] - target).abs()));
        if let Some(i) = nearest.filter(|i| !cols.contains(i)) {
            cols.push(i);
        }
    }
    cols.sort_unstable();
    let name_w = r.curves.iter().map(|c| c.name().len()).max().unwrap_or(5).clamp(5, 30);
    // name, then one 9-wide column per frequency, then a 9-wide flag: <= 30 + 8 * 9 + 9.
    let max_cols = (TABLE_WIDTH - name_w - 9) / 9;
    cols.truncate(max_cols);
    writeln!(out, "|T| at selected frequencies (every point: sweep.csv, sweep.json)")?;
    write!(out, "{:<name_w$}", "curve")?;
    for &i in &cols {
        write!(out, " {:>8}", format!("{} Hz", r.freq_hz[i]))?;
    }
    writeln!(out)?;
    for c in &r.curves {
        write!(out, "{:<name_w$}", c.name())?;
        for &i in &cols {
            write!(out, " {:>8.4}", c.transmissibility[i])?;
        }
        // An unstable loop's |T| is not a steady state: said on its row.
        writeln!(out, "{}", if c.stable { "" } else { " UNSTABLE" })?;
    }
    let (lo, hi) = (r.freq_hz.first().copied().unwrap_or(0.0), r.freq_hz.last().copied().unwrap_or(0.0));
    for c in &r.curves {
        match c.peak() {
            Some((i, t)) => writeln!(
                out,
                "max |T| {:<22} {t:.3} at {:.1} Hz (over {lo}-{hi} Hz){}",
                c.name(),
                r.freq_hz[i],
                if !c.stable {
                    "  [UNSTABLE loop: not a steady state]"
                } else if t < 0.63 {
                    "  [below the paper's 0.63]"
                } else {
                    ""
                }
            )?,
            None => writeln!(out, "max |T| {:<22} (no points)", c.name())?,
        }
    }
    print_ratios(out, r, name_w, "oracle (hybrid-fixed designed on the true plant)", |c| c.oracle_summary.as_ref())?;
    print_ratios(out, r, name_w, "fixed law (hybrid-fixed on the design model)", |c| c.fixed_summary.as_ref())
}

/// One block of ratios to a reference: per curve that has one, the max ratio and where,
/// and the ratio of the band medians per band. A separate block, so the table above keeps
/// its width: name (<= 30) + 9 + 8 + 4 x 9 <= 83 columns.
fn print_ratios(
    out: &mut impl Write,
    r: &SweepResult,
    name_w: usize,
    what: &str,
    summary: impl Fn(&SweepCurve) -> Option<&RatioSummary>,
) -> std::io::Result<()> {
    let rows: Vec<(&SweepCurve, &RatioSummary)> = r.curves.iter().filter_map(|c| summary(c).map(|s| (c, s))).collect();
    if rows.is_empty() {
        return Ok(());
    }
    writeln!(out, "|T| over the {what}: max, where; ratio of band medians")?;
    write!(out, "{:<name_w$} {:>8} {:>7}", "curve", "max", "at [Hz]")?;
    for [lo, hi] in RATIO_BANDS_HZ {
        write!(out, " {:>8}", format!("{lo}-{hi} Hz"))?;
    }
    writeln!(out)?;
    for (c, s) in rows {
        write!(out, "{:<name_w$} {:>8} {:>7.1}", c.name(), ratio(s.max), s.max_hz)?;
        for b in &s.band_ratio {
            write!(out, " {:>8}", ratio(*b))?;
        }
        writeln!(out)?;
    }
    Ok(())
}

/// A ratio in at most 8 columns with 3 significant digits (`-` for a band without points).
fn ratio(x: f64) -> String {
    if !x.is_finite() {
        "-".into()
    } else if x >= 100.0 {
        format!("{x:.0}")
    } else if x >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.3}")
    }
}
