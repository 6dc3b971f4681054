//! `havis live`: plant, controller and monitor as separate processes over iceoryx2.
//!
//! # Design
//! `havis live plant|controller|monitor` run one role each (`havis_live::{plant, controller,
//! monitor}`); `havis live` starts the three as child processes of this same binary (monitor,
//! controller, then plant, which waits until both subscribe) and stops them together: it waits
//! for the plant and the controller with a bound derived from `--duration`, then for the
//! monitor (it stops at the plant's end marker); a failure or the bound stops the rest
//! (SIGTERM, then SIGKILL after 2 s). Children inherit stdout, so the lockstep controller's
//! `digest: <16 hex>` line is this command's stdout; reports go to stderr.
//!
//! Reliability, as for every command:
//! - `--out DIR` (default `out`) is checked and locked (a second run on it is refused by
//!   name and pid) before anything starts; the monitor writes into `DIR/.live-<pid>/`, and
//!   its log becomes `DIR/live.mcap` only when all three processes succeeded, else
//!   `DIR/live.partial.mcap` (an earlier complete `live.mcap` stays); the controller's
//!   digest line is printed only for a run that succeeded;
//! - each `havis live` run gets its own service prefix, `havis/live/<pid>`, unless `--service`
//!   says otherwise; a second plant or controller on a service in use is refused by name;
//! - the children run in their own process group (a terminal's Ctrl-C reaches this process
//!   only) and die with it (`PR_SET_PDEATHSIG`); SIGINT, SIGTERM and SIGHUP
//!   ([`crate::interrupt`]) are forwarded to them, they are waited for (SIGKILL after 5 s) and
//!   the command exits 128 + signal: no orphan is left;
//! - a role whose peer never came exits 4, one refused because its service is in use 5 (by
//!   the error's kind, [`havis_live::error::LiveError`], which `havis live` reads back to
//!   say which it was), any other failure 1; a run that did nothing exits non-zero too
//!   (`--steps 0` is refused; a monitor that recorded nothing, a plant that never got a
//!   command exit 3).
//!
//! Real time: `--lost-after-periods N` sets after how many periods without a command the plant
//! declares the controller lost (default 2); `--rt` asks the OS for SCHED_FIFO, locked memory
//! and pins the plant and the controller to different cores (the monitor gets a lower
//! SCHED_FIFO priority, unpinned; [`havis_live::rt`]), and prints what was granted and what
//! was refused. `--spin-us N` sets how long a waiting plant or
//! controller busy-polls before it blocks until its peer's notification (default 0, 50 with
//! `--rt`: the measured choice, `havis_live::transport`).

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use havis_live::controller::ControllerOpts;
use havis_live::error::LiveError;
use havis_live::monitor::MonitorOpts;
use havis_live::plant::PlantOpts;
use havis_live::Clock;
use havis_sim::output::{OutputFiles, RunStatus};

use crate::interrupt;

/// Arguments of `havis live`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    role: Option<Role>,
    #[command(flatten)]
    common: Common,
    /// Output directory of the monitor's `live.mcap`.
    #[arg(long, default_value = "out", value_name = "DIR")]
    out: PathBuf,
}

#[derive(clap::Subcommand)]
enum Role {
    /// The plant simulator (the digest's SIL rig).
    Plant(Common),
    /// The controller (firmware sampling loop + reference hybrid controller).
    Controller(Common),
    /// The MCAP monitor.
    Monitor {
        #[command(flatten)]
        common: Common,
        /// Output directory of `live.mcap`.
        #[arg(long, default_value = "out", value_name = "DIR")]
        out: PathBuf,
    },
}

