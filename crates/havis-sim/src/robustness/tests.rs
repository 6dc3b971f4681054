//! The Monte Carlo's tests: draws, bit-identical splits, the oracle, unstable plants, percentiles.

use std::ops::Range;
use std::sync::atomic::AtomicBool;

use havis_core::analysis::digital::{DigitalLoop, LoopPlant};
use havis_core::params::PlantParams;

use super::report::sorted;
use super::*;
use crate::config::{Dist, Mode, Scenario, SweepForm};
use crate::mcap_log::LogWriter;
use crate::setup::Setup;
use crate::sweep::{run_sweep, SweepOptions};

/// Two frequencies, 1 s settle and 1 s window: milliseconds a plant.
const SMALL: &str = r#"
[sweep]
start_hz = 5.0
stop_hz = 10.0
step_hz = 5.0
settle_s = 1.0
window_s = 1.0
modes = ["uncontrolled", "linear", "hybrid"]
plants = ["nominal"]
[uncertainty]
samples = 6
freq_hz = [5.0, 10.0]
spec_band_hz = [5.0, 10.0]
"#;

const ZERO_WIDTH: &str = r#"
mass_kg = { dist = "uniform", low = 0.0, high = 0.0 }
pressure_pa = { dist = "normal", sd = 0.0 }
volume_m3 = { dist = "uniform", low = 0.0, high = 0.0, unit = "absolute" }
bellows_stiffness_n_per_m = { dist = "fixed" }
damping_n_s_per_m = { dist = "normal", sd = 0.0, unit = "absolute" }
force_constant_n_per_a = { dist = "uniform", low = 0.0, high = 0.0 }
resistance_ohm = { dist = "uniform", low = 0.0, high = 0.0 }
inductance_h = { dist = "normal", sd = 0.0 }
noise_rms_mps2 = { dist = "uniform", low = 0.0, high = 0.0 }
"#;

fn scenario(extra: &str) -> Scenario {
    Scenario::from_toml(&format!("{SMALL}{extra}"), Some("t.toml")).unwrap()
}

fn run(setup: &Setup, range: Range<u64>, threads: Option<usize>) -> RunOutcome {
    let cancel = AtomicBool::new(false);
    let mut progress = |_: usize, _: usize| {};
    run_plants(setup, range, RunOptions { cancel: &cancel, progress: &mut progress, threads }).unwrap()
}

#[test]
fn a_plant_depends_only_on_its_index() {
    let scn = Scenario::default();
    assert_eq!(draw(&scn, 7), draw(&scn, 7));
    assert_ne!(draw(&scn, 7), draw(&scn, 8));
    let nominal = Draw::nominal(&scn);
    for i in 0..2000 {
        let d = draw(&scn, i);
        for (k, (name, dist)) in scn.uncertainty.dists().into_iter().enumerate() {
            let (lo, hi) = dist.value_range(nominal.0[k]);
            assert!(d.0[k] >= lo && d.0[k] <= hi, "plant {i} {name} = {} outside [{lo}, {hi}]", d.0[k]);
        }
        d.apply(&scn).0.validate().unwrap();
    }
    // Another parameter's distribution does not move this one's draws.
    let mut other = scn.clone();
    other.uncertainty.volume_m3 = Dist::uniform_pct(-5.0, 5.0);
    assert_eq!(draw(&other, 3).0[0], draw(&scn, 3).0[0]);
    assert_ne!(draw(&other, 3).0[2], draw(&scn, 3).0[2]);
    // Another seed is another population.
    other.uncertainty.seed = 2;
    assert_ne!(draw(&other, 3).0[0], draw(&scn, 3).0[0]);
    // Uniform -20/+50 %: the mean of 2000 draws within 4 standard errors of +15 %.
    let mean: f64 = (0..2000).map(|i| draw(&scn, i).0[0] / 72.0 - 1.0).sum::<f64>() / 2000.0;
    assert!((mean - 0.15).abs() < 4.0 * 0.70 / 12f64.sqrt() / 2000f64.sqrt(), "{mean}");
}

