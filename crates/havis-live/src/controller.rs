//! The controller process: the unchanged firmware sampling loop on the IPC HAL.
//!
//! # Design
//! [`havis_firmware::sampling::SamplingLoop`] with the digest's reference controller
//! ([`havis_core::reference::reference_controller`]) steps through [`IpcHal`]. In lockstep
//! the run is [`havis_core::reference::RunPlan::REFERENCE`]'s number of steps and the digest
//! is computed exactly as `havis_firmware::digest::run` does (FNV-1a 64 over every commanded
//! `v`, then the network weights via [`DigestState`]); it is printed as the same
//! `digest: <16 hex>` line. In realtime the loop runs until the plant's end marker, the
//! duration bound, or `give_up` of plant silence (0 V is held meanwhile by the sampling
//! loop's sensor-fault path; the HAL reports it).
//!
//! With [`ControllerOpts::identify`] the law is the identification experiment of `havis
//! identify` instead: the planned coil multisine added to the passive isolator's 0 V
//! ([`havis_core::controller::excited::Excited`] around
//! [`havis_core::controller::Uncontrolled`], open loop as `havis identify --simulate`'s
//! default), so the monitor's `live.mcap` is a record `havis identify --record` accepts. Its
//! lockstep digest covers the commands only (the experiment has no learnt state).
//!
//! It refuses to start when another controller already publishes commands on the service,
//! and when its command subscribers (the plant, and the monitor if asked for) have not
//! appeared within `start_timeout`. The stop flag is polled at every step and in every wait.

use core::time::Duration;
use std::time::Instant;

use iceoryx2::prelude::PortFactory as _;

use havis_core::controller::excited::Excited;
use havis_core::controller::{ControlOutput, Controller, Uncontrolled};
use havis_core::reference::reference_controller;
use havis_firmware::digest::{DigestState, Fnv1a64};
use havis_firmware::sampling::{LoopConfig, LoopStats, SamplingLoop};

use crate::hal::{HalStats, IpcHal, Tap};
use crate::transport::{self, stopped, IpcError, Stop};
use crate::Clock;

/// Options of the controller process.
#[derive(Clone, Debug)]
pub struct ControllerOpts {
    /// Service prefix.
    pub prefix: String,
    /// Clock.
    pub clock: Clock,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Lockstep: steps to run (the digest's count).
    pub steps: u64,
    /// Upper bound of the run's wall time.
    pub max_wall: Duration,
    /// Silence after which the plant counts as lost.
    pub timeout: Duration,
    /// Wait for the first sample this long.
    pub start_timeout: Duration,
    /// Exit after the plant has been silent this long.
    pub give_up: Duration,
    /// Command subscribers (the plant, and the monitor if there is one) to wait for before
    /// the command publisher is created.
    pub subscribers: usize,
    /// Spin budget of a wait for the next sample ([`transport::Waiter`]).
    pub spin: Duration,
    /// Set to stop (signal).
    pub stop: Stop,
    /// Run the identification experiment: this excitation table (one period, V) added to
    /// 0 V, instead of the reference law.
    pub identify: Option<Vec<f32>>,
}

/// The identification experiment as the loop's controller: open loop plus the table.
struct Experiment(Excited<Uncontrolled, Vec<f32>>);

impl Controller for Experiment {
    fn compute(&mut self, acc_base: f32, acc_mass: f32) -> ControlOutput {
        self.0.compute(acc_base, acc_mass)
    }
    fn reset(&mut self) {
        self.0.reset()
    }
}

impl DigestState for Experiment {
    /// No learnt state: the commands, hashed by the run, are the whole digest.
    fn digest_state(&self, _h: &mut Fnv1a64) {}
}

/// What a controller run did.
#[derive(Clone, Copy, Debug, Default)]
pub struct ControllerReport {
    /// The lockstep digest (FNV-1a 64 as in `havis_firmware::digest`).
    pub digest: Option<u64>,
    /// The sampling loop's counters.
    pub loop_stats: LoopStats,
    /// The HAL's counters.
    pub hal: HalStats,
    /// The run ended because the plant was silent for `give_up`.
    pub gave_up: bool,
    /// DAC code written last.
    pub last_code: i32,
    /// Wall time, s.
    pub wall_s: f64,
    /// The run was stopped by the stop flag.
    pub interrupted: bool,
    /// CPU time of the process (user + system), s.
    pub cpu_s: f64,
}

impl core::fmt::Display for ControllerReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let (l, h) = (&self.loop_stats, &self.hal);
        write!(
            f,
            "controller: steps={} samples={} overruns={} sensor_fault_events={} faulted_samples={} gaps={} skipped={} \
             restarts={} plant_lost_events={} plant_lost_steps={} publish_errors={} wait_errors={} last_dac_code={} gave_up={} wall_s={:.3} \
             cpu_s={:.3} interrupted={}",
            l.steps,
            h.samples,
            l.overruns,
            l.sensor_fault_events,
            l.faulted_samples,
            h.gaps.gaps,
            h.skipped,
            h.gaps.restarts,
            h.plant_lost_events,
            h.plant_lost_steps,
            h.publish_errors,
            h.wait_errors,
            self.last_code,
            self.gave_up,
            self.wall_s,
            self.cpu_s,
            self.interrupted
        )
    }
}