#[derive(clap::Args, Clone, Debug)]
struct Common {
    /// Service prefix (`<prefix>/sensor`, `<prefix>/command`). Default: `havis/live/<pid>` for
    /// `havis live` (its own per run), `havis/live` for a role started on its own.
    #[arg(long)]
    service: Option<String>,
    /// `lockstep` (deterministic, as fast as possible) or `realtime`.
    #[arg(long, default_value = "lockstep")]
    clock: String,
    /// Sampling rate, Hz (lockstep: 2000 for the digest).
    #[arg(long, default_value_t = 2000.0)]
    rate: f64,
    /// Realtime run length, s; default 3 (lockstep runs the digest's 6000 steps unless
    /// --steps, and refuses --duration, which it would not use).
    #[arg(long, conflicts_with = "steps")]
    duration: Option<f64>,
    /// Steps (lockstep default: the digest's count; realtime default: duration * rate).
    #[arg(long)]
    steps: Option<u64>,
    /// Silence, ms, after which the other side counts as lost (lockstep plant: per command;
    /// controller: default 10 periods in realtime, 1000 ms in lockstep).
    #[arg(long)]
    timeout_ms: Option<u64>,
    /// Controller: exit after the plant has been silent this long, ms.
    #[arg(long, default_value_t = 2000)]
    give_up_ms: u64,
    /// Wait for the other processes this long at start, s.
    #[arg(long, default_value_t = 10.0)]
    start_timeout: f64,
    /// Subscribers to wait for at the start (`live plant` / `live controller` only; `havis
    /// live` sets 2 itself): plant, sensor subscribers before the first sample; controller,
    /// command subscribers before its publisher is created. 1 to the service's maximum.
    #[arg(long)]
    subscribers: Option<usize>,
    /// Realtime plant: periods without a command after which the controller counts as lost
    /// (0 V applied until it answers again).
    #[arg(long, default_value_t = 2, value_name = "N")]
    lost_after_periods: u32,
    /// Ask for real-time scheduling: SCHED_FIFO, locked memory, plant and controller pinned to
    /// different cores, the monitor at a lower priority; what the OS refuses is said and the
    /// run goes on without it.
    #[arg(long)]
    rt: bool,
    /// Plant and controller: busy-poll at most this long, us, where the peer's sample is
    /// expected, before blocking until its notification (0: always block at once). Default: 0,
    /// or 50 with --rt.
    #[arg(long, value_name = "US")]
    spin_us: Option<u64>,
    /// Base motion of the plant: the digest's exact 10 Hz sine by default, or a broadband
    /// floor (`vc`, `vc-a` .. `vc-g`, `random`) from the same generators as `havis evaluate`.
    #[arg(long, value_name = "KIND")]
    excitation: Option<String>,
    /// Run the identification experiment of `havis identify --plan` (its coil multisine,
    /// open loop) instead of the reference law: `live.mcap` is then a record for `havis
    /// identify --record` (drop the first period with `--skip`). Lockstep default length: the
    /// plan's record plus one period of settling.
    #[arg(long)]
    identify: bool,
}

/// The identification plan at `rate_hz` on the reference plant and sensors (what `havis
/// identify --plan` prints for the reference scenario at that rate).
fn identify_plan(rate_hz: f64) -> anyhow::Result<havis_sim::identify::plan::Plan> {
    let mut s = havis_sim::config::Scenario::reference();
    s.sampling.rate_hz = rate_hz;
    let setup = havis_sim::setup::Setup::new(&s).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    havis_sim::identify::plan::plan(&s.plant.params(), &setup.sensors, setup.fs_hz, &Default::default())
        .map_err(|e| anyhow!(havis_sim::error::chain(&e)))
}

/// `--duration` of a realtime run when not given, s.
const DEFAULT_DURATION_S: f64 = 3.0;

