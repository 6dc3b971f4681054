//! The family's report: a pure function of the rows (any order, any split over workers).
//!
//! # Design
//! Rows are sorted by (floor, plant, mode, oracle) first, so the report's bits do not depend
//! on the order the rows arrived in. Per (floor, plant, mode): the band ratios to the oracle,
//! the fixed law and the feedforward ([`FamilyCase`]); per (floor class, plant kind, mode) and
//! over all classes (`"all"`): the worst and the median ratio over the cases inside the limits
//! and the bands not noise-limited ([`FamilySummary`]; medians interpolate between order
//! statistics as [`crate::robustness::percentile`] does); then the learning issue's criteria
//! for the default hybrid, met or short, with the worst case named ([`FamilyReport::criteria`]).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use havis_core::controller::Mode;
use serde::Serialize;

use super::{plants, FamilyOptions, FamilyPlant, FamilyRow, FloorSpec, COHERENCE_LIMIT, SATURATION_LIMIT};
use crate::evaluate::RATIO_BANDS_HZ;
use crate::robustness::percentile;
use crate::setup::Setup;
use crate::Error;

/// One mode on one (floor, plant).
#[derive(Clone, Debug, Serialize)]
pub struct FamilyCase {
    /// Floor index in [`FamilyReport::floors`].
    pub floor: usize,
    /// Plant index in [`FamilyReport::plants`].
    pub plant: usize,
    /// Mode.
    pub mode: Mode,
    /// Median |H1| per band.
    pub band_median_h1: Vec<f64>,
    /// Ratio to the oracle per band.
    pub oracle_ratio: Vec<f64>,
    /// Ratio to the fixed law (`hybrid-fixed` on the design model) per band.
    pub fixed_ratio: Vec<f64>,
    /// Ratio to the plain feedforward per band.
    pub feedforward_ratio: Vec<f64>,
    /// Bands where both this curve's and the oracle's coherence are under [`COHERENCE_LIMIT`].
    pub noise_limited: Vec<bool>,
    /// Bands where the oracle's coherence is under [`COHERENCE_LIMIT`] (this curve's may not
    /// be: then it adds floor-driven motion the sensors resolve over a reference they do not).
    pub oracle_unresolved: Vec<bool>,
    /// rms coil voltage, V.
    pub coil_rms_v: f64,
    /// Fraction of samples at the coil's limit.
    pub saturated_fraction: f64,
    /// Faults counted.
    pub faults: u32,
    /// The references of this (floor, plant) (oracle, fixed law, feedforward) inside the
    /// coil's authority and unfaulted.
    pub inside_limits: bool,
}

/// Worst and median over a group of cases.
#[derive(Clone, Debug, Serialize)]
pub struct FamilySummary {
    /// Floor class (`"all"` over every class).
    pub class: String,
    /// `"nominal"`, `"drifted"` or `"population"`.
    pub plant_kind: String,
    /// Mode.
    pub mode: Mode,
    /// (floor, plant) cases.
    pub cases: usize,
    /// Cases inside the limits.
    pub inside: usize,
    /// Bands counted (inside the limits, not noise-limited).
    pub bands: usize,
    /// Worst and median band ratio to the oracle (NaN: nothing counted).
    pub oracle_worst: f64,
    /// See `oracle_worst`.
    pub oracle_median: f64,
    /// Worst band ratio to the fixed law.
    pub fixed_worst: f64,
    /// Median band ratio to the fixed law.
    pub fixed_median: f64,
    /// Worst band ratio to the plain feedforward.
    pub feedforward_worst: f64,
    /// Median band ratio to the plain feedforward.
    pub feedforward_median: f64,
    /// Where the worst ratio to the oracle is: floor, plant, band.
    pub oracle_worst_at: String,
}

/// The family's report.
#[derive(Clone, Debug, Serialize)]
pub struct FamilyReport {
    /// Sampling rate, Hz.
    pub fs_hz: f64,
    /// Settling per curve, s (the stated convergence time).
    pub settle_s: f64,
    /// Measured per curve, s (a record: its length less the settling).
    pub duration_s: f64,
    /// The options.
    pub options: FamilyOptions,
    /// The design model.
    pub design: String,
    /// The plant model (`linear`, `nonlinear`, `rig`).
    pub plant_model: String,
    /// The bands, Hz.
    pub bands_hz: Vec<[f64; 2]>,
    /// The floors (synthesised, then records).
    pub floors: Vec<FloorSpec>,
    /// The plants.
    pub plants: Vec<FamilyPlant>,
    /// Plants of the population left out, and why.
    pub notes: Vec<String>,
    /// Every (floor, plant, mode).
    pub cases: Vec<FamilyCase>,
    /// Per (class, plant kind, mode), and over all classes.
    pub summary: Vec<FamilySummary>,
    /// The default hybrid against the learning issue's criteria, one line each.
    pub criteria: Vec<String>,
    /// True when every floor ran to its end.
    pub complete: bool,
}

