//! `havis`: the command-line front end of the havis isolator tools.
//!
//! # Design
//! One subcommand per module; each module owns its argument struct and its `run`. The
//! maths lives in `havis-core` and `havis-sim`; this crate only parses, prints and writes.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod analyze;
mod config_cmd;
mod digest;
mod evaluate_cmd;
mod family_cmd;
mod identify_cmd;
mod interrupt;
mod live_cmd;
mod mcap_cmd;
mod names;
mod progress;
mod robustness_cmd;
mod simulate_cmd;
mod sweep_cmd;

#[derive(Parser)]
#[command(name = "havis", version, about = "Hybrid active vibration isolation: analysis, simulation, sweeps")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per process: the larger argument structs stay inline.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Closed-loop transmissibility, poles and stability verdict of a gain set.
    Analyze(analyze::Args),
    /// Print the reference scenario, or validate a scenario file.
    Config(config_cmd::Args),
    /// Run the reference sweep (or a scenario's): table, plot, CSV/JSON and an MCAP log.
    Sweep(sweep_cmd::Args),
    /// Every mode on every plant under broadband base motion (VC-A floor by default): H1,
    /// 1/3-octave payload velocity and VC class, plot, CSV/JSON.
    Evaluate(evaluate_cmd::Args),
    /// Every mode on a drawn family of floors (slopes, levels, tones, VC, NLNM/NHNM shapes,
    /// records) and plants, against the oracle, the fixed law and the feedforward.
    Family(family_cmd::Args),
    /// Monte Carlo over plant uncertainty (`[uncertainty]`): |T| bands, max |T|, spec pass
    /// fraction, worst and unstable plants; JSON, CSV, plot.
    Robustness(robustness_cmd::Args),
    /// One closed-loop time trace: plot of V_L, V_N, V (paper Figs. 11/12) and an MCAP log.
    Simulate(simulate_cmd::Args),
    /// From a record to a model: plan the excitation, simulate it, or fit a record's FRFs
    /// (parameters with 95 % intervals, `[plant]` TOML, plot).
    Identify(identify_cmd::Args),
    /// Digest of the firmware sampling loop on the reference SIL scenario (one line).
    Digest(digest::Args),
    /// Live loop over iceoryx2: plant, controller and monitor as separate processes.
    Live(live_cmd::Args),
    /// MCAP log tools: `recover` a log cut short by a crash.
    Mcap(mcap_cmd::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Analyze(a) => analyze::run(a),
        Command::Config(a) => config_cmd::run(a),
        Command::Digest(a) => digest::run(a),
        Command::Evaluate(a) => evaluate_cmd::run(a),
        Command::Family(a) => family_cmd::run(a),
        Command::Identify(a) => identify_cmd::run_cmd(a),
        Command::Live(a) => live_cmd::run(a),
        Command::Mcap(a) => mcap_cmd::run(a),
        Command::Robustness(a) => robustness_cmd::run(a),
        Command::Sweep(a) => sweep_cmd::run(a),
        Command::Simulate(a) => simulate_cmd::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS, // `havis ... | head`
        Err(e) => {
            // Each cause once (`chain`), not anyhow's `{:#}`, which repeats a cause an error
            // shows in its own text and also hands out as its source.
            eprintln!("error: {}", havis_sim::error::chain(&*e));
            ExitCode::from(2)
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe))
}
