//! The three baselines beside the hybrid: skyhook, model-based feedforward, filtered-x LMS.
//!
//! - feedforward: the noise-free sweep of the reference scenario against the digital-loop
//!   closed form of the same gains, at every point, on both plants (the drifted plant runs
//!   the nominal model's numbers);
//! - skyhook: the closed-form |T| at the resonance falls as Kv grows, and the verdict the
//!   sweep prints (`run_verdict`) is the digital loop's eigenvalues' (checked in the time
//!   domain too: an unstable verdict saturates the coil, a stable one does not);
//! - fxlms: at 10 Hz the mass acceleration is 20 dB below that of its mass feedback alone
//!   within 2 s of its start and again within 2 s of a step to 15 Hz (reference scenario,
//!   noise on, nominal and drifted plants); with the secondary-path model's sign flipped (a
//!   180 degree phase error) it diverges and the guard catches it: faults counted, the
//!   mass feedback alone afterwards, the coil not saturated.

use havis_core::analysis::abs;
use havis_core::analysis::digital::{DigitalLoop, LoopPlant};
use havis_core::analysis::lockin::LockIn;
use havis_core::controller::feedforward::ModelFeedforward;
use havis_core::controller::fxlms::{ReferenceFxlms, SecondaryPath};
use havis_core::controller::linear::{saturate, LinearLoop};
use havis_core::controller::Controller;
use havis_core::plant::Plant;
use havis_core::sim::{ClosedLoop, SilRig};
use havis_sim::config::{Mode, PlantVariant, Scenario, SweepForm};
use havis_sim::setup::Setup;
use havis_sim::sweep::run_verdict;

fn noise_free(modes: Vec<Mode>) -> Scenario {
    let mut s = Scenario::reference();
    s.sweep.modes = modes;
    s.sweep.form = SweepForm::Continuous;
    s.sensors.noise_rms_mps2 = 0.0;
    // These tests check the curves against closed forms: the oracle's runs would only cost.
    s.sweep.oracle = false;
    s
}

#[test]
fn feedforward_sweep_matches_the_digital_loop_of_its_gains() {
    let mut s = noise_free(vec![Mode::Feedforward]);
    s.sweep.settle_s = 30.0;
    s.sensors.adc_bits = 24;
    s.sensors.dac_bits = 24;
    let setup = Setup::new(&s).unwrap();
    let nominal = s.plant.params();
    // The gains: the model's numbers (docs/plant.md) with the linear law's mass feedback.
    let g = setup.controllers.feedforward_gains;
    let ff = ModelFeedforward::for_plant(&nominal).unwrap();
    assert_eq!((g.kpb, g.kvb, g.kab), (ff.kpb, ff.kvb, ff.kab));
    assert!((g.kpb - 10_284.0).abs() < 1.0 && (g.kvb - 95.53).abs() < 0.01 && (g.kab - 0.150).abs() < 5e-4);
    assert_eq!(
        (g.kp, g.kv, g.ka, g.kj),
        (setup.controllers.linear_gains.kp, setup.controllers.linear_gains.kv, setup.controllers.linear_gains.ka, 0.0)
    );

    let r = havis_tests::complete_sweep(&setup);
    for variant in [PlantVariant::Nominal, PlantVariant::Drifted] {
        // The drifted plant with the nominal model's gains: the controller does not re-derive.
        let d =
            DigitalLoop::new(&LoopPlant::OneDof(s.plant.params_for(variant)), &setup.controllers.coeffs, &g).unwrap();
        assert!(d.stability().stable);
        let c = r.curve("feedforward", variant.as_str()).unwrap();
        assert!(c.stable);
        // Against the sampled accelerations' closed form (what the lock-in reads) the 24-bit
        // loop is within 1.4e-4 (nominal, at 8 Hz where |T| is 0.0026) and 2.3e-5 (drifted):
        // 1e-3 leaves 7x for another quantisation history. (Against the displacements' it
        // was 1-2 %: the held voltage's images in the sampled acceleration.)
        let tol = 1e-3;
        let mut worst = (0.0f64, 0.0, 0.0);
        for (&f, &t) in r.freq_hz.iter().zip(&c.transmissibility) {
            // The sweep locks in on the sampled accelerations: their closed form.
            let expect = d.acceleration_transmissibility(f);
            let rel = (t / expect - 1.0).abs();
            assert!(rel < tol, "feedforward {} at {f} Hz: {t} vs {expect}", variant.as_str());
            if rel > worst.0 {
                worst = (rel, f, expect);
            }
        }
        println!(
            "feedforward {}: worst relative error {:.2e} at {} Hz (|T| = {:.4})",
            variant.as_str(),
            worst.0,
            worst.1,
            worst.2
        );
    }
}

