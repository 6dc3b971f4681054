//! The report of a population: the per-plant results aggregated into bands, distributions,
//! the worst and the excluded plants, and the ratios to the oracle.
//!
//! # Design
//! [`aggregate`] is a pure function of the per-plant results (sorted by index first), so
//! runs split over threads, chunks or Dask workers give the same bits; it runs only the
//! nominal plant itself (the curve drawn on top of the bands). Percentiles interpolate
//! linearly between order statistics (numpy's default).

use std::ops::Range;
use std::sync::atomic::AtomicBool;

use havis_core::params::PlantParams;
use serde::{Deserialize, Serialize};

use super::draw::Draw;
use super::run::{oracle_setup, run_mode_until, ModeRun, PlantRun, Status};
use crate::config::{nominal_param, DesignModel, Mode, Scenario};
use crate::setup::Setup;
use crate::sweep::{oracle_runs, own_oracle_mode};
use crate::Error;

/// The percentiles of the bands.
pub const PERCENTILES: [f64; 3] = [5.0, 50.0, 95.0];

/// A plant's full parameters, as the scenario names them (the `[plant]` keys, i.e. the
/// core's `PlantParams` flattened, and `noise_rms_mps2`): enough to re-run it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantRecord {
    /// The plant's parameters (flattened: one JSON key per field).
    #[serde(flatten)]
    pub plant: PlantParams,
    /// Accelerometer noise, m/s^2 rms.
    pub noise_rms_mps2: f64,
    /// Total stiffness K = Keq + Ky, N/m (derived).
    pub stiffness_n_per_m: f64,
    /// Undamped natural frequency, Hz (derived).
    pub natural_frequency_hz: f64,
}

impl PlantRecord {
    /// The record of a drawn plant.
    pub fn of(scenario: &Scenario, d: &Draw) -> Self {
        let (p, noise) = d.apply(scenario);
        Self {
            plant: p,
            noise_rms_mps2: noise,
            stiffness_n_per_m: p.stiffness_n_per_m(),
            natural_frequency_hz: p.natural_frequency_hz(),
        }
    }
}

/// The plant with the largest max |T| of a mode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorstPlant {
    /// Index in the population (`havis robustness --plant INDEX` re-runs it).
    pub index: u64,
    /// Its max |T| over the spec band.
    pub max_t: f64,
    /// Where, Hz.
    pub at_hz: f64,
    /// Its |T| at every frequency.
    pub transmissibility: Vec<f64>,
    /// Its parameters.
    pub params: PlantRecord,
}

/// A plant left out of a mode's bands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Excluded {
    /// Index in the population.
    pub index: u64,
    /// `unstable`, `faulted`, `verdict_failed` or `plant_refused`.
    pub reason: String,
    /// In words.
    pub detail: String,
    /// Spectral radius of the digital loop (`null` when it could not be computed).
    pub spectral_radius: Option<f64>,
    /// Its parameters.
    pub params: PlantRecord,
}

/// Percentiles of a distribution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quantiles {
    /// 5 %.
    pub p5: f64,
    /// 50 % (median).
    pub p50: f64,
    /// 95 %.
    pub p95: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

/// The plant with the largest ratio of a mode to the oracle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorstRatio {
    /// Index in the population.
    pub index: u64,
    /// Its max over the frequencies of |T| / |T_oracle|.
    pub max_ratio: f64,
    /// Where, Hz.
    pub at_hz: f64,
    /// Its ratio at every frequency.
    pub ratio: Vec<f64>,
    /// Its parameters.
    pub params: PlantRecord,
}

