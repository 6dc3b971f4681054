//! The firmware HAL traits over iceoryx2, for the controller process.
//!
//! # Design
//! [`IpcHal`] implements [`AdcPair`], [`Dac`] and [`SampleClock`] so that the unchanged
//! firmware [`havis_firmware::sampling::SamplingLoop`] runs on it:
//! - `wait_next` waits (bounded) for the next [`SensorSample`]; if several are queued it
//!   takes the newest and counts the others as skipped. `overrun` is raised when the next
//!   sample was already waiting when the loop asked for it: the previous command left after
//!   that sample's instant, i.e. after its deadline. It blocks until the plant's notification
//!   ([`crate::transport::Waiter`]); a spin budget, if given, is centred on the instant the
//!   next sample is due: in realtime that is the plant's schedule `t0 + k T` as seen here, the
//!   earliest `receipt - seq T` of the session (a late wake-up never moves it later, so the
//!   window does not drift behind the samples it is meant to catch).
//! - `read` returns the sample's codes; after a timeout (no plant) it fails with
//!   [`AdcError::Timeout`], which the sampling loop's sensor monitor turns into 0 V at the DAC.
//! - `write` publishes a [`CommandSample`] at once (output leaves before learning). The
//!   command carries V_L / V_N / V of the same step, taken from [`Tap`], a transparent
//!   wrapper of the controller that remembers its last output.
//!
//! No allocation or panic per sample; failures are counted.

use core::cell::Cell;
use core::time::Duration;
use std::rc::Rc;
use std::time::Instant;

use havis_core::controller::{ControlOutput, Controller};
use havis_firmware::digest::{DigestState, Fnv1a64};
use havis_firmware::hal::{AdcCode, AdcError, AdcPair, Dac, DacCode, SampleClock, Tick};

use crate::transport::{stopped, CommandOutlet, GapCounter, SensorSub, Stop, Waiter};
use crate::{CommandSample, SensorSample, FLAG_END, FLAG_PLANT_LOST};

/// A controller wrapper that records each `compute` output for the HAL (same behaviour and
/// digest as the wrapped controller).
#[derive(Clone, Debug)]
pub struct Tap<C> {
    inner: C,
    last: Rc<Cell<Option<ControlOutput>>>,
}

impl<C> Tap<C> {
    /// Wrap `inner`; hand [`Tap::probe`] to the HAL.
    pub fn new(inner: C) -> Self {
        Self { inner, last: Rc::default() }
    }
    /// The shared cell the HAL takes the last output from.
    pub fn probe(&self) -> Rc<Cell<Option<ControlOutput>>> {
        self.last.clone()
    }
    /// The wrapped controller.
    pub fn inner(&self) -> &C {
        &self.inner
    }
}

impl<C: Controller> Controller for Tap<C> {
    fn compute(&mut self, acc_base: f32, acc_mass: f32) -> ControlOutput {
        let o = self.inner.compute(acc_base, acc_mass);
        self.last.set(Some(o));
        o
    }
    fn learn(&mut self) {
        self.inner.learn()
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
}

impl<C: DigestState> DigestState for Tap<C> {
    fn digest_state(&self, h: &mut Fnv1a64) {
        self.inner.digest_state(h)
    }
}

/// Counters of the IPC HAL.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HalStats {
    /// Samples processed.
    pub samples: u64,
    /// Gaps in the received sensor sequence.
    pub gaps: GapCounter,
    /// Samples received but superseded by a newer one before they were processed.
    pub skipped: u64,
    /// Times the plant went silent (timeout).
    pub plant_lost_events: u32,
    /// Steps run without a plant (read failed, 0 V written).
    pub plant_lost_steps: u64,
    /// Commands that could not be published.
    pub publish_errors: u64,
    /// Receive errors.
    pub receive_errors: u64,
    /// Failed blocking waits (the wait then polls).
    pub wait_errors: u64,
}

/// The HAL of the controller process.
pub struct IpcHal {
    sub: SensorSub,
    waiter: Waiter,
    publ: CommandOutlet,
    probe: Rc<Cell<Option<ControlOutput>>>,
    current: Option<SensorSample>,
    last_seq: u64,
    last_t_ns: u64,
    last_rx: Option<Instant>,
    /// Realtime: the earliest `receipt - seq * period` of this plant session, i.e. the plant's
    /// sample schedule `t0 + k T` plus the smallest delivery delay seen.
    schedule: Option<Instant>,
    /// Expected period (realtime): the spin phase is placed where the next sample is due.
    period: Option<Duration>,
    timeout: Duration,
    start_timeout: Duration,
    v_limit: f32,
    plant_lost: bool,
    ended: bool,
    last_code: DacCode,
    stats: HalStats,
    stop: Stop,
}

