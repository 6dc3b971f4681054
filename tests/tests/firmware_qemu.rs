//! Firmware in QEMU: the `mps2-an386` image must print the same digest as the host.
//!
//! # Design
//! Builds `havis-qemu` for `thumbv7em-none-eabihf` (from `firmware/`, so its
//! `.cargo/config.toml` applies; in a separate target directory so the outer `cargo test`'s
//! build lock is never waited on), runs it under the runner command read from that same
//! config file (one source of truth for the QEMU flags) with a timeout, and compares its
//! `digest:` line with `havis_firmware::digest::run_reference` run here on the host -- the
//! function behind `havis digest`. The scenario (hybrid controller, linear for 1 s) is built
//! in one place, `havis_firmware::digest`. The bench image `havis-qemu-bench` runs every
//! mode's controller in the same rig; each of its `<label> digest:` lines must equal `havis_firmware::digest::run_mode` on the host. The worst
//! step of every mode's run is held to its instruction budget (`m4f_budget`). Skips loudly
//! only when `qemu-system-arm` is absent.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use havis_core::controller::Mode;
use havis_firmware::digest::{bench_label, run_mode, run_reference, DigestLine};
use havis_firmware::timing::NoTicks;

/// Wall-clock limit for the emulated run; it takes about a second here.
const QEMU_TIMEOUT: Duration = Duration::from_secs(120);

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