impl Common {
    fn base(&self) -> anyhow::Result<Option<havis_sim::config::Excitation>> {
        self.excitation.as_deref().map(crate::names::excitation).transpose().map_err(|e| anyhow::anyhow!(e))
    }
    /// The spin budget of a wait: `--spin-us`, else the default for `--rt` or not.
    fn spin(&self) -> Duration {
        Duration::from_micros(self.spin_us.unwrap_or(havis_live::transport::default_spin_us(self.rt)))
    }
    fn service(&self) -> String {
        self.service.clone().unwrap_or_else(|| havis_live::transport::DEFAULT_PREFIX.to_owned())
    }
    fn clock(&self) -> anyhow::Result<Clock> {
        match Clock::parse(&self.clock) {
            Some(c) => Ok(c),
            None => bail!("--clock must be lockstep or realtime, not {:?}", self.clock),
        }
    }
    fn steps(&self) -> anyhow::Result<u64> {
        if !(self.rate >= 1000.0 && self.rate <= 20000.0) {
            bail!("--rate must be in [1000, 20000] Hz");
        }
        let duration = self.duration.unwrap_or(DEFAULT_DURATION_S);
        if !(duration > 0.0 && duration <= 3600.0) {
            bail!("--duration must be in (0, 3600] s");
        }
        if !(1..=1000).contains(&self.lost_after_periods) {
            bail!("--lost-after-periods {}: must be in [1, 1000]", self.lost_after_periods);
        }
        if self.steps == Some(0) {
            bail!("--steps 0: a run of no sample does nothing; give at least 1");
        }
        if !(self.start_timeout > 0.0 && self.start_timeout <= 600.0) {
            bail!("--start-timeout must be in (0, 600] s");
        }
        if let Some(n) = self.subscribers.filter(|n| !(1..=havis_live::transport::MAX_SUBSCRIBERS).contains(n)) {
            bail!(
                "--subscribers {n}: must be in [1, {}] (the service's maximum)",
                havis_live::transport::MAX_SUBSCRIBERS
            );
        }
        if let Some(s) = self.spin_us.filter(|s| *s > havis_live::transport::MAX_SPIN_US) {
            bail!("--spin-us {s}: must be in [0, {}] us", havis_live::transport::MAX_SPIN_US);
        }
        let steps = match (self.steps, self.clock()?) {
            (Some(n), _) => n,
            (None, Clock::Lockstep) if self.duration.is_some() => bail!(
                "--duration applies to --clock realtime only; a lockstep run is counted in steps (--steps, \
                 default the digest's {})",
                havis_core::reference::RunPlan::REFERENCE.steps
            ),
            (None, Clock::Lockstep) if self.identify => {
                let p = identify_plan(self.rate)?;
                // One period of settling, the record, and one sample more: row k needs sample k + 1.
                (p.duration_s * p.rate_hz).round() as u64 + p.segment_len as u64 + 1
            }
            (None, Clock::Lockstep) => havis_core::reference::RunPlan::REFERENCE.steps as u64,
            (None, Clock::Realtime) => (duration * self.rate).round() as u64,
        };
        if steps == 0 {
            bail!(
                "--duration {} s at --rate {} Hz: a run of {} samples does nothing (as --steps 0); give at least \
                 one sample period, {} s",
                duration,
                self.rate,
                steps,
                1.0 / self.rate
            );
        }
        Ok(steps)
    }
    /// Upper bound of a run's wall time.
    fn max_wall(&self) -> anyhow::Result<Duration> {
        let steps = self.steps()? as f64;
        Ok(Duration::from_secs_f64(steps / self.rate * 1.5 + self.start_timeout + 10.0))
    }
    fn args(&self) -> Vec<String> {
        let mut v = vec![
            "--service".into(),
            self.service(),
            "--clock".into(),
            self.clock.clone(),
            "--rate".into(),
            self.rate.to_string(),
            "--give-up-ms".into(),
            self.give_up_ms.to_string(),
            "--start-timeout".into(),
            self.start_timeout.to_string(),
            "--lost-after-periods".into(),
            self.lost_after_periods.to_string(),
        ];
        if self.rt {
            v.push("--rt".into());
        }
        if let Some(x) = &self.excitation {
            v.extend(["--excitation".into(), x.clone()]);
        }
        if self.identify {
            v.push("--identify".into());
        }
        if let Some(s) = self.steps {
            v.extend(["--steps".into(), s.to_string()]);
        }
        if let Some(d) = self.duration {
            v.extend(["--duration".into(), d.to_string()]);
        }
        if let Some(t) = self.timeout_ms {
            v.extend(["--timeout-ms".into(), t.to_string()]);
        }
        if let Some(s) = self.spin_us {
            v.extend(["--spin-us".into(), s.to_string()]);
        }
        v
    }
}

/// Run `havis live`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    interrupt::install();
    match a.role {
        Some(Role::Plant(c)) => plant(&c),
        Some(Role::Controller(c)) => controller(&c),
        Some(Role::Monitor { common, out }) => monitor(&common, &out),
        None => all(&a.common, &a.out),
    }
}

/// `--rt` for a role: ask, and say what was granted. Plant on the last CPU, controller on the
/// first (different cores when there are two or more); the monitor unpinned, below them.
fn real_time(c: &Common, role: &str) {
    if !c.rt {
        return;
    }
    let n = havis_live::rt::cpus();
    let (priority, cpu) = match role {
        "plant" => (havis_live::rt::PRIORITY, n.checked_sub(1)),
        "controller" => (havis_live::rt::PRIORITY, Some(0)),
        _ => (havis_live::rt::MONITOR_PRIORITY, None),
    };
    eprintln!("{role}: {}", havis_live::rt::apply(priority, cpu.filter(|_| n >= 2)));
}

