//! Live loop: plant simulator, controller and monitor as separate processes over iceoryx2.
//!
//! # Design
//! - Two streams per run, named `<prefix>/sensor` ([`SensorSample`], plant -> controller and
//!   monitor) and `<prefix>/command` ([`CommandSample`], controller -> plant and monitor),
//!   each a publish-subscribe service with an event service `<prefix>/<leaf>/ready` beside it
//!   that is notified after every sample. Payloads are `#[repr(C)]`, fixed size, `ZeroCopySend` with a stable
//!   `type_name`, so a Python subscriber (PyPI `iceoryx2`) can read them by name and size.
//! - The controller runs the unchanged firmware [`havis_firmware::sampling::SamplingLoop`]
//!   with the digest's reference controller through [`hal::IpcHal`], an implementation of the
//!   firmware HAL traits: `wait_next` receives a sample, `read` returns its codes, `write`
//!   publishes the command.
//! - The plant is the digest's [`havis_core::sim::SilRig`] (`reference_rig`). Two clocks:
//!   *lockstep* (the plant waits for command `k` before integrating period `k`: deterministic,
//!   bit-identical to `havis digest`) and *realtime* (the plant publishes at the sampling rate;
//!   a command that is not there when the next sample is due is a deadline miss).
//! - Every wait is bounded and event-driven: the plant and the controller block in the OS
//!   until the peer's notification, the deadline or a signal ([`transport::Waiter`]; an
//!   optional spin budget, 50 us with `--rt` and none otherwise, is weighed there with the
//!   measurements); the stop flag of the process's signal handler cuts every wait short;
//!   nothing in the per-sample path allocates or panics. A role whose peer never appears
//!   refuses to run (an error, not an empty run), and a second plant or controller on a
//!   service in use is refused. Faults: a silent controller (`lost_after` periods, default 2)
//!   -> the plant applies 0 V and says so, and resumes when commands come back; a silent
//!   plant -> the read fails, the sampling loop's sensor monitor drives 0 V and the controller
//!   says so; dead nodes of killed processes are cleaned up on start
//!   ([`transport::cleanup_dead_nodes`]); sequence
//!   gaps are counted on every subscriber.

pub mod controller;
pub mod error;
pub mod hal;
pub mod monitor;
pub mod plant;
pub mod rt;
pub mod stats;
pub mod transport;

use iceoryx2::prelude::ZeroCopySend;

/// `SensorSample::flags`: the plant's stream ends with this sample (it carries no data).
pub const FLAG_END: u32 = 1;
/// `SensorSample::flags`: the plant considers the controller lost and applies 0 V.
pub const FLAG_CONTROLLER_LOST: u32 = 2;

/// `CommandSample::flags`: the controller has no plant (read failed); the code is 0.
pub const FLAG_PLANT_LOST: u32 = 1;

/// One sample of the plant: the two ADC codes for the controller plus the true state for the
/// monitor. Published once per sample period, `seq` counting from 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("havis_live::SensorSample")]
#[repr(C)]
pub struct SensorSample {
    /// Sample number, from 0 within a plant run.
    pub seq: u64,
    /// Simulation time of the sample, ns.
    pub t_ns: u64,
    /// ADC codes `[base, mass]`.
    pub adc: [i32; 2],
    /// [`FLAG_END`], [`FLAG_CONTROLLER_LOST`].
    pub flags: u32,
    /// Deadline misses so far (realtime clock; 0 in lockstep).
    pub missed: u32,
    /// Round-trip latency of the last command received (publish of its sample -> receipt), ns.
    pub latency_ns: u64,
    /// Sequence number that `latency_ns` belongs to (`u64::MAX`: none yet).
    pub latency_seq: u64,
    /// True plant motion: base x0, x0', x0'', mass x1, x1', x1'' (SI).
    pub state: [f64; 6],
    /// Coil voltage applied during the period that starts at this sample, V.
    pub v_applied: f64,
    /// Excitation frequency, Hz.
    pub freq_hz: f64,
    /// Excitation amplitude, m.
    pub amplitude_m: f64,
}

/// One command of the controller, answering the sensor sample with the same `seq`.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("havis_live::CommandSample")]
#[repr(C)]
pub struct CommandSample {
    /// The sensor sample this answers.
    pub seq: u64,
    /// Its simulation time, ns.
    pub t_ns: u64,
    /// DAC code written.
    pub dac: i32,
    /// [`FLAG_PLANT_LOST`].
    pub flags: u32,
    /// Linear output V_L, V.
    pub v_l: f32,
    /// Network output V_N, V.
    pub v_n: f32,
    /// Command V after saturation, V.
    pub v: f32,
    /// Controller fault count.
    pub health: u32,
}

/// The two clocks of the live loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// The plant waits for each command; as fast as possible, deterministic.
    Lockstep,
    /// The plant publishes at the sampling rate and counts deadline misses.
    Realtime,
}

impl Clock {
    /// Parse `lockstep` / `realtime`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "lockstep" => Some(Self::Lockstep),
            "realtime" => Some(Self::Realtime),
            _ => None,
        }
    }
}

/// Ask process `pid` to stop (SIGTERM); the live processes finish their files and exit.
pub fn terminate(pid: u32) {
    send_signal(pid, libc::SIGTERM);
}

/// Send signal `sig` to process `pid` (a child this process spawned).
pub fn send_signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) with a pid we spawned and a valid signal number has no memory effects.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}
