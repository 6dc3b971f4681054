//! `havis live` over iceoryx2: processes of the real binary, each test bounded in time and on
//! its own service prefix (tests run in parallel). Stale nodes of killed processes are part
//! of what is tested, so every spawned child is killed and reaped at the end of its test.

use std::io::Read;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_havis");

/// The realtime tests measure deadlines on a 2-core machine: one live test at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn prefix(tag: &str) -> String {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos();
    format!("havis-test/{tag}/{}/{nanos}", std::process::id())
}

/// Run to completion, killed after `limit`.
fn run(args: &[&str], limit: Duration) -> Output {
    let mut ch = Command::new(BIN).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let t = Instant::now();
    while ch.try_wait().unwrap().is_none() {
        if t.elapsed() > limit {
            let _ = ch.kill();
            let out = ch.wait_with_output().unwrap();
            panic!("{args:?} exceeded {limit:?}; stderr:\n{}", String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    ch.wait_with_output().unwrap()
}

/// A child killed and reaped when dropped.
struct Proc(Child);
impl Proc {
    fn start(args: &[&str]) -> Self {
        Self(Command::new(BIN).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap())
    }
    fn kill9(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
    /// Wait for exit (bounded) and return (success, stdout, stderr).
    fn finish(mut self, limit: Duration) -> (Option<i32>, String, String) {
        let t = Instant::now();
        while self.0.try_wait().unwrap().is_none() && t.elapsed() < limit {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
        let st = self.0.try_wait().unwrap().and_then(|s| s.code());
        let (mut o, mut e) = (String::new(), String::new());
        if let Some(mut s) = self.0.stdout.take() {
            let _ = s.read_to_string(&mut o);
        }
        if let Some(mut s) = self.0.stderr.take() {
            let _ = s.read_to_string(&mut e);
        }
        (st, o, e)
    }
}
impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn field(report: &str, key: &str) -> f64 {
    let pat = format!("{key}=");
    report
        .split_whitespace()
        .find_map(|w| w.strip_prefix(&pat))
        .unwrap_or_else(|| panic!("no {key} in {report}"))
        .parse()
        .unwrap()
}

fn line<'a>(text: &'a str, start: &str) -> &'a str {
    text.lines().find(|l| l.starts_with(start)).unwrap_or_else(|| panic!("no '{start}' line in:\n{text}"))
}

#[test]
fn lockstep_digest_equals_havis_digest_and_mcap_is_complete() {
    let _g = serial();
    let d = run(&["digest"], Duration::from_secs(60));
    let want = String::from_utf8(d.stdout).unwrap();
    let dir = std::env::temp_dir().join(format!("havis-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mcap = dir.join("live.mcap");
    let p = prefix("lockstep");
    let o =
        run(&["live", "--clock", "lockstep", "--service", &p, "--out", dir.to_str().unwrap()], Duration::from_secs(60));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let got = String::from_utf8(o.stdout).unwrap();
    assert_eq!(line(&got, "digest: "), line(&want, "digest: "), "{err}");
    let plant = line(&err, "plant: ");
    assert_eq!(field(plant, "samples"), 6000.0);
    assert_eq!(field(plant, "lost_events"), 0.0);
    let log = havis_sim::mcap_log::read_log_file(&mcap).unwrap();
    for topic in ["/plant", "/controller", "/excitation", "/live"] {
        assert_eq!(log.count(topic), 6000, "{topic}");
    }
    assert_eq!(log.column("/live", "seq").last().copied(), Some(5999.0));
    assert!(log.column("/live", "gaps").iter().all(|g| *g == 0.0));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_broadband_floor_drives_the_live_plant_from_the_same_generators() {
    let _g = serial();
    let dir = std::env::temp_dir().join(format!("havis-live-vc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = prefix("vc");
    let args = ["live", "--clock", "lockstep", "--steps", "4000", "--excitation", "vc", "--service", &p, "--out"];
    let o = run(&[&args[..], &[dir.to_str().unwrap()]].concat(), Duration::from_secs(60));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let log = havis_sim::mcap_log::read_log_file(&dir.join("live.mcap")).unwrap();
    assert_eq!(log.count("/plant"), 4000);
    assert!(log.text_column("/excitation", "kind").iter().all(|k| k == "vc"), "the log names the floor");
    // The base moves as the VC-A generator says: its nodes are the evaluation source's, to the
    // bit (through the log's JSON, read with serde_json's float_roundtrip).
    let a0 = log.column("/plant", "x0_ddot");
    let mut scn = havis_sim::config::Scenario::reference();
    scn.excitation = havis_sim::config::Excitation::Vc { class: "VC-A".into() };
    let mut src = havis_sim::source::build(&scn, 2000.0 * 4.0, None).unwrap();
    use havis_core::base_motion::AccelSource;
    for (k, a) in a0.iter().take(50).enumerate() {
        let want = src.next_accel_mps2();
        assert_eq!(a.to_bits(), want.to_bits(), "sample {k}: {a} vs {want}");
        for _ in 1..4 {
            src.next_accel_mps2();
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn controller_killed_plant_applies_zero_and_resumes() {
    let _g = serial();
    let p = prefix("ctlkill");
    let plant = Proc::start(&["live", "plant", "--clock", "realtime", "--duration", "4", "--service", &p]);
    let mut c1 = Proc::start(&["live", "controller", "--clock", "realtime", "--duration", "4", "--service", &p]);
    std::thread::sleep(Duration::from_millis(1500));
    c1.kill9();
    std::thread::sleep(Duration::from_millis(800));
    let c2 = Proc::start(&["live", "controller", "--clock", "realtime", "--duration", "4", "--service", &p]);
    let (st, _, err) = plant.finish(Duration::from_secs(15));
    let (_, _, err2) = c2.finish(Duration::from_secs(5));
    assert_eq!(st, Some(0), "{err}");
    let lost = line(&err, "plant: controller lost at sample");
    assert!(lost.contains("no command for 2 sample periods") && lost.contains("applying 0 V"), "{lost}");
    line(&err, "plant: controller back at sample");
    let r = line(&err, "plant: samples=");
    // On a loaded 2-core machine a debug controller also misses 2 periods now and then
    // (counted, 0 V meanwhile); the kill is the one long stretch: 0.8 s + a start = >1000
    // samples at 2 kHz, and the loop came back after it.
    assert!(field(r, "lost_events") >= 1.0 && field(r, "back_events") >= 1.0, "{err}");
    assert!(field(r, "longest_lost") > 1000.0, "{r}");
    assert!(err2.contains("controller: steps="), "{err2}");
}

#[test]
fn plant_killed_controller_holds_zero_and_reports() {
    let _g = serial();
    let p = prefix("plantkill");
    let mut plant = Proc::start(&["live", "plant", "--clock", "realtime", "--duration", "10", "--service", &p]);
    let ctl = Proc::start(&[
        "live",
        "controller",
        "--clock",
        "realtime",
        "--duration",
        "10",
        "--give-up-ms",
        "1000",
        "--service",
        &p,
    ]);
    std::thread::sleep(Duration::from_millis(1500));
    plant.kill9();
    let (st, _, err) = ctl.finish(Duration::from_secs(10));
    assert_eq!(st, Some(3), "gave up with its own exit code: {err}");
    assert!(line(&err, "controller: plant lost after seq").contains("holding 0 V"), "{err}");
    let r = line(&err, "controller: steps=");
    assert_eq!(field(r, "last_dac_code"), 0.0, "{r}");
    assert!(field(r, "plant_lost_events") >= 1.0, "{r}");
    assert!(field(r, "sensor_fault_events") >= 1.0, "the sampling loop drove 0 V: {r}");
}

#[test]
fn stale_service_of_killed_processes_does_not_stop_the_next_start() {
    let _g = serial();
    let p = prefix("stale");
    let mut plant = Proc::start(&["live", "plant", "--clock", "realtime", "--duration", "10", "--service", &p]);
    let mut ctl = Proc::start(&["live", "controller", "--clock", "realtime", "--duration", "10", "--service", &p]);
    std::thread::sleep(Duration::from_millis(1000));
    plant.kill9();
    ctl.kill9();
    let out = std::env::temp_dir().join(format!("havis-live-stale-{}", std::process::id()));
    let o = run(
        &["live", "--clock", "lockstep", "--steps", "500", "--service", &p, "--out", out.to_str().unwrap()],
        Duration::from_secs(30),
    );
    std::fs::remove_dir_all(&out).ok();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let r = line(&err, "plant: samples=");
    assert_eq!(field(r, "samples"), 500.0, "{r}");
    assert_eq!(field(r, "lost_events"), 0.0, "{r}");
    // The dead plant and controller nodes were removed (by this run's processes).
    assert!(field(r, "cleaned_dead_nodes") >= 1.0 || err.contains("cleaned up"), "{err}");
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("digest: "));
}

#[test]
fn sequence_gap_is_counted() {
    let _g = serial();
    // A controller stopped (SIGSTOP) for 100 ms at 2 kHz misses ~200 samples of its 64-deep
    // buffer: the overwritten ones are a gap, the queued ones are skipped, both counted.
    let p = prefix("gap");
    let plant = Proc::start(&["live", "plant", "--clock", "realtime", "--duration", "3", "--service", &p]);
    let ctl = Proc::start(&[
        "live",
        "controller",
        "--clock",
        "realtime",
        "--duration",
        "3",
        "--timeout-ms",
        "1000",
        "--service",
        &p,
    ]);
    std::thread::sleep(Duration::from_millis(1000));
    let pid = ctl.0.id().to_string();
    assert!(Command::new("kill").args(["-STOP", &pid]).status().unwrap().success());
    std::thread::sleep(Duration::from_millis(100));
    assert!(Command::new("kill").args(["-CONT", &pid]).status().unwrap().success());
    let (_, _, perr) = plant.finish(Duration::from_secs(10));
    let (_, _, err) = ctl.finish(Duration::from_secs(5));
    let r = line(&err, "controller: steps=");
    assert!(field(r, "gaps") >= 50.0, "{r}");
    assert!(field(r, "skipped") >= 1.0, "{r}");
    let pr = line(&perr, "plant: samples=");
    assert!(field(pr, "cmd_gaps") >= 50.0, "{pr}");
}

/// CPU time (user + system) of process `pid` so far, from `/proc/<pid>/stat`.
fn cpu_of(pid: u32) -> Duration {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // Fields after the command name's closing ')': state is the first, utime the 12th,
    // stime the 13th (stat(5) fields 14 and 15).
    let f: Vec<u64> =
        stat.rsplit_once(')').unwrap().1.split_whitespace().skip(1).map(|x| x.parse().unwrap_or(0)).collect();
    // SAFETY: sysconf only reads a configuration value.
    let tck = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    Duration::from_secs_f64((f[10] + f[11]) as f64 / tck)
}

/// `sig` to `p` (SIGSTOP / SIGCONT).
fn signal(p: &Proc, sig: &str) {
    assert!(Command::new("kill").args([sig, &p.0.id().to_string()]).status().unwrap().success());
}

/// CPU share of `p` over `wall`: (CPU time used, wall time measured).
fn cpu_share(p: &Proc, wall: Duration) -> (Duration, Duration) {
    let (c0, t0) = (cpu_of(p.0.id()), Instant::now());
    std::thread::sleep(wall);
    (cpu_of(p.0.id()) - c0, t0.elapsed())
}

#[test]
fn a_role_waiting_for_a_stopped_peer_sleeps_in_the_os_instead_of_spinning() {
    // A role that waits for its peer blocks on the peer's iceoryx2 notification (with a
    // deadline), it does not spin: with the peer stopped (SIGSTOP), the waiting role's CPU time
    // over 1.5 s stays under 5 % of the wall time. Behind the bound: a blocked lockstep plant
    // wakes once per 10 ms slice of its 1 s command timeout (100 wake-ups/s, a few us each),
    // a blocked realtime controller once per 5 ms timeout (10 periods at 2 kHz) to run one
    // 0 V step: about 1 %, below the 10 ms resolution of /proc here. The spinning wait this
    // replaces used all the CPU it was given (a whole core on an idle machine, a fair share of
    // 2 cores among ~8 runnable builders on a loaded one, 25 %), and so would a wake-up that
    // never blocks (a notification that is not consumed). The bound is on CPU time while
    // idle, not on speed: a slow machine only makes the waiting role use less.
    let _g = serial();
    let bound = 0.05;
    let share = |(cpu, wall): (Duration, Duration)| cpu.as_secs_f64() / wall.as_secs_f64();

    // Lockstep: the plant waits for each command (timeout 1 s, give up after 10 s).
    let p = prefix("idle-lockstep");
    let common = ["--clock", "lockstep", "--steps", "100000000", "--give-up-ms", "10000", "--service", &p];
    let plant = Proc::start(&[&["live", "plant"][..], &common].concat());
    let ctl = Proc::start(&[&["live", "controller"][..], &common].concat());
    std::thread::sleep(Duration::from_millis(1000));
    signal(&ctl, "-STOP");
    std::thread::sleep(Duration::from_millis(100));
    let plant_idle = cpu_share(&plant, Duration::from_millis(1500));
    signal(&ctl, "-CONT");
    let (st, _, err) = plant.finish(Duration::from_millis(100));
    assert_eq!(st, None, "the plant was still running (waiting), not exited: {err}");
    drop(ctl);
    assert!(share(plant_idle) < bound, "lockstep plant waiting for a stopped controller: {plant_idle:?}");

    // Realtime: the controller waits for the next sample (timeout 10 periods, give up after
    // 10 s), the plant is stopped.
    let p = prefix("idle-realtime");
    let common = ["--clock", "realtime", "--duration", "30", "--give-up-ms", "10000", "--service", &p];
    let plant = Proc::start(&[&["live", "plant"][..], &common].concat());
    let ctl = Proc::start(&[&["live", "controller"][..], &common].concat());
    std::thread::sleep(Duration::from_millis(1500));
    signal(&plant, "-STOP");
    std::thread::sleep(Duration::from_millis(100));
    let ctl_idle = cpu_share(&ctl, Duration::from_millis(1500));
    signal(&plant, "-CONT");
    let (st, _, err) = ctl.finish(Duration::from_millis(100));
    assert_eq!(st, None, "the controller was still running (waiting), not exited: {err}");
    drop(plant);
    assert!(share(ctl_idle) < bound, "realtime controller waiting for a stopped plant: {ctl_idle:?}");
}

#[test]
fn a_spin_budget_out_of_range_is_refused_by_name() {
    let out = std::env::temp_dir().join(format!("havis-live-spin-{}", std::process::id()));
    let o = run(&["live", "--spin-us", "1001", "--out", out.to_str().unwrap()], Duration::from_secs(20));
    std::fs::remove_dir_all(&out).ok();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--spin-us 1001: must be in [0, 1000] us"), "{err}");
}

#[test]
fn a_role_exits_by_the_kind_of_its_error() {
    let _g = serial();
    // No plant on the service: the controller waits its start timeout, then exits 4 (the
    // typed `LiveError::NoPeer`), with the message naming the service.
    let p = prefix("no-peer");
    let o = run(&["live", "controller", "--service", &p, "--start-timeout", "0.5"], Duration::from_secs(30));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(err.contains(&format!("controller: no plant on service '{p}'")), "{err}");
    assert_eq!(err.matches("no plant on service").count(), 1, "the cause once: {err}");

    // A second controller on a service whose controller is running: exit 5
    // (`LiveError::ServiceInUse`).
    let p = prefix("in-use");
    let rt = ["--clock", "realtime", "--duration", "30", "--start-timeout", "20", "--service", &p];
    let plant = Proc::start(&[&["live", "plant"][..], &rt].concat());
    let first = Proc::start(&[&["live", "controller"][..], &rt].concat());
    std::thread::sleep(Duration::from_millis(1500));
    let o = run(&["live", "controller", "--service", &p, "--start-timeout", "5"], Duration::from_secs(30));
    let err = String::from_utf8_lossy(&o.stderr);
    drop(first);
    drop(plant);
    assert_eq!(o.status.code(), Some(5), "{err}");
    assert!(err.contains("already has a publisher"), "{err}");
}

/// The identification experiment in the live loop: `havis live --identify` runs the planned
/// multisine through the firmware sampling loop over IPC, and its `live.mcap` is a record
/// `havis identify` accepts. Less its settling period it is the host run of the same scenario
/// (`identify::plan::run`, open loop, VC-A floor): the same plant, floor and sensors on both
/// sides, so the same samples to the bit, and so the same parameters (not merely within the
/// intervals; a mismatch of timing by one sample, or of scaling, would fail here).
#[test]
fn the_live_identification_run_is_the_host_run_of_the_same_scenario() {
    use havis_sim::identify::{formats::read_mcap, identify, plan, IdentifyOptions, Known};
    let _g = serial();
    let dir = std::env::temp_dir().join(format!("havis-live-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = prefix("identify");
    let args = ["live", "--identify", "--excitation", "vc-a", "--service", &p, "--out"];
    let o = run(&[&args[..], &[dir.to_str().unwrap()]].concat(), Duration::from_secs(120));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let s = havis_sim::config::Scenario::reference();
    let setup = havis_sim::setup::Setup::new(&s).unwrap();
    let pl = plan::plan(&s.plant.params(), &setup.sensors, setup.fs_hz, &Default::default()).unwrap();
    let live =
        read_mcap(&dir.join("live.mcap")).unwrap().skip(pl.segment_len as f64 / pl.rate_hz, "live.mcap").unwrap();
    let mut host =
        plan::run(&setup, &pl, havis_sim::config::Mode::Uncontrolled, havis_sim::config::PlantVariant::Nominal, None)
            .unwrap();
    host.coil_a = None;
    host.excitation_v = None;
    assert_eq!(live.len(), host.len());
    assert_eq!(live, host, "the live record is the host's");
    let known = Known { mass_kg: Some(72.0), resistance_ohm: Some(3.0), ..Known::default() };
    let opts = IdentifyOptions { known, ..Default::default() };
    let (a, b) = (
        identify(&live, "live", &opts, &s.plant.params()).unwrap(),
        identify(&host, "host", &opts, &s.plant.params()).unwrap(),
    );
    for (pa, pb) in a.fit.params.iter().zip(&b.fit.params) {
        assert_eq!((pa.value, pa.ci95), (pb.value, pb.ci95), "{}", pa.name);
    }
    std::fs::remove_dir_all(&dir).ok();
}