fn plant(c: &Common) -> anyhow::Result<ExitCode> {
    let clock = c.clock()?;
    let o = PlantOpts {
        prefix: c.service(),
        clock,
        rate_hz: c.rate,
        steps: c.steps()?,
        cmd_timeout: Duration::from_millis(c.timeout_ms.unwrap_or(1000)),
        start_timeout: Duration::from_secs_f64(c.start_timeout),
        subscribers: c.subscribers.unwrap_or(1),
        lost_after: c.lost_after_periods,
        give_up: Duration::from_millis(c.give_up_ms),
        spin: c.spin(),
        stop: interrupt::flag(),
        base: c.base()?,
    };
    real_time(c, "plant");
    let r = match havis_live::plant::run(&o) {
        Ok(r) => r,
        Err(e) => return Ok(role_failed(&e)),
    };
    eprintln!("{r} clock={} rate_hz={} lost_after_periods={}", c.clock, c.rate, c.lost_after_periods);
    if r.interrupted {
        return Ok(interrupt::exit_code());
    }
    if r.latencies == 0 {
        eprintln!("plant: no command answered any of the {} samples: every sample lost", r.samples);
        return Ok(ExitCode::from(3));
    }
    Ok(if r.gave_up { ExitCode::from(3) } else { ExitCode::SUCCESS })
}

/// A role's error, printed once, and its exit code by kind ([`LiveError::exit_code`]: 4 no
/// peer, 5 service in use), which `havis live` reads back from its children.
fn role_failed(e: &LiveError) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(e.exit_code())
}

/// What a role's exit status says, for `havis live`'s report of a failed child.
fn child_failure(name: &str, st: std::process::ExitStatus) -> String {
    match st.code() {
        Some(4) => format!("{name} exited with {st}: its peer never appeared on the service"),
        Some(5) => format!("{name} exited with {st}: its service is in use by another run"),
        _ => format!("{name} exited with {st}"),
    }
}

fn controller(c: &Common) -> anyhow::Result<ExitCode> {
    let clock = c.clock()?;
    let default_timeout = match clock {
        Clock::Lockstep => Duration::from_millis(1000),
        Clock::Realtime => Duration::from_secs_f64(10.0 / c.rate),
    };
    let o = ControllerOpts {
        prefix: c.service(),
        clock,
        rate_hz: c.rate,
        steps: c.steps()?,
        max_wall: c.max_wall()?,
        timeout: c.timeout_ms.map(Duration::from_millis).unwrap_or(default_timeout),
        start_timeout: Duration::from_secs_f64(c.start_timeout),
        give_up: Duration::from_millis(c.give_up_ms),
        subscribers: c.subscribers.unwrap_or(1),
        spin: c.spin(),
        stop: interrupt::flag(),
        identify: if c.identify { Some(identify_plan(c.rate)?.table) } else { None },
    };
    real_time(c, "controller");
    let r = match havis_live::controller::run(&o) {
        Ok(r) => r,
        Err(e) => return Ok(role_failed(&e)),
    };
    // A digest is only a digest of a whole run.
    if let (Some(d), false) = (r.digest, r.interrupted || r.gave_up) {
        println!("{}", havis_firmware::digest::DigestLine(d));
    }
    eprintln!("{r}");
    if r.interrupted {
        return Ok(interrupt::exit_code());
    }
    Ok(if r.gave_up || r.hal.samples == 0 { ExitCode::from(3) } else { ExitCode::SUCCESS })
}

