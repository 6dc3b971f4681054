//! One gain set inspected: transmissibility over a frequency grid, poles and the verdict.
//!
//! # Design
//! The single implementation behind `havis analyze` and the Python `havis.analyze`: it
//! calls `havis_core::analysis` and packs the result. The analog loop is the paper's
//! eq. (24); the digital loop is the sampled loop as it runs (conditioning filters,
//! one-sample delay, ZOH) at a given sampling rate. Poles are in rad/s; for the digital
//! loop they are the s-plane equivalents `ln(z) fs` of the closed-loop eigenvalues.
//!
//! What it refuses, so that a caller never prints a result that is not one:
//! - gains outside their plant-scaled range ([`Gains::check_range`]; the message names the
//!   gain and the range);
//! - a sampling rate outside [`digital_fs_range`] for the digital loop (the message names
//!   the rate, the only conditioning setting the callers expose, and its range);
//! - an analysis whose iterations did not converge or whose independent verdicts disagree
//!   (`havis_core::analysis::AnalysisError`);
//! - a transmissibility or pole that is not finite.

use havis_core::analysis::continuous::ContinuousLoop;
use havis_core::analysis::digital::{DigitalLoop, LoopPlant};
use havis_core::analysis::{abs, grid_len};
use havis_core::conditioning::ConditionerConfig;
use havis_core::controller::gains::Gains;
use havis_core::params::PlantParams;
use havis_core::plant::FS_RANGE_HZ;
use serde::Serialize;

use crate::Error;

/// The highest jerk-differentiator bandwidth the conditioning accepts, as a fraction of the
/// sampling rate (the upper end of `ConditionerConfig::validate`'s `jerk_bandwidth_hz`
/// range, `0.45 fs`; a test keeps the two equal).
pub const JERK_BANDWIDTH_MAX_FRACTION: f64 = 0.45;

/// Sampling rates at which the digital loop can be analysed with the reference
/// conditioning, Hz: the plant models' range, raised at the bottom to where the reference
/// 200 Hz jerk differentiator fits (`fs >= 200 / 0.45 = 444.4 Hz`).
pub fn digital_fs_range() -> (f64, f64) {
    let jerk = ConditionerConfig::REFERENCE.jerk_bandwidth_hz / JERK_BANDWIDTH_MAX_FRACTION;
    (FS_RANGE_HZ.0.max(jerk), FS_RANGE_HZ.1)
}

/// The reference conditioning at sampling rate `fs_hz`, for the digital loop. `option` is
/// how the caller spells the rate (`--fs`, `fs`): a refused rate is reported under that
/// name with [`digital_fs_range`] (rounded inwards to 0.1 Hz) and why.
pub fn digital_config(fs_hz: f64, option: &str) -> Result<ConditionerConfig, Error> {
    let (lo, hi) = digital_fs_range();
    let cfg = ConditionerConfig::at_rate(fs_hz);
    if fs_hz.is_finite() && fs_hz >= lo && fs_hz <= hi && cfg.validate().is_ok() {
        return Ok(cfg);
    }
    Err(Error::invalid(
        option,
        format!(
            "{option} = {}: the digital loop needs a sampling rate in [{:.1}, {hi}] Hz (its conditioning's \
         {} Hz jerk differentiator must stay below {JERK_BANDWIDTH_MAX_FRACTION} x the sampling rate)",
            crate::config::num(fs_hz),
            (lo * 10.0).ceil() / 10.0,
            ConditionerConfig::REFERENCE.jerk_bandwidth_hz
        ),
    ))
}

/// Which loop to analyse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LoopKind {
    /// The paper's continuous loop, eq. (24).
    Analog,
    /// The sampled loop with the given conditioning (its `fs_hz` is the sampling rate).
    Digital(ConditionerConfig),
}

/// The result of inspecting one gain set.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct AnalysisReport {
    /// `"analog"` or `"digital"`.
    #[serde(rename = "loop")]
    pub loop_kind: &'static str,
    /// The gains analysed, by name.
    pub gains: std::collections::BTreeMap<&'static str, f64>,
    /// Every pole strictly stable.
    pub stable: bool,
    /// Closed-loop poles `[re, im]`, rad/s.
    pub poles: Vec<[f64; 2]>,
    /// Frequencies, Hz.
    pub freq_hz: Vec<f64>,
    /// `|x1/x0|` at each frequency.
    pub transmissibility: Vec<f64>,
    /// Frequency of the largest `|T|` on the grid, Hz.
    pub peak_hz: f64,
    /// Largest `|T|` on the grid.
    pub peak_transmissibility: f64,
}

