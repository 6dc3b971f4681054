//! `havis analyze` (being written).
use std::process::ExitCode;

/// Arguments of `havis analyze`.
#[derive(clap::Args)]
pub struct Args {}

/// Run `havis analyze`.
pub fn run(_a: Args) -> anyhow::Result<ExitCode> {
    Ok(ExitCode::SUCCESS)
}
