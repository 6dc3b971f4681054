//! One closed-loop time trace: a mode, a plant, an excitation, a duration.
//!
//! # Design
//! The single implementation behind `havis simulate` and the Python `havis.simulate`:
//! [`TraceRun`] builds the loop through [`Setup`] (a sine, optionally stepped in frequency at
//! given times, at the next upper turning point of the base as in a sweep; or a recorded base
//! acceleration, in memory or streamed from its file) and steps it, sample by sample, into a
//! caller's sink, as many samples per call as asked: the CLI streams a run of any length
//! through its log, its statistics ([`WindowStats`]) and its plot buffer, and checks for a
//! stop between calls, in memory that does not grow with the duration. [`simulate`] and
//! [`simulate_record`] run the same stepping to the end (their `_until` forms stop at a flag,
//! keeping the prefix run, for Python's Ctrl-C) and also keep every sample as
//! columns named like the MCAP fields (`t`, `x0`, ..., `v_l`, `v_n`, `v`, `health`), for
//! Python. An RMS over a time window is one accumulator ([`Rms`]), fed sample by sample or
//! from a stored column.

use std::sync::atomic::{AtomicBool, Ordering};

use havis_core::excitation::Excitation;
use havis_core::plant::driven::DrivenPlant;
use havis_core::sim::{ClosedLoop, Sample};

use crate::config::{Mode, PlantVariant};
use crate::record::RecordView;
use crate::setup::{AnyController, AnyLoop, Setup};
use crate::source::{AnySource, RecordInput};
use crate::Error;
/// What to simulate.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceSpec {
    /// Controller mode.
    pub mode: Mode,
    /// Plant variant.
    pub plant: PlantVariant,
    /// Excitation frequency at the start, Hz (amplitude from the sweep's rule).
    pub freq_hz: f64,
    /// Length, s.
    pub duration_s: f64,
    /// Frequency steps `(time s, new frequency Hz)`, in increasing time.
    pub freq_steps: Vec<(f64, f64)>,
}

/// Longest trace, s (one hour at 20 kHz is 72 M samples per column).
pub const MAX_DURATION_S: f64 = 3600.0;

/// Shortest meaningful trace at `freq_hz`, s: two periods of the excitation. The statistics
/// of a trace (`havis simulate`'s RMS) are taken over its second half, and an RMS over less
/// than one whole period depends on where in the period it starts; a shorter trace (down to
/// no sample at all) would give a number that means nothing, or NaN.
pub fn min_duration_s(freq_hz: f64) -> f64 {
    2.0 / freq_hz
}

/// Every sample of a trace, column-wise (SI units, volts).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// Column names in order, as in [`Trace::columns`].
    pub names: Vec<&'static str>,
    /// Columns, each one value per sample.
    pub columns: Vec<Vec<f64>>,
}

impl Trace {
    /// Column names (the MCAP field names, plus `t`, `freq_hz`, `amplitude_m`, `v_applied`).
    pub const NAMES: [&'static str; 15] = [
        "t",
        "x0",
        "x0_dot",
        "x0_ddot",
        "x1",
        "x1_dot",
        "x1_ddot",
        "v_l",
        "v_n",
        "v",
        "health",
        "freq_hz",
        "amplitude_m",
        "v_applied",
        "current_a",
    ];

    fn with_capacity(n: usize) -> Self {
        Self { names: Self::NAMES.to_vec(), columns: (0..Self::NAMES.len()).map(|_| Vec::with_capacity(n)).collect() }
    }

    /// Position of column `name` in [`Trace::NAMES`].
    pub fn index(name: &str) -> Option<usize> {
        Self::NAMES.iter().position(|n| *n == name)
    }

    /// One sample as the values of [`Trace::NAMES`], in order.
    pub fn row(s: &Sample) -> [f64; 15] {
        let p = &s.plant;
        [
            s.t_s,
            p.x0,
            p.x0_dot,
            p.x0_ddot,
            p.x1,
            p.x1_dot,
            p.x1_ddot,
            s.control.v_l as f64,
            s.control.v_n as f64,
            s.control.v as f64,
            s.control.faults as f64,
            s.excitation_freq_hz,
            s.excitation_amplitude_m,
            s.v_applied,
            p.current_a,
        ]
    }

    fn push(&mut self, s: &Sample) {
        for (c, v) in self.columns.iter_mut().zip(Self::row(s)) {
            c.push(v);
        }
    }

