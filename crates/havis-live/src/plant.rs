//! The plant process: the digest's SIL rig, published sample by sample.
//!
//! # Design
//! The rig is the `havis digest` scenario's ([`havis_core::reference::reference_rig`]: its
//! plant under the exact 10 Hz sine, its sensors) at the chosen rate, or with `--excitation`
//! the same plant driven by a generated floor from the evaluation's generators
//! ([`live_plant`]). Per sample `k`: integrate period `k-1` (`advance`, not before the first),
//! read the ADC pair, publish [`SensorSample`] `k`, then take command `k`:
//! - lockstep: wait for it (bounded by `cmd_timeout`), as fast as the two processes go. The
//!   order is exactly the firmware SIL HAL's, so the controller's digest equals `havis digest`;
//! - realtime: sample `k` is published at `t0 + k T`; command `k` must arrive before
//!   `t0 + (k+1) T`, else it is a deadline miss (the previous command stays latched, as on a
//!   board whose DAC holds). After `lost_after` consecutive misses (`--lost-after-periods`,
//!   default 2 sample periods without a command) the controller counts as lost: the plant
//!   applies 0 V, logs it, and resumes with the first command that answers the current sample.
//!
//! Start and stop: the plant refuses to start (an error, so a non-zero exit) when another plant
//! already publishes on the service, and when its controller (and the subscribers asked for)
//! have not appeared within `start_timeout`: a plant without controller would only produce
//! lost samples. In lockstep a controller silent for `give_up` ends the run (`gave_up`). The
//! stop flag is polled at every sample and in every wait. Waits for a command block until the
//! controller's notification or the deadline ([`crate::transport::Waiter`], spinning first for
//! the spin budget if one is given); the realtime pacing sleeps until the sample is due,
//! spinning only the last spin budget of it.
//!
//! Round-trip latency = publish of sample `k` -> receipt of command `k` (plant's monotonic
//! clock), late commands included. Commands flagged [`FLAG_PLANT_LOST`] are ignored.

use core::time::Duration;
use std::time::Instant;

use havis_core::params::PlantParams;
use havis_core::plant::driven::{DrivenPlant, DEFAULT_SUBSTEPS};
use havis_core::plant::linear::LinearPlant;
use havis_core::plant::{Plant, PlantOutputs};
use havis_core::reference::reference_plant;
use havis_core::sim::{SensorConfig, SilRig};
use havis_firmware::hal::DacCode;
use havis_firmware::sampling::LoopConfig;
use havis_sim::config::{Excitation, Scenario};
use havis_sim::source::AnySource;
use iceoryx2::prelude::PortFactory as _;

use crate::stats::LatencyHist;
use crate::transport::{self, sleep_until, stopped, CommandSub, GapCounter, IpcError, SensorOutlet, Stop};
use crate::{Clock, SensorSample, FLAG_CONTROLLER_LOST, FLAG_END, FLAG_PLANT_LOST};

/// Options of the plant process.
#[derive(Clone, Debug)]
pub struct PlantOpts {
    /// Service prefix.
    pub prefix: String,
    /// Clock.
    pub clock: Clock,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Samples to run.
    pub steps: u64,
    /// Lockstep: wait this long for a command before applying 0 V.
    pub cmd_timeout: Duration,
    /// Wait this long for the controller (and monitor) before the first sample.
    pub start_timeout: Duration,
    /// Sensor subscribers to wait for before the first sample (controller + monitor = 2).
    pub subscribers: usize,
    /// Consecutive misses after which the controller counts as lost (realtime).
    pub lost_after: u32,
    /// Lockstep: end the run when the controller has been silent this long.
    pub give_up: Duration,
    /// Spin budget of a wait ([`transport::Waiter`]; the last `spin` of the pacing sleep too).
    pub spin: Duration,
    /// Set to stop (signal).
    pub stop: Stop,
    /// Base motion: `None` for the digest's exact sine, or a generated floor (the scenario's
    /// `[excitation]` kinds `vc`, `random`, `multisine`; records are `havis evaluate`'s).
    pub base: Option<Excitation>,
}

/// The live plant's model: the digest's exactly discretised 1-DOF plant under its sine, or the
/// same plant driven by a generated floor ([`havis_core::plant::driven`]).
// One per run, built once: boxing the sine plant would add a pointer chase per sample.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum LivePlant {
    /// The `havis digest` scenario's plant (bit-identical digest).
    Sine(LinearPlant),
    /// Driven by an [`AnySource`] at [`DEFAULT_SUBSTEPS`] nodes per period.
    Driven(Box<DrivenPlant<AnySource<'static>>>),
}

macro_rules! live {
    ($self:ident, $p:ident => $e:expr) => {
        match $self {
            LivePlant::Sine($p) => $e,
            LivePlant::Driven($p) => $e,
        }
    };
}

