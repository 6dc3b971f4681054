//! `havis identify`: plan the identification experiment, run it in simulation, or estimate a
//! model from a record.
//!
//! # Design
//! Three actions on the scenario (embedded default or `--config`):
//! - `--plan`: the coil multisine and its predicted FRF variance
//!   ([`havis_sim::identify::plan::plan`]), printed and written to `identify-plan.json` and
//!   `identify-excitation.csv` (one period of the table);
//! - `--simulate`: the planned run on the scenario's plant (`--mode` the stabilising law,
//!   `uncontrolled` for open loop; `--plant drifted` for the drifted plant), written to
//!   `identify-record.csv` (columns `t_s, coil_v, base_accel_mps2, payload_accel_mps2,
//!   coil_a, excitation_v`) and `identify-record.mcap` (the same samples on `/identify`),
//!   then identified like a record unless `--no-fit`;
//! - `--record FILE`: a CSV record (`--columns role=name,...` renames columns), a WAV record
//!   (`--channels role=index,...` maps channels to roles, `--wav-full-scale` gives the
//!   physical value at digital full scale, one for all or `role=X,...`), or an MCAP log
//!   written by havis (the `/identify` topic of `--simulate`, or `/controller` and `/plant` of
//!   `havis simulate` and `havis live`); see [`havis_sim::identify::formats`]. `--skip S`
//!   drops its first seconds (the settling period of `havis live --identify`).
//!
//! The estimate ([`havis_sim::identify::identify`]) needs the parameters a record does not
//! determine (`--known mass_kg=72,resistance_ohm=3`; with `coil_a` in the record only the
//! mass). It writes `identify.toml` (a `[plant]` every command accepts), `identify.json` and
//! `identify.png` into `--out`, all three or none. Exit status: 0 done, 2 bad input.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{anyhow, bail, Context};
use havis_sim::config::{Mode, PlantVariant, Scenario};
use havis_sim::identify::formats::{read_record, write_mcap, RecordKind, RecordSpec};
use havis_sim::identify::plan::{plan, run, to_csv, PlanOptions};
use havis_sim::identify::{identify, write_outputs, Channels, Identification, IdentifyOptions, Known, VoltageTiming};
use havis_sim::setup::Setup;

/// Arguments of `havis identify`.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("action").required(true).args(["plan", "simulate", "record"])))]
pub struct Args {
    /// Scenario file (TOML); without it, the reference.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print and write the planned excitation and its predicted FRF variance.
    #[arg(long)]
    plan: bool,
    /// Run the planned experiment on the scenario's plant and identify its record.
    #[arg(long)]
    simulate: bool,
    /// Identify a record: CSV, WAV (`.wav`) or an MCAP log written by havis (`.mcap`).
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// WAV record: the channel (0-based) of each role, `role=index,...` (default
    /// coil_v=0,base_accel_mps2=1,payload_accel_mps2=2; coil_a and excitation_v optional).
    #[arg(long, value_name = "MAP")]
    channels: Option<String>,
    /// WAV record: the physical value at digital full scale (V, m/s^2, A), one `X` for every
    /// channel or `role=X,...` per channel (required for WAV, as in `havis evaluate`).
    #[arg(long, value_name = "X|MAP")]
    wav_full_scale: Option<String>,
    /// Rename record columns: `role=name,...` (roles t_s, coil_v, base_accel_mps2,
    /// payload_accel_mps2, coil_a, excitation_v).
    #[arg(long, value_name = "MAP")]
    columns: Option<String>,
    /// Parameters the record does not determine: `mass_kg=72,resistance_ohm=3` (or
    /// force_constant_n_per_a, inductance_h); with the coil current recorded, the mass alone.
    #[arg(long, value_name = "LIST", conflicts_with_all = ["plan", "no_fit"])]
    known: Option<String>,
    /// Band, Hz: `LO,HI` (default 1,200).
    #[arg(long, value_name = "LO,HI")]
    band: Option<String>,
    /// What the record's coil_v is: `command` (havis records: applied one sample later,
    /// held; the default), `held` (applied over the sample period), `sampled` (measured
    /// continuously).
    #[arg(long, conflicts_with_all = ["plan", "no_fit"])]
    voltage: Option<String>,
    /// Fit the coil path alone (the base motion counted as noise).
    #[arg(long, conflicts_with_all = ["plan", "no_fit"])]
    coil_only: bool,
    /// Mechanical poles of the rational fit beside the physical one (2 for the 1-DOF model,
    /// 2 more per mode, at most 8; the coil path has one pole more, the coil's); default: the
    /// smallest order that explains every octave.
    #[arg(long, value_name = "N", conflicts_with_all = ["plan", "no_fit"])]
    rational_order: Option<usize>,
    /// Fit the coil's counter-EMF (`L i' + R i = v - KE y'`) too, and say whether the record
    /// shows it; it fixes one of the two scales, so one known parameter suffices (none with
    /// the coil current).
    #[arg(long, conflicts_with_all = ["plan", "no_fit"])]
    counter_emf: bool,
    /// Welch segment length (the multisine's period), samples; default from the band.
    #[arg(long, value_name = "N", conflicts_with_all = ["plan", "no_fit"])]
    segment: Option<usize>,
    /// `--simulate`: the stabilising law under the excitation (default uncontrolled).
    #[arg(long)]
    mode: Option<String>,
    /// `--simulate`: `nominal` (default) or `drifted` plant.
    #[arg(long)]
    plant: Option<String>,
    /// `--simulate`: record length, s (default: the plan's).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// `--simulate`: write the record only.
    #[arg(long)]
    no_fit: bool,
    /// `--simulate`: drop the coil current from the record (voltage and accelerations only).
    #[arg(long)]
    no_current: bool,
    /// `--record`: drop the record's first S seconds (the settling of a run recorded from
    /// its start, such as `havis live --identify`'s one period).
    #[arg(long, value_name = "S")]
    skip: Option<f64>,
    /// Output directory.
    #[arg(long, default_value = "out", value_name = "DIR")]
    out: PathBuf,
}