#[test]
fn zero_width_distributions_give_exactly_the_nominal_sweep() {
    for form in [SweepForm::Continuous, SweepForm::Independent] {
        let mut scn = scenario(ZERO_WIDTH);
        scn.sweep.form = form;
        let setup = Setup::new(&scn).unwrap();
        let cancel = AtomicBool::new(false);
        let mut progress = |_: usize, _: usize| {};
        let sweep = run_sweep(
            &setup,
            SweepOptions { cancel: &cancel, progress: &mut progress },
            None::<&mut LogWriter<std::fs::File>>,
        )
        .unwrap();
        assert_eq!(sweep.result.freq_hz, scn.uncertainty.freq_hz);
        let out = run(&setup, 0..3, None);
        assert!(out.completed);
        let report = aggregate(&setup, &out.runs, 0..3).unwrap();
        // The oracle on the nominal draw is the sweep's oracle on the nominal plant.
        let oracle = &sweep.result.oracle[0].transmissibility;
        for r in &out.runs {
            assert_eq!(&r.oracle.as_ref().unwrap().transmissibility, oracle, "{form:?} plant {}", r.index);
        }
        assert_eq!(&report.oracle.as_ref().unwrap().nominal_transmissibility, oracle);
        for (m, &mode) in scn.sweep.modes.iter().enumerate() {
            let nominal = &sweep.result.curve(mode.as_str(), "nominal").unwrap().transmissibility;
            for r in &out.runs {
                assert_eq!(r.draw, Draw::nominal(&scn));
                assert_eq!(r.modes[m].status, Status::Ok, "{:?}", r.modes[m]);
                assert_eq!(&r.modes[m].transmissibility, nominal, "{form:?} {mode:?} plant {}", r.index);
            }
            let mr = &report.modes[m];
            assert_eq!(&mr.nominal_transmissibility, nominal);
            for band in [&mr.p5, &mr.p50, &mr.p95] {
                assert_eq!(band.as_ref().unwrap(), nominal, "{form:?} {mode:?}");
            }
            assert_eq!(mr.counted, 3);
            assert!(mr.max_t.iter().all(|&t| t == mr.nominal_max_t));
        }
    }
}

#[test]
fn threads_and_chunks_give_the_same_bits() {
    let scn = scenario("");
    let setup = Setup::new(&scn).unwrap();
    let one = run(&setup, 0..6, Some(1));
    let all = run(&setup, 0..6, None);
    // Chunks through the byte encoding, out of order, as from Dask workers.
    let mut chunks = Vec::new();
    for r in [4..6, 0..1, 1..4] {
        chunks.extend(decode_runs(&scn, &encode_runs(&scn, &run(&setup, r, Some(2)).runs)).unwrap());
    }
    assert_eq!(one.runs, all.runs);
    // The byte encoding keeps every run exactly, the oracle's included.
    assert!(one.runs.iter().all(|r| r.oracle.as_ref().is_some_and(|o| o.status == Status::Ok)));
    assert_eq!(decode_runs(&scn, &encode_runs(&scn, &one.runs)).unwrap(), one.runs);
    let a = aggregate(&setup, &one.runs, 0..6).unwrap().to_json().unwrap();
    let b = aggregate(&setup, &all.runs, 0..6).unwrap().to_json().unwrap();
    let c = aggregate(&setup, &chunks, 0..6).unwrap().to_json().unwrap();
    assert_eq!(a, b);
    assert_eq!(a, c);
    let r = aggregate(&setup, &chunks, 0..6).unwrap();
    assert!(r.completed && r.plants_done == 6);
    // The default spread moves |T|: the bands are not one curve.
    let h = r.mode("hybrid").unwrap();
    assert!(h.p95.as_ref().unwrap()[0] > h.p5.as_ref().unwrap()[0]);
    // Results of another scenario, or twice the same plant, are refused.
    let mut other = scn.clone();
    other.uncertainty.seed = 9;
    assert!(decode_runs(&other, &encode_runs(&scn, &one.runs)).unwrap_err().to_string().contains("different scenario"));
    let twice: Vec<PlantRun> = one.runs.iter().chain(&one.runs[..1]).cloned().collect();
    assert!(aggregate(&setup, &twice, 0..6).unwrap_err().to_string().contains("twice"));
    // Another spec aggregates the same results (nothing to run again).
    let mut strict = scn.clone();
    // Below what any plant reaches at 10 Hz (the sensors' noise alone leaves about 6e-5).
    strict.uncertainty.spec_max_t = 1e-6;
    strict.uncertainty.spec_band_hz = [10.0, 10.0];
    let again = decode_runs(&strict, &encode_runs(&scn, &one.runs)).unwrap();
    let s = aggregate(&Setup::new(&strict).unwrap(), &again, 0..6).unwrap();
    assert_eq!(s.mode("hybrid").unwrap().passed, 0);
    assert_eq!(s.mode("hybrid").unwrap().p50, h.p50);
    // Missing plants: an incomplete report over the others.
    let part = aggregate(&setup, &one.runs[..4], 0..6).unwrap();
    assert!(!part.completed && part.plants_done == 4);
}