    /// A column by name.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.names.iter().position(|n| *n == name).map(|i| self.columns[i].as_slice())
    }

    /// Samples.
    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// RMS of a column over `[t0, t1)` s (NaN if no sample falls there or no such column).
    pub fn rms(&self, name: &str, t0: f64, t1: f64) -> f64 {
        let (Some(t), Some(x)) = (self.column("t"), self.column(name)) else { return f64::NAN };
        let mut r = Rms::new(t0, t1);
        for (ti, xi) in t.iter().zip(x) {
            r.push(*ti, *xi);
        }
        r.value()
    }
}

use crate::config::num;

/// Check a trace request against the setup: the first bad field, named, with its range.
pub fn validate(setup: &Setup, spec: &TraceSpec) -> Result<(), Error> {
    let nyq = setup.fs_hz / 2.0;
    let f_ok = |f: f64| f.is_finite() && f > 0.0 && f < nyq;
    if !f_ok(spec.freq_hz) {
        return Err(Error::invalid(
            "freq_hz",
            format!("freq_hz = {}: must be in (0, {}) Hz (below Nyquist)", num(spec.freq_hz), num(nyq)),
        ));
    }
    let min = min_duration_s(spec.freq_hz);
    if !(spec.duration_s.is_finite() && spec.duration_s >= min && spec.duration_s <= MAX_DURATION_S) {
        return Err(Error::invalid(
            "duration_s",
            format!(
                "duration_s = {}: must be in [{}, {MAX_DURATION_S}] s at {} Hz (at least two periods of the \
             excitation, so that the second half the statistics use holds a whole one)",
                num(spec.duration_s),
                num(min),
                num(spec.freq_hz)
            ),
        ));
    }
    let mut last = 0.0;
    for &(t, f) in &spec.freq_steps {
        if !(t.is_finite() && t >= last && t < spec.duration_s) {
            return Err(Error::invalid(
                "freq_steps",
                format!("frequency step at t = {} s: times must increase and lie in [0, duration_s)", num(t)),
            ));
        }
        if !f_ok(f) {
            return Err(Error::invalid(
                "freq_steps",
                format!("frequency step to {} Hz: must be in (0, {}) Hz", num(f), num(nyq)),
            ));
        }
        last = t;
    }
    Ok(())
}

/// The loop of a trace: a sine plant, or a plant driven by a record.
enum Loop<'a> {
    Sine(Box<AnyLoop>),
    Driven(Box<ClosedLoop<DrivenPlant<AnySource<'a>>, AnyController>>),
}

/// A trace being run: the closed loop, how far it got, the frequency steps still to come.
pub struct TraceRun<'a> {
    lp: Loop<'a>,
    done: u64,
    total: u64,
    /// `(first sample at which to look for the turning point, new excitation)`, in order.
    steps: Vec<(u64, Excitation)>,
    next_step: usize,
}

impl<'a> TraceRun<'a> {
    /// A sine trace (checked by [`validate`]).
    pub fn sine(setup: &Setup, spec: &TraceSpec) -> Result<Self, Error> {
        validate(setup, spec)?;
        let cl = setup.closed_loop(spec.mode, spec.plant, setup.excitation(spec.freq_hz))?;
        let steps = spec.freq_steps.iter().map(|&(t, f)| (setup.samples(t), setup.excitation(f))).collect();
        Ok(Self { lp: Loop::Sine(Box::new(cl)), done: 0, total: setup.samples(spec.duration_s), steps, next_step: 0 })
    }

    /// A trace of `mode` on `plant` driven by a recorded base acceleration (its length sets
    /// the duration; a file is streamed, samples in memory are borrowed), with the scenario's
    /// sensors.
    pub fn record(setup: &Setup, mode: Mode, plant: PlantVariant, record: RecordInput<'a>) -> Result<Self, Error> {
        let src = crate::source::build(&setup.scenario, setup.node_rate_hz(), Some(record))?;
        let cl = setup.driven_loop(mode, plant, src, setup.sensors)?;
        let total = cl.rig.plant().len_periods().unwrap_or(0);
        if total == 0 {
            let (what, n, rate) = match record {
                RecordInput::Samples(r) => ("base_acceleration", r.accel_mps2.len() as u64, r.rate_hz),
                RecordInput::File(f) => ("record", f.samples, f.rate_hz),
            };
            return Err(Error::invalid(
                what,
                format!("{what}: {n} samples at {rate} Hz is shorter than one sample period of the loop"),
            ));
        }
        Ok(Self { lp: Loop::Driven(Box::new(cl)), done: 0, total, steps: Vec::new(), next_step: 0 })
    }

    /// Samples of the whole run (a frequency step near the end may add up to one period of
    /// the old frequency: the switch waits for the base's turning point).
    pub fn len(&self) -> u64 {
        self.total
    }

    /// No sample to run at all (never true of a built run).
    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    /// Samples run so far.
    pub fn done(&self) -> u64 {
        self.done
    }