fn band(a: &Args) -> anyhow::Result<(f64, f64)> {
    match &a.band {
        None => Ok(PlanOptions::default().band_hz),
        Some(s) => {
            let v: Vec<f64> = s
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| anyhow!("--band {s}: expected LO,HI in Hz"))?;
            match v[..] {
                [lo, hi] => Ok((lo, hi)),
                _ => bail!("--band {s}: expected LO,HI in Hz"),
            }
        }
    }
}

/// Run `havis identify`.
pub fn run_cmd(a: Args) -> anyhow::Result<ExitCode> {
    let s = match &a.config {
        Some(p) => Scenario::from_file(p).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?,
        None => Scenario::reference(),
    };
    let band = band(&a)?;
    // The options of one action, checked here: clap's `requires` does not fire for these
    // (measured: `--mode` without `--simulate`, `--columns` without `--record` accepted).
    let only_simulate = [
        ("--mode", a.mode.is_some()),
        ("--plant", a.plant.is_some()),
        ("--duration", a.duration.is_some()),
        ("--no-fit", a.no_fit),
        ("--no-current", a.no_current),
    ];
    if let Some((name, _)) = only_simulate.iter().find(|(_, given)| *given && !a.simulate) {
        bail!("{name} applies to --simulate only: without it the option would be ignored");
    }
    let kind = a.record.as_deref().map(RecordKind::of);
    if a.columns.is_some() && kind != Some(RecordKind::Csv) {
        bail!("--columns applies to a CSV --record only (WAV maps channels with --channels; MCAP names its fields)");
    }
    if a.skip.is_some() && a.record.is_none() {
        bail!("--skip applies to --record only (--simulate drops its settling period itself)");
    }
    for (name, given) in [("--channels", a.channels.is_some()), ("--wav-full-scale", a.wav_full_scale.is_some())] {
        if given && kind != Some(RecordKind::Wav) {
            bail!("{name} applies to a WAV --record only (a .wav file); it would be ignored here");
        }
    }
    // Defaults here rather than in clap, so that `requires`/`conflicts_with` see only what
    // was given.
    let voltage = a.voltage.as_deref().unwrap_or("command");
    let timing = VoltageTiming::from_name(voltage)
        .ok_or_else(|| anyhow!("--voltage {voltage}: expected command, held or sampled"))?;
    let known = Known::parse(a.known.as_deref().unwrap_or("")).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let opts = IdentifyOptions {
        band_hz: band,
        segment_len: a.segment,
        timing,
        base_input: !a.coil_only,
        known,
        rational_order: a.rational_order,
        counter_emf: a.counter_emf,
        ..Default::default()
    };
    let mut out = std::io::stdout().lock();
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let setup = Setup::new(&s).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let popts = PlanOptions { band_hz: band, ..Default::default() };
    if a.plan || a.simulate {
        let p = plan(&s.plant.params(), &setup.sensors, setup.fs_hz, &popts)
            .map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
        writeln!(
            out,
            "excitation: Schroeder multisine, {} lines {:.4}-{:.4} Hz (every {} bins of {} samples = {:.3} s), \
             {:.4} V each, peak {:.2} V, rms {:.3} V, crest {:.2}; payload stroke <= {:.3} mm",
            p.lines,
            p.band_hz.0,
            p.band_hz.1,
            havis_sim::identify::plan::LINE_STEP,
            p.segment_len,
            p.segment_len as f64 / p.rate_hz,
            p.line_amplitude_v,
            p.peak_v,
            p.rms_v,
            p.crest_factor,
            p.stroke_bound_m * 1e3
        )?;
        writeln!(
            out,
            "record: {:.1} s ({} averages); predicted relative std of the coil path per line, worst of each octave:",
            p.duration_s, p.averages
        )?;
        for (lo, hi, r) in &p.predicted_rel_std {
            writeln!(out, "  {lo:>8.3}-{hi:>8.3} Hz  {:.2e}", r)?;
        }
        writeln!(
            out,
            "target {:.0e} per line: {}",
            popts.target_rel_std,
            if p.meets_target { "met" } else { "NOT met within the longest run" }
        )?;
        if a.plan {
            let json = serde_json::to_string_pretty(&p)?;
            std::fs::write(a.out.join("identify-plan.json"), json)?;
            let mut csv = String::from("t_s,excitation_v\n");
            for (i, v) in p.table.iter().enumerate() {
                csv.push_str(&format!("{},{}\n", i as f64 / p.rate_hz, v));
            }
            std::fs::write(a.out.join("identify-excitation.csv"), csv)?;
            writeln!(
                out,
                "wrote {}, {}",
                a.out.join("identify-plan.json").display(),
                a.out.join("identify-excitation.csv").display()
            )?;
            return Ok(ExitCode::SUCCESS);
        }
        let (mode_name, plant_name) =
            (a.mode.as_deref().unwrap_or("uncontrolled"), a.plant.as_deref().unwrap_or("nominal"));
        let mode = Mode::from_name(mode_name).ok_or_else(|| anyhow!("--mode {mode_name}: unknown"))?;
        let variant = match plant_name {
            "nominal" => PlantVariant::Nominal,
            "drifted" => PlantVariant::Drifted,
            o => bail!("--plant {o}: expected nominal or drifted"),
        };
        let t0 = Instant::now();
        let mut ch = run(&setup, &p, mode, variant, a.duration).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
        if a.no_current {
            ch.coil_a = None;
        }
        let path = a.out.join("identify-record.csv");
        let tmp = a.out.join("identify-record.partial.csv");
        std::fs::write(&tmp, to_csv(&ch))?;
        std::fs::rename(&tmp, &path)?;
        let mcap = a.out.join("identify-record.mcap");
        let scn_toml = toml::to_string(&s).context("scenario to TOML")?;
        write_mcap(&mcap, &ch, &scn_toml).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
        writeln!(
            out,
            "simulated {:.1} s ({} plant, {mode}) in {:.1} s: {}, {}",
            ch.duration_s(),
            plant_name,
            t0.elapsed().as_secs_f64(),
            path.display(),
            mcap.display()
        )?;
        if a.no_fit {
            return Ok(ExitCode::SUCCESS);
        }
        return fit_and_write(&mut out, &ch, &path.display().to_string(), &opts, &s, &a);
    }
    // The `action` group makes one of --plan, --simulate, --record required.
    let Some(rec) = &a.record else { bail!("one of --plan, --simulate, --record is required") };
    let t0 = Instant::now();
    let chain = |e: havis_sim::identify::IdentifyError| anyhow!(havis_sim::error::chain(&e));
    let spec = RecordSpec {
        columns: a.columns.clone(),
        channels: a.channels.clone(),
        wav_full_scale: a.wav_full_scale.clone(),
    };
    let ch = read_record(rec, &spec).map_err(chain)?;
    let ch = match a.skip {
        Some(s) => ch.skip(s, &rec.display().to_string()).map_err(chain)?,
        None => ch,
    };
    writeln!(
        out,
        "read {} ({} samples at {} Hz) in {:.2} s",
        rec.display(),
        ch.len(),
        ch.rate_hz,
        t0.elapsed().as_secs_f64()
    )?;
    fit_and_write(&mut out, &ch, &rec.display().to_string(), &opts, &s, &a)
}