/// A mode against the oracle over the population: per plant, its |T| over the oracle's on
/// the same plant (`hybrid-fixed` designed on that plant), the max over the frequencies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OracleRatio {
    /// Plants whose run of this mode and the oracle's are both counted, by index...
    pub index: Vec<u64>,
    /// ...and their max over `[uncertainty] freq_hz` of |T| / |T_oracle|.
    pub max_ratio: Vec<f64>,
    /// Its percentiles (`null` when no plant was counted).
    pub quantiles: Option<Quantiles>,
    /// The counted plant with the largest max ratio (lowest index on ties).
    pub worst: Option<WorstRatio>,
    /// The max ratio on the nominal plant.
    pub nominal_max_ratio: f64,
    /// 5 % band of the ratio at each frequency over the counted plants.
    pub p5: Option<Vec<f64>>,
    /// Median ratio at each frequency.
    pub p50: Option<Vec<f64>>,
    /// 95 % band of the ratio at each frequency.
    pub p95: Option<Vec<f64>>,
}

/// The oracle's own runs over the population.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OracleReport {
    /// The mode that is the oracle (`hybrid-fixed`) and its design model (`truth`).
    pub mode: String,
    /// Plants where the oracle's run is counted (stable, unfaulted).
    pub counted: u64,
    /// |T| of the oracle on the nominal plant.
    pub nominal_transmissibility: Vec<f64>,
    /// Plants where it is not, with the reason (no ratio for them).
    pub excluded: Vec<Excluded>,
}

/// One mode over the population.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModeReport {
    /// `uncontrolled`, `linear` or `hybrid`.
    pub mode: String,
    /// |T| of the nominal plant at each frequency.
    pub nominal_transmissibility: Vec<f64>,
    /// Max |T| of the nominal plant over the spec band.
    pub nominal_max_t: f64,
    /// Plants in the bands: stable and unfaulted.
    pub counted: u64,
    /// 5 % band of |T| at each frequency (`null` when no plant was counted).
    pub p5: Option<Vec<f64>>,
    /// Median |T| at each frequency.
    pub p50: Option<Vec<f64>>,
    /// 95 % band of |T| at each frequency.
    pub p95: Option<Vec<f64>>,
    /// The distribution of max |T| over the spec band: indices of the counted plants...
    pub max_t_index: Vec<u64>,
    /// ...and their max |T|.
    pub max_t: Vec<f64>,
    /// Its percentiles (`null` when no plant was counted).
    pub max_t_quantiles: Option<Quantiles>,
    /// Plants that meet the spec.
    pub passed: u64,
    /// `passed / plants_done` (an excluded plant fails).
    pub pass_fraction: f64,
    /// The counted plant with the largest max |T| (lowest index on ties).
    pub worst: Option<WorstPlant>,
    /// Plants left out, by index.
    pub excluded: Vec<Excluded>,
    /// Against the oracle (`null` with `[sweep] oracle = false`).
    pub oracle_ratio: Option<OracleRatio>,
}

/// One uncertain parameter as the run used it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamSpread {
    /// `[uncertainty]` key.
    pub name: String,
    /// `fixed`, `uniform` or `normal`.
    pub dist: String,
    /// Nominal value.
    pub nominal: f64,
    /// Smallest and largest value its distribution can give.
    pub range: [f64; 2],
}

/// The whole Monte Carlo: `robustness.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobustnessReport {
    /// `uncertainty.seed`.
    pub seed: u64,
    /// First plant index.
    pub first_index: u64,
    /// Plants asked for (indices `first_index ..first_index + samples`).
    pub samples: u64,
    /// Plants finished.
    pub plants_done: u64,
    /// `plants_done == samples`.
    pub completed: bool,
    /// `[sweep] form`.
    pub form: String,
    /// Frequencies, Hz.
    pub freq_hz: Vec<f64>,
    /// `uncertainty.spec_max_t`.
    pub spec_max_t: f64,
    /// `uncertainty.spec_band_hz`.
    pub spec_band_hz: [f64; 2],
    /// The distributions.
    pub parameters: Vec<ParamSpread>,
    /// The nominal plant.
    pub nominal: PlantRecord,
    /// One per `[sweep] modes`.
    pub modes: Vec<ModeReport>,
    /// The oracle's runs (`null` with `[sweep] oracle = false`).
    pub oracle: Option<OracleReport>,
}

