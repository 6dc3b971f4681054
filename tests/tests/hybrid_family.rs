//! The default hybrid on floor families the tests draw themselves (`havis_sim::family`, the
//! code of `havis family`), against its own fixed law (`hybrid-fixed`), the plain feedforward
//! and the oracle (`hybrid-fixed` designed on the simulated plant).
//!
//! Every synthesised class (slope f^-2..f^+1, slope with 1-3 machinery tones at drawn
//! frequencies, VC-A..VC-G, NLNM- and NHNM-shaped), levels drawn in log-slices of
//! 1e-3..3e-2 m/s^2 rms (the coil's authority reaches about 0.1 m/s^2 on steep spectra: the
//! family command shows where it saturates), seeds fixed (a failure must be repeatable) with
//! their floors drawn; `HAVIS_FAMILY_SEEDS=N` runs N seeds. Plants: nominal, drifted and 20
//! of the `[uncertainty]` population on the linear model; nominal and drifted on the `rig`
//! and `nonlinear` models. Seismic sensors; 30 s of settling (the stated convergence time:
//! the estimator's memory is 30 s, its first solve after 0.128 s), then 90 s measured.
//!
//! Criteria (the learning issue's), over the cases inside the coil's authority and the bands
//! where the sensors resolve the reference (the oracle's coherence at least
//! [`COHERENCE_LIMIT`]; [`SATURATION_LIMIT`]; a test also checks that enough bands are
//! counted, so the limits cannot hide a failure): per band, the hybrid at most 1.1x its fixed
//! law and 1.1x the plain feedforward, times the estimates' scatter allowance below; within 2x
//! of the oracle on every mismatched plant. The allowance: a band's median of 90 s Welch
//! estimates at the 1e-4 level moves by up to 8 % between two realisations of the same law
//! (measured: the hybrid on the nominal plant against its fixed law, 0.77-1.12 over eight
//! floors, where the estimator holds the model's gains to 1e-4), so the fixed-law and
//! feedforward bounds are 1.1 x 1.08.
//!
//! Where the reference is under the sensors' noise but the hybrid is not (the family's report
//! counts those bands), the hybrid's estimation noise would show: such a band over the
//! fixed-law bound is printed, not asserted. Measured over four seeds (asserted bands): the
//! hybrid at most 1.024x its fixed law and 1.11x the oracle on the linear model, 1.006x and
//! 1.07x on the rig, 1.024x and 1.011x on the nonlinear model; no unresolved band over the
//! bound. Under the uniform loading, before the estimator's fixes of issue 22's last round
//! (CHANGELOG.md), the unresolved bands reached 1.28x the fixed law on the linear model and, on the rig at
//! 3-10 Hz, 1.9-2.6x (nominal) and 2.9-5.4x the oracle (drifted) on 3 of 4 seeds.

use std::sync::atomic::{AtomicBool, AtomicU64};

use havis_core::controller::Mode;
use havis_sim::config::{PlantModel, Scenario, SensorPreset};
use havis_sim::family::{run_family, FamilyOptions, FamilyReport, FamilyRun, COHERENCE_LIMIT, SATURATION_LIMIT};
use havis_sim::setup::Setup;

/// Bound on the ratio to the fixed law and to the feedforward: 1.1 times the scatter allowance.
const FIXED_BOUND: f64 = 1.1 * 1.08;
/// Bound on the ratio to the oracle on a mismatched plant (the goal).
const ORACLE_BOUND: f64 = 2.0;

fn family(model: PlantModel, population: u64, seed: u64) -> FamilyReport {
    let mut s = Scenario::reference();
    s.plant.model = model;
    s.evaluate.sensors = SensorPreset::Seismic;
    s.evaluate.settle_s = 30.0;
    s.evaluate.duration_s = 90.0;
    let setup = Setup::new(&s).unwrap();
    let mut o = FamilyOptions::default_for(&s);
    o.floors_per_class = 1;
    o.seed = seed;
    o.population = population;
    o.level_mps2 = [1e-3, 3e-2];
    o.modes = vec![Mode::Hybrid];
    let (progress, stop) = (AtomicU64::new(0), AtomicBool::new(false));
    run_family(&setup, &o, &[], &FamilyRun { progress: &progress, stop: &stop }).unwrap()
}