fn ratio(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x / y).collect()
}

fn worst_median(mut v: Vec<f64>) -> (f64, f64) {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    (v[v.len() - 1], percentile(&v, 50.0))
}

/// The report of a family's rows; `records` names the record floors (after the synthesised).
pub fn report(
    setup: &Setup,
    opts: &FamilyOptions,
    rows: &[FamilyRow],
    records: &[String],
    complete: bool,
) -> Result<FamilyReport, Error> {
    let (ps, notes) = plants(setup, opts);
    let mut floors = opts.floors();
    for (i, name) in records.iter().enumerate() {
        floors.push(FloorSpec {
            class: super::FloorClass::Record,
            index: i,
            seed: 0,
            slope: None,
            level_mps2: f64::NAN,
            vc_class: None,
            tones: Vec::new(),
            description: name.clone(),
        });
    }
    let mut sorted: Vec<&FamilyRow> = rows.iter().collect();
    sorted.sort_by_key(|r| (r.floor, r.plant, r.mode, r.oracle));
    // (floor, plant) -> its rows.
    let mut by_case: BTreeMap<(usize, usize), Vec<&FamilyRow>> = BTreeMap::new();
    for r in &sorted {
        if r.floor >= floors.len() || r.plant >= ps.len() {
            return Err(Error::Transport(format!("row of floor {} plant {}: not in this family", r.floor, r.plant)));
        }
        by_case.entry((r.floor, r.plant)).or_default().push(r);
    }
    let mut cases = Vec::new();
    for ((f, p), rs) in &by_case {
        let find = |m: Mode, oracle: bool| rs.iter().find(|r| r.mode == m && r.oracle == oracle);
        let oracle = find(Mode::HybridFixed, true).or_else(|| find(Mode::HybridFixed, false));
        let fixed = find(Mode::HybridFixed, false);
        let ff = find(Mode::Feedforward, false);
        // The physical limit is the references': when the oracle, the fixed law or the
        // feedforward clips, the floor is beyond the coil's authority. A mode that clips where
        // they do not is failing on its own, and its ratios show it.
        let within = |r: &&&FamilyRow| r.saturated_fraction <= SATURATION_LIMIT && r.faults == 0;
        let inside = [oracle, fixed, ff].iter().all(|r| r.is_none_or(|r| within(&r)));
        for r in rs.iter().filter(|r| !r.oracle) {
            let to =
                |x: Option<&&FamilyRow>| x.map(|x| ratio(&r.band_median_h1, &x.band_median_h1)).unwrap_or_default();
            cases.push(FamilyCase {
                floor: *f,
                plant: *p,
                mode: r.mode,
                band_median_h1: r.band_median_h1.clone(),
                oracle_ratio: to(oracle),
                fixed_ratio: to(fixed),
                feedforward_ratio: to(ff),
                oracle_unresolved: oracle
                    .map(|o| o.band_coherence.iter().map(|g| g.is_nan() || *g < COHERENCE_LIMIT).collect())
                    .unwrap_or_default(),
                // Neither this curve nor the oracle resolves the band: both H1 are noise.
                noise_limited: oracle
                    .map(|o| {
                        let low = |g: &f64| g.is_nan() || *g < COHERENCE_LIMIT;
                        o.band_coherence.iter().zip(&r.band_coherence).map(|(a, b)| low(a) && low(b)).collect()
                    })
                    .unwrap_or_default(),
                coil_rms_v: r.coil_rms_v,
                saturated_fraction: r.saturated_fraction,
                faults: r.faults,
                inside_limits: inside,
            });
        }
    }
    let summary = summarise(&cases, &floors, &ps, opts);
    let criteria = criteria(setup, &cases, &floors, &ps);
    let e = &setup.scenario.evaluate;
    Ok(FamilyReport {
        fs_hz: setup.fs_hz,
        settle_s: e.settle_s,
        duration_s: e.duration_s,
        options: opts.clone(),
        design: setup.design_name().to_string(),
        plant_model: format!("{:?}", setup.scenario.plant.model).to_lowercase(),
        bands_hz: RATIO_BANDS_HZ.to_vec(),
        floors,
        plants: ps,
        notes,
        cases,
        summary,
        criteria,
        complete,
    })
}

