//! Cross-crate integration tests live in `tests/tests/`; what several of them share is here.

use std::sync::atomic::AtomicBool;

use havis_sim::mcap_log::LogWriter;
use havis_sim::output::SweepResult;
use havis_sim::setup::Setup;
use havis_sim::sweep::{run_sweep, SweepOptions};

/// `setup`'s sweep run to its end (no stop, no log, no progress), asserted complete: every
/// point of every curve measured.
pub fn complete_sweep(setup: &Setup) -> SweepResult {
    let cancel = AtomicBool::new(false);
    let mut progress = |_: usize, _: usize| {};
    let o = run_sweep(
        setup,
        SweepOptions { cancel: &cancel, progress: &mut progress },
        None::<&mut LogWriter<std::fs::File>>,
    )
    .unwrap();
    assert!(o.completed && o.points_done == o.points_total, "{} of {} points", o.points_done, o.points_total);
    o.result
}