#[test]
fn the_oracle_is_hybrid_fixed_designed_on_each_drawn_plant() {
    let modes = "[sweep]\nmodes = [\"hybrid\", \"hybrid-fixed\"]\n";
    let text = |extra: &str| {
        format!(
            "{}{extra}",
            SMALL.replace("[sweep]\n", modes).replace("modes = [\"uncontrolled\", \"linear\", \"hybrid\"]\n", "")
        )
    };
    // Draws equal to the nominal plant: the nominal design is the truth, so hybrid-fixed
    // is its own oracle, bit for bit: ratio exactly 1 on every plant.
    let scn = Scenario::from_toml(&format!("{}{ZERO_WIDTH}", text("")), None).unwrap();
    let setup = Setup::new(&scn).unwrap();
    let out = run(&setup, 0..3, None);
    let r = aggregate(&setup, &out.runs, 0..3).unwrap();
    let fixed = r.mode("hybrid-fixed").unwrap().oracle_ratio.clone().unwrap();
    assert_eq!(fixed.max_ratio, vec![1.0; 3]);
    assert_eq!(fixed.nominal_max_ratio, 1.0);
    assert_eq!(fixed.p50.unwrap(), vec![1.0; 2]);
    // The default spread: the oracle is hybrid-fixed run on a `[design] model = "truth"`
    // scenario, plant by plant (the same run path), and there that mode is the oracle.
    let scn = Scenario::from_toml(&text(""), None).unwrap();
    let truth = Scenario::from_toml(&text("[design]\nmodel = \"truth\"\n"), None).unwrap();
    let (setup, truth_setup) = (Setup::new(&scn).unwrap(), Setup::new(&truth).unwrap());
    assert!(oracle_runs(&scn) && !oracle_runs(&truth));
    let (a, b) = (run(&setup, 0..4, None), run(&truth_setup, 0..4, None));
    for (x, y) in a.runs.iter().zip(&b.runs) {
        assert_eq!(x.oracle.as_ref(), Some(&y.modes[1]), "plant {}", x.index);
        assert!(y.oracle.is_none());
    }
    let (ra, rb) = (aggregate(&setup, &a.runs, 0..4).unwrap(), aggregate(&truth_setup, &b.runs, 0..4).unwrap());
    let own = rb.mode("hybrid-fixed").unwrap().oracle_ratio.clone().unwrap();
    assert_eq!(own.max_ratio, vec![1.0; 4]);
    // Against it, the law designed on the nominal model differs on every drawn plant (the
    // draws move M by -20/+50 %, K, C0 ...): measured 1.03-2.06x at 5 and 10 Hz here (two
    // frequencies, 1 s settling; the reference grid gives 18-411x, `havis robustness`).
    // An oracle designed on the nominal model instead would give exactly 1.
    let nominal_law = ra.mode("hybrid-fixed").unwrap().oracle_ratio.clone().unwrap();
    assert_eq!(nominal_law.index, vec![0, 1, 2, 3]);
    assert!(nominal_law.max_ratio.iter().all(|&x| x != 1.0), "{:?}", nominal_law.max_ratio);
    let q = nominal_law.quantiles.unwrap();
    assert!(q.max > 1.5, "{q:?}");
    assert_eq!(q.max, nominal_law.worst.as_ref().unwrap().max_ratio);
    assert!(q.p5 <= q.p50 && q.p50 <= q.p95 && q.p95 <= q.max);
    // Results with and without an oracle run do not mix.
    assert!(aggregate(&truth_setup, &a.runs, 0..4).unwrap_err().to_string().contains("oracle"));
    // `[sweep] oracle = false`: no oracle run, no ratio, whatever the design model.
    for extra in ["", "[design]\nmodel = \"truth\"\n"] {
        let off = Scenario::from_toml(&text(extra).replace("[sweep]\n", "[sweep]\noracle = false\n"), None).unwrap();
        let setup = Setup::new(&off).unwrap();
        let out = run(&setup, 0..2, None);
        assert!(out.runs.iter().all(|r| r.oracle.is_none()));
        let r = aggregate(&setup, &out.runs, 0..2).unwrap();
        assert!(r.oracle.is_none() && r.modes.iter().all(|m| m.oracle_ratio.is_none()), "{extra}");
    }
}