fn fit_and_write(
    out: &mut impl Write,
    ch: &Channels,
    source: &str,
    opts: &IdentifyOptions,
    s: &Scenario,
    a: &Args,
) -> anyhow::Result<ExitCode> {
    let t0 = Instant::now();
    let id = identify(ch, source, opts, &s.plant.params()).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    let fit_s = t0.elapsed().as_secs_f64();
    print_identification(out, &id)?;
    let files = write_outputs(&a.out, &id).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    writeln!(
        out,
        "identified in {fit_s:.2} s; wrote {}",
        files.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )?;
    Ok(ExitCode::SUCCESS)
}

fn print_identification(out: &mut impl Write, id: &Identification) -> anyhow::Result<()> {
    let f = &id.frfs;
    writeln!(
        out,
        "{}: {:.1} s at {} Hz, {} averages of {} samples ({:.4} Hz bins){}; band {}-{} Hz",
        id.source,
        id.duration_s,
        id.rate_hz,
        f.averages,
        f.segment_len,
        f.resolution_hz,
        if f.instrumental { ", excitation as instrument" } else { "" },
        id.options.band_hz.0,
        id.options.band_hz.1
    )?;
    writeln!(out, "{}", id.fit.determines)?;
    writeln!(out, "{:<24} {:>13} {:>27}  source", "parameter", "value", "95 % interval")?;
    for p in &id.fit.params {
        writeln!(out, "{:<24} {:>13.6e} [{:>12.6e}, {:>12.6e}]  {}", p.name, p.value, p.ci95.0, p.ci95.1, p.source)?;
    }
    if let Some(c) = &id.fit.counter_emf {
        writeln!(
            out,
            "counter-EMF: the record shows it (delta chi2 {:.2} against the fit without it, 95 % point {:.2}); \
             the [plant] damping is C0 plus its KE^2/R",
            c.delta_chi2,
            havis_sim::identify::fit::COUNTER_EMF_CHI2
        )?;
    }
    writeln!(
        out,
        "fit: chi2/dof {:.3} ({} dof), {} evaluations; coil path on {} ({} bins)",
        id.fit.residual_variance,
        id.fit.dof,
        id.fit.evaluations,
        if id.fit.periodic { "the multisine's lines" } else { "every third bin (random excitation)" },
        id.fit.coil_bins.len()
    )?;
    writeln!(out, "{:<8} {:>17} {:>12} {:>10} {:>10}", "path", "band (Hz)", "error", "chi2/dof", "coherence")?;
    for b in &id.fit.bands {
        writeln!(
            out,
            "{:<8} {:>8.2}-{:>8.2} {:>11.3e} {:>10.2} {:>10.4}{}",
            b.path,
            b.band_hz.0,
            b.band_hz.1,
            b.error,
            b.chi2_per_dof,
            b.coherence,
            if b.misfit { "  MISFIT" } else { "" }
        )?;
    }
    for r in &id.rational {
        writeln!(
            out,
            "rational fit, {} path: {} mechanical poles (numerator/denominator degrees {}/{} in s), chi2/dof {:.3}{} ({})",
            r.path,
            r.order,
            r.num_degree,
            r.den_degree,
            r.chi2_per_dof,
            if r.explained { "" } else { ", NOT every octave explained" },
            r.rule
        )?;
        writeln!(
            out,
            "  G(s) = sum num[j] x^j / sum den[j] x^j, x = s / {:.6e} rad/s; num [{}]; den [{}]",
            r.omega_scale_rad_s,
            r.num.iter().map(|v| format!("{v:.6e}")).collect::<Vec<_>>().join(", "),
            r.den.iter().map(|v| format!("{v:.6e}")).collect::<Vec<_>>().join(", ")
        )?;
        for p in &r.poles {
            writeln!(
                out,
                "  pole {:>10.4} Hz +/- {:.2e}, damping {:>8.4} +/- {:.2e} (95 %)",
                p.frequency_hz,
                1.96 * p.frequency_std_hz.unwrap_or(f64::NAN),
                p.damping,
                1.96 * p.damping_std.unwrap_or(f64::NAN)
            )?;
        }
        let chi: Vec<String> =
            r.bands.iter().map(|b| format!("{:.1}-{:.1} Hz {:.2}", b.band_hz.0, b.band_hz.1, b.chi2_per_dof)).collect();
        writeln!(out, "  chi2/dof per octave: {}", chi.join(", "))?;
    }
    for w in &id.warnings {
        writeln!(out, "warning: {w}")?;
    }
    Ok(())
}
