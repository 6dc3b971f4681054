//! `--rt`: real-time scheduling for the plant and controller processes.
//!
//! # Design
//! Three requests to the OS, each tried on its own and each reported plainly (granted, or
//! refused with the OS's reason), since a refused one still leaves a working, only less
//! punctual, loop:
//! - `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page fault in the loop;
//! - `sched_setscheduler(SCHED_FIFO, priority)`: the loop preempts ordinary processes. Linux
//!   keeps 5 % of every second for non-real-time tasks (`sched_rt_runtime_us`), so a spinning
//!   loop cannot lock the machine;
//! - `sched_setaffinity` to one CPU: plant and controller on different cores, no migration.
//!
//! The monitor asks for SCHED_FIFO too, at [`MONITOR_PRIORITY`], below the loop and unpinned:
//! the loop preempts it, but the ordinary processes of a shared machine do not (measured at
//! 10 kHz with four other builds running, load average 11: as an ordinary process it lost
//! 4 % of the sensor samples to its full buffer, 17 % with a 70 us spin budget). It sleeps
//! when idle, so it cannot hold a core.
//!
//! Needs root or `CAP_SYS_NICE` / `CAP_IPC_LOCK` (or `ulimit -r` / `-l`); a container may
//! refuse even root.

use std::fmt;

pub use crate::error::RtRefusal;

/// SCHED_FIFO priority of the plant and the controller (1..=99; kernel threads such as the
/// watchdog run at 99).
pub const PRIORITY: i32 = 80;
/// SCHED_FIFO priority of the monitor: below the loop, above every ordinary process.
pub const MONITOR_PRIORITY: i32 = 10;

/// What the OS granted.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RtReport {
    /// `Ok(())` or the OS's refusal of `mlockall`.
    pub mlock: Result<(), RtRefusal>,
    /// Of `sched_setscheduler(SCHED_FIFO)`.
    pub fifo: Result<(), RtRefusal>,
    /// Of `sched_setaffinity`, with the CPU asked for (`None`: not asked).
    pub pin: Option<(usize, Result<(), RtRefusal>)>,
    /// The SCHED_FIFO priority asked for.
    pub priority: i32,
}

impl RtReport {
    /// Everything asked for was granted.
    pub fn all_granted(&self) -> bool {
        self.mlock.is_ok() && self.fifo.is_ok() && self.pin.as_ref().is_none_or(|(_, r)| r.is_ok())
    }
}

fn show(r: &Result<(), RtRefusal>) -> String {
    match r {
        Ok(()) => "granted".to_owned(),
        Err(e) => format!("REFUSED ({e})"),
    }
}

impl fmt::Display for RtReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "rt: SCHED_FIFO priority {} {}; memory lock {}", self.priority, show(&self.fifo), show(&self.mlock))?;
        if let Some((cpu, r)) = &self.pin {
            write!(f, "; pinned to CPU {cpu} {}", show(r))?;
        }
        if !self.all_granted() {
            write!(f, " -> running with what was granted")?;
        }
        Ok(())
    }
}

fn os_result(rc: libc::c_int) -> Result<(), RtRefusal> {
    if rc == 0 {
        Ok(())
    } else {
        let e = std::io::Error::last_os_error();
        let hint = match e.raw_os_error() {
            Some(libc::EPERM) => ": needs root or CAP_SYS_NICE / CAP_IPC_LOCK, or a higher ulimit -r / -l",
            Some(libc::ENOMEM) => ": the locked-memory limit (ulimit -l) is too small",
            _ => "",
        };
        Err(RtRefusal::Os { error: e.to_string(), hint })
    }
}

/// Number of CPUs this process may run on.
pub fn cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Ask for real-time scheduling (SCHED_FIFO at `priority`) of the calling process, pinned to
/// `cpu` if given.
pub fn apply(priority: i32, cpu: Option<usize>) -> RtReport {
    // SAFETY: mlockall takes only flags and has no memory-safety preconditions.
    let mlock = os_result(unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) });
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: pid 0 is the calling process; `param` is a valid, initialised sched_param that
    // outlives the call.
    let fifo = os_result(unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) });
    let pin = cpu.map(|c| {
        // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes inside it (c is checked
        // against the set's size); pid 0 is the calling process and the size is the set's.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if c >= 8 * std::mem::size_of::<libc::cpu_set_t>() {
                return (c, Err(RtRefusal::CpuOutOfRange(c)));
            }
            libc::CPU_SET(c, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        (c, os_result(r))
    });
    RtReport { mlock, fifo, pin, priority }
}
