//! The sampling loop: one control step per sample period.
//!
//! # Design
//! Per sample `k`, in this order (output leaves before learning):
//! 1. [`SampleClock::wait_next`] -- sample `k` is latched; an overrun of step `k-1` is counted;
//! 2. [`AdcPair::read`] -- raw codes `[base, mass]`, checked by the [`SensorMonitor`];
//! 3. codes -> m/s^2 (`code * lsb`, the LSB size built once from the ADC's scale);
//! 4. [`Controller::compute`] -> volts at the coil;
//! 5. saturate to `+/- v_limit_v` (a non-finite command becomes 0 V and is counted);
//! 6. volts at the coil -> DAC code, `round((v / amp_gain) / dac_lsb)` clamped to the rails;
//! 7. [`Dac::write`];
//! 8. [`Controller::learn`].
//!
//! **Deadline.** Steps 2-8 must finish before the next sample instant: one sample period,
//! `1 / sample_rate_hz` = 500 us at the default 2 kHz. The clock reports when it was late
//! (see [`crate::hal`]); every such report is counted in [`LoopStats::overruns`]. An overrun
//! does not change the output: the late command is still the newest one.
//!
//! **Sensor faults.** A channel whose code sits at a rail for `rail_stuck_samples`
//! consecutive samples, a code outside the converter's range, or a failed read, puts the loop
//! in the faulted state: the DAC is driven to 0 V (code 0), compute and learn are skipped (a
//! network must not learn from a dead sensor) and [`StepOutcome::sensor_fault`] is raised.
//! It clears after `fault_clear_samples` consecutive healthy samples; the controller is then
//! [`Controller::reset`] (its filters hold pre-fault history) and runs again from that sample.
//!
//! No heap, no panics (no indexing beyond fixed `[_; 2]`, saturating counters), no loops
//! other than the fixed two-channel check.

use havis_core::controller::{ControlOutput, Controller};
use havis_core::io::{AdcCode, ConverterScale, DacCode};
use havis_core::params::{in_range, positive, ParamError};

use crate::hal::{AdcError, AdcPair, Dac, Hal, SampleClock, Tick, CH_BASE, CH_MASS};

/// Loop configuration, validated once by [`SamplingLoop::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopConfig {
    /// Sampling rate, Hz (1 kHz..20 kHz, docs/reference-experiment.md); sets the deadline.
    pub sample_rate_hz: f32,
    /// Both accelerometer channels' ADC scale (m/s^2).
    pub adc: ConverterScale,
    /// DAC scale, volts at the DAC output.
    pub dac: ConverterScale,
    /// Power amplifier gain, V at the coil per V at the DAC.
    pub amp_gain: f32,
    /// Command limit, volts at the coil (symmetric).
    pub v_limit_v: f32,
    /// Consecutive samples at a rail before a channel counts as stuck (>= 1).
    pub rail_stuck_samples: u16,
    /// Consecutive healthy samples before a sensor fault clears (>= 1).
    pub fault_clear_samples: u16,
}

impl LoopConfig {
    /// The reference loop (docs/plant.md, docs/reference-experiment.md):
    /// - 2 kHz: a 500 us deadline;
    /// - ADC 16 bit, +/- 20 m/s^2; DAC 16 bit, +/- 10 V; amplifier gain 2, so the DAC's
    ///   +/- 10 V span covers the coil's +/- 20 V limit exactly;
    /// - stuck after 20 samples = 10 ms at a rail: a genuine shock saturating a +/- 20 m/s^2
    ///   accelerometer lasts a few ms at most, a dead or disconnected sensor stays there;
    /// - clear after 20 healthy samples (10 ms), so a flickering sensor does not toggle the
    ///   controller on and off at the sampling rate.
    pub const REFERENCE: Self = Self {
        sample_rate_hz: havis_core::reference::REFERENCE_RATE_HZ,
        adc: ConverterScale::ACCEL_DEFAULT,
        dac: ConverterScale::DAC_DEFAULT,
        amp_gain: 2.0,
        v_limit_v: 20.0,
        rail_stuck_samples: 20,
        fault_clear_samples: 20,
    };