fn qemu_present() -> bool {
    Command::new("qemu-system-arm")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// The `runner = "..."` of `firmware/.cargo/config.toml`, split into words.
fn runner(root: &Path) -> Vec<String> {
    let cfg =
        std::fs::read_to_string(root.join("firmware/.cargo/config.toml")).expect("read firmware/.cargo/config.toml");
    let line = cfg
        .lines()
        .map(str::trim)
        .find(|l| l.starts_with("runner"))
        .expect("runner line in firmware/.cargo/config.toml");
    let q = line.split('"').nth(1).expect("quoted runner");
    q.split_whitespace().map(String::from).collect()
}

/// Build `bin` for the MCU (see the module doc), run it under the runner, return everything
/// it printed; `None` when `qemu-system-arm` is absent (the test then skips loudly).
fn run_image(bin: &str, test: &str) -> Option<String> {
    if !qemu_present() {
        let msg = format!(
            "SKIPPED firmware_qemu::{test}: qemu-system-arm not found on PATH (apt-get install -y \
             qemu-system-arm); the firmware digest was NOT checked"
        );
        eprintln!("\n*** {msg} ***\n");
        println!("{msg}");
        return None;
    }
    let root = workspace_root();
    let target_dir = root.join("target/qemu-it");
    let status = Command::new(env!("CARGO"))
        .args(["build", "--release", "--bin", bin])
        .current_dir(root.join("firmware"))
        .env("CARGO_TARGET_DIR", &target_dir)
        .status()
        .expect("run cargo build for the QEMU image");
    assert!(status.success(), "building {bin} failed");
    let elf = target_dir.join("thumbv7em-none-eabihf/release").join(bin);

    let r = runner(&root);
    let mut child = Command::new(&r[0])
        .args(&r[1..])
        .arg(&elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start qemu-system-arm");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for qemu") {
            break s;
        }
        if t0.elapsed() > QEMU_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("QEMU did not exit within {QEMU_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut out = String::new();
    let mut err = String::new();
    child.stdout.take().expect("stdout").read_to_string(&mut out).expect("read stdout");
    child.stderr.take().expect("stderr").read_to_string(&mut err).expect("read stderr");
    println!("--- QEMU {bin} stdout ---\n{out}--- QEMU stderr ---\n{err}---");

    assert!(status.success(), "QEMU image {bin} exited with {status:?} (non-zero: a fault, see its output)");
    // QEMU 7.2 sends semihosting output to stderr when no semihosting chardev is given (as in
    // the runner); look in both streams.
    Some(format!("{out}{err}"))
}

#[test]
fn qemu_image_digest_matches_host() {
    let Some(all) = run_image("havis-qemu", "qemu_image_digest_matches_host") else { return };
    let img = all.lines().find(|l| l.starts_with("digest: ")).expect("a digest line from the image");
    let host = DigestLine(run_reference(NoTicks, u32::MAX).digest).to_string();
    assert_eq!(img.trim_end(), host, "firmware in QEMU and host disagree");
    assert!(all.lines().any(|l| l.starts_with("instructions/step: ")), "a timing line");
    assert!(all.lines().any(|l| l.starts_with("takeover 1.5-3 s: ")), "a takeover line");
    assert!(all.lines().any(|l| l.starts_with("budget: ")), "a budget line");
}

/// M4F instruction budget of one control step of each mode (QEMU `-icount shift=5`, SysTick x
/// 5/4), held by the **worst** step: a 2 kHz loop must meet its deadline every period, so a
/// periodic spike counts as much as a slow mean.
/// - 2 500 for the default `hybrid` (its fixed law, the estimator's filters and sums every
///   period, one stage of a window's solve at most in any period) and for every other mode
///   (the loop alone, the linear laws, the fixed law, and a new mode until it says
///   otherwise here): the M4F budget of the
///   default controller (issue 22). The default `hybrid` measured a worst step of about 1 600
///   when the budget became a maximum, so code placement alone cannot trip it, a regression of
///   its arithmetic or a periodic step that piles work into one period can.
/// - 6 000 for the paper's reference step (`hybrid-70x16`, the target the M4F kernels were
///   written for; about 5 050 every adapting step).
/// - 10 000 for `fxlms-64` (64-tap FIR, the normalisation's energies and the update every
///   period; about 4 700 at worst): the budget of every mode, two thirds of the 15 625
///   instructions of the 500 us deadline at 32 ns.
fn m4f_budget(mode: Mode) -> u64 {
    match mode {
        Mode::HybridPaper => 6_000,
        Mode::Fxlms => 10_000,
        _ => 2_500,
    }
}

/// `(mean, max)` of `<label> instructions/step: mean N max M (deadline ...)`: every step of
/// the run, from the first (nothing is left out as start-up: the linear-only second, the
/// switch to the adaptive law and every later step are all periods the loop must meet).
fn whole_run_counts(all: &str, label: &str) -> (u64, u64) {
    let prefix = format!("{label} instructions/step: mean ");
    let line = all.lines().find(|l| l.starts_with(&prefix)).unwrap_or_else(|| panic!("a `{prefix}` line"));
    let words: Vec<&str> = line[prefix.len()..].split_whitespace().collect();
    let count = |w: Option<&&str>, what: &str| -> u64 {
        let w = w.copied().unwrap_or_default();
        w.parse().unwrap_or_else(|e| panic!("`{line}`: {what} `{w}` is not a count: {e}"))
    };
    assert_eq!(words.get(1), Some(&"max"), "`{line}`: `mean N max M`");
    (count(words.first(), "mean"), count(words.get(2), "max"))
}

#[test]
fn qemu_bench_every_step_of_every_mode_within_instruction_budget() {
    let Some(all) = run_image("havis-qemu-bench", "qemu_bench_every_step_of_every_mode_within_instruction_budget")
    else {
        return;
    };
    let mut over = Vec::new();
    for mode in Mode::ALL {
        let (label, budget) = (bench_label(mode), m4f_budget(mode));
        let (mean, max) = whole_run_counts(&all, label);
        println!("{label}: mean {mean} max {max} instructions/step (budget {budget})");
        assert!(mean <= max, "{label}: mean {mean} above max {max}: the bench's line is misread");
        if max > budget {
            over.push(format!("{label}: worst step {max} (mean {mean}) instructions > budget {budget}"));
        }
    }
    assert!(over.is_empty(), "control steps on the M4F over their budget:\n{}", over.join("\n"));
}

/// Every controller of the bench image, by its label there, against the host's
/// `run_mode` (which builds the controller through the mode dispatch, the bench through the
/// concrete type: the same arithmetic either way).
#[test]
fn qemu_bench_digests_match_host_for_every_mode() {
    let Some(all) = run_image("havis-qemu-bench", "qemu_bench_digests_match_host_for_every_mode") else { return };
    for (label, mode) in Mode::ALL.map(|m| (bench_label(m), m)) {
        let prefix = format!("{label} digest: ");
        let img = all.lines().find(|l| l.starts_with(&prefix)).unwrap_or_else(|| panic!("a {prefix} line"));
        let host = DigestLine(run_mode(mode, NoTicks, u32::MAX).digest).to_string();
        assert_eq!(img.trim_end().strip_prefix(&format!("{label} ")), Some(host.as_str()), "{label}: QEMU vs host");
        let timing = format!("{label} instructions/step: ");
        assert!(all.lines().any(|l| l.starts_with(&timing)), "a {timing} line");
        let steps = all.lines().find(|l| l.starts_with(&format!("{label} steps: "))).expect("a steps line");
        assert!(steps.contains("controller_faults: 0 nonfinite: 0"), "{steps}");
    }
    // The reference hybrid of the bench is the digest image's.
    assert!(all.contains(&format!("hybrid-70x16 {}", DigestLine(run_reference(NoTicks, u32::MAX).digest))));
}