    /// Whether the run reached its end.
    pub fn finished(&self) -> bool {
        self.done >= self.total
    }

    /// Run up to `max` more samples (a frequency step in the middle may add up to one period
    /// of the old frequency), each handed to `sink`; returns the samples run (0 once finished).
    pub fn run(&mut self, max: u64, mut sink: impl FnMut(&Sample)) -> u64 {
        let (start, end) = (self.done, self.done.saturating_add(max));
        while self.done < self.total && self.done < end {
            match (&mut self.lp, self.steps.get(self.next_step)) {
                (Loop::Sine(cl), Some(&(at, e))) if self.done >= at => {
                    self.next_step += 1;
                    self.done += cl.step_excitation(e, &mut sink);
                }
                (Loop::Sine(cl), _) => {
                    sink(&cl.step());
                    self.done += 1;
                }
                (Loop::Driven(cl), _) => {
                    sink(&cl.step());
                    self.done += 1;
                }
            }
        }
        self.done - start
    }

    /// Run to the end, keeping every sample (each also handed to `sink`).
    pub fn collect(self, sink: impl FnMut(&Sample)) -> Trace {
        static NEVER: AtomicBool = AtomicBool::new(false);
        self.collect_until(&NEVER, sink)
    }

    /// [`TraceRun::collect`], looking at `stop` every [`crate::sweep::STOP_CHECK_SAMPLES`]
    /// samples: once it is set, the samples run so far (a prefix of the whole trace; compare
    /// [`Trace::len`] with [`TraceRun::len`]).
    pub fn collect_until(mut self, stop: &AtomicBool, mut sink: impl FnMut(&Sample)) -> Trace {
        let mut trace = Trace::with_capacity(self.total as usize);
        while !self.finished() && !stop.load(Ordering::Relaxed) {
            self.run(crate::sweep::STOP_CHECK_SAMPLES, |s| {
                trace.push(s);
                sink(s);
            });
        }
        trace
    }
}

/// Run a trace to the end and keep every sample; every sample also goes to `sink`.
pub fn simulate(setup: &Setup, spec: &TraceSpec, sink: impl FnMut(&Sample)) -> Result<Trace, Error> {
    Ok(TraceRun::sine(setup, spec)?.collect(sink))
}

/// [`simulate`] that stops within [`crate::sweep::STOP_CHECK_SAMPLES`] samples of `stop`
/// being set, with the samples run so far.
pub fn simulate_until(
    setup: &Setup,
    spec: &TraceSpec,
    stop: &AtomicBool,
    sink: impl FnMut(&Sample),
) -> Result<Trace, Error> {
    Ok(TraceRun::sine(setup, spec)?.collect_until(stop, sink))
}

/// A trace of `mode` on `plant` driven by a recorded base acceleration (its length sets the
/// duration), with the scenario's sensors. Columns as [`simulate`]; `freq_hz` and
/// `amplitude_m` are 0 (no sine).
pub fn simulate_record(
    setup: &Setup,
    mode: Mode,
    plant: PlantVariant,
    record: RecordView<'_>,
    sink: impl FnMut(&Sample),
) -> Result<Trace, Error> {
    static NEVER: AtomicBool = AtomicBool::new(false);
    simulate_record_until(setup, mode, plant, record, &NEVER, sink)
}

/// [`simulate_record`] that stops within [`crate::sweep::STOP_CHECK_SAMPLES`] samples of
/// `stop` being set, with the samples run so far.
pub fn simulate_record_until(
    setup: &Setup,
    mode: Mode,
    plant: PlantVariant,
    record: RecordView<'_>,
    stop: &AtomicBool,
    sink: impl FnMut(&Sample),
) -> Result<Trace, Error> {
    Ok(TraceRun::record(setup, mode, plant, RecordInput::Samples(record))?.collect_until(stop, sink))
}

/// The RMS of one quantity over samples whose time lies in `[t0, t1)` s, accumulated one
/// sample at a time (two numbers of state).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rms {
    t0: f64,
    t1: f64,
    sum_sq: f64,
    n: u64,
}

impl Rms {
    /// Nothing accumulated yet, window `[t0, t1)` s.
    pub fn new(t0: f64, t1: f64) -> Self {
        Self { t0, t1, sum_sq: 0.0, n: 0 }
    }

    /// Take `x` if `t_s` falls in the window.
    pub fn push(&mut self, t_s: f64, x: f64) {
        if t_s >= self.t0 && t_s < self.t1 {
            self.sum_sq += x * x;
            self.n += 1;
        }
    }

    /// Samples taken.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The RMS (NaN if no sample fell in the window).
    pub fn value(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        }
    }
}