/// Percentile `p` (0..=100) of sorted finite `x` by linear interpolation between order
/// statistics (numpy's default, "type 7").
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = (n - 1) as f64 * p / 100.0;
            let i = (h.floor() as usize).min(n - 1);
            if i + 1 >= n {
                sorted[n - 1]
            } else {
                sorted[i] + (h - i as f64) * (sorted[i + 1] - sorted[i])
            }
        }
    }
}

pub(super) fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// The percentiles of `x` (`None` when empty).
fn quantiles_of(x: &[f64]) -> Option<Quantiles> {
    (!x.is_empty()).then(|| {
        let s = sorted(x.to_vec());
        Quantiles {
            p5: percentile(&s, 5.0),
            p50: percentile(&s, 50.0),
            p95: percentile(&s, 95.0),
            min: s[0],
            max: s[s.len() - 1],
        }
    })
}

/// `t / reference` per frequency.
fn ratio(t: &[f64], reference: &[f64]) -> Vec<f64> {
    t.iter().zip(reference).map(|(a, b)| a / b).collect()
}

/// Max of `t` over the indices in `band` with its index (first on ties).
fn band_max(t: &[f64], band: &[usize]) -> (f64, usize) {
    band.iter().fold((f64::NEG_INFINITY, 0), |best, &i| if t[i] > best.0 { (t[i], i) } else { best })
}

/// The [`PERCENTILES`] bands at each of `nf` frequencies over `rows` (one per plant, `nf`
/// values each); `None` without a row.
fn bands(rows: &[&[f64]], nf: usize) -> [Option<Vec<f64>>; 3] {
    if rows.is_empty() {
        return [None, None, None];
    }
    let columns: Vec<Vec<f64>> = (0..nf).map(|i| sorted(rows.iter().map(|r| r[i]).collect())).collect();
    PERCENTILES.map(|p| Some(columns.iter().map(|c| percentile(c, p)).collect::<Vec<f64>>()))
}

/// The largest of per-plant `(max, at)` pairs ([`band_max`]) as `(plant, max, at)`, the
/// lowest plant on ties; `None` without a plant.
fn worst_of(maxima: &[(f64, usize)]) -> Option<(usize, f64, usize)> {
    maxima.iter().enumerate().fold(None, |best, (k, &(t, i))| match best {
        Some((_, b, _)) if b >= t => best,
        _ => Some((k, t, i)),
    })
}

/// Aggregate per-plant results of plants `indices` (any order, each at most once) into the
/// report. Runs the nominal plant itself (the curve drawn on top of the bands).
pub fn aggregate(setup: &Setup, runs: &[PlantRun], indices: Range<u64>) -> Result<RobustnessReport, Error> {
    static NEVER: AtomicBool = AtomicBool::new(false);
    aggregate_until(setup, runs, indices, &NEVER)
}