    /// Check every field; the first bad one is reported by name.
    pub fn validate(&self) -> Result<(), ParamError> {
        in_range("sample_rate_hz", self.sample_rate_hz as f64, 1_000.0, 20_000.0, "in [1000, 20000] Hz")?;
        self.adc.validate("adc.bits", "adc.full_scale")?;
        self.dac.validate("dac.bits", "dac.full_scale")?;
        positive("amp_gain", self.amp_gain as f64)?;
        positive("v_limit_v", self.v_limit_v as f64)?;
        in_range("rail_stuck_samples", self.rail_stuck_samples as f64, 1.0, 65_535.0, "in [1, 65535]")?;
        in_range("fault_clear_samples", self.fault_clear_samples as f64, 1.0, 65_535.0, "in [1, 65535]")?;
        Ok(())
    }

    /// The deadline of steps 2-8, seconds: one sample period.
    pub fn deadline_s(&self) -> f32 {
        1.0 / self.sample_rate_hz
    }
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self::REFERENCE
    }
}

/// Health of the two sensor channels.
#[derive(Clone, Copy, Debug)]
pub struct SensorMonitor {
    min_code: i32,
    max_code: i32,
    stuck_after: u16,
    clear_after: u16,
    rail_run: [u16; 2],
    healthy_run: u16,
    faulted: bool,
    events: u32,
}

/// What the monitor concluded for one sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SensorVerdict {
    /// Both channels usable.
    Healthy,
    /// Faulted: output 0 V, no compute, no learn.
    Faulted,
    /// The fault cleared at this sample: reset the controller, then run.
    Cleared,
}

impl SensorMonitor {
    /// A monitor for `adc` codes with the given persistence thresholds (clamped to >= 1).
    pub fn new(adc: &ConverterScale, stuck_after: u16, clear_after: u16) -> Self {
        Self {
            min_code: adc.min_code(),
            max_code: adc.max_code(),
            stuck_after: if stuck_after == 0 { 1 } else { stuck_after },
            clear_after: if clear_after == 0 { 1 } else { clear_after },
            rail_run: [0; 2],
            healthy_run: 0,
            faulted: false,
            events: 0,
        }
    }

    /// Fold in one read.
    pub fn update(&mut self, read: &Result<[AdcCode; 2], AdcError>) -> SensorVerdict {
        let bad = match read {
            Err(_) => {
                self.rail_run = [0; 2];
                true
            }
            Ok(codes) => {
                let mut bad = false;
                for (run, code) in self.rail_run.iter_mut().zip(codes.iter()) {
                    let c = code.0;
                    if c > self.max_code || c < self.min_code {
                        bad = true;
                        *run = 0;
                    } else if c == self.max_code || c == self.min_code {
                        *run = run.saturating_add(1);
                        bad |= *run >= self.stuck_after;
                    } else {
                        *run = 0;
                    }
                }
                bad
            }
        };
        if bad {
            if !self.faulted {
                self.events = self.events.saturating_add(1);
            }
            self.faulted = true;
            self.healthy_run = 0;
            SensorVerdict::Faulted
        } else if self.faulted {
            self.healthy_run = self.healthy_run.saturating_add(1);
            if self.healthy_run >= self.clear_after {
                self.faulted = false;
                self.healthy_run = 0;
                SensorVerdict::Cleared
            } else {
                SensorVerdict::Faulted
            }
        } else {
            SensorVerdict::Healthy
        }
    }

    /// `true` while faulted.
    pub fn faulted(&self) -> bool {
        self.faulted
    }

    /// Number of times the monitor entered the faulted state.
    pub fn events(&self) -> u32 {
        self.events
    }
}

