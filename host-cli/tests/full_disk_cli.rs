//! A full disk, through the binary: every writing command on an output directory that is a
//! small tmpfs (issue 25, "a full disk reads 'attempted another write after a write method
//! failed'"). The unit tests write single files to `/dev/full`; this runs the commands as a
//! user does, so the whole path (log, results, plot, rename, lock) meets `ENOSPC`.
//!
//! Asserted, for each command with and without its log, on sizes drawn here (4-64 KiB, so the
//! disk fills in the log, the results or the plot): a failing exit (not 0), the OS's "No space left on device"
//! in the message once, no final-named result file, and the directory's lock released (a
//! second run on it is not refused as a concurrent one). Mounting a tmpfs needs root (the CI
//! machine's case); elsewhere the test says so and checks nothing.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_havis");

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A tmpfs of `kib` KiB mounted at a fresh directory, unmounted on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(name: &str, kib: u32) -> Option<Self> {
        let d = std::env::temp_dir().join(format!("havis-full-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs"])
            .arg(&d)
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            Some(Self(d))
        } else {
            let _ = std::fs::remove_dir(&d);
            None
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).output();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `Command` built in place.
trait Tap {
    fn tap(self, f: impl Fn(&mut Self)) -> Self;
}

impl Tap for Command {
    fn tap(mut self, f: impl Fn(&mut Self)) -> Self {
        f(&mut self);
        self
    }
}

/// A small scenario: a short sweep and a short evaluation, logs on.
fn scenario(dir: &Path) -> PathBuf {
    let p = dir.join("s.toml");
    std::fs::write(
        &p,
        "[sweep]\nstart_hz = 5.0\nstop_hz = 8.0\nstep_hz = 1.0\nwindow_s = 2.0\nsettle_s = 1.0\n\
         modes = [\"linear\", \"feedforward\"]\nplants = [\"nominal\"]\noracle = false\n\
         [evaluate]\nsettle_s = 1.0\nduration_s = 12.5\nmodes = [\"linear\"]\nplants = [\"nominal\"]\n",
    )
    .unwrap();
    p
}

#[test]
fn a_full_disk_fails_the_run_with_the_os_message_and_leaves_no_final_file() {
    let cfg_dir = std::env::temp_dir().join(format!("havis-full-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&cfg_dir).unwrap();
    let cfg = scenario(&cfg_dir);
    let mut x = 0x2545_f491_4f6c_dd1du64;
    let mut checked = 0;
    for (cmd, finals) in [
        ("sweep", &["sweep.csv", "sweep.json", "sweep.png", "sweep.mcap"][..]),
        ("evaluate", &["evaluate.csv", "evaluate.json", "evaluate.png", "evaluate.mcap"][..]),
    ] {
        for no_log in [false, true] {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let kib = 4 + (x % 61) as u32;
            let Some(fs) = Tmpfs::mount(cmd, kib) else {
                println!("skipped: mounting a tmpfs needs root");
                std::fs::remove_dir_all(&cfg_dir).ok();
                return;
            };
            let out = fs.0.join("out");
            let args = |c: &mut Command| {
                c.arg(cmd).arg("--config").arg(&cfg).arg("--out").arg(&out);
                if no_log {
                    c.arg("--no-log");
                }
            };
            let run = Command::new(BIN).tap(args).output().unwrap();
            let err = text(&run.stderr);
            println!(
                "{cmd} (no log: {no_log}) on {kib} KiB: {:?}: {}",
                run.status.code(),
                err.lines().last().unwrap_or("")
            );
            assert!(!run.status.success(), "{cmd} on a full {kib} KiB disk exited 0: {err}");
            assert_eq!(err.matches("No space left on device").count(), 1, "{cmd}, {kib} KiB: {err}");
            assert!(!err.contains("attempted another write"), "{cmd}, {kib} KiB: {err}");
            for f in finals {
                assert!(!out.join(f).exists(), "{cmd}, {kib} KiB: a final-named {f} from a failed run");
            }
            // The lock went with the run: a second run is refused for the disk, not for a
            // concurrent owner.
            let again = Command::new(BIN).tap(args).output().unwrap();
            assert!(!text(&again.stderr).contains("another run"), "{cmd}: {}", text(&again.stderr));
            checked += 1;
        }
    }
    assert_eq!(checked, 4);
    std::fs::remove_dir_all(&cfg_dir).ok();
}
