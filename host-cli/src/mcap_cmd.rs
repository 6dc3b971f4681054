//! `havis mcap recover IN OUT`: repair an MCAP log whose writer was killed.
//!
//! # Design
//! A log cut short by SIGKILL or a power loss (a `*.partial.mcap` without footer) is refused
//! by readers that start from the summary (the Python `mcap` package, Foxglove).
//! [`havis_sim::mcap_log::recover_file`] keeps every complete chunk and every complete message
//! of the chunk that was being written, and writes them to `OUT` with a fresh summary and
//! footer, like `mcap recover` of the reference Go tool. `OUT` appears only once complete.
//! A complete input is copied message for message. Exit status: 0 recovered, 2 bad input.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, bail};

/// Arguments of `havis mcap`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    action: Action,
}

#[derive(clap::Subcommand, Debug)]
enum Action {
    /// Rewrite a cut-short or damaged MCAP file as a valid one (every readable message kept,
    /// new summary and footer).
    Recover {
        /// The damaged file.
        input: PathBuf,
        /// The file to write (replaced if it exists; must differ from INPUT).
        output: PathBuf,
    },
}

/// Run `havis mcap`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    match a.action {
        Action::Recover { input, output } => {
            let same = match (input.canonicalize(), output.canonicalize()) {
                (Ok(i), Ok(o)) => i == o,
                _ => false,
            };
            if same {
                bail!("OUTPUT must differ from INPUT ({}): the input is kept as it is", input.display());
            }
            let r =
                havis_sim::mcap_log::recover_file(&input, &output).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
            println!("recovered {} -> {}: {r}", input.display(), output.display());
            if r.messages == 0 {
                eprintln!(
                    "note: no complete message in {}; {} holds its schemas and channels only",
                    input.display(),
                    output.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