/// Counters kept by the loop (all saturating).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopStats {
    /// Control steps run (steps 2-8).
    pub steps: u32,
    /// Deadlines missed, as reported by the sample clock.
    pub overruns: u32,
    /// Times a sensor fault was raised.
    pub sensor_fault_events: u32,
    /// Samples spent in the faulted state (output forced to 0 V).
    pub faulted_samples: u32,
    /// Commands that were not finite and were replaced by 0 V.
    pub nonfinite_commands: u32,
    /// Commands clipped at `+/- v_limit_v`.
    pub saturated_commands: u32,
    /// The controller's own fault count, as last reported.
    pub controller_faults: u32,
}

/// What one control step did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepOutcome {
    /// The controller's output (zero when faulted).
    pub ctl: ControlOutput,
    /// The command actually sent, volts at the coil (saturated, finite; 0 V when faulted).
    pub v_cmd: f32,
    /// The code written to the DAC.
    pub code: DacCode,
    /// A sensor fault holds the output at 0 V.
    pub sensor_fault: bool,
}

/// The sampling loop over a controller `C`.
#[derive(Clone, Debug)]
pub struct SamplingLoop<C> {
    ctrl: C,
    cfg: LoopConfig,
    adc_lsb: f32,
    dac_lsb: f32,
    dac_min: f32,
    dac_max: f32,
    monitor: SensorMonitor,
    stats: LoopStats,
}

impl<C: Controller> SamplingLoop<C> {
    /// Validate `cfg` and build the loop around `ctrl`.
    pub fn new(ctrl: C, cfg: LoopConfig) -> Result<Self, ParamError> {
        cfg.validate()?;
        Ok(Self {
            ctrl,
            adc_lsb: cfg.adc.units_per_lsb() as f32,
            dac_lsb: cfg.dac.units_per_lsb() as f32,
            dac_min: cfg.dac.min_code() as f32,
            dac_max: cfg.dac.max_code() as f32,
            monitor: SensorMonitor::new(&cfg.adc, cfg.rail_stuck_samples, cfg.fault_clear_samples),
            stats: LoopStats::default(),
            cfg,
        })
    }

    /// Step 1: wait for the next sample and count an overrun.
    pub fn wait<K: SampleClock>(&mut self, clock: &mut K) -> Tick {
        let t = clock.wait_next();
        if t.overrun {
            self.stats.overruns = self.stats.overruns.saturating_add(1);
        }
        t
    }

    /// Steps 2-8, the part under the deadline.
    pub fn control<H: AdcPair + Dac>(&mut self, hal: &mut H) -> StepOutcome {
        self.stats.steps = self.stats.steps.saturating_add(1);
        let read = hal.read();
        let verdict = self.monitor.update(&read);
        self.stats.sensor_fault_events = self.monitor.events();
        let codes = match (verdict, read) {
            (SensorVerdict::Faulted, _) | (_, Err(_)) => {
                self.stats.faulted_samples = self.stats.faulted_samples.saturating_add(1);
                let code = DacCode(0);
                hal.write(code);
                return StepOutcome { ctl: ControlOutput::default(), v_cmd: 0.0, code, sensor_fault: true };
            }
            (SensorVerdict::Cleared, Ok(c)) => {
                self.ctrl.reset();
                c
            }
            (SensorVerdict::Healthy, Ok(c)) => c,
        };
        let acc_base = codes[CH_BASE].0 as f32 * self.adc_lsb;
        let acc_mass = codes[CH_MASS].0 as f32 * self.adc_lsb;
        let ctl = self.ctrl.compute(acc_base, acc_mass);
        self.stats.controller_faults = ctl.faults;
        let v_cmd = self.saturate(ctl.v);
        let code = self.volts_to_code(v_cmd);
        hal.write(code);
        self.ctrl.learn();
        StepOutcome { ctl, v_cmd, code, sensor_fault: false }
    }

    /// Steps 1-8.
    pub fn step<H: Hal>(&mut self, hal: &mut H) -> StepOutcome {
        self.wait(hal);
        self.control(hal)
    }

