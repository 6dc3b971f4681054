//! One closed-loop time trace: a mode, a plant, an excitation, a duration.
//!
//! # Design
//! The single implementation behind `havis simulate` and the Python `havis.simulate`: it
//! builds the loop through [`Setup`], optionally steps the excitation frequency at given
//! times (at the next upper turning point of the base, as in a sweep), and returns every
//! sample as columns named like the MCAP fields (`t`, `x0`, ..., `v_l`, `v_n`, `v`,
//! `health`). Each sample is also handed to a sink (for logging while it runs).

use havis_core::sim::Sample;

use crate::config::{Mode, PlantVariant};
use crate::record::RecordView;
use crate::setup::Setup;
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

    fn push(&mut self, s: &Sample) {
        let p = &s.plant;
        let row = [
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
        ];
        for (c, v) in self.columns.iter_mut().zip(row) {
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
        let (mut s, mut n) = (0.0, 0usize);
        for (ti, xi) in t.iter().zip(x) {
            if *ti >= t0 && *ti < t1 {
                s += xi * xi;
                n += 1;
            }
        }
        if n == 0 {
            f64::NAN
        } else {
            (s / n as f64).sqrt()
        }
    }
}

/// Check a trace request against the setup: the first bad field, named, with its range.
pub fn validate(setup: &Setup, spec: &TraceSpec) -> Result<(), Error> {
    let nyq = setup.fs_hz / 2.0;
    let f_ok = |f: f64| f.is_finite() && f > 0.0 && f < nyq;
    if !f_ok(spec.freq_hz) {
        return Err(Error::invalid(
            "freq_hz",
            format!("freq_hz = {}: must be in (0, {nyq}) Hz (below Nyquist)", spec.freq_hz),
        ));
    }
    let min = min_duration_s(spec.freq_hz);
    if !(spec.duration_s.is_finite() && spec.duration_s >= min && spec.duration_s <= MAX_DURATION_S) {
        return Err(Error::invalid(
            "duration_s",
            format!(
                "duration_s = {}: must be in [{min}, {MAX_DURATION_S}] s at {} Hz (at least two periods of the \
             excitation, so that the second half the statistics use holds a whole one)",
                spec.duration_s, spec.freq_hz
            ),
        ));
    }
    let mut last = 0.0;
    for &(t, f) in &spec.freq_steps {
        if !(t.is_finite() && t >= last && t < spec.duration_s) {
            return Err(Error::invalid(
                "freq_steps",
                format!("frequency step at t = {t} s: times must increase and lie in [0, duration_s)"),
            ));
        }
        if !f_ok(f) {
            return Err(Error::invalid("freq_steps", format!("frequency step to {f} Hz: must be in (0, {nyq}) Hz")));
        }
        last = t;
    }
    Ok(())
}

/// Run a trace; every sample also goes to `sink`.
pub fn simulate(setup: &Setup, spec: &TraceSpec, mut sink: impl FnMut(&Sample)) -> Result<Trace, Error> {
    validate(setup, spec)?;
    let n_total = setup.samples(spec.duration_s);
    let mut cl = setup.closed_loop(spec.mode, spec.plant, setup.excitation(spec.freq_hz))?;
    let mut trace = Trace::with_capacity(n_total as usize);
    let mut k = 0u64;
    let mut record = |s: &Sample, trace: &mut Trace| {
        trace.push(s);
        sink(s);
    };
    for &(t, f) in &spec.freq_steps {
        let until = setup.samples(t).min(n_total);
        while k < until {
            let s = cl.step();
            record(&s, &mut trace);
            k += 1;
        }
        if k < n_total {
            k += cl.step_excitation(setup.excitation(f), |s| record(s, &mut trace));
        }
    }
    while k < n_total {
        let s = cl.step();
        record(&s, &mut trace);
        k += 1;
    }
    Ok(trace)
}

/// A trace of `mode` on `plant` driven by a recorded base acceleration (its length sets the
/// duration), with the scenario's sensors. Columns as [`simulate`]; `freq_hz` and
/// `amplitude_m` are 0 (no sine).
pub fn simulate_record(
    setup: &Setup,
    mode: Mode,
    plant: PlantVariant,
    record: RecordView<'_>,
    mut sink: impl FnMut(&Sample),
) -> Result<Trace, Error> {
    let src = crate::source::record_source(record, setup.node_rate_hz())?;
    let mut cl = setup.driven_loop(mode, plant, src, setup.sensors)?;
    let n = cl.rig.plant().len_periods().unwrap_or(0);
    if n == 0 {
        return Err(Error::invalid(
            "base_acceleration",
            format!(
                "base_acceleration: {} samples at {} Hz is shorter than one sample period of the loop",
                record.accel_mps2.len(),
                record.rate_hz
            ),
        ));
    }
    let mut trace = Trace::with_capacity(n as usize);
    for _ in 0..n {
        let s = cl.step();
        trace.push(&s);
        sink(&s);
    }
    Ok(trace)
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
            let e = simulate(&setup, &bad, |_| {}).unwrap_err();
            assert_eq!(e.key().as_deref(), Some("duration_s"));
            let e = e.to_string();
            assert!(e.contains("duration_s") && e.contains("[0.2, 3600] s at 10 Hz"), "{e}");
        }
        let shortest = TraceSpec { duration_s: 0.2, ..spec.clone() };
        assert_eq!(simulate(&setup, &shortest, |_| {}).unwrap().len(), 400);
        let bad = TraceSpec { freq_steps: vec![(0.3, 5.0), (0.2, 6.0)], ..spec };
        assert!(simulate(&setup, &bad, |_| {}).unwrap_err().to_string().contains("increase"));
    }
}