/// A counted band ratio: `(ratio, case, band)`.
type Counted<'a> = (f64, &'a FamilyCase, usize);

/// The counted band ratios of `cases`: `(ratio, case, band)` over the cases inside the
/// limits and the bands not noise-limited.
fn counted<'a>(cases: impl Iterator<Item = &'a FamilyCase>, pick: fn(&FamilyCase) -> &Vec<f64>) -> Vec<Counted<'a>> {
    cases
        .filter(|c| c.inside_limits)
        .flat_map(|c| {
            pick(c)
                .iter()
                .enumerate()
                .filter(|(b, _)| !c.noise_limited.get(*b).copied().unwrap_or(false))
                .map(move |(b, x)| (*x, c, b))
        })
        .collect()
}

fn describe(c: &FamilyCase, b: usize, floors: &[FloorSpec], ps: &[FamilyPlant]) -> String {
    let [lo, hi] = RATIO_BANDS_HZ[b];
    format!("{} {}, {}, {lo}-{hi} Hz", floors[c.floor].class.as_str(), floors[c.floor].description, ps[c.plant].label)
}

fn summarise(
    cases: &[FamilyCase],
    floors: &[FloorSpec],
    ps: &[FamilyPlant],
    opts: &FamilyOptions,
) -> Vec<FamilySummary> {
    let mut classes: Vec<String> = floors.iter().map(|f| f.class.as_str().to_string()).collect();
    classes.dedup();
    classes.push("all".into());
    let mut kinds: Vec<&str> = ps.iter().map(|p| p.kind).collect();
    kinds.dedup();
    let mut out = Vec::new();
    for class in &classes {
        for kind in &kinds {
            for mode in opts.run_modes() {
                let group: Vec<&FamilyCase> = cases
                    .iter()
                    .filter(|c| {
                        c.mode == mode
                            && ps[c.plant].kind == *kind
                            && (class == "all" || floors[c.floor].class.as_str() == class)
                    })
                    .collect();
                if group.is_empty() {
                    continue;
                }
                let o = counted(group.iter().copied(), |c| &c.oracle_ratio);
                let (ow, om) = worst_median(o.iter().map(|x| x.0).collect());
                let at = o
                    .iter()
                    .filter(|x| x.0.is_finite())
                    .max_by(|a, b| a.0.total_cmp(&b.0))
                    .map(|(_, c, b)| describe(c, *b, floors, ps))
                    .unwrap_or_default();
                let (fw, fm) =
                    worst_median(counted(group.iter().copied(), |c| &c.fixed_ratio).iter().map(|x| x.0).collect());
                let (ffw, ffm) = worst_median(
                    counted(group.iter().copied(), |c| &c.feedforward_ratio).iter().map(|x| x.0).collect(),
                );
                out.push(FamilySummary {
                    class: class.clone(),
                    plant_kind: kind.to_string(),
                    mode,
                    cases: group.len(),
                    inside: group.iter().filter(|c| c.inside_limits).count(),
                    bands: o.len(),
                    oracle_worst: ow,
                    oracle_median: om,
                    fixed_worst: fw,
                    fixed_median: fm,
                    feedforward_worst: ffw,
                    feedforward_median: ffm,
                    oracle_worst_at: at,
                });
            }
        }
    }
    out
}