    /// Clip to `+/- v_limit_v`; a non-finite command becomes 0 V (counted).
    fn saturate(&mut self, v: f32) -> f32 {
        let lim = self.cfg.v_limit_v;
        if !v.is_finite() {
            self.stats.nonfinite_commands = self.stats.nonfinite_commands.saturating_add(1);
            0.0
        } else if v > lim {
            self.stats.saturated_commands = self.stats.saturated_commands.saturating_add(1);
            lim
        } else if v < -lim {
            self.stats.saturated_commands = self.stats.saturated_commands.saturating_add(1);
            -lim
        } else {
            v
        }
    }

    /// Volts at the coil (finite) to a DAC code: `round((v / gain) / lsb)` clamped to the
    /// rails; `f32`, ties away from zero like [`ConverterScale::quantise`].
    pub fn volts_to_code(&self, v_coil: f32) -> DacCode {
        let c = libm::roundf((v_coil / self.cfg.amp_gain) / self.dac_lsb);
        let c = if c >= self.dac_max {
            self.dac_max
        } else if c <= self.dac_min {
            self.dac_min
        } else if c.is_finite() {
            c
        } else {
            0.0
        };
        DacCode(c as i32)
    }

    /// The counters.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// The configuration.
    pub fn config(&self) -> &LoopConfig {
        &self.cfg
    }

    /// `true` while a sensor fault holds the output at 0 V.
    pub fn sensor_faulted(&self) -> bool {
        self.monitor.faulted()
    }

    /// The controller.
    pub fn controller(&self) -> &C {
        &self.ctrl
    }

