//! `identify` end to end: the experiment run on the simulated plants, the estimate against the
//! truth, and the refusals of bad records.

use havis_core::params::PlantParams;
use havis_sim::config::{Mode, PlantModel, PlantVariant, Scenario};
use havis_sim::identify::plan::{plan, run, PlanOptions};
use havis_sim::identify::{identify, Channels, Identification, IdentifyOptions, Known};
use havis_sim::setup::Setup;

const KNOWN: Known =
    Known { mass_kg: Some(72.0), resistance_ohm: Some(3.0), force_constant_n_per_a: None, inductance_h: None };

fn scenario(model: PlantModel, seed: u64) -> Scenario {
    let mut s = Scenario::reference();
    s.seed = seed;
    s.plant.model = model;
    s
}

/// A record of `duration_s` from the scenario's plant, open loop; current and excitation
/// dropped unless asked (the voltage-and-accelerations case).
fn record(s: &Scenario, duration_s: f64, keep_current: bool) -> Channels {
    record_at(s, duration_s, keep_current, PlanOptions::default().peak_fraction)
}

/// [`record`] with the excitation's peak at `peak_fraction` of the amplifier's limit.
fn record_at(s: &Scenario, duration_s: f64, keep_current: bool, peak_fraction: f64) -> Channels {
    let setup = Setup::new(s).unwrap();
    let o = PlanOptions { peak_fraction, ..Default::default() };
    let p = plan(&s.plant.params(), &setup.sensors, setup.fs_hz, &o).unwrap();
    let mut ch = run(&setup, &p, Mode::Uncontrolled, PlantVariant::Nominal, Some(duration_s)).unwrap();
    if !keep_current {
        ch.coil_a = None;
    }
    ch.excitation_v = None;
    ch
}

