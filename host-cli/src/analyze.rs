//! `havis analyze`: transmissibility, poles and the stability verdict of a gain set.
//!
//! # Design
//! Parses `--gains` and `--freqs`, calls [`havis_sim::analysis_report::analyze`] (the same
//! function the Python bindings call), prints JSON or a table. An unstable loop is never
//! shown silently: the table is headed and followed by a loud line, and the JSON carries
//! `"stable": false`. The exit status is 0 for a successful analysis (stable or not) and
//! 2 for bad input (a gain outside its plant-scaled range, `--fs` outside the digital loop's
//! range, each named with its range) or an analysis that gave no result (an iteration that
//! did not converge, verdicts that disagree, a non-finite value): never a table of NaN.

use std::io::Write;
use std::process::ExitCode;

use anyhow::anyhow;
use havis_core::params::PlantParams;
use havis_sim::analysis_report::{analyze, digital_config, parse_freq_grid, parse_gains, AnalysisReport, LoopKind};

/// Arguments of `havis analyze`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gains as NAME=VALUE,... with names Kp, Kv, Ka, Kj, Kpb, Kvb, Kab (missing ones are 0;
    /// without --gains the loop is uncontrolled).
    #[arg(long)]
    gains: Option<String>,
    /// Frequency grid start:stop:step in Hz, inclusive.
    #[arg(long, default_value = "0.5:50:0.5")]
    freqs: String,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Which loop: `analog` (the paper's eq. 24) or `digital` (filters, delay, ZOH at --fs).
    #[arg(long = "loop", default_value = "analog", value_parser = ["analog", "digital"])]
    loop_kind: String,
    /// Sampling rate of the digital loop, Hz (444.5 to 100000: the reference conditioning's
    /// 200 Hz jerk differentiator must stay below 0.45 fs); default 2000. Only with
    /// `--loop digital` (the analog loop has no rate).
    #[arg(long)]
    fs: Option<f64>,
}

/// `--fs` when not given: the reference rig's sampling rate (`sampling.rate_hz`).
const DEFAULT_FS_HZ: f64 = 2000.0;

/// Run `havis analyze`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let gains = match &a.gains {
        Some(s) => parse_gains(s).map_err(|e| anyhow!("--gains: {e}"))?,
        None => havis_core::controller::gains::Gains::ZERO,
    };
    let grid = parse_freq_grid(&a.freqs).map_err(|e| anyhow!("--freqs {e}"))?;
    let kind = match a.loop_kind.as_str() {
        "digital" => LoopKind::Digital(digital_config(a.fs.unwrap_or(DEFAULT_FS_HZ), "--fs").map_err(|e| anyhow!(e))?),
        _ if a.fs.is_some() => {
            anyhow::bail!("--fs applies to --loop digital only (the analog loop has no sampling rate)")
        }
        _ => LoopKind::Analog,
    };
    let report = analyze(&PlantParams::REFERENCE, &gains, &grid.points(), kind).map_err(|e| anyhow!(e))?;
    let mut out = std::io::stdout().lock();
    if a.json {
        serde_json::to_writer(&mut out, &report)?;
        writeln!(out)?;
    } else {
        print_table(&mut out, &report)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn print_table(out: &mut impl Write, r: &AnalysisReport) -> std::io::Result<()> {
    let unstable_banner = "!!! UNSTABLE: this closed loop has poles in the right half-plane; the |T| below is the \
                           steady state it would never reach !!!";
    writeln!(out, "havis analyze ({} loop, reference plant)", r.loop_kind)?;
    let g: Vec<String> = r.gains.iter().map(|(k, v)| format!("{k}={v}")).collect();
    writeln!(out, "gains: {}", g.join(", "))?;
    if !r.stable {
        writeln!(out, "{unstable_banner}")?;
    }
    writeln!(out, "poles (rad/s):")?;
    for p in &r.poles {
        let mark = if p[0] >= 0.0 { "   <-- right half-plane" } else { "" };
        writeln!(out, "  {:>14.4} {:+14.4}j{mark}", p[0], p[1])?;
    }
    writeln!(out, "{:>10}  {:>12}  {:>9}", "freq [Hz]", "|T|", "|T| [dB]")?;
    for (f, t) in r.freq_hz.iter().zip(&r.transmissibility) {
        writeln!(out, "{f:>10.3}  {t:>12.5}  {:>9.2}", 20.0 * t.log10())?;
    }
    writeln!(out, "peak |T| = {:.4} at {:.3} Hz", r.peak_transmissibility, r.peak_hz)?;
    if r.stable {
        writeln!(out, "verdict: STABLE")?;
    } else {
        writeln!(out, "verdict: UNSTABLE")?;
        writeln!(out, "{unstable_banner}")?;
    }
    Ok(())
}