/// A validated inclusive frequency grid `start:stop:step`, Hz.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FreqGrid {
    /// First frequency, Hz.
    pub start: f64,
    /// Last frequency (inclusive, if on the grid), Hz.
    pub stop: f64,
    /// Step, Hz.
    pub step: f64,
}

/// Most points a grid may have.
pub const MAX_GRID_POINTS: usize = 1_000_000;

impl FreqGrid {
    /// Check the grid: finite, `0 <= start <= stop`, `step > 0`, at most
    /// [`MAX_GRID_POINTS`] points. The message names the offending part.
    pub fn new(start: f64, stop: f64, step: f64) -> Result<Self, Error> {
        let n = crate::config::num;
        let (start_s, stop_s, step_s) = (n(start), n(stop), n(step));
        for (name, v) in [("start", start), ("stop", stop), ("step", step)] {
            if !v.is_finite() {
                return Err(Error::invalid(name, format!("{name} = {}: must be a finite number", n(v))));
            }
        }
        if start < 0.0 {
            return Err(Error::invalid("start", format!("start = {start_s}: must be >= 0 Hz")));
        }
        if step <= 0.0 {
            return Err(Error::invalid("step", format!("step = {step_s}: must be > 0 Hz")));
        }
        if stop < start {
            return Err(Error::invalid(
                "stop",
                format!("stop = {stop_s} is below start = {start_s}: need start <= stop"),
            ));
        }
        if (stop - start) / step + 1.0 > MAX_GRID_POINTS as f64 {
            return Err(Error::invalid(
                "step",
                format!("{start_s}:{stop_s}:{step_s} has more than {MAX_GRID_POINTS} points"),
            ));
        }
        Ok(Self { start, stop, step })
    }

    /// The frequencies.
    pub fn points(&self) -> Vec<f64> {
        (0..grid_len(self.start, self.stop, self.step)).map(|i| self.start + i as f64 * self.step).collect()
    }
}

/// Parse `start:stop:step` (Hz).
pub fn parse_freq_grid(s: &str) -> Result<FreqGrid, Error> {
    let parts: Vec<&str> = s.split(':').collect();
    if parts.len() != 3 {
        return Err(Error::invalid("grid", format!("'{s}': expected start:stop:step in Hz, e.g. 0.5:50:0.5")));
    }
    let mut v = [0.0; 3];
    for (i, (p, name)) in parts.iter().zip(["start", "stop", "step"]).enumerate() {
        v[i] = p
            .trim()
            .parse::<f64>()
            .map_err(|_| Error::invalid(name, format!("'{s}': {name} '{p}' is not a number")))?;
    }
    FreqGrid::new(v[0], v[1], v[2]).map_err(|e| match e {
        Error::Invalid { key, message } => Error::Invalid { key, message: format!("'{s}': {message}") },
        e => e,
    })
}

/// Parse `Kp=1,Kv=1000,...`: any subset of the 7 names (case-insensitive), each at most
/// once, finite values; missing gains are 0.
pub fn parse_gains(s: &str) -> Result<Gains, Error> {
    let mut g = Gains::ZERO;
    let mut seen = [false; 7];
    for item in s.split(',').map(str::trim).filter(|x| !x.is_empty()) {
        let Some((name, value)) = item.split_once('=') else {
            return Err(Error::invalid("gains", format!("'{item}': expected NAME=VALUE, e.g. Kv=1000")));
        };
        let (name, value) = (name.trim(), value.trim());
        let Some(i) = Gains::NAMES.iter().position(|n| n.eq_ignore_ascii_case(name)) else {
            return Err(Error::invalid(
                "gains",
                format!("unknown gain '{name}': expected one of {}", Gains::NAMES.join(", ")),
            ));
        };
        let canonical = Gains::NAMES[i];
        let v: f64 = value
            .parse()
            .map_err(|_| Error::invalid(canonical, format!("gain {canonical} = '{value}' is not a number")))?;
        if !v.is_finite() {
            return Err(Error::invalid(canonical, format!("gain {canonical} = {value}: must be a finite number")));
        }
        if seen[i] {
            return Err(Error::invalid(canonical, format!("gain {canonical} is given twice")));
        }
        seen[i] = true;
        g.set(canonical, v);
    }
    Ok(g)
}