/// [`aggregate`], whose runs of the nominal plant stop within
/// [`crate::sweep::STOP_CHECK_SAMPLES`] samples of `cancel` being set (the nominal |T| is
/// then NaN: an interrupted run's report).
pub fn aggregate_until(
    setup: &Setup,
    runs: &[PlantRun],
    indices: Range<u64>,
    cancel: &AtomicBool,
) -> Result<RobustnessReport, Error> {
    let scn = &setup.scenario;
    let u = &scn.uncertainty;
    let mut runs: Vec<&PlantRun> = runs.iter().collect();
    runs.sort_by_key(|r| r.index);
    if let Some(w) = runs.windows(2).find(|w| w[0].index == w[1].index) {
        return Err(Error::Transport(format!("plant {} is in the results twice", w[0].index)));
    }
    if let Some(r) = runs.iter().find(|r| !indices.contains(&r.index)) {
        return Err(Error::Transport(format!(
            "plant {} is outside the indices {}..{}",
            r.index, indices.start, indices.end
        )));
    }
    let modes = &scn.sweep.modes;
    if let Some(r) = runs.iter().find(|r| r.modes.len() != modes.len()) {
        return Err(Error::Transport(format!(
            "plant {} has {} modes, the scenario {}",
            r.index,
            r.modes.len(),
            modes.len()
        )));
    }
    let own_run = oracle_runs(scn);
    if let Some(r) = runs.iter().find(|r| r.oracle.is_some() != own_run) {
        return Err(Error::Transport(format!(
            "plant {} {} an oracle run, the scenario {}",
            r.index,
            if r.oracle.is_some() { "has" } else { "has no" },
            if own_run { "runs one" } else { "does not" }
        )));
    }
    let nf = u.freq_hz.len();
    let [lo, hi] = u.spec_band_hz;
    let band: Vec<usize> = (0..nf).filter(|&i| (lo..=hi).contains(&u.freq_hz[i])).collect();
    let nominal_draw = Draw::nominal(scn);
    let done = runs.len() as u64;
    let full = |run: Option<ModeRun>| match run {
        Some(n) if n.transmissibility.len() == nf => n.transmissibility,
        _ => vec![f64::NAN; nf],
    };
    // The oracle's run on a plant: its own, or the mode that is the oracle; and on the
    // nominal plant, run here as the modes' are.
    let own_mode = own_oracle_mode(scn);
    let oracle_of =
        |r: &PlantRun| -> Option<ModeRun> { r.oracle.clone().or_else(|| own_mode.map(|k| r.modes[k].clone())) };
    let oracle_nominal: Option<Vec<f64>> = match (own_run, own_mode) {
        (true, _) => Some(full(run_mode_until(&oracle_setup(setup)?, &nominal_draw, Mode::HybridFixed, cancel)?)),
        (false, Some(k)) => Some(full(run_mode_until(setup, &nominal_draw, modes[k], cancel)?)),
        (false, None) => None,
    };
    let counted_oracle =
        |r: &PlantRun| oracle_of(r).filter(|o| o.status == Status::Ok && o.transmissibility.len() == nf);
    let mut reports = Vec::new();
    for (m, &mode) in modes.iter().enumerate() {
        let nominal_t = full(run_mode_until(setup, &nominal_draw, mode, cancel)?);
        let counted: Vec<&PlantRun> = runs
            .iter()
            .copied()
            .filter(|r| r.modes[m].status == Status::Ok && r.modes[m].transmissibility.len() == nf)
            .collect();
        let rows: Vec<&[f64]> = counted.iter().map(|r| r.modes[m].transmissibility.as_slice()).collect();
        let [p5, p50, p95] = bands(&rows, nf);
        let maxima: Vec<(f64, usize)> = counted.iter().map(|r| band_max(&r.modes[m].transmissibility, &band)).collect();
        let max_t: Vec<f64> = maxima.iter().map(|x| x.0).collect();
        let quantiles = quantiles_of(&max_t);
        let passed = max_t.iter().filter(|&&t| t <= u.spec_max_t).count() as u64;
        let worst = worst_of(&maxima).map(|(k, t, i)| WorstPlant {
            index: counted[k].index,
            max_t: t,
            at_hz: u.freq_hz[i],
            transmissibility: counted[k].modes[m].transmissibility.clone(),
            params: PlantRecord::of(scn, &counted[k].draw),
        });
        let excluded = runs
            .iter()
            .filter(|r| r.modes[m].status != Status::Ok)
            .map(|r| {
                let mr = &r.modes[m];
                Excluded {
                    index: r.index,
                    reason: mr.status.as_str().into(),
                    detail: mr.detail.clone(),
                    spectral_radius: mr.spectral_radius.is_finite().then_some(mr.spectral_radius),
                    params: PlantRecord::of(scn, &r.draw),
                }
            })
            .collect();
        let oracle_ratio = oracle_nominal.as_ref().map(|on| {
            let per_plant: Vec<(u64, Vec<f64>, &PlantRun)> = counted
                .iter()
                .filter_map(|r| {
                    counted_oracle(r).map(|o| (r.index, ratio(&r.modes[m].transmissibility, &o.transmissibility), *r))
                })
                .collect();
            let all: Vec<usize> = (0..nf).collect();
            let maxima: Vec<(f64, usize)> = per_plant.iter().map(|(_, q, _)| band_max(q, &all)).collect();
            let max_ratio: Vec<f64> = maxima.iter().map(|x| x.0).collect();
            let worst = worst_of(&maxima);
            let rows: Vec<&[f64]> = per_plant.iter().map(|p| p.1.as_slice()).collect();
            let [p5, p50, p95] = bands(&rows, nf);
            OracleRatio {
                index: per_plant.iter().map(|p| p.0).collect(),
                quantiles: quantiles_of(&max_ratio),
                worst: worst.map(|(k, t, i)| WorstRatio {
                    index: per_plant[k].0,
                    max_ratio: t,
                    at_hz: u.freq_hz[i],
                    ratio: per_plant[k].1.clone(),
                    params: PlantRecord::of(scn, &per_plant[k].2.draw),
                }),
                max_ratio,
                nominal_max_ratio: band_max(&ratio(&nominal_t, on), &all).0,
                p5,
                p50,
                p95,
            }
        });
        reports.push(ModeReport {
            mode: mode.as_str().into(),
            nominal_max_t: band_max(&nominal_t, &band).0,
            nominal_transmissibility: nominal_t,
            counted: counted.len() as u64,
            p5,
            p50,
            p95,
            max_t_index: counted.iter().map(|r| r.index).collect(),
            max_t,
            max_t_quantiles: quantiles,
            passed,
            pass_fraction: if done > 0 { passed as f64 / done as f64 } else { 0.0 },
            worst,
            excluded,
            oracle_ratio,
        });
    }
    let oracle = oracle_nominal.map(|on| OracleReport {
        mode: format!("{} designed on {}", Mode::HybridFixed.as_str(), DesignModel::Truth.as_str()),
        counted: runs.iter().filter(|r| counted_oracle(r).is_some()).count() as u64,
        nominal_transmissibility: on,
        excluded: runs
            .iter()
            .filter_map(|r| oracle_of(r).filter(|o| o.status != Status::Ok).map(|o| (r, o)))
            .map(|(r, o)| Excluded {
                index: r.index,
                reason: o.status.as_str().into(),
                detail: o.detail.clone(),
                spectral_radius: o.spectral_radius.is_finite().then_some(o.spectral_radius),
                params: PlantRecord::of(scn, &r.draw),
            })
            .collect(),
    });
    let p = scn.plant.params();
    let noise = scn.sensors.noise_rms_mps2;
    let parameters = u
        .dists()
        .into_iter()
        .map(|(name, d)| {
            let nominal = nominal_param(&p, noise, name);
            let (a, b) = d.value_range(nominal);
            ParamSpread { name: name.into(), dist: d.kind().into(), nominal, range: [a, b] }
        })
        .collect();
    let samples = indices.end.saturating_sub(indices.start);
    Ok(RobustnessReport {
        seed: u.seed,
        first_index: indices.start,
        samples,
        plants_done: done,
        completed: done == samples,
        form: scn.sweep.form.as_str().into(),
        freq_hz: u.freq_hz.clone(),
        spec_max_t: u.spec_max_t,
        spec_band_hz: u.spec_band_hz,
        parameters,
        nominal: PlantRecord::of(scn, &nominal_draw),
        modes: reports,
        oracle,
    })
}

impl RobustnessReport {
    /// The report of `mode`, if run.
    pub fn mode(&self, mode: &str) -> Option<&ModeReport> {
        self.modes.iter().find(|m| m.mode == mode)
    }
}