impl IpcHal {
    /// A HAL on `sub` (woken by `waiter`) / `publ`; `timeout`: silence after which the plant
    /// counts as lost (`start_timeout` before the first sample); `period`: the sampling period
    /// if known; `stop` cuts every wait short.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        sub: SensorSub,
        waiter: Waiter,
        publ: CommandOutlet,
        probe: Rc<Cell<Option<ControlOutput>>>,
        period: Option<Duration>,
        timeout: Duration,
        start_timeout: Duration,
        v_limit: f32,
        stop: Stop,
    ) -> Self {
        Self {
            sub,
            waiter,
            publ,
            probe,
            current: None,
            last_seq: 0,
            last_t_ns: 0,
            last_rx: None,
            schedule: None,
            period,
            timeout,
            start_timeout,
            v_limit,
            plant_lost: false,
            ended: false,
            last_code: DacCode(0),
            stats: HalStats::default(),
            stop,
        }
    }

    /// The plant sent its end-of-stream sample.
    pub fn ended(&self) -> bool {
        self.ended
    }
    /// No sample within the timeout (0 V is being held).
    pub fn plant_lost(&self) -> bool {
        self.plant_lost
    }
    /// The last DAC code written.
    pub fn last_code(&self) -> DacCode {
        self.last_code
    }
    /// Counters.
    pub fn stats(&self) -> HalStats {
        HalStats { publish_errors: self.publ.errors, wait_errors: self.waiter.errors, ..self.stats }
    }
    /// Time since the last sample was received (since start if none).
    pub fn silent_for(&self, start: Instant) -> Duration {
        self.last_rx.unwrap_or(start).elapsed()
    }

    /// Drain `sub`; keep the newest data sample. Returns whether one was found (or the end
    /// marker, which sets `ended`). Takes the fields it needs, so that the waiter can run it.
    fn drain(sub: &SensorSub, stats: &mut HalStats, ended: &mut bool, found: &mut Option<SensorSample>) -> bool {
        loop {
            match sub.receive() {
                Ok(Some(s)) => {
                    let s = *s;
                    if s.flags & FLAG_END != 0 {
                        *ended = true;
                        return true;
                    }
                    stats.gaps.see(s.seq);
                    if found.is_some() {
                        stats.skipped = stats.skipped.saturating_add(1);
                    }
                    *found = Some(s);
                }
                Ok(None) => return found.is_some(),
                Err(_) => {
                    stats.receive_errors = stats.receive_errors.saturating_add(1);
                    return found.is_some();
                }
            }
        }
    }
}

impl SampleClock for IpcHal {
    fn wait_next(&mut self) -> Tick {
        // Lockstep has no deadline: the plant publishes the next sample as soon as the command
        // is out, while the loop is still learning.
        let overrun = self.period.is_some() && self.current.is_some() && self.sub.has_samples().unwrap_or(false);
        let now = Instant::now();
        let timeout = if self.last_rx.is_some() { self.timeout } else { self.start_timeout };
        // Spin (if at all) where the next sample is due: centred on the plant's schedule in
        // realtime, at once in lockstep (the plant answers as soon as the command is out).
        let spin_from = match (self.period, self.schedule) {
            (Some(p), Some(t0)) => {
                let due = t0 + p.mul_f64(self.last_seq.saturating_add(1) as f64);
                due.checked_sub(self.waiter.spin() / 2).unwrap_or(now).max(now)
            }
            _ => now,
        };
        let deadline = now + timeout;
        let mut found = None;
        let stop = self.stop;
        let (sub, stats, ended) = (&self.sub, &mut self.stats, &mut self.ended);
        let got = self.waiter.until(spin_from, deadline, || Self::drain(sub, stats, ended, &mut found));
        self.current = None;
        if found.is_none() && !self.ended && stopped(stop) {
            // Stopping: no sample, but not a lost plant either (the loop ends after this step).
            return Tick { overrun };
        }
        if got && !self.ended {
            if let Some(s) = found {
                if self.plant_lost {
                    self.plant_lost = false;
                    eprintln!("controller: plant back at seq {}", s.seq);
                }
                let at = Instant::now();
                if let Some(p) = self.period {
                    // A restarted plant has a new schedule (so has one that comes back after
                    // being lost, reset below); a delivery sooner than any before moves it
                    // earlier.
                    if s.seq <= self.last_seq {
                        self.schedule = None;
                    }
                    let t0 = at.checked_sub(p.mul_f64(s.seq as f64));
                    self.schedule = match (self.schedule, t0) {
                        (Some(a), Some(b)) => Some(a.min(b)),
                        (a, b) => b.or(a),
                    };
                }
                self.last_rx = Some(at);
                self.last_seq = s.seq;
                self.last_t_ns = s.t_ns;
                self.current = Some(s);
                self.stats.samples = self.stats.samples.saturating_add(1);
            }
        } else if !self.ended {
            if !self.plant_lost {
                self.plant_lost = true;
                self.stats.plant_lost_events = self.stats.plant_lost_events.saturating_add(1);
                self.stats.gaps.reset();
                self.schedule = None;
                eprintln!(
                    "controller: plant lost after seq {} (no sample for {} ms): holding 0 V",
                    self.last_seq,
                    timeout.as_millis()
                );
            }
            self.stats.plant_lost_steps = self.stats.plant_lost_steps.saturating_add(1);
        }
        Tick { overrun }
    }
}

impl AdcPair for IpcHal {
    fn read(&mut self) -> Result<[AdcCode; 2], AdcError> {
        match self.current {
            Some(s) => Ok([AdcCode(s.adc[0]), AdcCode(s.adc[1])]),
            None if self.ended => Err(AdcError::Transport),
            None => Err(AdcError::Timeout),
        }
    }
}

impl Dac for IpcHal {
    fn write(&mut self, code: DacCode) {
        self.last_code = code;
        let ctl = self.probe.take().unwrap_or_default();
        let v =
            if !ctl.v.is_finite() || self.current.is_none() { 0.0 } else { ctl.v.clamp(-self.v_limit, self.v_limit) };
        let cmd = CommandSample {
            seq: self.last_seq,
            t_ns: self.last_t_ns,
            dac: code.0,
            flags: if self.current.is_none() { FLAG_PLANT_LOST } else { 0 },
            v_l: ctl.v_l,
            v_n: ctl.v_n,
            v,
            health: ctl.faults,
        };
        self.publ.send(cmd);
    }
}