/// Analyse `gains` on plant `p` over `freqs` (each finite and >= 0 Hz; below Nyquist for
/// the digital loop). The gains must lie in their range on `p` ([`Gains::check_range`]).
/// The analog verdict is Routh-Hurwitz on eq. (24)'s full denominator, cross-checked with
/// the companion-matrix and state-space eigenvalues; the digital one is the spectral radius
/// of the closed-loop transition matrix. Any failure or non-finite result is an error.
///
/// What `havis analyze` prints: the paper's Figure 5 gain set is unstable (a right-half-plane
/// pair), the same set without its jerk gain is stable:
/// ```
/// use havis_core::controller::gains::Gains;
/// use havis_core::params::PlantParams;
/// use havis_sim::analysis_report::{analyze, LoopKind};
///
/// let fig5 = Gains { kp: 1.0, kv: 1000.0, ka: 10.0, kj: 50.0, kpb: 10285.0, kvb: 10.0, kab: -10.0 };
/// let freqs: Vec<f64> = (1..=100).map(|i| 0.5 * i as f64).collect();
/// let r = analyze(&PlantParams::REFERENCE, &fig5, &freqs, LoopKind::Analog)?;
/// assert!(!r.stable);
/// assert!(r.poles.iter().any(|[re, _]| *re > 0.0));
/// let r = analyze(&PlantParams::REFERENCE, &Gains { kj: 0.0, ..fig5 }, &freqs, LoopKind::Analog)?;
/// assert!(r.stable && r.transmissibility.len() == freqs.len());
/// # Ok::<(), havis_sim::Error>(())
/// ```
pub fn analyze(p: &PlantParams, gains: &Gains, freqs: &[f64], kind: LoopKind) -> Result<AnalysisReport, Error> {
    if let Some((i, v)) = freqs.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0)) {
        return Err(Error::invalid(
            format!("freq_hz[{i}]"),
            format!("freq_hz[{i}] = {v}: frequencies must be finite and >= 0 Hz"),
        ));
    }
    p.validate().map_err(Error::param(""))?;
    gains.check_range(p).map_err(|e| Error::invalid(e.gain, e.to_string()))?;
    let (stable, poles, t): (bool, Vec<[f64; 2]>, Vec<f64>) = match kind {
        LoopKind::Analog => {
            let l = ContinuousLoop::new(p, gains).map_err(Error::analysis("the analog loop"))?;
            let v = l.verdict().map_err(Error::analysis("the analog loop's verdict"))?;
            let poles = v.poles.as_slice().iter().map(|z| [z.re, z.im]).collect();
            (v.stable, poles, freqs.iter().map(|&f| l.transmissibility(f)).collect())
        }
        LoopKind::Digital(cfg) => {
            let coeffs = cfg.coefficients().map_err(Error::param(""))?;
            if let Some(f) = freqs.iter().find(|&&f| f >= cfg.fs_hz / 2.0) {
                return Err(Error::invalid(
                    "freq_hz",
                    format!("frequency {f} Hz is at or above the Nyquist frequency {} Hz", cfg.fs_hz / 2.0),
                ));
            }
            let l = DigitalLoop::new(&LoopPlant::OneDof(*p), &coeffs, gains)
                .map_err(Error::analysis("the digital loop"))?;
            let ev = l.eigenvalues().map_err(Error::analysis("the digital loop's eigenvalues"))?;
            let mut poles: Vec<[f64; 2]> = ev
                .iter()
                .filter(|z| abs(**z) > 1e-12)
                .map(|z| [libm::log(abs(*z)) * cfg.fs_hz, libm::atan2(z.im, z.re) * cfg.fs_hz])
                .collect();
            poles.sort_by(|a, b| b[0].total_cmp(&a[0]).then(b[1].total_cmp(&a[1])));
            let r = ev.iter().map(|z| abs(*z)).fold(0.0, f64::max);
            (r < 1.0, poles, freqs.iter().map(|&f| l.transmissibility(f)).collect())
        }
    };
    if let Some(z) = poles.iter().find(|z| !(z[0].is_finite() && z[1].is_finite())) {
        return Err(Error::invalid(
            "poles",
            format!("a closed-loop pole is not finite ({} {:+}j): no result", z[0], z[1]),
        ));
    }
    if let Some((f, v)) = freqs.iter().zip(&t).find(|(_, v)| !v.is_finite()) {
        return Err(Error::invalid(
            "transmissibility",
            format!("|T| at {f} Hz is not finite ({v}): the loop's response overflowed, no result"),
        ));
    }
    let (peak_hz, peak_transmissibility) = freqs
        .iter()
        .zip(&t)
        .fold((f64::NAN, f64::NEG_INFINITY), |best, (&f, &v)| if v > best.1 { (f, v) } else { best });
    Ok(AnalysisReport {
        loop_kind: match kind {
            LoopKind::Analog => "analog",
            LoopKind::Digital(_) => "digital",
        },
        gains: Gains::NAMES.iter().copied().zip(gains.as_array()).collect(),
        stable,
        poles,
        freq_hz: freqs.to_vec(),
        transmissibility: t,
        peak_hz,
        peak_transmissibility,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_parse_and_errors_name_the_culprit() {
        let g = parse_gains("Kp=1,Kv=1000,Ka=10,Kj=50,Kpb=10285,Kvb=10,Kab=-10").unwrap();
        assert_eq!(g, Gains::PAPER_FIG5);
        assert_eq!(parse_gains("kv=5").unwrap(), Gains { kv: 5.0, ..Gains::ZERO });
        assert!(parse_gains("Kv=abc").unwrap_err().to_string().contains("Kv"));
        assert!(parse_gains("Kq=3").unwrap_err().to_string().contains("Kq"));
        assert!(parse_gains("Kv=nan").unwrap_err().to_string().contains("finite"));
        assert!(parse_gains("Kv=inf").unwrap_err().to_string().contains("Kv"));
        assert!(parse_gains("Kv=1,kv=2").unwrap_err().to_string().contains("twice"));
        assert!(parse_gains("Kv").unwrap_err().to_string().contains("NAME=VALUE"));
    }

    #[test]
    fn grids_parse_inclusively_and_reject_bad_ranges() {
        let g = parse_freq_grid("0.5:50:0.5").unwrap();
        let p = g.points();
        assert_eq!(p.len(), 100);
        assert_eq!((p[0], p[99]), (0.5, 50.0));
        assert!(parse_freq_grid("5:1:0.5").unwrap_err().to_string().contains("stop"));
        assert!(parse_freq_grid("1:5:0").unwrap_err().to_string().contains("step"));
        assert!(parse_freq_grid("1:5").unwrap_err().to_string().contains("start:stop:step"));
        assert!(parse_freq_grid("a:5:1").unwrap_err().to_string().contains("start 'a'"));
        assert!(parse_freq_grid("-1:5:1").unwrap_err().to_string().contains("start"));
    }

    #[test]
    fn reports_agree_with_core_and_flag_instability() {
        let p = PlantParams::REFERENCE;
        let f: Vec<f64> = parse_freq_grid("0.5:50:0.5").unwrap().points();
        let r = analyze(&p, &Gains::PAPER_FIG5, &f, LoopKind::Analog).unwrap();
        assert!(!r.stable);
        assert_eq!(r.poles.len(), 3);
        assert!(r.poles.iter().any(|z| (z[0] - 2.2).abs() < 0.1 && (z[1] - 6.2).abs() < 0.1));
        let u = analyze(&p, &Gains::ZERO, &f, LoopKind::Analog).unwrap();
        assert!(u.stable && (u.peak_hz - 5.5).abs() < 1e-9 && (u.peak_transmissibility - 4.05).abs() < 0.03);
        let d = analyze(&p, &Gains::ZERO, &f, LoopKind::Digital(ConditionerConfig::REFERENCE)).unwrap();
        for (a, b) in u.transmissibility.iter().zip(&d.transmissibility) {
            assert!((a / b - 1.0).abs() < 1e-9);
        }
        assert!(d.stable);
        assert!(analyze(&p, &Gains::ZERO, &[1500.0], LoopKind::Digital(ConditionerConfig::REFERENCE)).is_err());
        assert!(analyze(&p, &Gains::ZERO, &[1.0, f64::NAN], LoopKind::Analog)
            .unwrap_err()
            .to_string()
            .contains("freq_hz[1]"));
        assert!(analyze(&p, &Gains::ZERO, &[-2.0], LoopKind::Analog).unwrap_err().to_string().contains("freq_hz[0]"));
    }

    #[test]
    fn out_of_range_gains_are_refused_by_name_with_their_range() {
        let p = PlantParams::REFERENCE;
        let b = havis_core::controller::gains::GainBounds::for_plant(&p).unwrap().max_abs;
        for kind in [LoopKind::Analog, LoopKind::Digital(ConditionerConfig::REFERENCE)] {
            for (i, name) in Gains::NAMES.iter().enumerate() {
                let mut g = Gains::ZERO;
                g.set(name, 1e305);
                let e = analyze(&p, &g, &[1.0], kind).unwrap_err();
                assert_eq!(e.key().as_deref(), Some(*name));
                let e = e.to_string();
                assert!(e.contains(&format!("gain {name} = 1e305")), "{e}");
                assert!(e.contains(&format!("{:.4e}", b[i])), "{e}");
            }
        }
    }

    #[test]
    fn large_gains_in_range_give_finite_results_or_an_error() {
        // The verdict's agreement with the state-space eigenvalues is tested in havis-core;
        // here: no NaN ever reaches a report.
        let p = PlantParams::REFERENCE;
        let f: Vec<f64> = parse_freq_grid("0:999:37").unwrap().points();
        for g in [
            Gains { kp: 2e12, ..Gains::ZERO },
            Gains { kv: 1e9, ..Gains::ZERO },
            Gains { ka: -1e6, ..Gains::ZERO },
            Gains { kp: 4e21, kv: 6e13, ka: 1e6, kj: 1e4, kpb: -4e21, kvb: -6e13, kab: -1e6 },
        ] {
            for kind in [LoopKind::Analog, LoopKind::Digital(ConditionerConfig::REFERENCE)] {
                if let Ok(r) = analyze(&p, &g, &f, kind) {
                    assert!(r.transmissibility.iter().all(|t| t.is_finite()), "{g:?} {kind:?}");
                    assert!(r.poles.iter().flatten().all(|x| x.is_finite()));
                    assert!(r.peak_transmissibility.is_finite());
                }
            }
        }
        let r = analyze(&p, &Gains { kp: 2e12, ..Gains::ZERO }, &[1.0], LoopKind::Analog).unwrap();
        assert!(!r.stable && r.poles.len() == 3, "{r:?}");
    }

    #[test]
    fn digital_sampling_rate_range_names_the_option_and_matches_the_conditioning() {
        let (lo, hi) = digital_fs_range();
        assert!(digital_config(lo, "--fs").is_ok() && digital_config(hi, "--fs").is_ok());
        for fs in [lo * (1.0 - 1e-9), hi * (1.0 + 1e-9), 100.0, f64::NAN, -5.0] {
            let e = digital_config(fs, "--fs").unwrap_err();
            assert_eq!(e.key().as_deref(), Some("--fs"));
            let e = e.to_string();
            assert!(e.starts_with(&format!("--fs = {fs}:")) && e.contains("[444.5, 100000] Hz"), "{e}");
            assert!(!e.contains("jerk_bandwidth_hz"), "names a setting the caller cannot change: {e}");
        }
        // The rounded bound in the message is itself accepted.
        assert!(digital_config(444.5, "fs").is_ok());
        // JERK_BANDWIDTH_MAX_FRACTION is the conditioning's own limit.
        let at = |bw: f64| ConditionerConfig { jerk_bandwidth_hz: bw, ..ConditionerConfig::at_rate(1000.0) }.validate();
        assert!(at(JERK_BANDWIDTH_MAX_FRACTION * 1000.0).is_ok());
        assert!(at(JERK_BANDWIDTH_MAX_FRACTION * 1000.0 * (1.0 + 1e-9)).is_err());
    }
}
