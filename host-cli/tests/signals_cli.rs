//! Signals, interrupted and killed runs, stale files and the live loop's process handling,
//! through the real binary. Every child is bounded in time (killed and reaped at the end of
//! its test, or when it overruns); assertions are about what the files and exit statuses say,
//! never about how long something took.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use havis_sim::mcap_log::{read_log_file, TOPIC_CONTROLLER, TOPIC_PLANT, TOPIC_SWEEP};

const BIN: &str = env!("CARGO_BIN_EXE_havis");

fn havis() -> Command {
    Command::new(BIN)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("havis-signals-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A child killed and reaped when dropped (a failing test leaves no process behind).
struct Proc(Option<Child>);

impl Proc {
    fn start(cmd: &mut Command) -> Self {
        Self(Some(cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()))
    }
    fn child(&mut self) -> &mut Child {
        self.0.as_mut().unwrap()
    }
    fn pid(&self) -> u32 {
        self.0.as_ref().unwrap().id()
    }
    fn signal(&self, sig: &str) {
        assert!(Command::new("kill").args([&format!("-{sig}"), &self.pid().to_string()]).status().unwrap().success());
    }
    /// Send `sig` if the process may still be there (no check: it may have exited already).
    fn signal_again(&self, sig: &str) {
        let _ = Command::new("kill").args([&format!("-{sig}"), &self.pid().to_string()]).stderr(Stdio::null()).status();
    }
    fn running(&mut self) -> bool {
        self.child().try_wait().unwrap().is_none()
    }
    /// Wait for exit within `limit` (killed after it): the output.
    fn finish(mut self, limit: Duration) -> Output {
        let t = Instant::now();
        while self.running() && t.elapsed() < limit {
            std::thread::sleep(Duration::from_millis(20));
        }
        let overran = self.running();
        let mut ch = self.0.take().unwrap();
        let _ = ch.kill();
        let out = ch.wait_with_output().unwrap();
        assert!(!overran, "still running after {limit:?}; stderr:\n{}", String::from_utf8_lossy(&out.stderr));
        out
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(ch) = self.0.as_mut() {
            let _ = ch.kill();
            let _ = ch.wait();
        }
    }
}

/// Wait (bounded) until `path` exists with at least `bytes` bytes.
fn wait_for_file(p: &mut Proc, path: &Path, bytes: u64, limit: Duration) {
    let t = Instant::now();
    while path.metadata().map_or(0, |m| m.len()) < bytes {
        assert!(p.running(), "{} never reached {bytes} bytes: the process ended first", path.display());
        assert!(t.elapsed() < limit, "{} never reached {bytes} bytes within {limit:?}", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn sigterm_during_a_sweep_leaves_a_readable_log_and_files_marked_incomplete() {
    let d = tmp("sweep-term");
    let out = d.join("out");
    std::fs::create_dir_all(&out).unwrap();
    // An earlier run's files: its final-named ones stay as they were (an interrupted run
    // never replaces a complete one), its partial ones go.
    for f in ["sweep.csv", "sweep.json", "sweep.png", "sweep.mcap", "sweep.partial.mcap"] {
        std::fs::write(out.join(f), "old run").unwrap();
    }
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let mut p = Proc::start(havis().args(["sweep", "--log-rate", "full", "--out"]).arg(&out));
    let log = out.join("sweep.partial.mcap");
    wait_for_file(&mut p, &log, 1 << 20, Duration::from_secs(60));
    p.signal("TERM");
    // A second signal (an impatient Ctrl-C) must not skip closing the log.
    std::thread::sleep(Duration::from_millis(20));
    p.signal_again("INT");
    let o = p.finish(Duration::from_secs(60));
    let stdout = text(&o.stdout);
    assert_eq!(o.status.code(), Some(143), "128 + the first signal\n{stdout}\n{}", text(&o.stderr));
    assert!(stdout.contains("INTERRUPTED (SIGTERM) after"), "{stdout}");
    // The log is finished (footer) and says the run was interrupted.
    let data = read_log_file(&log).unwrap();
    assert!(data.complete, "{:?}", data.stopped);
    let st = data.run_status().expect("a run record");
    assert!(!st.complete);
    assert_eq!(st.interrupted_by.as_deref(), Some("SIGTERM"));
    let points = data.count(TOPIC_SWEEP);
    // The default sweep: every point x every mode x both plants.
    let sw = havis_sim::config::Scenario::default().sweep;
    let total = sw.point_count() * sw.modes.len() * sw.plants.len();
    assert!(points > 0 && points < total, "{points}");
    assert_eq!(st.interrupted_at.as_deref(), Some(format!("{points} of {total} points").as_str()));
    // Every result file is partial and says so; nothing carries a final name.
    for f in ["sweep.partial.csv", "sweep.partial.json", "sweep.partial.png"] {
        assert!(out.join(f).metadata().unwrap().len() > 0, "{f}");
    }
    for f in ["sweep.csv", "sweep.json", "sweep.png", "sweep.mcap"] {
        assert_eq!(std::fs::read_to_string(out.join(f)).unwrap(), "old run", "{f}: the earlier run's, untouched");
    }
    let j = json(&out.join("sweep.partial.json"));
    assert_eq!(j["complete"], false);
    assert_eq!(j["interrupted_by"], "SIGTERM");
    assert_eq!(j["interrupted_at"], format!("{points} of {total} points"));
    assert!(out.join("tuned_gains.partial.json").exists() && !out.join("tuned_gains.json").exists());
    assert_eq!(std::fs::read_to_string(out.join("notes.txt")).unwrap(), "mine", "other files are left alone");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_complete_sweep_replaces_every_stale_file_and_says_complete() {
    let d = tmp("sweep-stale");
    let out = d.join("out");
    std::fs::create_dir_all(&out).unwrap();
    for f in ["sweep.partial.csv", "sweep.partial.json", "sweep.partial.png", "sweep.partial.mcap", "sweep.csv"] {
        std::fs::write(out.join(f), "old run").unwrap();
    }
    let cfg = d.join("small.toml");
    std::fs::write(
        &cfg,
        "[sweep]\nstart_hz = 2.0\nstop_hz = 3.0\nstep_hz = 1.0\nsettle_s = 1.0\nwindow_s = 1.0\n\
         modes = [\"linear\"]\nplants = [\"nominal\"]\n",
    )
    .unwrap();
    let p = Proc::start(havis().args(["sweep", "--config"]).arg(&cfg).arg("--out").arg(&out));
    let o = p.finish(Duration::from_secs(120));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let mut names: Vec<String> =
        std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["sweep.csv", "sweep.json", "sweep.mcap", "sweep.png", "tuned_gains.json"]);
    assert_eq!(json(&out.join("sweep.json"))["complete"], true);
    assert!(json(&out.join("sweep.json")).get("interrupted_by").is_none());
    let data = read_log_file(&out.join("sweep.mcap")).unwrap();
    assert_eq!(data.run_status().map(|s| s.complete), Some(true));
    assert!(std::fs::read_to_string(out.join("sweep.csv")).unwrap().starts_with("freq_hz,"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_sigkilled_sweep_log_is_recovered() {
    let d = tmp("sweep-kill");
    let out = d.join("out");
    let mut p = Proc::start(havis().args(["sweep", "--log-rate", "full", "--out"]).arg(&out));
    let log = out.join("sweep.partial.mcap");
    wait_for_file(&mut p, &log, 3 << 20, Duration::from_secs(60));
    p.signal("KILL");
    let o = p.finish(Duration::from_secs(10));
    assert_eq!(o.status.code(), None, "killed by the signal");
    // What a killed writer left: no footer, but every complete message reads.
    let cut = read_log_file(&log).unwrap();
    assert!(!cut.complete && cut.stopped.is_some());
    assert!(cut.run_status().is_none(), "the writer never finished it");
    let n = cut.count(TOPIC_PLANT);
    assert!(n > 0);
    let fixed = d.join("recovered.mcap");
    let r = havis().args(["mcap", "recover"]).arg(&log).arg(&fixed).output().unwrap();
    assert!(r.status.success(), "{}", text(&r.stderr));
    assert!(text(&r.stdout).contains("recovered"), "{}", text(&r.stdout));
    let back = read_log_file(&fixed).unwrap();
    assert!(back.complete, "summary and footer written");
    assert_eq!(back.count(TOPIC_PLANT), n);
    assert_eq!(back.count(TOPIC_CONTROLLER), cut.count(TOPIC_CONTROLLER));
    assert_eq!(back.count(TOPIC_SWEEP), cut.count(TOPIC_SWEEP));
    assert_eq!(back.column(TOPIC_PLANT, "x1"), cut.column(TOPIC_PLANT, "x1"));
    assert_eq!(back.run_status().map(|s| s.complete), Some(false), "a recovered run is marked incomplete");
    assert!(back.scenario_toml().is_some());
    // The input is never overwritten; a missing input is an error.
    let same = havis().args(["mcap", "recover"]).arg(&log).arg(&log).output().unwrap();
    assert!(!same.status.success() && text(&same.stderr).contains("differ"));
    let missing = havis().args(["mcap", "recover"]).arg(d.join("nope.mcap")).arg(d.join("x.mcap")).output().unwrap();
    assert!(!missing.status.success() && text(&missing.stderr).contains("nope.mcap"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn simulate_stops_on_sigterm_and_sighup_with_its_log_closed() {
    for (sig, code) in [("TERM", 143), ("HUP", 129)] {
        let d = tmp(&format!("simulate-{sig}"));
        let out = d.join("out");
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join("simulate.png"), "old run").unwrap();
        let mut p = Proc::start(havis().args(["simulate", "--duration", "300", "--out"]).arg(&out));
        let log = out.join("simulate.partial.mcap");
        wait_for_file(&mut p, &log, 1 << 20, Duration::from_secs(60));
        p.signal(sig);
        let o = p.finish(Duration::from_secs(60));
        let stdout = text(&o.stdout);
        assert_eq!(o.status.code(), Some(code), "{stdout}\n{}", text(&o.stderr));
        assert!(stdout.contains(&format!("INTERRUPTED (SIG{sig})")), "{stdout}");
        let data = read_log_file(&log).unwrap();
        assert!(data.complete);
        let st = data.run_status().unwrap();
        assert!(!st.complete && st.interrupted_by.as_deref() == Some(&format!("SIG{sig}")[..]));
        assert!(st.interrupted_at.unwrap().ends_with("of 300 s"));
        assert!(data.count(TOPIC_PLANT) > 0);
        // The run stops between two simulated seconds: the log holds every sample it reports.
        let n: usize = stdout.lines().find_map(|l| l.split_once(" samples, ")?.0.parse().ok()).unwrap();
        assert_eq!(data.count(TOPIC_PLANT), n, "{stdout}");
        assert_eq!(std::fs::read_to_string(out.join("simulate.png")).unwrap(), "old run", "earlier run kept");
        assert!(!out.join("simulate.mcap").exists());
        assert!(out.join("simulate.partial.png").exists());
        std::fs::remove_dir_all(&d).ok();
    }
}

#[test]
fn evaluate_stops_on_sigint_with_partial_files() {
    let d = tmp("evaluate");
    let out = d.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("evaluate.json"), "old run").unwrap();
    let mut p = Proc::start(havis().args(["evaluate", "--duration", "600", "--out"]).arg(&out));
    // Started once it holds the directory's lock (taken after the input checks).
    let t = Instant::now();
    while !out.join(".havis.lock").exists() {
        assert!(p.running() && t.elapsed() < Duration::from_secs(60), "evaluate never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Samples logged (not a wall-time guess, which a loaded machine defeats).
    wait_for_file(&mut p, &out.join("evaluate.partial.mcap"), 1 << 16, Duration::from_secs(120));
    p.signal("INT");
    let o = p.finish(Duration::from_secs(120));
    let stdout = text(&o.stdout);
    assert_eq!(o.status.code(), Some(130), "{stdout}\n{}", text(&o.stderr));
    assert!(!out.join("evaluate.csv").exists());
    assert_eq!(std::fs::read_to_string(out.join("evaluate.json")).unwrap(), "old run", "earlier run kept");
    // Stopped after a first estimate: partial files that say so; before one: only the log, said.
    if out.join("evaluate.partial.json").exists() {
        let j = json(&out.join("evaluate.partial.json"));
        assert_eq!((j["complete"].clone(), j["interrupted_by"].clone()), (false.into(), "SIGINT".into()));
        assert!(out.join("evaluate.partial.csv").exists());
    } else {
        assert!(stdout.contains("INTERRUPTED (SIGINT)") && stdout.contains("only the log was written"), "{stdout}");
    }
    // Either way the log was closed: readable, with what was simulated.
    let log = havis_sim::mcap_log::read_log_file(&out.join("evaluate.partial.mcap")).unwrap();
    assert!(log.count(havis_sim::mcap_log::TOPIC_PLANT) > 0);
    std::fs::remove_dir_all(&d).ok();
}

// ---- live loop -------------------------------------------------------------------------

/// The live tests measure nothing in real time, but each starts three processes: one at a
/// time on a 2-core machine.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn reference_digest() -> String {
    let d = havis().arg("digest").output().unwrap();
    text(&d.stdout).lines().find(|l| l.starts_with("digest: ")).unwrap().to_owned()
}

/// Pids whose parent is `pid` (from /proc).
fn children_of(pid: u32) -> Vec<u32> {
    let mut v = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(child) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        // pid (comm) state ppid ...: comm may hold spaces, so parse after the last ')'.
        let after = stat.rsplit_once(')').map_or("", |(_, r)| r);
        if after.split_whitespace().nth(1).and_then(|p| p.parse::<u32>().ok()) == Some(pid) {
            v.push(child);
        }
    }
    v
}

/// A process that no longer exists, or only as a zombie nobody will reap.
fn gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s.rsplit_once(')').is_some_and(|(_, r)| r.trim_start().starts_with('Z')),
    }
}

#[test]
fn two_concurrent_live_runs_both_give_the_reference_digest() {
    let _g = serial();
    let want = reference_digest();
    let d = tmp("live-two");
    // Default service names: each run gets its own.
    let a = Proc::start(havis().args(["live", "--out"]).arg(d.join("a")));
    let b = Proc::start(havis().args(["live", "--out"]).arg(d.join("b")));
    for (name, p) in [("a", a), ("b", b)] {
        let o = p.finish(Duration::from_secs(120));
        assert!(o.status.success(), "{name}: {}", text(&o.stderr));
        assert_eq!(text(&o.stdout).lines().find(|l| l.starts_with("digest: ")), Some(want.as_str()), "{name}");
        let log = read_log_file(&d.join(name).join("live.mcap")).unwrap();
        assert_eq!(log.count(TOPIC_PLANT), 6000, "{name}");
    }
    // The same explicit service twice at once: each run either completes with the reference
    // digest or is refused by name; none exits 0 with another digest.
    let svc = format!("havis-test/same/{}", std::process::id());
    let a = Proc::start(havis().args(["live", "--service", &svc, "--out"]).arg(d.join("c")));
    let b = Proc::start(havis().args(["live", "--service", &svc, "--out"]).arg(d.join("e")));
    for p in [a, b] {
        let o = p.finish(Duration::from_secs(120));
        let (out, err) = (text(&o.stdout), text(&o.stderr));
        if o.status.success() {
            assert_eq!(out.lines().find(|l| l.starts_with("digest: ")), Some(want.as_str()), "{err}");
        } else {
            assert!(err.contains("already has a publisher") || err.contains("exited with"), "{err}");
            assert!(!out.contains("digest: "), "a refused run prints no digest: {out}");
        }
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn sigterm_to_havis_live_stops_its_three_children_and_closes_the_log() {
    let _g = serial();
    let d = tmp("live-term");
    let mut p = Proc::start(havis().args(["live", "--clock", "realtime", "--duration", "60", "--out"]).arg(&d));
    let t = Instant::now();
    let kids = loop {
        let k = children_of(p.pid());
        if k.len() == 3 {
            break k;
        }
        assert!(p.running() && t.elapsed() < Duration::from_secs(30), "children never started: {k:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    // Running: the monitor has written its file (in the run's staging directory; it reaches
    // `--out` when the run ends).
    let staged = d.join(format!(".live-{}", p.pid())).join("live.partial.mcap");
    wait_for_file(&mut p, &staged, 1, Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(500));
    p.signal("TERM");
    let o = p.finish(Duration::from_secs(30));
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(143), "{err}");
    for k in &kids {
        assert!(gone(*k), "child {k} outlived `havis live`");
    }
    assert!(err.contains("plant: stop requested (signal)"), "{err}");
    let log = read_log_file(&d.join("live.partial.mcap")).unwrap();
    assert!(log.complete, "the monitor closed its log: {:?}", log.stopped);
    assert_eq!(log.run_status().and_then(|s| s.interrupted_by), Some("SIGTERM".into()));
    assert!(!d.join("live.mcap").exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn sigkill_of_havis_live_leaves_no_orphan() {
    let _g = serial();
    let d = tmp("live-kill");
    let mut p = Proc::start(havis().args(["live", "--clock", "realtime", "--duration", "60", "--out"]).arg(&d));
    let t = Instant::now();
    let kids = loop {
        let k = children_of(p.pid());
        if k.len() == 3 {
            break k;
        }
        assert!(p.running() && t.elapsed() < Duration::from_secs(30), "children never started: {k:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    // A killed `havis live` cannot move its log: it stays in the run's staging directory.
    let staged = d.join(format!(".live-{}", p.pid())).join("live.partial.mcap");
    wait_for_file(&mut p, &staged, 1, Duration::from_secs(30));
    p.signal("KILL");
    let _ = p.finish(Duration::from_secs(10));
    // The children get SIGTERM when their parent dies (PR_SET_PDEATHSIG) and stop.
    let t = Instant::now();
    while !kids.iter().all(|k| gone(*k)) {
        assert!(t.elapsed() < Duration::from_secs(30), "children outlived a killed `havis live`: {kids:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    let log = read_log_file(&staged).unwrap();
    assert!(log.complete, "the monitor closed its log on the way out: {:?}", log.stopped);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn live_runs_that_would_do_nothing_exit_non_zero() {
    let _g = serial();
    let d = tmp("live-nothing");
    let o = havis().args(["live", "--steps", "0", "--out"]).arg(&d).output().unwrap();
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("--steps 0"), "{}", text(&o.stderr));
    // --out is checked before anything starts.
    let blocker = d.join("a-file");
    std::fs::write(&blocker, "x").unwrap();
    let o = havis().args(["live", "--out"]).arg(blocker.join("sub")).output().unwrap();
    assert!(!o.status.success() && text(&o.stderr).contains("a-file"), "{}", text(&o.stderr));
    assert!(!text(&o.stderr).contains("plant:"), "no process was started");
    // A plant whose controller never comes: refused after its start timeout.
    let svc = format!("havis-test/alone/{}", std::process::id());
    let p = Proc::start(havis().args(["live", "plant", "--start-timeout", "1", "--service", &svc]));
    let o = p.finish(Duration::from_secs(30));
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("no controller on service"), "{}", text(&o.stderr));
    // ... and one told to stop while it waits stops, with the signal's status.
    let mut p = Proc::start(havis().args(["live", "plant", "--start-timeout", "600", "--service", &svc]));
    std::thread::sleep(Duration::from_millis(500));
    assert!(p.running());
    p.signal("TERM");
    let o = p.finish(Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(143), "{}", text(&o.stderr));
    // A monitor that records nothing.
    let p = Proc::start(havis().args(["live", "monitor", "--start-timeout", "1", "--service", &svc, "--out"]).arg(&d));
    let o = p.finish(Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(3), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("recorded nothing"));
    assert!(d.join("live.partial.mcap").exists() && !d.join("live.mcap").exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn live_writes_into_out_by_default() {
    let _g = serial();
    let d = tmp("live-default-out");
    let o = havis().args(["live", "--steps", "200"]).current_dir(&d).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(d.join("out").join("live.mcap").exists());
    assert!(!d.join("live.mcap").exists());
    std::fs::remove_dir_all(&d).ok();
}