fn monitor(c: &Common, out: &Path) -> anyhow::Result<ExitCode> {
    let mut meta = BTreeMap::new();
    meta.insert("clock".to_owned(), c.clock.clone());
    meta.insert("rate_hz".to_owned(), c.rate.to_string());
    meta.insert("service".to_owned(), c.service());
    meta.insert("lost_after_periods".to_owned(), c.lost_after_periods.to_string());
    meta.insert("rt".to_owned(), c.rt.to_string());
    let kind = c.base()?.map_or("sine", |b| b.kind());
    meta.insert("excitation".to_owned(), kind.to_owned());
    meta.insert("identify".to_owned(), c.identify.to_string());
    let o = MonitorOpts {
        identify: c.identify,
        prefix: c.service(),
        out_dir: out.to_path_buf(),
        max_wall: c.max_wall()?,
        // Longer than the plant's own wait for its peers.
        start_timeout: Duration::from_secs_f64(c.start_timeout + 5.0),
        meta,
        stop: interrupt::flag(),
        stop_reason: interrupt::signal_name,
        base_kind: kind,
    };
    real_time(c, "monitor");
    let r = match havis_live::monitor::run(&o) {
        Ok(r) => r,
        Err(e) => return Ok(role_failed(&e)),
    };
    eprintln!("{r}");
    if r.interrupted {
        return Ok(interrupt::exit_code());
    }
    if r.sensor == 0 {
        eprintln!("monitor: recorded nothing");
        return Ok(ExitCode::from(3));
    }
    Ok(ExitCode::SUCCESS)
}

fn spawn(role: &str, args: &[String], capture: bool) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("own executable")?;
    let mut cmd = Command::new(exe);
    cmd.arg("live").arg(role).args(args);
    if capture {
        cmd.stdout(std::process::Stdio::piped());
    }
    // Own process group: a terminal's Ctrl-C reaches the orchestrator only, which forwards it.
    cmd.process_group(0);
    // SAFETY: the closure runs in the child between fork and exec and only calls prctl(2)
    // and getppid(2), both async-signal-safe; it touches no memory of the parent.
    unsafe {
        let parent = std::process::id() as libc::pid_t;
        cmd.pre_exec(move || {
            // Die with the orchestrator (SIGKILL of `havis live` leaves no orphan).
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                // The orchestrator died before prctl took effect.
                libc::_exit(1);
            }
            Ok(())
        });
    }
    cmd.spawn().with_context(|| format!("start the {role}"))
}

/// Signal every running child, then wait for them all; SIGKILL after `grace`.
fn stop(children: &mut [(&str, Child)], sig: libc::c_int, grace: Duration) {
    for (_, ch) in children.iter_mut() {
        if matches!(ch.try_wait(), Ok(None)) {
            havis_live::send_signal(ch.id(), sig);
        }
    }
    let t = Instant::now() + grace;
    for (name, ch) in children.iter_mut() {
        while matches!(ch.try_wait(), Ok(None)) && Instant::now() < t {
            std::thread::sleep(Duration::from_millis(10));
        }
        if matches!(ch.try_wait(), Ok(None)) {
            eprintln!("live: {name} still running {:.0} s after {}: killed", grace.as_secs_f64(), interrupt::name(sig));
            let _ = ch.kill();
            let _ = ch.wait();
        }
    }
}

/// Move the monitor's log (final or partial name) out of the staging directory to the run's
/// partial name, then end the run's files with `status`; the staging directory goes.
fn settle_log(files: &OutputFiles, staging: &Path, status: &RunStatus) -> anyhow::Result<Vec<PathBuf>> {
    let name = havis_live::monitor::FILE;
    let staged = [staging.join(name), havis_sim::output::partial_path(&staging.join(name))];
    if let Some(p) = staged.iter().find(|p| p.exists()) {
        std::fs::rename(p, files.partial(name))
            .with_context(|| format!("move {} to {}", p.display(), files.partial(name).display()))?;
    }
    let _ = std::fs::remove_dir_all(staging);
    files.finish(status).map_err(|e| anyhow!(havis_sim::error::chain(&e)))
}