#[test]
fn skyhook_resonance_falls_with_kv_and_its_verdict_is_the_digital_loops() {
    let kvs = [100.0, 300.0, 1000.0, 3000.0, 10_000.0, 30_000.0, -200.0];
    let p = havis_core::params::PlantParams::REFERENCE;
    let f_res = p.natural_frequency_hz();
    let mut last = f64::INFINITY;
    for kv in kvs {
        let mut s = Scenario::reference();
        s.controller.skyhook.kv = kv;
        s.sensors.noise_rms_mps2 = 0.0;
        let setup = Setup::new(&s).unwrap();
        let g = setup.controllers.fixed_law(Mode::Skyhook);
        assert_eq!(g.as_array(), [0.0, kv, 0.0, 0.0, 0.0, 0.0, 0.0]);
        for variant in [PlantVariant::Nominal, PlantVariant::Drifted] {
            let plant = LoopPlant::OneDof(s.plant.params_for(variant));
            let d = DigitalLoop::new(&plant, &setup.controllers.coeffs, &g).unwrap();
            let radius = d.eigenvalues().unwrap().iter().map(|z| abs(*z)).fold(0.0, f64::max);
            let verdict = run_verdict(&setup, Mode::Skyhook, variant).unwrap();
            assert_eq!(verdict.stable, radius < 1.0, "Kv {kv} {}", variant.as_str());
            assert!((verdict.margin - (radius - 1.0)).abs() < 1e-12);
            let warned =
                setup.instability_warnings().iter().any(|w| w.contains("skyhook") && w.contains(variant.as_str()));
            assert_eq!(warned, !verdict.stable, "Kv {kv} {}", variant.as_str());
            // In the time domain: 3 s at 10 Hz, noise-free; an unstable loop runs into the
            // voltage limit, a stable one stays far below it.
            let mut cl = setup.closed_loop(Mode::Skyhook, variant, setup.excitation(10.0)).unwrap();
            let mut vmax = 0.0f32;
            cl.run(setup.samples(3.0), |x| vmax = vmax.max(x.control.v.abs()));
            println!("skyhook Kv {kv} {}: spectral radius {radius:.6}, max |V| {vmax:.2} V", variant.as_str());
            if verdict.stable {
                assert!(vmax < 10.0, "Kv {kv}: {vmax}");
            } else {
                assert!(vmax >= 20.0, "Kv {kv}: {vmax}");
            }
            if variant == PlantVariant::Nominal && kv > 0.0 && verdict.stable {
                let t = d.transmissibility(f_res);
                println!("  |T({f_res:.2} Hz)| = {t:.4}");
                assert!(t < last, "Kv {kv}: |T| at the resonance {t} does not fall (was {last})");
                last = t;
            }
        }
    }
    // The default skyhook is stable on both plants.
    let setup = Setup::new(&Scenario::reference()).unwrap();
    for variant in [PlantVariant::Nominal, PlantVariant::Drifted] {
        assert!(run_verdict(&setup, Mode::Skyhook, variant).unwrap().stable);
    }
}

/// Mass acceleration amplitude at `f` (lock-in on the true motion) over the next `secs`.
fn mass_accel<P: Plant, C: Controller>(cl: &mut ClosedLoop<P, C>, f: f64, secs: f64) -> f64 {
    let mut l = LockIn::new(f, 2000.0);
    cl.run((secs * 2000.0) as u64, |s| l.push(s.plant.x1_ddot));
    abs(l.amplitude())
}

/// The mass feedback of the fxlms mode alone, steady state at `f` on `variant`.
fn mass_feedback_alone(setup: &Setup, variant: PlantVariant, f: f64) -> f64 {
    let plant = setup.plant(variant, setup.excitation(f)).unwrap();
    let ctrl = LinearLoop::new(setup.controllers.coeffs, &setup.controllers.fxlms_gains, 20.0).unwrap();
    let mut cl = ClosedLoop::new(SilRig::new(plant, setup.sensors).unwrap(), ctrl);
    cl.run(setup.samples(5.0), |_| {});
    mass_accel(&mut cl, f, 0.5)
}

#[test]
fn fxlms_converges_within_2_s_and_again_after_a_frequency_step() {
    let setup = Setup::new(&Scenario::reference()).unwrap();
    let start = setup.controllers.settings.fxlms.start_s as f64;
    for variant in [PlantVariant::Nominal, PlantVariant::Drifted] {
        let mut cl = setup.closed_loop(Mode::Fxlms, variant, setup.excitation(10.0)).unwrap();
        // From the start to 1.5 s after it, then the window [start + 1.5, start + 2) s.
        cl.run(setup.samples(start + 1.5), |_| {});
        let a = mass_accel(&mut cl, 10.0, 0.5);
        let b = mass_feedback_alone(&setup, variant, 10.0);
        let db = 20.0 * (a / b).log10();
        println!("fxlms {} 10 Hz: {a:.2e} vs mass feedback alone {b:.2e} m/s^2: {db:.1} dB", variant.as_str());
        assert!(db <= -20.0, "{db} dB");
        // A step to 15 Hz at an upper turning point; 2 s later the same margin.
        cl.step_excitation(setup.excitation(15.0), |_| {});
        cl.run(setup.samples(1.5), |_| {});
        let a = mass_accel(&mut cl, 15.0, 0.5);
        let b = mass_feedback_alone(&setup, variant, 15.0);
        let db = 20.0 * (a / b).log10();
        println!("fxlms {} after the step to 15 Hz: {a:.2e} vs {b:.2e} m/s^2: {db:.1} dB", variant.as_str());
        assert!(db <= -20.0, "{db} dB");
        let mut faults = 0;
        cl.run(setup.samples(2.0), |s| faults = s.control.faults);
        assert_eq!(faults, 0);
    }
}