impl Plant for LivePlant {
    fn step(&mut self, v_volts: f64) {
        live!(self, p => p.step(v_volts))
    }
    fn outputs(&self) -> PlantOutputs {
        live!(self, p => p.outputs())
    }
    fn excitation(&self) -> havis_core::excitation::Excitation {
        live!(self, p => p.excitation())
    }
    fn base_kind(&self) -> &'static str {
        live!(self, p => p.base_kind())
    }
    fn time_s(&self) -> f64 {
        live!(self, p => p.time_s())
    }
    fn sample_period_s(&self) -> f64 {
        live!(self, p => p.sample_period_s())
    }
    fn reset(&mut self) {
        live!(self, p => p.reset())
    }
}

/// The plant of a run: the reference sine plant, or the reference plant driven by `base`.
pub fn live_plant(cfg: &LoopConfig, base: Option<&Excitation>) -> Result<LivePlant, IpcError> {
    let Some(x) = base else {
        return reference_plant(cfg.sample_rate_hz as f64).map(LivePlant::Sine).map_err(|e| IpcError::setup("rig", e));
    };
    let mut scn = Scenario::reference();
    scn.sampling.rate_hz = cfg.sample_rate_hz as f64;
    scn.excitation = x.clone();
    scn.validate().map_err(|e| IpcError::setup("excitation", e))?;
    let fs = cfg.sample_rate_hz as f64;
    let src = havis_sim::source::build(&scn, fs * DEFAULT_SUBSTEPS as f64, None)
        .map_err(|e| IpcError::setup("excitation", havis_sim::error::chain(&e)))?;
    DrivenPlant::linear(&PlantParams::REFERENCE, fs, DEFAULT_SUBSTEPS, src)
        .map(|p| LivePlant::Driven(Box::new(p)))
        .map_err(|e| IpcError::setup("plant", format!("plant.{e}")))
}

/// What a plant run did.
#[derive(Clone, Debug, Default)]
pub struct PlantReport {
    /// Samples published.
    pub samples: u64,
    /// Wall time of the loop, s.
    pub wall_s: f64,
    /// Deadline misses while a controller was present (realtime).
    pub missed: u32,
    /// Commands that arrived after their deadline.
    pub late: u64,
    /// Times the controller was declared lost.
    pub lost_events: u32,
    /// Times it came back.
    pub back_events: u32,
    /// Samples run at 0 V because the controller was lost.
    pub lost_samples: u64,
    /// Longest run of consecutive lost samples.
    pub longest_lost: u64,
    /// Gaps in the command sequence.
    pub cmd_gaps: u64,
    /// Samples the plant itself published more than one period late (machine overload).
    pub plant_late: u64,
    /// Dead nodes cleaned up at start.
    pub cleaned: usize,
    /// Samples that could not be published or notified.
    pub publish_errors: u64,
    /// Failed blocking waits (the wait then polls).
    pub wait_errors: u64,
    /// CPU time of the process (user + system), s.
    pub cpu_s: f64,
    /// Round trip p50 / p99 / max, ns, and count.
    pub p50_ns: u64,
    /// p99, ns.
    pub p99_ns: u64,
    /// Max, ns.
    pub max_ns: u64,
    /// Round trips measured.
    pub latencies: u64,
    /// The run was stopped by the stop flag.
    pub interrupted: bool,
    /// Lockstep: the run ended because the controller was silent for `give_up`.
    pub gave_up: bool,
}

impl core::fmt::Display for PlantReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "plant: samples={} wall_s={:.3} samples_per_s={:.0} missed={} late={} lost_events={} back_events={} \
             lost_samples={} longest_lost={} cmd_gaps={} plant_late={} cleaned_dead_nodes={} publish_errors={} wait_errors={} latencies={} \
             p50_us={:.1} p99_us={:.1} max_us={:.1} cpu_s={:.3} interrupted={} gave_up={}",
            self.samples,
            self.wall_s,
            if self.wall_s > 0.0 { self.samples as f64 / self.wall_s } else { 0.0 },
            self.missed,
            self.late,
            self.lost_events,
            self.back_events,
            self.lost_samples,
            self.longest_lost,
            self.cmd_gaps,
            self.plant_late,
            self.cleaned,
            self.publish_errors,
            self.wait_errors,
            self.latencies,
            self.p50_ns as f64 / 1e3,
            self.p99_ns as f64 / 1e3,
            self.max_ns as f64 / 1e3,
            self.cpu_s,
            self.interrupted,
            self.gave_up,
        )
    }
}

const RING: usize = 1024;