/// Assert the criteria on a family's hybrid cases; returns (counted bands, all bands).
fn check(r: &FamilyReport, what: &str) -> (usize, usize) {
    let nominal = Scenario::reference().plant.params();
    let (mut counted, mut all) = (0, 0);
    let (mut worst_fixed, mut worst_ff, mut worst_oracle) = (0.0f64, 0.0f64, 0.0f64);
    for c in r.cases.iter().filter(|c| c.mode == Mode::Hybrid) {
        let floor = &r.floors[c.floor];
        let plant = &r.plants[c.plant];
        assert_eq!(c.faults, 0, "{what}: {} on {}: faults", floor.description, plant.label);
        all += c.band_median_h1.len();
        if !c.inside_limits {
            continue;
        }
        for b in 0..c.band_median_h1.len() {
            if c.noise_limited[b] {
                continue;
            }
            if c.oracle_unresolved[b] {
                let [lo, hi] = r.bands_hz[b];
                let worst = c.fixed_ratio[b].max(c.feedforward_ratio[b]).max(c.oracle_ratio[b]);
                if worst > FIXED_BOUND {
                    println!(
                        "  over an unresolved reference: {what}: {} on {}, {lo}-{hi} Hz: x fixed {:.3}, x ff {:.3}, x oracle {:.3}",
                        floor.description, plant.label, c.fixed_ratio[b], c.feedforward_ratio[b], c.oracle_ratio[b]
                    );
                }
                continue;
            }
            counted += 1;
            let [lo, hi] = r.bands_hz[b];
            let at = format!("{what}: {} {} on {}, {lo}-{hi} Hz", floor.class.as_str(), floor.description, plant.label);
            assert!(c.fixed_ratio[b] <= FIXED_BOUND, "{at}: hybrid {:.3}x its fixed law", c.fixed_ratio[b]);
            assert!(
                c.feedforward_ratio[b] <= FIXED_BOUND,
                "{at}: hybrid {:.3}x the feedforward",
                c.feedforward_ratio[b]
            );
            worst_fixed = worst_fixed.max(c.fixed_ratio[b]);
            worst_ff = worst_ff.max(c.feedforward_ratio[b]);
            if plant.params != nominal {
                assert!(c.oracle_ratio[b] <= ORACLE_BOUND, "{at}: hybrid {:.3}x the oracle", c.oracle_ratio[b]);
                worst_oracle = worst_oracle.max(c.oracle_ratio[b]);
            }
        }
    }
    println!(
        "{what}: {counted} of {all} bands counted; worst x fixed law {worst_fixed:.3}, x feedforward {worst_ff:.3}, x oracle (mismatched) {worst_oracle:.3}"
    );
    for line in &r.criteria {
        println!("  {line}");
    }
    (counted, all)
}

fn seeds() -> u64 {
    std::env::var("HAVIS_FAMILY_SEEDS").ok().and_then(|v| v.parse().ok()).unwrap_or(1)
}

#[test]
fn on_a_drawn_family_and_20_drawn_plants_the_hybrid_pays_and_stays_near_the_oracle() {
    for seed in 1..=seeds() {
        let r = family(PlantModel::Linear, 20, 0x5eed_0000 + seed);
        assert_eq!(r.plants.len(), 22, "nominal, drifted and 20 drawn plants: {:?}", r.notes);
        let (counted, all) = check(&r, &format!("linear, seed {seed}"));
        // The limits must not hide the criteria: a quarter of the bands at least is resolved
        // (measured: 146-176 of 440 over four seeds; the rest are VC, NHNM and upper bands
        // where both payloads' motion is under the seismic sensors' 25 ng/sqrt(Hz)).
        assert!(counted * 4 >= all, "only {counted} of {all} bands counted");
    }
}

#[test]
fn on_the_rig_and_the_nonlinear_models_the_hybrid_pays_and_stays_near_the_oracle() {
    for seed in 1..=seeds() {
        for model in [PlantModel::Rig, PlantModel::Nonlinear] {
            let r = family(model, 0, 0x5eed_0100 + seed);
            let (counted, all) = check(&r, &format!("{model:?}, seed {seed}"));
            // On the rig the oracle's payload motion is under the sensors' noise above 3 Hz
            // (measured: 8 of 40 bands counted, all at 1-3 Hz): at least one band in eight.
            assert!(counted * 8 >= all, "{model:?}: only {counted} of {all} bands counted");
        }
    }
}

#[test]
fn the_limits_are_where_the_physics_puts_them() {
    // A floor above the coil's authority is reported outside it, and one far under the
    // sensors' noise is noise-limited in every band: the two limits are measured, not assumed.
    let mut s = Scenario::reference();
    s.evaluate.sensors = SensorPreset::Seismic;
    s.evaluate.settle_s = 10.0;
    s.evaluate.duration_s = 30.0;
    let setup = Setup::new(&s).unwrap();
    let mut o = FamilyOptions::default_for(&s);
    o.floors_per_class = 1;
    o.classes = vec!["slope".into()];
    o.modes = vec![Mode::HybridFixed];
    let (progress, stop) = (AtomicU64::new(0), AtomicBool::new(false));
    let run = |o: &FamilyOptions| run_family(&setup, o, &[], &FamilyRun { progress: &progress, stop: &stop }).unwrap();
    o.level_mps2 = [1.0, 1.0];
    let loud = run(&o);
    for c in &loud.cases {
        assert!(!c.inside_limits, "1 m/s^2 rms: {} at the limit {:.4} of the time", c.mode, c.saturated_fraction);
        assert!(c.saturated_fraction > SATURATION_LIMIT);
    }
    o.level_mps2 = [1e-9, 1e-9];
    let quiet = run(&o);
    for c in &quiet.cases {
        assert!(c.inside_limits);
        assert!(
            c.noise_limited.iter().all(|n| *n),
            "1e-9 m/s^2 rms: {:?} (coherence limit {COHERENCE_LIMIT})",
            c.noise_limited
        );
    }
}