#[test]
fn fxlms_never_trips_its_guard_at_low_frequencies() {
    // Below 2 Hz the secondary path's group delay is 60-110 ms: with the plain normalised
    // step the FIR ran into the voltage limit there within 0.1 s of its start. The step's
    // corner keeps it stable: 7 s from rest (a sweep point) at 0.5-3 Hz, no fault, and no
    // worse than the mass feedback alone.
    let setup = Setup::new(&Scenario::reference()).unwrap();
    for variant in [PlantVariant::Nominal, PlantVariant::Drifted] {
        for f in [0.5, 1.0, 1.5, 2.0, 3.0] {
            let mut cl = setup.closed_loop(Mode::Fxlms, variant, setup.excitation(f)).unwrap();
            let mut faults = 0;
            cl.run(setup.samples(5.0), |s| faults = s.control.faults);
            let a = mass_accel(&mut cl, f, 2.0);
            let b = mass_feedback_alone(&setup, variant, f);
            println!("fxlms {} {f} Hz from rest: {a:.2e} vs mass feedback alone {b:.2e} m/s^2", variant.as_str());
            assert_eq!(faults, 0, "{} {f} Hz", variant.as_str());
            assert!(a < b, "{} {f} Hz", variant.as_str());
        }
    }
}

#[test]
fn fxlms_with_a_wrong_secondary_path_diverges_and_the_guard_catches_it() {
    let setup = Setup::new(&Scenario::reference()).unwrap();
    let wrong = SecondaryPath::new(&setup.controllers.model, setup.controllers.coeffs, &setup.controllers.fxlms_gains)
        .unwrap()
        .scaled(-1.0);
    let ctrl = ReferenceFxlms::with_secondary_path(
        &setup.controllers.settings.fxlms,
        setup.controllers.coeffs,
        &setup.controllers.fxlms_gains,
        wrong,
    )
    .unwrap();
    let max = setup.controllers.settings.fxlms.max_divergences;
    let plant = setup.plant(PlantVariant::Nominal, setup.excitation(10.0)).unwrap();
    let mut cl = ClosedLoop::new(SilRig::new(plant, setup.sensors).unwrap(), ctrl);
    let lim = setup.controllers.settings.fxlms.voltage_limit_v;
    let (mut clipped, mut peak_accel) = (0u32, 0.0f64);
    cl.run(setup.samples(8.0), |s| {
        if s.control.v_n.abs() >= lim {
            clipped += 1;
        }
        peak_accel = peak_accel.max(s.plant.x1_ddot.abs());
    });
    let alone = mass_feedback_alone(&setup, PlantVariant::Nominal, 10.0);
    let c = &cl.controller;
    println!(
        "wrong path: {} divergences, {} faults, {clipped} samples with the FIR at the limit in 8 s, peak mass \
         acceleration {peak_accel:.2} m/s^2 (mass feedback alone: amplitude {alone:.3})",
        c.divergences(),
        c.faults(),
    );
    // It did diverge (the FIR ran into the voltage limit, the payload shook far more than
    // under the mass feedback alone), and each divergence was caught.
    assert!(clipped > 0 && peak_accel > 10.0 * alone);
    assert_eq!((c.divergences(), c.faults()), (max, max));
    assert!(c.adaptation_disabled() && !c.adaptive_active());
    assert!(c.weights().iter().all(|&w| w == 0.0));
    // From then on the mass feedback alone: V = sat(V_L), never at the limit, and the mass
    // moves as under the mass feedback alone.
    let mut worst = 0.0f32;
    let mut l = LockIn::new(10.0, 2000.0);
    cl.run(setup.samples(2.0), |s| {
        assert_eq!(s.control.v_n, 0.0);
        assert_eq!(s.control.v, saturate(s.control.v_l, lim));
        assert_eq!(s.control.faults, max);
        worst = worst.max(s.control.v.abs());
        l.push(s.plant.x1_ddot);
    });
    assert!(worst < 0.5 * lim, "{worst}");
    let a = abs(l.amplitude());
    assert!((a / alone - 1.0).abs() < 0.02, "{a} vs {alone}");
}
