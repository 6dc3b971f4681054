//! `havis config`: print the reference scenario, or check a scenario file.
//!
//! # Design
//! `--print-default` writes the embedded TOML (every key, its default and its reason) to
//! stdout, the starting point of any scenario: `havis config --print-default > my.toml`.
//! `--check FILE` runs the same parse and validation as `havis sweep` and prints the first
//! error as `file:line:column: key: message`; a record excitation's file is read and checked
//! as `havis evaluate` checks it. Exit status: 0 valid, 1 invalid (the answer to
//! the question asked), 2 for usage errors (from `main`).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use havis_sim::config::{Scenario, DEFAULT_TOML};

/// Arguments of `havis config`.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("action").required(true).args(["print_default", "check"])))]
pub struct Args {
    /// Print the reference scenario (docs/reference-experiment.md) as commented TOML.
    #[arg(long)]
    print_default: bool,
    /// Validate a scenario file and print the first error, if any.
    #[arg(long, value_name = "FILE")]
    check: Option<PathBuf>,
}

/// Run `havis config`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let mut out = std::io::stdout().lock();
    if a.print_default {
        out.write_all(DEFAULT_TOML.as_bytes())?;
        return Ok(ExitCode::SUCCESS);
    }
    let Some(path) = a.check else { return Ok(ExitCode::from(2)) };
    match Scenario::from_file(&path) {
        Ok(s) => {
            // The run's own derivations (gain tuning, discretisation, the loops' designs):
            // what `havis sweep` would refuse at its start, refused here too.
            if let Err(e) = havis_sim::setup::Setup::new(&s) {
                eprintln!("{}: {}", path.display(), havis_sim::error::chain(&e));
                return Ok(ExitCode::from(1));
            }
            // A record excitation: the file checked as `evaluate` and `simulate` check it
            // (regular file, every line, rate, range), streamed.
            if let Err(e) = crate::evaluate_cmd::load_record(&s) {
                eprintln!("{}: excitation.file: {}", path.display(), havis_sim::error::chain(&*e));
                return Ok(ExitCode::from(1));
            }
            let sw = &s.sweep;
            writeln!(
                out,
                "{}: ok ({} points {}..{} Hz x {} modes x {} plants, fs {} Hz)",
                path.display(),
                sw.point_count(),
                sw.start_hz,
                sw.stop_hz,
                sw.modes.len(),
                sw.plants.len(),
                s.sampling.rate_hz
            )?;
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("{e}");
            Ok(ExitCode::from(1))
        }
    }
}