#[test]
fn unstable_plants_are_reported_and_not_averaged() {
    // The tuned loop loses stability between 3x and 5x the nominal force constant.
    let scn = scenario("force_constant_n_per_a = { dist = \"uniform\", low = 0.0, high = 500.0 }\n");
    let setup = Setup::new(&scn).unwrap();
    let out = run(&setup, 0..6, None);
    let report = aggregate(&setup, &out.runs, 0..6).unwrap();
    let lin = scn.sweep.modes.iter().position(|&m| m == Mode::Linear).unwrap();
    let mut unstable = Vec::new();
    for r in &out.runs {
        let (p, _) = r.draw.apply(&scn);
        let st = DigitalLoop::new(&LoopPlant::OneDof(p), &setup.controllers.coeffs, &setup.controllers.linear_gains)
            .unwrap()
            .verdict()
            .unwrap();
        assert_eq!(st.stable, r.modes[lin].status == Status::Ok, "plant {}: {:?}", r.index, r.modes[lin]);
        if !st.stable {
            unstable.push(r.index);
            assert_eq!(r.modes[lin].status, Status::Unstable);
            assert!(r.modes[lin].transmissibility.is_empty(), "not simulated");
        }
    }
    assert!(!unstable.is_empty() && unstable.len() < 6, "{unstable:?}");
    let m = report.mode("linear").unwrap();
    assert_eq!(m.excluded.iter().map(|e| e.index).collect::<Vec<_>>(), unstable);
    assert!(m.excluded.iter().all(|e| e.reason == "unstable" && e.spectral_radius.unwrap() > 1.0));
    assert_eq!(m.counted as usize, 6 - unstable.len());
    assert!(m.max_t_index.iter().all(|i| !unstable.contains(i)));
    // The bands are the percentiles of the stable plants alone.
    for i in 0..2 {
        let col = sorted(
            out.runs
                .iter()
                .filter(|r| !unstable.contains(&r.index))
                .map(|r| r.modes[lin].transmissibility[i])
                .collect(),
        );
        assert_eq!(m.p50.as_ref().unwrap()[i], percentile(&col, 50.0));
        assert_eq!(m.p95.as_ref().unwrap()[i], percentile(&col, 95.0));
    }
    // An unstable plant fails the spec.
    assert!(m.passed as usize <= 6 - unstable.len());
    // No NaN anywhere (it would be a JSON null): the unstable plants are listed, not measured.
    assert!(!report.to_json().unwrap().contains("null"));
    // The uncontrolled (passive) plant is stable whatever KE: every plant counted.
    assert_eq!(report.mode("uncontrolled").unwrap().counted, 6);
}

#[test]
fn percentiles_interpolate_between_order_statistics() {
    let x = [1.0, 2.0, 4.0, 8.0, 16.0];
    assert_eq!(percentile(&x, 0.0), 1.0);
    assert_eq!(percentile(&x, 50.0), 4.0);
    assert_eq!(percentile(&x, 100.0), 16.0);
    // numpy.percentile([1, 2, 4, 8, 16], 95) = 8 + 0.8 * 8.
    assert!((percentile(&x, 95.0) - 14.4).abs() < 1e-12);
    assert_eq!(percentile(&[3.0], 5.0), 3.0);
    assert!(percentile(&[], 5.0).is_nan());
}

/// The JSON of a plant record keeps one key per `[plant]` key (what the Python tests
/// feed back into `havis.Plant.from_dict`), plus the noise and the two derived values,
/// and reads back to the same record.
#[test]
fn plant_record_json_has_the_plant_keys() {
    let s = scenario("mass_kg = { dist = \"uniform\", low = 10.0, high = 20.0 }\n");
    let rec = PlantRecord::of(&s, &draw(&s, 3));
    assert!(rec.plant.mass_kg >= 1.1 * 72.0 - 1e-9 && rec.plant.mass_kg <= 1.2 * 72.0 + 1e-9, "{rec:?}");
    let v = serde_json::to_value(&rec).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    let plant = serde_json::to_value(PlantParams::REFERENCE).unwrap();
    let mut want: Vec<&str> = plant.as_object().unwrap().keys().map(String::as_str).collect();
    want.extend(["natural_frequency_hz", "noise_rms_mps2", "stiffness_n_per_m"]);
    want.sort_unstable();
    assert_eq!(keys, want);
    assert_eq!(keys.len(), 16);
    assert_eq!(v["mass_kg"], rec.plant.mass_kg);
    assert_eq!(serde_json::from_value::<PlantRecord>(v).unwrap(), rec);
}