/// Running RMS of some of a trace's columns over one window, fed sample by sample: the
/// statistics of a trace that is not kept.
#[derive(Clone, Debug, PartialEq)]
pub struct WindowStats {
    columns: Vec<(usize, Rms)>,
}

impl WindowStats {
    /// RMS of the columns `names` ([`Trace::NAMES`]) over `[t0, t1)` s.
    pub fn new(names: &[&str], t0: f64, t1: f64) -> Result<Self, String> {
        let columns = names
            .iter()
            .map(|n| Trace::index(n).map(|i| (i, Rms::new(t0, t1))).ok_or_else(|| format!("no column {n:?}")))
            .collect::<Result<_, _>>()?;
        Ok(Self { columns })
    }

    /// Take one sample.
    pub fn push(&mut self, s: &Sample) {
        let row = Trace::row(s);
        for (i, r) in &mut self.columns {
            r.push(s.t_s, row[*i]);
        }
    }

    /// The RMS of column `name` (NaN if not accumulated or no sample in the window).
    pub fn rms(&self, name: &str) -> f64 {
        let i = Trace::index(name);
        self.columns.iter().find(|(c, _)| Some(*c) == i).map_or(f64::NAN, |(_, r)| r.value())
    }

    /// Samples in the window.
    pub fn count(&self) -> u64 {
        self.columns.first().map_or(0, |(_, r)| r.count())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Scenario;

    #[test]
    fn columns_have_the_expected_length_and_bad_requests_are_named() {
        let setup = Setup::new(&Scenario::reference()).unwrap();
        let spec = TraceSpec {
            mode: Mode::Linear,
            plant: PlantVariant::Nominal,
            freq_hz: 10.0,
            duration_s: 0.5,
            freq_steps: vec![],
        };
        let t = simulate(&setup, &spec, |_| {}).unwrap();
        assert_eq!(t.len(), 1000);
        assert!(t.columns.iter().all(|c| c.len() == 1000));
        assert_eq!(t.column("t").unwrap()[1], 1.0 / 2000.0);
        let bad = TraceSpec { freq_hz: 1500.0, ..spec.clone() };
        assert!(simulate(&setup, &bad, |_| {}).unwrap_err().to_string().contains("freq_hz"));
        for d in [-1.0, 1e-9, 0.199, f64::NAN, 3600.5] {
            let bad = TraceSpec { duration_s: d, ..spec.clone() };
            let e = simulate(&setup, &bad, |_| {}).unwrap_err().to_string();
            assert!(e.contains("duration_s") && e.contains("[0.2, 3600] s at 10 Hz"), "{e}");
        }
        let shortest = TraceSpec { duration_s: 0.2, ..spec.clone() };
        assert_eq!(simulate(&setup, &shortest, |_| {}).unwrap().len(), 400);
        let bad = TraceSpec { freq_steps: vec![(0.3, 5.0), (0.2, 6.0)], ..spec };
        assert!(simulate(&setup, &bad, |_| {}).unwrap_err().to_string().contains("increase"));
    }

    #[test]
    fn chunked_run_and_streamed_statistics_equal_the_whole_trace() {
        let setup = Setup::new(&Scenario::reference()).unwrap();
        // Steps at odd times, one inside a chunk and one whose turning-point search crosses
        // a chunk boundary: the chunking must not move them.
        let spec = TraceSpec {
            mode: Mode::Hybrid,
            plant: PlantVariant::Drifted,
            freq_hz: 10.0,
            duration_s: 2.0,
            freq_steps: vec![(0.4321, 7.0), (1.2, 13.0)],
        };
        let whole = simulate(&setup, &spec, |_| {}).unwrap();
        let mut run = TraceRun::sine(&setup, &spec).unwrap();
        let (t0, t1) = (1.0, 2.0);
        let names = ["v_l", "v_n", "v", "x1_ddot", "x0_ddot"];
        let mut stats = WindowStats::new(&names, t0, t1).unwrap();
        let mut rows = Vec::new();
        while run.run(397, |s| {
            rows.push(Trace::row(s));
            stats.push(s);
        }) > 0
        {}
        assert!(run.finished() && run.done() as usize == whole.len());
        for (k, r) in rows.iter().enumerate() {
            for (c, v) in whole.columns.iter().zip(r) {
                assert_eq!(c[k].to_bits(), v.to_bits(), "sample {k}");
            }
        }
        for n in names {
            assert_eq!(stats.rms(n), whole.rms(n, t0, t1), "{n}");
        }
        assert_eq!(stats.count(), 2000);
        assert!(stats.rms("t").is_nan() && WindowStats::new(&["nope"], 0.0, 1.0).is_err());
    }
}
