//! `havis robustness`: the stepped sine on a population of plants drawn from `[uncertainty]`.
//!
//! # Design
//! The order of `havis sweep`, so that nothing is lost and bad input costs nothing:
//! 1. the scenario (embedded default or `--config FILE`, then `--samples`) is read and
//!    validated completely, and `--out DIR` is created and probed for writing;
//! 2. the controllers are designed on the nominal plant (`Setup::new`: gains tuned as for
//!    `havis sweep`), once;
//! 3. every (plant, mode) runs in parallel ([`havis_sim::robustness::run_plants`]: all cores,
//!    or `--threads N`), with a progress bar on a terminal; Ctrl-C stops after the runs in
//!    progress and keeps every plant that finished;
//! 4. the results are aggregated ([`havis_sim::robustness::aggregate`]) and written as
//!    `robustness.json`, `robustness.csv` and `robustness.png`; one summary line per mode,
//!    and, unless `[sweep] oracle = false`, one of its ratio to the oracle (hybrid-fixed
//!    designed on each drawn plant).
//!    The output rule of every command ([`havis_sim::output::OutputFiles`]): the files are
//!    written as `robustness.partial.*` and renamed only when every plant finished; an
//!    interrupted run leaves its partial files (`"complete": false`, `"interrupted_by"`)
//!    beside an earlier complete run's, which it never overwrites; `--out` is locked while
//!    the run writes it.
//!
//! `--plant INDEX` runs plant INDEX alone (the worst plant of a report, say): the same draw,
//! the same numbers; an INDEX outside the population (`[0, samples)`) is refused. Wall time is printed, never written: the files depend only on the
//! scenario and the plants, not on threads or timing.
//!
//! Exit status: 0 done, 128 + signal when interrupted (files hold the finished plants), 2 bad
//! input.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{anyhow, Context};
use havis_sim::config::Scenario;
use havis_sim::output::{write_json_with_status, OutputFiles, RunStatus};
use havis_sim::robustness::{aggregate_until, run_plants, RobustnessReport, RunOptions};
use havis_sim::setup::Setup;

/// Arguments of `havis robustness`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); without it, the reference scenario and its `[uncertainty]`.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output directory for robustness.json, robustness.csv, robustness.png.
    #[arg(long, default_value = "out", value_name = "DIR")]
    out: PathBuf,
    /// Override `uncertainty.samples`: the number of plants.
    #[arg(long, value_name = "N")]
    samples: Option<u64>,
    /// Worker threads (default: every core).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1024))]
    threads: Option<u32>,
    /// Run plant INDEX of the population alone (e.g. a report's worst plant).
    #[arg(long, value_name = "INDEX", conflicts_with = "samples")]
    plant: Option<u64>,
}

fn scenario(a: &Args) -> anyhow::Result<Scenario> {
    let mut s = match &a.config {
        Some(p) => {
            let text = havis_sim::input::read_text_capped(p, havis_sim::input::MAX_SCENARIO_BYTES)
                .with_context(|| format!("cannot read --config {}", p.display()))?;
            Scenario::from_toml(&text, Some(&p.display().to_string()))
                .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?
        }
        None => Scenario::reference(),
    };
    if let Some(n) = a.samples {
        s.uncertainty.samples = n;
        s.validate().map_err(|e| anyhow!("--samples {n}: {e}"))?;
    }
    Ok(s)
}

/// The files `havis robustness` writes.
const FILES: [&str; 3] = ["robustness.json", "robustness.csv", "robustness.png"];