/// The criteria of the learning issue for the default hybrid, over the counted bands: at
/// most 1.1x its fixed law and 1.1x the plain feedforward (every plant), within 2x of the
/// oracle (every plant the design is not: the mismatched ones).
fn criteria(setup: &Setup, cases: &[FamilyCase], floors: &[FloorSpec], ps: &[FamilyPlant]) -> Vec<String> {
    let hybrid = || cases.iter().filter(|c| c.mode == Mode::Hybrid);
    let nominal = setup.scenario.plant.params();
    let mismatched = |c: &&FamilyCase| ps[c.plant].params != nominal;
    let mut out = Vec::new();
    let lines: [(&str, f64, Vec<Counted<'_>>); 3] = [
        ("x its fixed law", 1.1, counted(hybrid(), |c| &c.fixed_ratio)),
        ("x the plain feedforward", 1.1, counted(hybrid(), |c| &c.feedforward_ratio)),
        ("x the oracle (mismatched plants)", 2.0, counted(hybrid().filter(mismatched), |c| &c.oracle_ratio)),
    ];
    for (what, bound, v) in lines {
        let over = v.iter().filter(|x| x.0 > bound).count();
        let worst = v.iter().filter(|x| x.0.is_finite()).max_by(|a, b| a.0.total_cmp(&b.0));
        let line = match worst {
            None => format!("hybrid <= {bound}{what}: nothing counted"),
            Some((w, c, b)) => format!(
                "hybrid <= {bound}{what}: {} ({over} of {} bands over; worst {w:.2} at {})",
                if over == 0 { "met" } else { "SHORT" },
                v.len(),
                describe(c, *b, floors, ps)
            ),
        };
        out.push(line);
    }
    let outside = hybrid().filter(|c| !c.inside_limits).count();
    let noisy: usize =
        hybrid().filter(|c| c.inside_limits).map(|c| c.noise_limited.iter().filter(|x| **x).count()).sum();
    out.push(format!(
        "not counted: {outside} (floor, plant) cases outside the coil's authority or faulted (> {:.1} % of samples at the limit), {noisy} noise-limited bands (its and the oracle's coherence < {COHERENCE_LIMIT})",
        100.0 * SATURATION_LIMIT
    ));
    out
}

impl FamilyReport {
    /// The summary as a text table (at most 100 columns).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "floor family: {} floors x {} plants ({} model, design \"{}\"), {:.0} s settled + {:.0} s measured at {} Hz",
            self.floors.len(),
            self.plants.len(),
            self.plant_model,
            self.design,
            self.settle_s,
            self.duration_s,
            self.fs_hz
        );
        let _ = writeln!(s, "band ratios of median |H1| (1-3/3-10/10-30/30-50 Hz): worst / median over counted bands");
        let _ = writeln!(
            s,
            "{:<7} {:<10} {:<13} {:>7} {:>6} {:>15} {:>15} {:>15}",
            "floors", "plant", "mode", "inside", "bands", "x oracle", "x fixed law", "x feedforward"
        );
        let pair = |w: f64, m: f64| if w.is_finite() { format!("{w:.2} / {m:.2}") } else { "-".into() };
        for r in &self.summary {
            let _ = writeln!(
                s,
                "{:<7} {:<10} {:<13} {:>7} {:>6} {:>15} {:>15} {:>15}",
                r.class,
                r.plant_kind,
                r.mode.as_str(),
                format!("{}/{}", r.inside, r.cases),
                r.bands,
                pair(r.oracle_worst, r.oracle_median),
                pair(r.fixed_worst, r.fixed_median),
                pair(r.feedforward_worst, r.feedforward_median)
            );
        }
        let _ = writeln!(s, "\ncriteria (the default hybrid):");
        for c in &self.criteria {
            let _ = writeln!(s, "  {c}");
        }
        for n in &self.notes {
            let _ = writeln!(s, "  note: {n}");
        }
        s
    }

    /// One CSV row per (floor, plant, mode): the floor's values, the bands' medians and ratios.
    pub fn to_csv(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# havis family, complete = {}", self.complete);
        let _ = write!(s, "class,floor,plant,mode,inside_limits,coil_rms_v,saturated_fraction,faults");
        for what in ["h1", "x_oracle", "x_fixed", "x_feedforward", "noise_limited"] {
            for [lo, hi] in &self.bands_hz {
                let _ = write!(s, ",{what}_{lo}_{hi}hz");
            }
        }
        s.push('\n');
        let cells = |v: &[f64]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",");
        let n = self.bands_hz.len();
        let pad = |v: &[f64]| if v.is_empty() { vec!["".to_string(); n].join(",") } else { cells(v) };
        for c in &self.cases {
            let f = &self.floors[c.floor];
            let _ = writeln!(
                s,
                "{},\"{}\",{},{},{},{},{},{},{},{},{},{},{}",
                f.class.as_str(),
                f.description,
                self.plants[c.plant].label,
                c.mode.as_str(),
                c.inside_limits,
                c.coil_rms_v,
                c.saturated_fraction,
                c.faults,
                pad(&c.band_median_h1),
                pad(&c.oracle_ratio),
                pad(&c.fixed_ratio),
                pad(&c.feedforward_ratio),
                c.noise_limited.iter().map(|b| b.to_string()).collect::<Vec<_>>().join(",")
            );
        }
        s
    }
}