struct Loop {
    rig: SilRig<LivePlant>,
    publ: SensorOutlet,
    sub: CommandSub,
    sent: Vec<(u64, Instant)>,
    hist: LatencyHist,
    gaps: GapCounter,
    r: PlantReport,
    lost: bool,
    lost_run: u64,
    last_latency: (u64, u64),
}

impl Loop {
    fn publish(&mut self, seq: u64, flags: u32) {
        let o = self.rig.plant().outputs();
        let e = self.rig.plant().excitation();
        let adc = if flags & FLAG_END != 0 {
            [0, 0]
        } else {
            let a = self.rig.read_adc();
            [a[0].0, a[1].0]
        };
        let s = SensorSample {
            seq,
            t_ns: (self.rig.plant().time_s() * 1e9).round() as u64,
            adc,
            flags: flags | if self.lost { FLAG_CONTROLLER_LOST } else { 0 },
            missed: self.r.missed,
            latency_ns: self.last_latency.1,
            latency_seq: self.last_latency.0,
            state: [o.x0, o.x0_dot, o.x0_ddot, o.x1, o.x1_dot, o.x1_ddot],
            v_applied: self.rig.applied_volts(),
            freq_hz: e.freq_hz,
            amplitude_m: e.amplitude_m,
        };
        let now = Instant::now();
        if let Some(slot) = self.sent.get_mut(seq as usize % RING) {
            *slot = (seq, now);
        }
        self.publ.send(s);
    }

    /// Drain commands; returns the DAC code of command `want` if it arrived.
    fn take(&mut self, want: u64, found: &mut Option<i32>) -> bool {
        while let Ok(Some(c)) = self.sub.receive() {
            let c = *c;
            if c.flags & FLAG_PLANT_LOST != 0 {
                continue;
            }
            let now = Instant::now();
            self.gaps.see(c.seq);
            if let Some((seq, t)) = self.sent.get(c.seq as usize % RING) {
                if *seq == c.seq {
                    let ns = now.duration_since(*t).as_nanos() as u64;
                    self.hist.add(ns);
                    self.last_latency = (c.seq, ns);
                }
            }
            if c.seq == want {
                *found = Some(c.dac);
            } else if c.seq < want {
                self.r.late = self.r.late.saturating_add(1);
            }
        }
        found.is_some()
    }

    fn command(&mut self, k: u64, code: Option<i32>) {
        match code {
            Some(c) => {
                self.rig.write_dac(DacCode(c));
                if self.lost {
                    self.lost = false;
                    self.lost_run = 0;
                    self.r.back_events = self.r.back_events.saturating_add(1);
                    eprintln!("plant: controller back at sample {k}");
                }
            }
            None => {
                if self.lost {
                    self.rig.write_dac(DacCode(0));
                    self.r.lost_samples = self.r.lost_samples.saturating_add(1);
                    self.lost_run = self.lost_run.saturating_add(1);
                    self.r.longest_lost = self.r.longest_lost.max(self.lost_run);
                }
            }
        }
    }

    fn declare_lost(&mut self, k: u64, why: &str) {
        if !self.lost {
            self.lost = true;
            self.r.lost_events = self.r.lost_events.saturating_add(1);
            eprintln!("plant: controller lost at sample {k} ({why}): applying 0 V");
        }
        self.rig.write_dac(DacCode(0));
    }
}