    /// The controller, mutable (configuration changes outside the per-sample path).
    pub fn controller_mut(&mut self) -> &mut C {
        &mut self.ctrl
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::cell::RefCell;
    use std::rc::Rc;
    use std::vec::Vec;

    use super::*;

    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Ev {
        Wait,
        Read,
        Compute(f32, f32),
        Write(i32),
        Learn,
        Reset,
    }

    type Log = Rc<RefCell<Vec<Ev>>>;

    /// A mock platform: scripted ADC reads and overruns, every call logged.
    struct Mock {
        log: Log,
        codes: Vec<Result<[AdcCode; 2], AdcError>>,
        overruns: Vec<bool>,
        k: usize,
    }

    impl AdcPair for Mock {
        fn read(&mut self) -> Result<[AdcCode; 2], AdcError> {
            self.log.borrow_mut().push(Ev::Read);
            let r = self.codes.get(self.k).copied().unwrap_or(Ok([AdcCode(0); 2]));
            self.k += 1;
            r
        }
    }
    impl Dac for Mock {
        fn write(&mut self, code: DacCode) {
            self.log.borrow_mut().push(Ev::Write(code.0));
        }
    }
    impl SampleClock for Mock {
        fn wait_next(&mut self) -> Tick {
            self.log.borrow_mut().push(Ev::Wait);
            Tick { overrun: self.overruns.get(self.k).copied().unwrap_or(false) }
        }
    }

    /// A mock controller: a fixed voltage, every call logged into the same log.
    struct Ctl {
        v: f32,
        log: Log,
    }

    impl Controller for Ctl {
        fn compute(&mut self, b: f32, m: f32) -> ControlOutput {
            self.log.borrow_mut().push(Ev::Compute(b, m));
            ControlOutput { v_l: self.v, v_n: 0.0, v: self.v, faults: 0 }
        }
        fn learn(&mut self) {
            self.log.borrow_mut().push(Ev::Learn);
        }
        fn reset(&mut self) {
            self.log.borrow_mut().push(Ev::Reset);
        }
    }

    fn rig(v: f32, codes: Vec<Result<[AdcCode; 2], AdcError>>) -> (Mock, SamplingLoop<Ctl>, Log) {
        let log: Log = Rc::default();
        let ctl = Ctl { v, log: log.clone() };
        let m = Mock { log: log.clone(), codes, overruns: Vec::new(), k: 0 };
        (m, SamplingLoop::new(ctl, LoopConfig::REFERENCE).unwrap(), log)
    }

    fn count(log: &Log, f: impl Fn(&Ev) -> bool) -> usize {
        log.borrow().iter().filter(|e| f(e)).count()
    }

    #[test]
    fn order_is_wait_read_compute_write_learn() {
        let lsb = LoopConfig::REFERENCE.adc.units_per_lsb() as f32;
        let (mut m, mut lp, log) = rig(1.0, std::vec![Ok([AdcCode(100), AdcCode(-200)]); 2]);
        let out = lp.step(&mut m);
        lp.step(&mut m);
        // 1 V at the coil = 0.5 V at the DAC = 0.5 / (20 / 65536) = 1638.4 -> 1638.
        let one = [Ev::Wait, Ev::Read, Ev::Compute(100.0 * lsb, -200.0 * lsb), Ev::Write(1638), Ev::Learn];
        assert_eq!(*log.borrow(), [one, one].concat());
        assert_eq!(out.code, DacCode(1638));
        assert_eq!(out.v_cmd, 1.0);
        assert!(!out.sensor_fault);
    }

    #[test]
    fn overruns_are_counted() {
        let (mut m, mut lp, _) = rig(0.0, Vec::new());
        m.overruns = std::vec![false, true, true, false, true];
        for _ in 0..5 {
            lp.step(&mut m);
        }
        // wait_next sees k = 0..4 before each read: overruns at k = 1, 2, 4.
        assert_eq!(lp.stats().overruns, 3);
        assert_eq!(lp.stats().steps, 5);
    }

    #[test]
    fn saturation_and_dac_code() {
        let (mut m, mut lp, _) = rig(25.0, Vec::new());
        let out = lp.step(&mut m);
        assert_eq!(out.v_cmd, 20.0);
        assert_eq!(out.code, DacCode(32_767));
        assert_eq!(lp.stats().saturated_commands, 1);
        let (mut m, mut lp, _) = rig(f32::NAN, Vec::new());
        let out = lp.step(&mut m);
        assert_eq!((out.v_cmd, out.code), (0.0, DacCode(0)));
        assert_eq!(lp.stats().nonfinite_commands, 1);
    }

    #[test]
    fn dac_code_matches_core_quantise() {
        let (_, lp, _) = rig(0.0, Vec::new());
        let dac = LoopConfig::REFERENCE.dac;
        let mut v = -21.0f32;
        while v < 21.0 {
            let ours = lp.volts_to_code(v).0;
            let core = dac.quantise(v as f64 / 2.0);
            assert!((ours - core).abs() <= 0, "v = {v}: {ours} vs {core}");
            v += 0.000_731;
        }
    }

    #[test]
    fn adc_scaling_matches_core_for_every_code() {
        // The loop multiplies by an f32 LSB built once; the core converts through f64. For the
        // reference 16-bit +/- 20 m/s^2 ADC (LSB 5 * 2^-13) both are exact: equal for all codes.
        let adc = LoopConfig::REFERENCE.adc;
        let lsb = adc.units_per_lsb() as f32;
        for c in adc.min_code()..=adc.max_code() {
            assert_eq!((c as f32 * lsb).to_bits(), adc.to_units_f32(c).to_bits(), "code {c}");
        }
    }

    #[test]
    fn rail_stuck_sensor_forces_zero_volts_then_clears() {
        let cfg = LoopConfig::REFERENCE;
        let stuck = cfg.rail_stuck_samples as usize;
        let clear = cfg.fault_clear_samples as usize;
        let rail = AdcCode(cfg.adc.max_code());
        let mut codes = Vec::new();
        codes.extend(std::iter::repeat_n(Ok([AdcCode(5), AdcCode(5)]), 3));
        codes.extend(std::iter::repeat_n(Ok([AdcCode(5), rail]), stuck + 10));
        codes.extend(std::iter::repeat_n(Ok([AdcCode(5), AdcCode(5)]), clear + 3));
        let n = codes.len();
        let (mut m, mut lp, log) = rig(3.0, codes);
        let mut outs = Vec::new();
        for _ in 0..n {
            outs.push(lp.step(&mut m));
        }
        // Healthy, then rail samples are still used until the stuck threshold ...
        for o in &outs[..3 + stuck - 1] {
            assert!(!o.sensor_fault);
            assert_eq!(o.v_cmd, 3.0);
        }
        // ... then 0 V with the flag raised, through the rail run and the clearing period ...
        for o in &outs[3 + stuck - 1..3 + stuck + 10 + clear - 1] {
            assert!(o.sensor_fault);
            assert_eq!((o.v_cmd, o.code), (0.0, DacCode(0)));
        }
        // ... and back to normal after `clear` healthy samples, with one controller reset.
        for o in &outs[3 + stuck + 10 + clear - 1..] {
            assert!(!o.sensor_fault);
            assert_eq!(o.v_cmd, 3.0);
        }
        let resets = count(&log, |e| *e == Ev::Reset);
        assert_eq!(resets, 1);
        assert_eq!(lp.stats().sensor_fault_events, 1);
        assert_eq!(lp.stats().faulted_samples as usize, 10 + 1 + clear - 1);
        // While faulted neither compute nor learn ran.
        let computes = count(&log, |e| matches!(e, Ev::Compute(..)));
        let learns = count(&log, |e| *e == Ev::Learn);
        assert_eq!(computes, n - (10 + 1 + clear - 1));
        assert_eq!(learns, computes);
        assert!(!lp.sensor_faulted());
    }

    #[test]
    fn out_of_range_code_and_read_error_fault_at_once() {
        let cfg = LoopConfig::REFERENCE;
        let clear = cfg.fault_clear_samples as usize;
        let mut codes = std::vec![Ok([AdcCode(cfg.adc.max_code() + 1), AdcCode(0)])];
        codes.extend(std::iter::repeat_n(Ok([AdcCode(0); 2]), clear - 1));
        codes.push(Err(AdcError::Timeout));
        codes.extend(std::iter::repeat_n(Ok([AdcCode(0); 2]), clear));
        let n = codes.len();
        let (mut m, mut lp, _) = rig(1.0, codes);
        let outs: Vec<_> = (0..n).map(|_| lp.step(&mut m)).collect();
        assert!(outs[..clear].iter().all(|o| o.sensor_fault && o.v_cmd == 0.0));
        // The read error comes before the fault had cleared: it restarts the clearing count
        // within the same fault event.
        assert!(outs[clear].sensor_fault, "read error keeps it faulted");
        assert!(outs[clear + 1..n - 1].iter().all(|o| o.sensor_fault));
        assert!(!outs[n - 1].sensor_fault && outs[n - 1].v_cmd == 1.0);
        assert_eq!(lp.stats().sensor_fault_events, 1);
    }

    #[test]
    fn short_rail_excursions_are_not_faults() {
        let cfg = LoopConfig::REFERENCE;
        let rail = AdcCode(cfg.adc.min_code());
        let mut codes = Vec::new();
        for _ in 0..5 {
            codes.extend(std::iter::repeat_n(Ok([rail, rail]), cfg.rail_stuck_samples as usize - 1));
            codes.push(Ok([AdcCode(0), AdcCode(0)]));
        }
        let n = codes.len();
        let (mut m, mut lp, _) = rig(1.0, codes);
        assert!((0..n).all(|_| !lp.step(&mut m).sensor_fault));
        assert_eq!(lp.stats().sensor_fault_events, 0);
    }

    #[test]
    fn config_is_validated() {
        let mut c = LoopConfig::REFERENCE;
        c.sample_rate_hz = 50_000.0;
        assert_eq!(SamplingLoop::new(havis_core::controller::Uncontrolled, c).unwrap_err().field, "sample_rate_hz");
        let mut c = LoopConfig::REFERENCE;
        c.rail_stuck_samples = 0;
        assert!(SamplingLoop::new(havis_core::controller::Uncontrolled, c).is_err());
        assert!((LoopConfig::REFERENCE.deadline_s() - 500e-6).abs() < 1e-9);
    }
}
