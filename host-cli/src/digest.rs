//! `havis digest`: the bit-exactness check of the firmware's sampling loop.
//!
//! # Design
//! Runs the reference digest scenario through the SAME code the QEMU image runs,
//! [`havis_firmware::digest::run_reference`] (firmware sampling loop + software-in-the-loop
//! HAL), without a tick source, and prints exactly one line, `digest: <16 hex digits>`. The
//! QEMU image prints the same line; `tests/tests/firmware_qemu.rs` compares them. The digest's
//! definition is in `havis_firmware::digest`.

use std::process::ExitCode;

use havis_firmware::digest::{run_reference, DigestLine};
use havis_firmware::timing::NoTicks;

/// Arguments of `havis digest` (none: the scenario is fixed).
#[derive(clap::Args)]
pub struct Args {}

/// Run `havis digest`.
pub fn run(_a: Args) -> anyhow::Result<ExitCode> {
    let r = run_reference(NoTicks, u32::MAX);
    println!("{}", DigestLine(r.digest));
    Ok(ExitCode::SUCCESS)
}