fn truth(p: &PlantParams) -> [(&'static str, f64); 6] {
    [
        ("mass_kg", p.mass_kg),
        ("resistance_ohm", p.resistance_ohm),
        ("force_constant_n_per_a", p.force_constant_n_per_a),
        ("inductance_h", p.inductance_h),
        ("stiffness_n_per_m", p.stiffness_n_per_m()),
        ("damping_n_s_per_m", p.damping_n_s_per_m),
    ]
}

fn report(id: &Identification, p: &PlantParams) {
    for (name, v) in truth(p) {
        let r = id.fit.param(name).unwrap();
        println!(
            "  {name:<24} {:>12.5e} +/- {:>9.3e} (truth {v:.5e}, {:+.2} sigma) {}",
            r.value,
            1.96 * r.std,
            if r.std > 0.0 { (r.value - v) / r.std } else { 0.0 },
            r.source
        );
    }
    for b in &id.fit.bands {
        println!(
            "  {:<5} {:>7.2}-{:>7.2} Hz: error {:.3e} chi2/dof {:.2} coherence {:.4}{}",
            b.path,
            b.band_hz.0,
            b.band_hz.1,
            b.error,
            b.chi2_per_dof,
            b.coherence,
            if b.misfit { "  MISFIT" } else { "" }
        );
    }
    println!("  s^2 = {:.3}, {} evaluations, {}", id.fit.residual_variance, id.fit.evaluations, id.fit.termination);
}

fn ident(ch: &Channels, s: &Scenario, opts: &IdentifyOptions) -> Identification {
    identify(ch, "test", opts, &s.plant.params()).unwrap()
}

fn known_opts() -> IdentifyOptions {
    IdentifyOptions { known: KNOWN, ..Default::default() }
}

const FITTED: [&str; 4] = ["force_constant_n_per_a", "inductance_h", "stiffness_n_per_m", "damping_n_s_per_m"];

/// The intervals are honest: over 20 seeds (noise and floor) every fitted parameter's 95 %
/// interval holds the truth in at least 17 (a binomial(20, 0.95) count is below 17 with
/// probability 1.6 %; the seeds are fixed, so the test is deterministic). 45 s records (the
/// plan's length: 10 averages). CI runs seeds 1-10 (at least 8 of 10: below with probability
/// 1.2 %); `HAVIS_IDENTIFY_SEEDS=20` runs the full 20 (measured: 17, 19, 20 and 18 of 20 for
/// KE, L, K, C0).
#[test]
fn linear_plant_intervals_hold_the_truth_in_17_of_20_seeds() {
    use rayon::prelude::*;
    let seeds: u64 = std::env::var("HAVIS_IDENTIFY_SEEDS").ok().and_then(|v| v.parse().ok()).unwrap_or(10);
    // At least 85 % of the seeds (17 of 20, 8 of 10 rounded down from 8.5).
    let need = (seeds as usize * 17) / 20;
    let ids: Vec<(Scenario, Identification)> = (1..=seeds)
        .into_par_iter()
        .map(|seed| {
            let s = scenario(PlantModel::Linear, seed);
            let id = ident(&record(&s, 45.1, false), &s, &known_opts());
            (s, id)
        })
        .collect();
    println!("seed 1:");
    report(&ids[0].1, &ids[0].0.plant.params());
    let truth = truth(&ids[0].0.plant.params());
    for name in FITTED {
        let v = truth.iter().find(|t| t.0 == name).unwrap().1;
        let hits = ids.iter().filter(|(_, id)| id.fit.param(name).unwrap().contains(v)).count();
        let z: Vec<String> = ids
            .iter()
            .map(|(_, id)| {
                let r = id.fit.param(name).unwrap();
                format!("{:+.1}", (r.value - v) / r.std)
            })
            .collect();
        println!("{name}: truth in the 95 % interval in {hits} of {seeds} seeds; z = {}", z.join(" "));
        assert!(hits >= need, "{name}: {hits} of {seeds}");
    }
}

/// The intervals shrink as 1/sqrt(T): 4x the averages, half the interval. Tolerance: each
/// interval is scaled by its own residual variance, itself uncertain by ~sqrt(2 / dof) ~ 3 %,
/// and the weights are estimated from 10 averages in the short record (their scatter moves
/// the interval by ~10 %): 1.6..2.5.
#[test]
fn intervals_shrink_as_one_over_sqrt_duration() {
    let s = scenario(PlantModel::Linear, 3);
    let short = ident(&record(&s, 45.1, false), &s, &known_opts());
    // (K + 1) N / 2 samples give K averages of N = 16384: 10 and 40.
    let long = ident(&record(&s, 168.0, false), &s, &known_opts());
    assert_eq!((short.frfs.averages, long.frfs.averages), (10, 40));
    for name in FITTED {
        let r = short.fit.param(name).unwrap().std / long.fit.param(name).unwrap().std;
        println!("{name}: std 45 s / 168 s = {r:.3}");
        assert!((1.6..2.5).contains(&r), "{name}: {r}");
    }
}

/// With the coil current recorded the resistance is fitted too (only the mass given), and
/// the instrumental estimate (excitation column) agrees.
#[test]
fn current_determines_the_resistance() {
    let s = scenario(PlantModel::Linear, 4);
    let setup = Setup::new(&s).unwrap();
    let p = plan(&s.plant.params(), &setup.sensors, setup.fs_hz, &PlanOptions::default()).unwrap();
    let ch = run(&setup, &p, Mode::Uncontrolled, PlantVariant::Nominal, Some(45.1)).unwrap();
    let opts = IdentifyOptions { known: Known { mass_kg: Some(72.0), ..Default::default() }, ..Default::default() };
    let id = ident(&ch, &s, &opts);
    report(&id, &s.plant.params());
    assert!(id.frfs.instrumental);
    let r = id.fit.param("resistance_ohm").unwrap();
    assert_eq!(r.source, "fit");
    for (name, v) in truth(&s.plant.params()) {
        let row = id.fit.param(name).unwrap();
        // The current is exact in simulation: R and L are determined to ~1e-9; the
        // mechanical parameters keep their noise-limited intervals (3 sigma: one case).
        assert!((row.value - v).abs() <= 3.0 * row.std + 1e-7 * v, "{name}: {} vs {v}", row.value);
    }
    // Two knowns with the current over-determine: refused, naming what is determined.
    let e = identify(&ch, "rec.csv", &known_opts(), &s.plant.params()).unwrap_err().to_string();
    assert!(e.contains("give 1 known parameter") && e.contains("rec.csv"), "{e}");
}

/// The nonlinear air spring as truth: the fitted linear parameters against the small-signal
/// (linearised) ones. At the plan's 10 V peak the stroke bound is 1.6 mm, 7 % of the spring's
/// volume: the fit is a describing function (K about 2.6 % high) and every band is flagged.
/// At 1 V peak (0.16 mm) the fit is within 0.6 % of the linearisation (measured: K +0.40 %,
/// KE +0.03 %, C0 -0.3 %; the K offset shrinks 6.5x for 10x less stroke, not the 100x a
/// cubic stiffening alone would give, so part of it is not the stroke: not explained yet).
#[test]
fn nonlinear_plant_fits_its_small_signal_values() {
    let s = scenario(PlantModel::Nonlinear, 5);
    let large = ident(&record(&s, 45.1, false), &s, &known_opts());
    println!("nonlinear plant, 10 V peak:");
    report(&large, &s.plant.params());
    assert!(large.fit.bands.iter().any(|b| b.misfit), "the distortion at 1.6 mm must show");
    let small = ident(&record_at(&s, 45.1, false, 0.05), &s, &known_opts());
    println!("nonlinear plant, 1 V peak:");
    report(&small, &s.plant.params());
    for (name, v) in truth(&s.plant.params()) {
        let r = small.fit.param(name).unwrap().value / v - 1.0;
        assert!(r.abs() < 0.006, "{name}: {:+.3} %", 100.0 * r);
    }
}

/// The rig as truth. With the base as second input the payload's own equation is the 1-DOF
/// model whatever the base does, so the rig is identified like the linear plant; the coil
/// path alone (base motion counted as noise, and the actuator's reaction moving the base)
/// does not fit near the base mode at 3 Hz, and the band is flagged.
#[test]
fn rig_fits_with_the_base_as_input_and_is_flagged_without() {
    // The rig's base moves with the actuator's reaction (coherent with the coil): the floor
    // must move the base independently for two inputs to be told apart. A flat 1-200 Hz
    // floor of 0.05 m/s^2 rms over 1-100 Hz (VC-A is ~1e-3 per band), fitted over 1-100 Hz:
    // above the floor's band the base moves with the coil alone and the inputs are collinear.
    let mut s = scenario(PlantModel::Rig, 6);
    s.excitation = havis_sim::config::Excitation::Random { band_hz: [1.0, 100.0], rms_mps2: 0.05 };
    let ch = record(&s, 45.1, false);
    let known_opts = || IdentifyOptions { band_hz: (1.0, 100.0), ..known_opts() };
    let id = ident(&ch, &s, &known_opts());
    println!("rig, base as input:");
    report(&id, &s.plant.params());
    assert!(id.fit.bands.iter().all(|b| !b.misfit), "{:?}", id.fit.bands);
    for name in FITTED {
        let v = truth(&s.plant.params()).iter().find(|t| t.0 == name).unwrap().1;
        let r = id.fit.param(name).unwrap();
        assert!((r.value - v).abs() < 4.0 * r.std, "{name}: {} vs {v} +/- {}", r.value, r.std);
    }
    let coil_only = ident(&ch, &s, &IdentifyOptions { base_input: false, ..known_opts() });
    println!("rig, coil path alone:");
    report(&coil_only, &s.plant.params());
    let flagged: Vec<_> = coil_only.fit.bands.iter().filter(|b| b.misfit).collect();
    assert!(flagged.iter().any(|b| b.band_hz.0 <= 3.0 && b.band_hz.1 >= 3.0), "{flagged:?}");
    assert!(coil_only.warnings.iter().any(|w| w.contains("does not explain")), "{:?}", coil_only.warnings);
}

/// Bad records: each refused before any fit with the file, the column or the band named.
#[test]
fn bad_records_are_refused_with_file_column_and_band() {
    use havis_sim::identify::plan::to_csv;
    use havis_sim::identify::record::parse_csv;
    use havis_sim::identify::Columns;
    let s = scenario(PlantModel::Linear, 7);
    let good = record(&s, 45.1, false);
    let params = s.plant.params();
    let err = |ch: &Channels, o: &IdentifyOptions| identify(ch, "floor.csv", o, &params).unwrap_err();
    // NaN in a channel.
    let mut ch = good.clone();
    ch.payload_accel_mps2[1000] = f64::NAN;
    let e = err(&ch, &known_opts());
    assert_eq!(e.column.as_deref(), Some("payload_accel_mps2"));
    assert!(e.to_string().contains("floor.csv") && e.to_string().contains("sample 1000"), "{e}");
    // A channel at the ADC's full scale (20 m/s^2).
    let mut ch = good.clone();
    for v in &mut ch.base_accel_mps2[5000..5010] {
        *v = 20.0 - 6e-4;
    }
    let e = err(&ch, &known_opts());
    assert_eq!(e.column.as_deref(), Some("base_accel_mps2"));
    assert!(e.to_string().contains("clipped") && e.to_string().contains("10 samples"), "{e}");
    // Too short for the band: 8 averages of 8.2 s segments need 36.9 s.
    let mut ch = good.clone();
    for x in [&mut ch.coil_v, &mut ch.base_accel_mps2, &mut ch.payload_accel_mps2] {
        x.truncate(40_000);
    }
    let e = err(&ch, &known_opts());
    assert!(e.to_string().contains("too short") && e.to_string().contains("from 1 Hz"), "{e}");
    assert!(e.to_string().contains("36.9 s"), "{e}");
    // No excitation in a band: the record's multisine stops at 200 Hz, the fit asks for 300.
    let e = err(&good, &IdentifyOptions { band_hz: (1.0, 400.0), ..known_opts() });
    assert!(e.to_string().contains("no excitation in 256.000-400.000 Hz"), "{e}");
    assert_eq!(e.band_hz, Some((256.0, 400.0)));
    // Coherence too low: payload noise 300x the sensor's. The lowest octave, where the coil
    // moves the payload least, is refused by name; above 8 Hz the fit goes on with the
    // low-coherence octaves warned.
    let mut ch = good.clone();
    let mut rng = havis_core::rng::SplitMix64::new(9);
    for v in &mut ch.payload_accel_mps2 {
        *v += 0.3 * rng.normal();
    }
    let e = identify(&ch, "noisy.csv", &known_opts(), &params).unwrap_err();
    assert_eq!(e.band_hz, Some((1.0, 2.0)), "{e}");
    assert!(e.to_string().contains("noisy.csv, column coil_v: no excitation in 1.000-2.000 Hz"), "{e}");
    match identify(&ch, "noisy.csv", &IdentifyOptions { band_hz: (8.0, 200.0), ..known_opts() }, &params) {
        Ok(id) => println!("noisy record, 8-200 Hz: warnings {:?}", id.warnings),
        Err(e) => println!("noisy record, 8-200 Hz: {e}"),
    }
    // Knowns missing: the message says what the record determines.
    let e = err(&good, &IdentifyOptions::default());
    assert!(e.to_string().contains("determines K/M, C0/M, KE/(M R) and L/R"), "{e}");
    // CSV: a missing column and a misnamed one (renaming fixes it).
    let text = to_csv(&Channels { coil_a: None, excitation_v: None, ..good.clone() });
    let renamed = text.replacen("payload_accel_mps2", "acc1", 1);
    let e = parse_csv(&renamed, "rig.csv", &Columns::default()).unwrap_err();
    assert_eq!(e.column.as_deref(), Some("payload_accel_mps2"));
    assert!(e.to_string().contains("rig.csv") && e.to_string().contains("--columns payload_accel_mps2=NAME"), "{e}");
    assert!(e.to_string().contains("acc1"), "the columns the file has are listed: {e}");
    let cols = Columns::default().with_renames("payload_accel_mps2=acc1").unwrap();
    let back = parse_csv(&renamed, "rig.csv", &cols).unwrap();
    assert_eq!(back.rate_hz, 2000.0);
    assert_eq!(back.payload_accel_mps2.len(), good.len());
    // A non-number names its line and column.
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[11] = lines[11].replacen(',', ",x,", 1).replacen(",x,", ",nan,", 1);
    let e = parse_csv(&lines.join("\n"), "rig.csv", &Columns::default()).unwrap_err();
    assert!(e.to_string().contains("line 12, column `coil_v`"), "{e}");
    assert!(Columns::default().with_renames("coil=V1").is_err());
}

/// Nothing half-written: a failed identification leaves no output file, a good one all three
/// (and the `[plant]` it writes is a scenario every command accepts).
#[test]
fn outputs_are_all_or_nothing_and_the_toml_is_a_scenario() {
    use havis_sim::identify::{write_outputs, OUTPUT_NAMES};
    let s = scenario(PlantModel::Linear, 8);
    let dir = std::env::temp_dir().join(format!("havis-identify-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut ch = record(&s, 45.1, false);
    let id = ident(&ch, &s, &known_opts());
    let files = write_outputs(&dir, &id).unwrap();
    assert_eq!(files.len(), 3);
    let text = std::fs::read_to_string(dir.join("identify.toml")).unwrap();
    let back = Scenario::from_toml(&text, None).unwrap();
    let k = back.plant.params().stiffness_n_per_m();
    assert!((k / id.fit.param("stiffness_n_per_m").unwrap().value - 1.0).abs() < 1e-9, "{k}");
    assert_eq!(back.plant.params().mass_kg, 72.0);
    // The rational fits ride along as comments: every path's, its coefficients read back
    // from the text to the seven figures written.
    assert!(!id.rational.is_empty());
    for r in &id.rational {
        let at = text.find(&format!("# Rational fit, {} path: {} mechanical poles", r.path, r.order)).unwrap();
        let num_line = text[at..].lines().find(|l| l.starts_with("#   num = [")).unwrap();
        let got: Vec<f64> = num_line
            .trim_start_matches("#   num = [")
            .trim_end_matches(']')
            .split(", ")
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(got.len(), r.num.len(), "{num_line}");
        for (g, w) in got.iter().zip(&r.num) {
            assert!((g - w).abs() <= 1e-6 * w.abs(), "{} path: {g} written for {w}", r.path);
        }
    }
    // A bad record fails before writing: the earlier files are removed by `prepare` only
    // when a run writes, so check a fresh directory stays empty.
    ch.coil_v[3] = f64::INFINITY;
    let fresh = dir.join("fresh");
    assert!(identify(&ch, "bad.csv", &known_opts(), &s.plant.params()).is_err());
    for n in OUTPUT_NAMES {
        assert!(!fresh.join(n).exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A random (not periodic) coil excitation: no lines are found, the coil path is fitted on
/// every third bin through the window's kernel, and the truth is still within 4 sigma (one
/// realisation; 4 sigma: two-sided probability 6e-5 per parameter).
#[test]
fn random_coil_excitation_uses_the_kernel() {
    let s = scenario(PlantModel::Linear, 9);
    let setup = Setup::new(&s).unwrap();
    let mut p = plan(&s.plant.params(), &setup.sensors, setup.fs_hz, &PlanOptions::default()).unwrap();
    // White noise, 2 V rms, as long as the record (never repeats within it).
    let mut rng = havis_core::rng::SplitMix64::new(99);
    p.table = (0..100_000).map(|_| (2.0 * rng.normal()) as f32).collect();
    let mut ch = run(&setup, &p, Mode::Uncontrolled, PlantVariant::Nominal, Some(45.1)).unwrap();
    ch.coil_a = None;
    ch.excitation_v = None;
    let id = ident(&ch, &s, &known_opts());
    println!("random coil excitation:");
    report(&id, &s.plant.params());
    assert!(!id.fit.periodic);
    for name in FITTED {
        let v = truth(&s.plant.params()).iter().find(|t| t.0 == name).unwrap().1;
        let r = id.fit.param(name).unwrap();
        assert!((r.value - v).abs() < 4.0 * r.std, "{name}: {} vs {v} +/- {}", r.value, r.std);
    }
}

/// From records to a design: the drifted plant identified from a 45 s open-loop record (mass
/// and resistance given), its `identify.toml` taken as `[design] model = FILE`, and
/// `hybrid-fixed` designed on it run on the drifted plant under a drawn floor: within 1.25x of
/// the oracle (`hybrid-fixed` designed on the true plant) in every band, where the nominal
/// design is tens of times above it. 1.25: the fitted stiffness and damping are good to about
/// 0.1-0.5 % (their 95 % intervals here), and the fixed law's error on the drifted plant grows
/// about linearly with the model's error (15 % stiffness, 30 % damping give 30-300x); measured
/// 0.97-1.03x on four floors.
#[test]
fn a_design_on_the_identified_model_is_near_the_oracle() {
    use havis_sim::config::{DesignModel, SensorPreset};
    use havis_sim::evaluate::{evaluate, EvalOptions};
    use havis_sim::family::floors::{draw, synthesise, FloorClass};
    use havis_sim::identify::write_outputs;
    use havis_sim::record::RecordView;
    use havis_sim::source::RecordInput;
    use std::sync::atomic::{AtomicBool, AtomicU64};

    let s = scenario(PlantModel::Linear, 3);
    let setup = Setup::new(&s).unwrap();
    let drifted = s.plant.params_for(PlantVariant::Drifted);
    let o = PlanOptions::default();
    let p = plan(&drifted, &setup.sensors, setup.fs_hz, &o).unwrap();
    let mut ch = run(&setup, &p, Mode::Uncontrolled, PlantVariant::Drifted, Some(45.1)).unwrap();
    ch.coil_a = None;
    ch.excitation_v = None;
    let known = Known { mass_kg: Some(drifted.mass_kg), resistance_ohm: Some(drifted.resistance_ohm), ..KNOWN };
    let id = identify(&ch, "drifted.csv", &IdentifyOptions { known, ..Default::default() }, &s.plant.params()).unwrap();
    report(&id, &drifted);
    let dir = std::env::temp_dir().join(format!("havis-identify-design-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_outputs(&dir, &id).unwrap();

    let floor = synthesise(&draw(FloorClass::Slope, 0, 1, 11, [5e-3, 5e-3]), 2000.0, 90.0);
    let run_on = |design: DesignModel| {
        let mut e = s.clone();
        e.design.model = design;
        e.evaluate.modes = vec![Mode::HybridFixed];
        e.evaluate.plants = vec![PlantVariant::Drifted];
        e.evaluate.sensors = SensorPreset::Seismic;
        e.evaluate.settle_s = 10.0;
        let setup = Setup::new(&e).unwrap();
        let (progress, stop) = (AtomicU64::new(0), AtomicBool::new(false));
        let rec = RecordInput::Samples(RecordView { accel_mps2: &floor, rate_hz: 2000.0 });
        evaluate(&setup, Some(rec), &EvalOptions { progress: &progress, stop: &stop, log: None }).unwrap()
    };
    let identified = run_on(DesignModel::File(dir.join("identify.toml").display().to_string()));
    let nominal = run_on(DesignModel::Nominal);
    let (to_oracle, nominal_to_oracle) = (&identified.curves[0].oracle_ratio, &nominal.curves[0].oracle_ratio);
    println!("identified design / oracle {to_oracle:.3?}; nominal design / oracle {nominal_to_oracle:.3?}");
    for (b, r) in to_oracle.iter().enumerate() {
        assert!(*r <= 1.25 && *r >= 0.8, "band {b}: the identified design {r:.3}x the oracle");
        assert!(nominal_to_oracle[b] > 5.0 * r, "band {b}: the nominal design only {:.3}x", nominal_to_oracle[b]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn print_rational(id: &Identification) {
    for r in &id.rational {
        println!(
            "  rational {} path: {} mechanical poles (degrees {}/{}), chi2/dof {:.3}, explained {}, tried {:?}",
            r.path,
            r.order,
            r.num_degree,
            r.den_degree,
            r.chi2_per_dof,
            r.explained,
            r.tried.iter().map(|t| (t.order, t.worst_band_chi2_per_dof)).collect::<Vec<_>>()
        );
        for p in &r.poles {
            println!(
                "    pole {:.5} Hz +/- {:.2e} damping {:.5} +/- {:.2e}",
                p.frequency_hz,
                p.frequency_std_hz.unwrap(),
                p.damping,
                p.damping_std.unwrap()
            );
        }
        for b in &r.bands {
            println!("    {:>7.2}-{:>7.2} Hz chi2/dof {:.2}", b.band_hz.0, b.band_hz.1, b.chi2_per_dof);
        }
    }
}

/// `(frequency Hz, damping)` of the continuous poles of `a`, one of each conjugate pair.
fn modes_of(a: nalgebra_lm::DMatrix<f64>) -> Vec<(f64, f64)> {
    let mut m: Vec<(f64, f64)> = a
        .complex_eigenvalues()
        .iter()
        .filter(|z| z.im >= 0.0)
        .map(|z| (z.norm() / (2.0 * std::f64::consts::PI), -z.re / z.norm()))
        .collect();
    m.sort_by(|a, b| a.0.total_cmp(&b.0));
    m
}

/// The rational fit's poles against `truth`, each within 4 of its standard deviations plus a
/// relative `slack` (the model error the noise does not cover).
fn assert_poles(r: &havis_sim::identify::RationalFit, truth: &[(f64, f64)], slack: f64) {
    assert_eq!(r.poles.len(), truth.len(), "{:?}", r.poles);
    for (p, (f, z)) in r.poles.iter().zip(truth) {
        let (fs, zs) = (p.frequency_std_hz.unwrap(), p.damping_std.unwrap());
        println!(
            "  {} pole {:.5} Hz (truth {f:.5}, {:+.2} sigma), damping {:.5} (truth {z:.5}, {:+.2} sigma)",
            r.path,
            p.frequency_hz,
            (p.frequency_hz - f) / fs,
            p.damping,
            (p.damping - z) / zs
        );
        assert!((p.frequency_hz - f).abs() <= 4.0 * fs + slack * f, "{} Hz vs {f}", p.frequency_hz);
        assert!((p.damping - z).abs() <= 4.0 * zs + slack * z.abs(), "damping {} vs {z}", p.damping);
    }
}

/// On the linear plant the rule picks the 1-DOF order on both paths (2 mechanical poles; the
/// coil path 3 with the coil's), and the rational poles are the plant's: the resonance
/// `sqrt(K/M)` with damping `C0 / (2 sqrt(K M))`, and on the coil path the coil's `R / L`
/// (real: damping 1).
#[test]
fn linear_plant_rational_fit_is_the_one_dof_order() {
    let s = scenario(PlantModel::Linear, 2);
    let id = ident(&record(&s, 45.1, false), &s, &known_opts());
    print_rational(&id);
    let p = s.plant.params();
    let (k, m, c0) = (p.stiffness_n_per_m(), p.mass_kg, p.damping_n_s_per_m);
    let wn = (k / m).sqrt();
    let resonance = (wn / (2.0 * std::f64::consts::PI), c0 / (2.0 * (k * m).sqrt()));
    let coil = (p.resistance_ohm / p.inductance_h / (2.0 * std::f64::consts::PI), 1.0);
    assert_eq!(id.rational.len(), 2);
    for r in &id.rational {
        assert!(r.explained, "{}: {:?}", r.path, r.bands);
        assert_eq!(r.order, 2, "{} path: {:?}", r.path, r.tried);
        assert_eq!(r.tried.len(), 1, "the first order explains it");
    }
    assert_eq!((id.rational[0].path, id.rational[0].den_degree), ("coil", 3));
    assert_eq!((id.rational[1].path, id.rational[1].den_degree), ("base", 2));
    // The noise alone: the truth within 4 sigma (no slack).
    assert_poles(&id.rational[0], &[resonance, coil], 0.0);
    assert_poles(&id.rational[1], &[resonance], 0.0);
}

/// The rig's coil path alone (its base moving under the actuator's reaction, the floor
/// counted as noise): the 1-DOF fit flags every octave, a rational fit of 4 mechanical poles
/// explains every one, and its poles are the rig's coupled modes from its state matrix (the
/// base mode at 1.73 Hz, below the base's own 3 Hz with the payload on it, and the payload's
/// at 9.7 Hz) and the coil's `R / L`, each within 4 of its standard deviations. The floor is
/// the reference VC-A (with the 0.05 m/s^2 floor of the test above the base mode's octave has
/// coherence 0.6 and its pole is known to 2 %, not 0.3 %).
#[test]
fn rig_misfit_is_explained_by_a_rational_fit_with_the_base_mode() {
    let s = scenario(PlantModel::Rig, 6);
    let ch = record(&s, 45.1, false);
    let opts = IdentifyOptions { base_input: false, ..known_opts() };
    let id = ident(&ch, &s, &opts);
    report(&id, &s.plant.params());
    print_rational(&id);
    let flagged: Vec<_> = id.fit.bands.iter().filter(|b| b.misfit).collect();
    assert!(!flagged.is_empty());
    assert_eq!(id.rational.len(), 1);
    let r = &id.rational[0];
    assert!(r.explained, "{:?}", r.bands);
    assert_eq!((r.order, r.den_degree), (4, 5), "{:?}", r.tried);
    for b in &flagged {
        let after = r.bands.iter().find(|x| x.band_hz == b.band_hz).unwrap();
        println!(
            "  {:.1}-{:.1} Hz: chi2/dof {:.2} (1-DOF) -> {:.2} (rational)",
            b.band_hz.0, b.band_hz.1, b.chi2_per_dof, after.chi2_per_dof
        );
        assert!(!after.misfit);
    }
    let (a, _, _) = havis_core::plant::rig::rig_matrices(&s.plant.params(), &s.plant.base).unwrap();
    let truth = modes_of(nalgebra_lm::DMatrix::from_iterator(5, 5, a.iter().copied()));
    println!("  rig modes (state matrix): {truth:?}");
    // The base mode: the coupled mode nearest the base's own sqrt(Kb / Mb).
    let own = s.plant.base.natural_frequency_hz;
    let base_mode = truth.iter().min_by(|x, y| (x.0 - own).abs().total_cmp(&(y.0 - own).abs())).unwrap();
    assert!(r.poles.iter().any(|p| (p.frequency_hz / base_mode.0 - 1.0).abs() < 0.02), "{:?}", r.poles);
    assert_poles(r, &truth, 0.0);
    assert!(id.warnings.iter().any(|w| w.contains("rational fit of 4 mechanical poles") && w.contains("explains")));
}

/// A record of the reference coil with its counter-EMF (`L i' + R i = v - KE x1'`, the base
/// still: the coil path alone), which no havis plant model has: the states `[x1, x1', i]`
/// discretised exactly here for the held voltage, the plan's multisine as the command
/// (applied from the next sample, as havis records), white noise of `noise` m/s^2 on both
/// accelerometers and of `noise` A on the coil current (a shunt's); `emf` scales the
/// counter-EMF (0: the paper's model).
fn coil_record_with_counter_emf(p: &PlantParams, emf: f64, duration_s: f64, noise: f64, seed: u64) -> Channels {
    use havis_core::lti::expm_and_integral;
    let s = Scenario::reference();
    let setup = Setup::new(&s).unwrap();
    let plan = plan(p, &setup.sensors, setup.fs_hz, &PlanOptions::default()).unwrap();
    let (m, c0, k) = (p.mass_kg, p.damping_n_s_per_m, p.stiffness_n_per_m());
    let (ke, r, l) = (p.force_constant_n_per_a, p.resistance_ohm, p.inductance_h);
    #[rustfmt::skip]
    let a = nalgebra::Matrix3::new(
        0.0, 1.0, 0.0,
        -k / m, -c0 / m, ke / m,
        0.0, -emf * ke / l, -r / l,
    );
    let b = nalgebra::Vector3::new(0.0, 0.0, 1.0 / l);
    let t = 1.0 / setup.fs_hz;
    let (phi, psi) = expm_and_integral(&a, t);
    let gamma = psi * b;
    let mut rng = havis_core::rng::SplitMix64::new(seed);
    let n = (duration_s * setup.fs_hz) as usize;
    let warm = plan.segment_len;
    let mut x = nalgebra::Vector3::zeros();
    let mut held = 0.0;
    let mut ch = Channels {
        rate_hz: setup.fs_hz,
        coil_v: Vec::with_capacity(n),
        base_accel_mps2: Vec::with_capacity(n),
        payload_accel_mps2: Vec::with_capacity(n),
        coil_a: Some(Vec::with_capacity(n)),
        excitation_v: None,
    };
    for j in 0..warm + n {
        let v = plan.table[j % plan.table.len()] as f64;
        if j >= warm {
            let acc = (-k * x[0] - c0 * x[1] + ke * x[2]) / m;
            ch.coil_v.push(v);
            ch.base_accel_mps2.push(noise * rng.normal());
            ch.payload_accel_mps2.push(acc + noise * rng.normal());
            if let Some(i) = ch.coil_a.as_mut() {
                i.push(x[2] + noise * rng.normal());
            }
        }
        x = phi * x + gamma * held;
        held = v;
    }
    ch
}

#[test]
fn a_counter_emf_is_fitted_and_told_from_the_damping() {
    // The reference coil with its counter-EMF (KE^2 / R = 224 N s/m, a third of C0), the coil
    // path and its current, three seeds of the sensors' noise: fitted with the counter-EMF
    // and nothing known, the record shows it (delta chi2 above the 95 % point of one degree
    // of freedom), and M, KE, R, L, K, C0 and KE^2 / R each hold the truth in their 95 %
    // interval on at least two of the three seeds (each on all three with probability 0.86:
    // two is the bound a fair interval misses with probability 7e-3). Without the option
    // (the mass known), the paper's model carries the counter-EMF in its damping: C0 +
    // KE^2 / R within 5 % (measured printed). On a record without a counter-EMF the option
    // does not find one and refuses (it would fix no scale); the coil path without the
    // current cannot tell it from C0 and is refused.
    let p = Scenario::reference().plant.params();
    let cd_true = p.force_constant_n_per_a.powi(2) / p.resistance_ohm;
    let truth: Vec<(&str, f64)> =
        truth(&p).into_iter().chain([(havis_sim::identify::fit::COUNTER_EMF_DAMPING, cd_true)]).collect();
    let opts = IdentifyOptions { base_input: false, counter_emf: true, ..Default::default() };
    let mut hits = vec![0usize; truth.len()];
    for seed in 1..=3u64 {
        let ch = coil_record_with_counter_emf(&p, 1.0, 45.1, 1e-3, seed);
        let id = identify(&ch, "emf", &opts, &p).unwrap();
        let c = id.fit.counter_emf.clone().unwrap();
        println!("seed {seed}: delta chi2 {:.1}, shown {}", c.delta_chi2, c.shown);
        for r in &id.fit.params {
            println!("  {:<32} {:>12.5e} [{:.5e}, {:.5e}]", r.name, r.value, r.ci95.0, r.ci95.1);
        }
        assert!(c.shown, "seed {seed}: the counter-EMF not shown (delta chi2 {:.2})", c.delta_chi2);
        for (h, (name, v)) in hits.iter_mut().zip(&truth) {
            if id.fit.param(name).unwrap().contains(*v) {
                *h += 1;
            }
        }
        // The [plant] has no counter-EMF: its damping is C0 plus KE^2 / R.
        let want = p.damping_n_s_per_m + cd_true;
        assert!((id.plant.damping_n_s_per_m / want - 1.0).abs() < 0.05, "{} vs {want}", id.plant.damping_n_s_per_m);
        if seed == 1 {
            let mass = Known { mass_kg: Some(p.mass_kg), ..Known::default() };
            let without = IdentifyOptions { counter_emf: false, known: mass, ..opts.clone() };
            let plain = identify(&ch, "emf", &without, &p).unwrap();
            let c0 = plain.fit.param("damping_n_s_per_m").unwrap().value;
            println!(
                "without the option: C0 {c0:.1} N s/m (C0 {:.1} + KE^2/R {cd_true:.1}), chi2/dof {:.2}",
                p.damping_n_s_per_m, plain.fit.residual_variance
            );
            assert!((c0 / want - 1.0).abs() < 0.05, "{c0} vs {want}");
        }
    }
    for (h, (name, _)) in hits.iter().zip(&truth) {
        assert!(*h >= 2, "{name}: the truth in its interval on {h} of 3 seeds");
    }
    // No counter-EMF in the record: not shown, and then it fixes no scale: refused, naming the
    // paper's model's fit and what it needs.
    let plain_record = coil_record_with_counter_emf(&p, 0.0, 45.1, 1e-3, 4);
    let e = identify(&plain_record, "no emf", &opts, &p).err().unwrap().to_string();
    println!("no counter-EMF in the record: {e}");
    assert!(e.contains("does not show a counter-EMF") && e.contains("without --counter-emf"), "{e}");
    let mass = Known { mass_kg: Some(p.mass_kg), ..Known::default() };
    let mut no_current = coil_record_with_counter_emf(&p, 1.0, 45.1, 1e-3, 5);
    no_current.coil_a = None;
    let e = identify(&no_current, "emf", &IdentifyOptions { known: mass, ..opts.clone() }, &p).err().unwrap();
    assert!(e.to_string().contains("cannot tell a counter-EMF from the damping"), "{e}");
}