/// Run the plant process to completion.
pub fn run(o: &PlantOpts) -> Result<PlantReport, IpcError> {
    let (node, cleaned) = transport::node("havis-plant")?;
    let sensor = transport::open_sensor(&node, &o.prefix)?;
    let command = transport::open_command(&node, &o.prefix)?;
    transport::refuse_second(sensor.data.dynamic_config().number_of_publishers(), "plant", &o.prefix, "sensor")?;
    let publ = sensor.outlet()?;
    // Two plants started at the same instant both got past the check: both refuse.
    transport::refuse_second(sensor.data.dynamic_config().number_of_publishers() - 1, "plant", &o.prefix, "sensor")?;
    let (sub, mut waiter) = command.inlet(transport::LOOP_BUFFER, o.spin, o.stop)?;
    transport::precise_timers();
    let cfg = LoopConfig { sample_rate_hz: o.rate_hz as f32, ..LoopConfig::REFERENCE };
    let plant = live_plant(&cfg, o.base.as_ref())?;
    // The digest scenario's sensors (`havis_core::reference::reference_rig`).
    let rig = SilRig::new(plant, SensorConfig::REFERENCE).map_err(|e| IpcError::setup("rig", e))?;

    // Wait for the controller's command publisher, the sensor subscribers (controller and
    // monitor) and as many command subscribers (this plant and the monitor): a subscriber
    // only gets what is published after it exists, so starting earlier loses samples.
    let ready = transport::poll_until(Instant::now() + o.start_timeout, Duration::from_millis(1), || {
        stopped(o.stop)
            || (command.data.dynamic_config().number_of_publishers() >= 1
                && sensor.data.dynamic_config().number_of_subscribers() >= o.subscribers
                && command.data.dynamic_config().number_of_subscribers() >= o.subscribers)
    });
    if stopped(o.stop) {
        eprintln!("plant: stop requested (signal) while waiting for the controller; nothing run");
        return Ok(PlantReport { cleaned, interrupted: true, ..PlantReport::default() });
    }
    if !ready {
        return Err(IpcError::NoPeer {
            role: "plant",
            peer: "controller",
            prefix: o.prefix.clone(),
            timeout_s: o.start_timeout.as_secs_f64(),
            counts: format!(
                "command publishers {}, sensor subscribers {} of {}, command subscribers {} of {}",
                command.data.dynamic_config().number_of_publishers(),
                sensor.data.dynamic_config().number_of_subscribers(),
                o.subscribers,
                command.data.dynamic_config().number_of_subscribers(),
                o.subscribers
            ),
        });
    }
    let mut lp = Loop {
        rig,
        publ,
        sub,
        sent: vec![(u64::MAX, Instant::now()); RING],
        hist: LatencyHist::new(),
        gaps: GapCounter::default(),
        r: PlantReport { cleaned, ..PlantReport::default() },
        lost: false,
        lost_run: 0,
        last_latency: (u64::MAX, 0),
    };
    let period = Duration::from_secs_f64(1.0 / o.rate_hz);
    let t0 = Instant::now() + Duration::from_millis(1);
    let mut misses_run = 0u32;
    let mut k = 0u64;
    let mut last_cmd = Instant::now();
    let lost_why = format!("no command for {} sample period{}", o.lost_after, if o.lost_after == 1 { "" } else { "s" });
    while k < o.steps {
        if stopped(o.stop) {
            eprintln!("plant: stop requested (signal) at sample {k}");
            lp.r.interrupted = true;
            break;
        }
        match o.clock {
            Clock::Lockstep => {
                if k > 0 {
                    lp.rig.advance();
                }
                lp.publish(k, 0);
                let mut found = None;
                let now = Instant::now();
                waiter.until(now, now + o.cmd_timeout, || lp.take(k, &mut found));
                if found.is_none() {
                    if stopped(o.stop) {
                        continue;
                    }
                    lp.declare_lost(k, "no command within the timeout");
                    if last_cmd.elapsed() > o.give_up {
                        eprintln!(
                            "plant: controller silent for {:.1} s: giving up at sample {k}",
                            last_cmd.elapsed().as_secs_f64()
                        );
                        lp.r.gave_up = true;
                        lp.command(k, found);
                        k += 1;
                        break;
                    }
                } else {
                    last_cmd = Instant::now();
                }
                lp.command(k, found);
            }
            Clock::Realtime => {
                let due = t0 + period.mul_f64(k as f64);
                sleep_until(due, o.spin);
                if Instant::now() > due + period {
                    lp.r.plant_late = lp.r.plant_late.saturating_add(1);
                }
                if k > 0 {
                    lp.rig.advance();
                }
                lp.publish(k, 0);
                let next = due + period;
                let mut found = None;
                waiter.until(Instant::now(), next, || lp.take(k, &mut found));
                if found.is_none() {
                    if stopped(o.stop) {
                        continue;
                    }
                    if !lp.lost {
                        lp.r.missed = lp.r.missed.saturating_add(1);
                    }
                    misses_run = misses_run.saturating_add(1);
                    if misses_run >= o.lost_after {
                        lp.declare_lost(k, &lost_why);
                    }
                } else {
                    misses_run = 0;
                }
                lp.command(k, found);
            }
        }
        k += 1;
    }
    lp.r.wall_s = t0.elapsed().as_secs_f64().max(0.0);
    lp.r.samples = k;
    lp.publish(k, FLAG_END);
    // Late commands still in flight count toward the latency figures.
    let mut none = None;
    let now = Instant::now();
    waiter.until(now, now + Duration::from_millis(5), || lp.take(u64::MAX, &mut none));
    lp.r.cmd_gaps = lp.gaps.gaps;
    lp.r.p50_ns = lp.hist.quantile_ns(0.5);
    lp.r.p99_ns = lp.hist.quantile_ns(0.99);
    lp.r.max_ns = lp.hist.max_ns();
    lp.r.latencies = lp.hist.count();
    lp.r.publish_errors = lp.publ.errors;
    lp.r.wait_errors = waiter.errors;
    // A publisher's undelivered samples go with it: give the subscribers (the monitor may be
    // a whole lockstep run behind) time to drain before this process exits.
    std::thread::sleep(transport::LINGER);
    lp.r.cpu_s = transport::cpu_time().as_secs_f64();
    Ok(lp.r)
}
