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

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Child, Command, ExitCode};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use havis_live::controller::ControllerOpts;
use havis_live::plant::PlantOpts;
use havis_live::Clock;

/// Arguments of `havis live`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    role: Option<Role>,
    #[command(flatten)]
    common: Common,
    /// MCAP file written by the monitor.
    #[arg(long, default_value = "live.mcap")]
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
        /// MCAP file to write.
        #[arg(long, default_value = "live.mcap")]
        out: PathBuf,
    },
}

#[derive(clap::Args, Clone, Debug)]
struct Common {
    /// Service prefix (`<prefix>/sensor`, `<prefix>/command`); unique per concurrent run.
    #[arg(long, default_value = havis_live::transport::DEFAULT_PREFIX)]
    service: String,
    /// `lockstep` (deterministic, as fast as possible) or `realtime`.
    #[arg(long, default_value = "lockstep")]
    clock: String,
    /// Sampling rate, Hz (lockstep: 2000 for the digest).
    #[arg(long, default_value_t = 2000.0)]
    rate: f64,
    /// Realtime run length, s (lockstep runs the digest's 6000 steps unless --steps).
    #[arg(long, default_value_t = 3.0)]
    duration: f64,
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
    /// Subscribers to wait for at the start: plant, sensor subscribers before the first
    /// sample; controller, command subscribers before its publisher is created.
    #[arg(long, default_value_t = 1)]
    subscribers: usize,
}

impl Common {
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
        if !(self.duration > 0.0 && self.duration <= 3600.0) {
            bail!("--duration must be in (0, 3600] s");
        }
        Ok(match (self.steps, self.clock()?) {
            (Some(n), _) => n,
            (None, Clock::Lockstep) => havis_firmware::digest::RunPlan::REFERENCE.steps as u64,
            (None, Clock::Realtime) => (self.duration * self.rate).round() as u64,
        })
    }
    /// Upper bound of a run's wall time.
    fn max_wall(&self) -> anyhow::Result<Duration> {
        let steps = self.steps()? as f64;
        Ok(Duration::from_secs_f64(steps / self.rate * 1.5 + self.start_timeout + 10.0))
    }
    fn args(&self) -> Vec<String> {
        let mut v = vec![
            "--service".into(),
            self.service.clone(),
            "--clock".into(),
            self.clock.clone(),
            "--rate".into(),
            self.rate.to_string(),
            "--duration".into(),
            self.duration.to_string(),
            "--give-up-ms".into(),
            self.give_up_ms.to_string(),
            "--start-timeout".into(),
            self.start_timeout.to_string(),
        ];
        if let Some(s) = self.steps {
            v.extend(["--steps".into(), s.to_string()]);
        }
        if let Some(t) = self.timeout_ms {
            v.extend(["--timeout-ms".into(), t.to_string()]);
        }
        v
    }
}

/// Run `havis live`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    match a.role {
        Some(Role::Plant(c)) => plant(&c),
        Some(Role::Controller(c)) => controller(&c),
        Some(Role::Monitor { common, out }) => monitor(&common, &out),
        None => all(&a.common, &a.out),
    }
}

fn plant(c: &Common) -> anyhow::Result<ExitCode> {
    let clock = c.clock()?;
    let o = PlantOpts {
        prefix: c.service.clone(),
        clock,
        rate_hz: c.rate,
        steps: c.steps()?,
        cmd_timeout: Duration::from_millis(c.timeout_ms.unwrap_or(1000)),
        start_timeout: Duration::from_secs_f64(c.start_timeout),
        subscribers: c.subscribers,
        lost_after: 2,
    };
    let r = havis_live::plant::run(&o)?;
    eprintln!("{r} clock={} rate_hz={}", c.clock, c.rate);
    Ok(ExitCode::SUCCESS)
}

fn controller(c: &Common) -> anyhow::Result<ExitCode> {
    let clock = c.clock()?;
    let default_timeout = match clock {
        Clock::Lockstep => Duration::from_millis(1000),
        Clock::Realtime => Duration::from_secs_f64(10.0 / c.rate),
    };
    let o = ControllerOpts {
        prefix: c.service.clone(),
        clock,
        rate_hz: c.rate,
        steps: c.steps()?,
        max_wall: c.max_wall()?,
        timeout: c.timeout_ms.map(Duration::from_millis).unwrap_or(default_timeout),
        start_timeout: Duration::from_secs_f64(c.start_timeout),
        give_up: Duration::from_millis(c.give_up_ms),
        subscribers: c.subscribers,
    };
    let r = havis_live::controller::run(&o)?;
    if let Some(d) = r.digest {
        println!("{}", havis_firmware::digest::DigestLine(d));
    }
    eprintln!("{r}");
    Ok(if r.gave_up { ExitCode::from(3) } else { ExitCode::SUCCESS })
}

fn monitor(c: &Common, out: &std::path::Path) -> anyhow::Result<ExitCode> {
    let mut meta = BTreeMap::new();
    meta.insert("clock".to_owned(), c.clock.clone());
    meta.insert("rate_hz".to_owned(), c.rate.to_string());
    meta.insert("service".to_owned(), c.service.clone());
    let r = havis_live::monitor::run(&c.service, out, c.max_wall()?, meta)?;
    eprintln!("{r} file={}", out.display());
    Ok(ExitCode::SUCCESS)
}

fn spawn(role: &str, args: &[String]) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("own executable")?;
    Command::new(exe).arg("live").arg(role).args(args).spawn().with_context(|| format!("start the {role}"))
}

fn stop(children: &mut [(&str, Child)]) {
    for (_, ch) in children.iter_mut() {
        if matches!(ch.try_wait(), Ok(None)) {
            havis_live::terminate(ch.id());
        }
    }
    let t = Instant::now() + Duration::from_secs(2);
    for (_, ch) in children.iter_mut() {
        while matches!(ch.try_wait(), Ok(None)) && Instant::now() < t {
            std::thread::sleep(Duration::from_millis(10));
        }
        if matches!(ch.try_wait(), Ok(None)) {
            let _ = ch.kill();
            let _ = ch.wait();
        }
    }
}

fn all(c: &Common, out: &std::path::Path) -> anyhow::Result<ExitCode> {
    c.clock()?;
    let deadline = Instant::now() + c.max_wall()? + Duration::from_secs(5);
    let base = c.args();
    let mut mon_args = base.clone();
    mon_args.extend(["--out".into(), out.display().to_string()]);
    let mut children: Vec<(&str, Child)> = Vec::new();
    children.push(("monitor", spawn("monitor", &mon_args)?));
    // Two subscribers of each stream: the sensor samples go to the controller and the
    // monitor, the commands to the plant and the monitor.
    let mut ctl_args = base.clone();
    ctl_args.extend(["--subscribers".into(), "2".into()]);
    children.push(("controller", spawn("controller", &ctl_args)?));
    let mut plant_args = base.clone();
    plant_args.extend(["--subscribers".into(), "2".into()]);
    children.push(("plant", spawn("plant", &plant_args)?));
    let mut failed = None;
    // Plant and controller first, then the monitor (it stops at the plant's end marker).
    for idx in [2usize, 1, 0] {
        loop {
            let (name, ch) = &mut children[idx];
            match ch.try_wait() {
                Ok(Some(st)) => {
                    if !st.success() {
                        failed.get_or_insert(format!("{name} exited with {st}"));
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
        if failed.is_some() {
            break;
        }
    }
    stop(&mut children);
    match failed {
        Some(f) => bail!("live: {f}"),
        None => Ok(ExitCode::SUCCESS),
    }
}