/// Run `havis robustness`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let scn = scenario(&a)?;
    let u = &scn.uncertainty;
    let indices = match a.plant {
        Some(i) if i >= u.samples => {
            anyhow::bail!(
                "--plant {i}: the population has {} plant(s) (uncertainty.samples), so INDEX must be in [0, {}]",
                u.samples,
                u.samples.saturating_sub(1)
            )
        }
        Some(i) => i..i + 1,
        None => 0..u.samples,
    };
    let files = OutputFiles::prepare(&a.out, &FILES).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let setup = Setup::new(&scn).map_err(|e| anyhow!(e))?;
    let total = (indices.end - indices.start) as usize;
    let mut stdout = std::io::stdout().lock();
    if let Some(t) = &setup.tuned {
        let g: Vec<String> = t.by_name.iter().map(|(k, v)| format!("{k}={v:.6}")).collect();
        writeln!(stdout, "linear gains tuned at {} Hz on the nominal plant: {}", t.target_hz, g.join(", "))?;
    }
    let spread: Vec<String> = u
        .dists()
        .into_iter()
        .filter(|(_, d)| !d.is_point())
        .map(|(name, d)| {
            let (lo, hi) = d.offset_range();
            let unit = match d {
                havis_sim::config::Dist::Uniform { unit: havis_sim::config::Unit::Absolute, .. }
                | havis_sim::config::Dist::Normal { unit: havis_sim::config::Unit::Absolute, .. } => "",
                _ => " %",
            };
            format!("{name} {} [{lo:+}, {hi:+}]{unit}", d.kind())
        })
        .collect();
    writeln!(
        stdout,
        "{} plant(s) from seed {} ({}), {} mode(s) at {} frequencies, {} form",
        total,
        u.seed,
        if spread.is_empty() { "no spread".to_string() } else { spread.join(", ") },
        scn.sweep.modes.len(),
        u.freq_hz.len(),
        scn.sweep.form.as_str()
    )?;

    // SIGINT, SIGTERM and SIGHUP alike (the shared handler): the plants in progress finish.
    let cancel = crate::interrupt::install();
    let bar = crate::progress::bar(total as u64, "{elapsed_precise} [{bar:40}] {pos}/{len} plants ({eta} left)");
    let mut progress = |done: usize, _total: usize| {
        if let Some(b) = &bar {
            b.set_position(done as u64);
        }
    };
    let t0 = Instant::now();
    let threads = a.threads.map(|n| n as usize);
    let outcome = run_plants(&setup, indices.clone(), RunOptions { cancel, progress: &mut progress, threads });
    let wall = t0.elapsed().as_secs_f64();
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let outcome = outcome.map_err(|e| anyhow!(e))?;
    let report = aggregate_until(&setup, &outcome.runs, indices, cancel).map_err(|e| anyhow!(e))?;
    // Complete only if nothing was cut: the plants, and the nominal runs of the report.
    let completed = outcome.completed && !crate::interrupt::requested();
    let status = if completed {
        RunStatus::complete()
    } else {
        RunStatus::interrupted(
            crate::interrupt::signal_name(),
            format!("{} of {} plants", report.plants_done, report.samples),
        )
    };
    write_json_with_status(&files.partial("robustness.json"), &report, &status)
        .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    report.write_csv(&files.partial("robustness.csv")).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let title = format!("havis robustness: |X1/X0| over {} plant(s), nominal controllers", report.plants_done);
    havis_sim::plot::robustness_png(&files.partial("robustness.png"), &report, &title)
        .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let written = files.finish(&status).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    print_summary(&mut stdout, &report)?;
    let threads_used = threads.unwrap_or_else(rayon_threads);
    writeln!(
        stdout,
        "{} of {} plants, {} closed-loop steps in {:.1} s wall on {} thread(s) ({:.2} M steps/s)",
        report.plants_done,
        report.samples,
        outcome.steps,
        wall,
        threads_used,
        outcome.steps as f64 / wall.max(1e-9) / 1e6
    )?;
    let names: Vec<String> = written.iter().map(|f| f.display().to_string()).collect();
    writeln!(stdout, "files: {}", names.join(", "))?;
    if !completed {
        writeln!(
            stdout,
            "INTERRUPTED after {} of {} plants; the files hold the finished plants",
            report.plants_done, report.samples
        )?;
        return Ok(crate::interrupt::exit_code());
    }
    Ok(ExitCode::SUCCESS)
}

/// The size of rayon's global pool: `RAYON_NUM_THREADS` if set, else every core.
fn rayon_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn print_summary(out: &mut impl Write, r: &RobustnessReport) -> std::io::Result<()> {
    let [lo, hi] = r.spec_band_hz;
    if let Some(o) = &r.oracle {
        let excluded = if o.excluded.is_empty() { String::new() } else { format!(", {} excluded", o.excluded.len()) };
        writeln!(
            out,
            "oracle: {} on every plant, counted on {} of {}{excluded}; x oracle = |T| / |T_oracle|",
            o.mode, o.counted, r.plants_done
        )?;
    }
    for m in &r.modes {
        match &m.max_t_quantiles {
            Some(q) => write!(
                out,
                "{:<13} max |T| over {lo}-{hi} Hz: median {:.4}, 95 % {:.4}, worst {:.4} (nominal {:.4}); \
                 |T| <= {} on {:.1} % ({} of {})",
                m.mode,
                q.p50,
                q.p95,
                q.max,
                m.nominal_max_t,
                r.spec_max_t,
                100.0 * m.pass_fraction,
                m.passed,
                r.plants_done
            )?,
            None => write!(out, "{:<13} no plant counted", m.mode)?,
        }
        let unstable = m.excluded.iter().filter(|e| e.reason == "unstable").count();
        if m.excluded.is_empty() {
            writeln!(out)?;
        } else {
            writeln!(
                out,
                "; {} excluded ({} UNSTABLE, {} other): not in the bands",
                m.excluded.len(),
                unstable,
                m.excluded.len() - unstable
            )?;
        }
        if let Some(o) = &m.oracle_ratio {
            match &o.quantiles {
                Some(q) => write!(
                    out,
                    "{:<13} x oracle (max over f): median {:.3}, 5-95 % {:.3}-{:.3}, nominal {:.3}",
                    "", q.p50, q.p5, q.p95, o.nominal_max_ratio
                )?,
                None => write!(out, "{:<13} x oracle: no plant counted", "")?,
            }
            match &o.worst {
                Some(w) => writeln!(out, "; worst {:.3} at {} Hz, plant #{}", w.max_ratio, w.at_hz, w.index)?,
                None => writeln!(out)?,
            }
        }
        if let Some(w) = &m.worst {
            writeln!(
                out,
                "{:<13} worst plant #{} (|T| {:.4} at {} Hz): M {:.2} kg, K {:.0} N/m, C0 {:.1} N s/m, KE {:.3} N/A, \
                 R {:.3} ohm, L {:.2} mH (re-run: --plant {})",
                "",
                w.index,
                w.max_t,
                w.at_hz,
                w.params.plant.mass_kg,
                w.params.stiffness_n_per_m,
                w.params.plant.damping_n_s_per_m,
                w.params.plant.force_constant_n_per_a,
                w.params.plant.resistance_ohm,
                w.params.plant.inductance_h * 1e3,
                w.index
            )?;
        }
    }
    Ok(())
}