/// Run the controller process.
pub fn run(o: &ControllerOpts) -> Result<ControllerReport, IpcError> {
    let (node, cleaned) = transport::node("havis-controller")?;
    if cleaned > 0 {
        eprintln!("controller: cleaned up {cleaned} dead node(s)");
    }
    let sensor = transport::open_sensor(&node, &o.prefix)?;
    let command = transport::open_command(&node, &o.prefix)?;
    let (sub, waiter) = sensor.inlet(transport::LOOP_BUFFER, o.spin, o.stop)?;
    transport::precise_timers();
    // Create the publisher only once its subscribers exist, so that none misses the first
    // commands.
    let ready = transport::poll_until(Instant::now() + o.start_timeout, Duration::from_millis(1), || {
        stopped(o.stop) || command.data.dynamic_config().number_of_subscribers() >= o.subscribers
    });
    if stopped(o.stop) {
        eprintln!("controller: stop requested (signal) while waiting for the plant; nothing run");
        return Ok(ControllerReport { interrupted: true, ..ControllerReport::default() });
    }
    if !ready {
        return Err(IpcError::NoPeer {
            role: "controller",
            peer: "plant",
            prefix: o.prefix.clone(),
            timeout_s: o.start_timeout.as_secs_f64(),
            counts: format!(
                "{} of {} command subscribers",
                command.data.dynamic_config().number_of_subscribers(),
                o.subscribers
            ),
        });
    }
    let publishers = || command.data.dynamic_config().number_of_publishers();
    transport::refuse_second(publishers(), "controller", &o.prefix, "command")?;
    let publ = command.outlet()?;
    // Two controllers started at the same instant both got past the check: both refuse.
    transport::refuse_second(publishers() - 1, "controller", &o.prefix, "command")?;
    let cfg = LoopConfig { sample_rate_hz: o.rate_hz as f32, ..LoopConfig::REFERENCE };
    match &o.identify {
        Some(table) => {
            let e = Excited::new(Uncontrolled, table.clone(), cfg.v_limit_v)
                .map_err(|e| IpcError::setup("controller", e))?;
            drive(o, Tap::new(Experiment(e)), cfg, sub, waiter, publ)
        }
        None => {
            let law = reference_controller(cfg.sample_rate_hz as f64).map_err(|e| IpcError::setup("controller", e))?;
            drive(o, Tap::new(law), cfg, sub, waiter, publ)
        }
    }
}

/// The sampling loop on the IPC HAL with `ctrl`, until the run's end.
fn drive<C: Controller + DigestState>(
    o: &ControllerOpts,
    ctrl: Tap<C>,
    cfg: LoopConfig,
    sub: transport::SensorSub,
    waiter: transport::Waiter,
    publ: transport::CommandOutlet,
) -> Result<ControllerReport, IpcError> {
    let probe = ctrl.probe();
    let mut lp = SamplingLoop::new(ctrl, cfg).map_err(|e| IpcError::setup("loop", e))?;
    let period = match o.clock {
        Clock::Lockstep => None,
        Clock::Realtime => Some(Duration::from_secs_f64(1.0 / o.rate_hz)),
    };
    let mut hal = IpcHal::new(sub, waiter, publ, probe, period, o.timeout, o.start_timeout, cfg.v_limit_v, o.stop);
    let start = Instant::now();
    let mut r = ControllerReport::default();
    match o.clock {
        Clock::Lockstep => {
            let mut h = Fnv1a64::new();
            for _ in 0..o.steps {
                let out = lp.step(&mut hal);
                if stopped(o.stop) {
                    r.interrupted = true;
                    break;
                }
                if hal.ended() || start.elapsed() > o.max_wall {
                    break;
                }
                h.write_f32(out.v_cmd);
                if hal.plant_lost() && hal.silent_for(start) > o.give_up {
                    r.gave_up = true;
                    break;
                }
            }
            lp.controller().digest_state(&mut h);
            r.digest = Some(h.finish());
        }
        Clock::Realtime => loop {
            lp.step(&mut hal);
            if stopped(o.stop) {
                r.interrupted = true;
                break;
            }
            if hal.ended() || start.elapsed() > o.max_wall {
                break;
            }
            if hal.plant_lost() && hal.silent_for(start) > o.give_up {
                r.gave_up = true;
                break;
            }
        },
    }
    r.loop_stats = *lp.stats();
    r.hal = hal.stats();
    r.last_code = hal.last_code().0;
    r.wall_s = start.elapsed().as_secs_f64();
    // As the plant: the monitor may not have drained the commands yet, and they go away with
    // this publisher (seen: a lockstep run whose monitor got none of the 6000 commands).
    std::thread::sleep(transport::LINGER);
    r.cpu_s = transport::cpu_time().as_secs_f64();
    Ok(r)
}