fn all(c: &Common, out: &Path) -> anyhow::Result<ExitCode> {
    c.clock()?;
    if let Some(n) = c.subscribers {
        bail!(
            "--subscribers {n}: `havis live` sets it for its own processes (2: the controller and the monitor \
             read the samples, the plant and the monitor the commands); it is for `havis live plant|controller`"
        );
    }
    let max_wall = c.max_wall()?;
    // Before anything starts: a bad --out fails now, the directory is this run's (locked),
    // and an earlier run's partial file goes.
    let files =
        OutputFiles::prepare(out, &[havis_live::monitor::FILE]).map_err(|e| anyhow!(havis_sim::error::chain(&e)))?;
    // The monitor writes into a directory of this run's own; its log reaches `--out` as
    // `live.mcap` only when every process succeeded (the one output rule), else as
    // `live.partial.mcap`, and an earlier complete `live.mcap` is never replaced by it.
    let staging = files.dir().join(format!(".live-{}", std::process::id()));
    std::fs::create_dir_all(&staging).with_context(|| format!("create {}", staging.display()))?;
    let mut c = c.clone();
    let service =
        c.service.get_or_insert_with(|| format!("{}/{}", havis_live::transport::DEFAULT_PREFIX, std::process::id()));
    eprintln!("live: service {service}, output {}", files.dir().display());
    let deadline = Instant::now() + max_wall + Duration::from_secs(5);
    let base = c.args();
    let mut mon_args = base.clone();
    mon_args.extend(["--out".into(), staging.display().to_string()]);
    let mut children: Vec<(&str, Child)> = Vec::new();
    let mut failed = None;
    // Two subscribers of each stream: the sensor samples go to the controller and the
    // monitor, the commands to the plant and the monitor.
    let mut ctl_args = base.clone();
    ctl_args.extend(["--subscribers".into(), "2".into()]);
    let mut plant_args = base.clone();
    plant_args.extend(["--subscribers".into(), "2".into()]);
    // The controller's stdout (its digest line) is held back until the run is known good: a
    // digest of a failed run is not the run's digest.
    let mut digest_reader = None;
    for (role, args) in [("monitor", &mon_args), ("controller", &ctl_args), ("plant", &plant_args)] {
        match spawn(role, args, role == "controller") {
            Ok(mut ch) => {
                if let Some(so) = ch.stdout.take() {
                    digest_reader = Some(std::thread::spawn(move || {
                        use std::io::BufRead;
                        std::io::BufReader::new(so).lines().map_while(Result::ok).collect::<Vec<String>>()
                    }));
                }
                children.push((role, ch))
            }
            Err(e) => {
                failed = Some(havis_sim::error::chain(&*e));
                break;
            }
        }
    }
    // Plant and controller first, then the monitor (it stops at the plant's end marker).
    let order: Vec<usize> = [2usize, 1, 0].into_iter().filter(|i| *i < children.len()).collect();
    'outer: for idx in order {
        if failed.is_some() {
            break;
        }
        loop {
            if interrupt::requested() {
                break 'outer;
            }
            let (name, ch) = &mut children[idx];
            match ch.try_wait() {
                Ok(Some(st)) => {
                    if !st.success() {
                        failed.get_or_insert(child_failure(name, st));
                    }
                    break;
                }
                Ok(None) if Instant::now() > deadline => {
                    failed.get_or_insert(format!("{name} still running at the time bound"));
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(10)),
                Err(e) => {
                    failed.get_or_insert(format!("{name}: {e}"));
                    break;
                }
            }
        }
    }
    let digest = |ok: bool| {
        let lines = digest_reader.map(|h| h.join().unwrap_or_default()).unwrap_or_default();
        if ok {
            for l in lines {
                println!("{l}");
            }
        } else if !lines.is_empty() {
            eprintln!("live: the controller's digest is withheld: the run did not complete");
        }
    };
    if let Some(sig) = interrupt::signal() {
        // Forward the signal (SIGHUP as SIGTERM: the children have no terminal to lose).
        let fwd = if sig == libc::SIGINT { libc::SIGINT } else { libc::SIGTERM };
        eprintln!("live: {} received: stopping the {} processes", interrupt::name(sig), children.len());
        stop(&mut children, fwd, Duration::from_secs(5));
        digest(false);
        let st = RunStatus::interrupted(interrupt::name(sig), "stopped by the signal");
        for p in settle_log(&files, &staging, &st)? {
            eprintln!("live: left {}", p.display());
        }
        return Ok(interrupt::exit_code());
    }
    stop(&mut children, libc::SIGTERM, Duration::from_secs(2));
    digest(failed.is_none());
    match failed {
        Some(f) => {
            let st = RunStatus { complete: false, interrupted_by: None, interrupted_at: Some(format!("error: {f}")) };
            let left = settle_log(&files, &staging, &st)?;
            let left: Vec<String> = left.iter().map(|p| p.display().to_string()).collect();
            bail!("live: {f}{}", if left.is_empty() { String::new() } else { format!("; left {}", left.join(", ")) })
        }
        None => {
            for p in settle_log(&files, &staging, &RunStatus::complete())? {
                eprintln!("live: wrote {}", p.display());
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
