//! The default hybrid under broadband floor motion, against the best fixed controller, and
//! its adaptation: the claims of `docs/modes.md` ("The default hybrid") and the evaluate table of
//! `docs/results.md`.
//!
//! - Under a VC-A floor and a flat 1-80 Hz random floor, on the nominal and the drifted
//!   plant: the hybrid's median |H1| in each band (1-3, 3-10, 10-30, 30-50 Hz) at or below the
//!   best non-adaptive mode's (linear tuned, skyhook, feedforward) and its max |H1| over
//!   1-50 Hz <= 0.1.
//! - The stepped-sine sweep: max |T| no worse than the paper's hybrid's (`docs/results.md`).
//! - A payload step (+25 % mass mid-run): the mass velocity rms back within 2x of its settled
//!   value in under 2 s.
//! - On the drifted plant the learned base law approaches the drifted plant's own
//!   feedforward (an independent closed form), not the model's.

use std::sync::atomic::{AtomicBool, AtomicU64};

use havis_core::controller::feedforward::ModelFeedforward;
use havis_core::controller::hybrid::HybridController;
use havis_core::controller::Mode;
use havis_core::plant::driven::DrivenPlant;
use havis_core::sim::{ClosedLoop, SilRig};
use havis_sim::config::{Excitation, PlantVariant, Scenario, SensorPreset};
use havis_sim::evaluate::{evaluate, EvalCurve, EvalOptions};
use havis_sim::setup::Setup;
use havis_sim::source::{build, AnySource};

type Loop = ClosedLoop<DrivenPlant<AnySource<'static>>, HybridController>;

/// The four bands of the issue, Hz.
const BANDS: [(f64, f64); 4] = [(1.0, 3.0), (3.0, 10.0), (10.0, 30.0), (30.0, 50.0)];

/// The evaluation's own per-band medians (`havis_sim::evaluate::RATIO_BANDS_HZ`, the bands
/// of [`BANDS`]).
fn band_medians(c: &EvalCurve) -> [f64; 4] {
    std::array::from_fn(|b| c.band_median_h1[b])
}

fn evaluation(excitation: Excitation) -> Vec<EvalCurve> {
    let mut s = Scenario::reference();
    s.excitation = excitation;
    s.evaluate.modes = vec![Mode::Linear, Mode::Skyhook, Mode::Feedforward, Mode::Hybrid];
    s.evaluate.sensors = SensorPreset::Seismic;
    // The reference's 30 s settling; 60 s of estimation (14 Hann averages) instead of 120 s.
    s.evaluate.duration_s = 60.0;
    s.validate().unwrap();
    let setup = Setup::new(&s).unwrap();
    let (p, stop) = (AtomicU64::new(0), AtomicBool::new(false));
    evaluate(&setup, None, &EvalOptions { progress: &p, stop: &stop, log: None }).unwrap().curves
}

fn check_against_fixed(name: &str, curves: &[EvalCurve]) {
    for plant in ["nominal", "drifted"] {
        let of = |m: &str| curves.iter().find(|c| c.mode.as_str() == m && c.plant.as_str() == plant).unwrap();
        let hybrid = of("hybrid");
        let h = band_medians(hybrid);
        for (b, (lo, hi)) in BANDS.iter().enumerate() {
            let (best, by) = ["linear", "skyhook", "feedforward"]
                .iter()
                .map(|m| (band_medians(of(m))[b], *m))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap();
            println!("{name} {plant} {lo}-{hi} Hz: hybrid {:.4}, best fixed {best:.4} ({by})", h[b]);
            // At or below: the margins measured are 2-10x (README), so estimator scatter
            // (14 averages: about 25 % per bin, far less on a band's median) cannot flip it.
            assert!(h[b] <= best, "{name} {plant} {lo}-{hi} Hz: hybrid {} above {by} {best}", h[b]);
        }
        assert!(hybrid.max_h1 <= 0.1, "{name} {plant}: max |H1| {} at {} Hz", hybrid.max_h1, hybrid.max_h1_hz);
        assert_eq!(hybrid.faults, 0, "{name} {plant}");
    }
}

#[test]
fn under_a_vc_a_floor_the_hybrid_beats_every_fixed_controller_in_every_band() {
    check_against_fixed("VC-A", &evaluation(Excitation::default()));
}

#[test]
fn under_a_flat_random_floor_the_hybrid_beats_every_fixed_controller_in_every_band() {
    check_against_fixed("flat", &evaluation(Excitation::Random { band_hz: [1.0, 80.0], rms_mps2: 0.01 }));
}

#[test]
fn the_stepped_sine_maximum_is_no_worse_than_the_papers_hybrid() {
    let mut s = Scenario::reference();
    s.sweep.modes = vec![Mode::HybridPaper, Mode::Hybrid];
    s.sweep.oracle = false; // the maxima of two curves: the oracle's runs would only cost
    let setup = Setup::new(&s).unwrap();
    let r = havis_tests::complete_sweep(&setup);
    for plant in ["nominal", "drifted"] {
        let max = |m: &str| {
            let c = r.curve(m, plant).unwrap();
            c.transmissibility.iter().copied().fold(0.0f64, f64::max)
        };
        let (paper, hybrid) = (max("hybrid-paper"), max("hybrid"));
        println!("{plant}: max |T| hybrid {hybrid:.3}, hybrid-paper {paper:.3}");
        // The paper's hybrid gives 0.190 / 0.181 (README); the default must not be worse.
        assert!(hybrid <= paper, "{plant}: {hybrid} > {paper}");
    }
}

/// The closed loop of the default hybrid on a linear 1-DOF plant under a flat random floor,
/// seismic sensors, at the reference rate.
fn hybrid_loop(plant: &havis_core::params::PlantParams) -> (Loop, f64) {
    let mut s = Scenario::reference();
    s.excitation = Excitation::Random { band_hz: [1.0, 80.0], rms_mps2: 0.01 };
    let setup = Setup::new(&s).unwrap();
    let fs = setup.fs_hz;
    let source = build(&s, setup.node_rate_hz(), None).unwrap();
    let driven = DrivenPlant::linear(plant, fs, s.evaluate.substeps, source).unwrap();
    let sensors = setup.evaluation_sensors();
    let rig = SilRig::new(driven, sensors).unwrap();
    let mut c = HybridController::new(
        &setup.controllers.settings.hybrid,
        setup.controllers.coeffs,
        &setup.controllers.fxlms_gains,
        &s.plant.params(),
        &setup.controllers.model,
    )
    .unwrap();
    // The estimator is told the sensors it runs with (as `setup::for_sensors` does).
    c.set_sensors(&sensors);
    (ClosedLoop::new(rig, c), fs)
}

/// Mass velocity rms over `seconds`.
fn velocity_rms(lp: &mut Loop, fs: f64, seconds: f64) -> f64 {
    let n = (seconds * fs) as u64;
    let mut sum = 0.0;
    lp.run(n, |s| sum += s.plant.x1_dot * s.plant.x1_dot);
    (sum / n as f64).sqrt()
}

#[test]
fn after_a_payload_step_the_mass_motion_is_back_within_twice_its_settled_rms_in_under_two_s() {
    let s = Scenario::reference();
    let nominal = s.plant.params();
    let (mut lp, fs) = hybrid_loop(&nominal);
    velocity_rms(&mut lp, fs, 30.0);
    // Settled: 0.5 s windows over 10 s; their largest is the bar (a window-to-window scatter
    // of the broadband motion, not a fixed number).
    let settled = (0..20).map(|_| velocity_rms(&mut lp, fs, 0.5)).fold(0.0f64, f64::max);
    let heavier = havis_core::params::PlantParams { mass_kg: nominal.mass_kg * 1.25, ..nominal };
    lp.rig.plant_mut().change_linear_params(&heavier).unwrap();
    // Windows of 0.25 s after the step; the first one within 2x of settled, and every later
    // one up to 5 s.
    let windows: Vec<f64> = (0..20).map(|_| velocity_rms(&mut lp, fs, 0.25)).collect();
    let back = windows.iter().position(|&v| v <= 2.0 * settled).map(|k| (k + 1) as f64 * 0.25);
    println!("settled {settled:.3e} m/s; after the step {windows:?}; back within 2x after {back:?} s");
    let back = back.expect("never back within 2x");
    assert!(back < 2.0, "back after {back} s");
    assert!(windows[(back / 0.25) as usize..].iter().all(|&v| v <= 2.0 * settled), "{windows:?}");
    assert_eq!(lp.controller.faults(), 0);
}

#[test]
fn on_the_drifted_plant_the_estimated_base_gains_approach_the_drifted_feedforward() {
    // The indirect adaptation estimates Kab, Kvb, Kpb themselves: after 60 s under the flat
    // floor they are compared with the closed form of the drifted plant (stiffness -15 %,
    // damping -30 %, payload +25 %: Kvb -26.8 %, Kpb -15 %, Kab -30 %), and on the nominal
    // plant with the model's own.
    let s = Scenario::reference();
    for variant in [PlantVariant::Nominal, PlantVariant::Drifted] {
        let truth = s.plant.params_for(variant);
        let (mut lp, fs) = hybrid_loop(&truth);
        velocity_rms(&mut lp, fs, 60.0);
        let t = ModelFeedforward::for_plant(&truth).unwrap();
        let want = [t.kab, t.kvb, t.kpb];
        let got = lp.controller.base_gains();
        let rel: Vec<f64> = got.iter().zip(&want).map(|(g, w)| (*g as f64 - w) / w).collect();
        println!("{variant:?}: estimated [Kab, Kvb, Kpb] {got:?}, closed form {want:?}, relative error {rel:?}");
        // Measured (the payload's two terms estimated apart, the command on the DAC's grid):
        // Kpb within 3e-5, Kvb within 1.1e-4, Kab within 2.1e-4 on both plants under this flat
        // floor (with one payload term at the model's L / R: Kvb 6e-3 and Kab 0.12 on the
        // drifted plant; with the command off the grid, Kab 7e-3 on the nominal one). Bounds
        // as set when the uniform loading measured 2e-5 / 5e-4 / 8e-4; the fixed law's error
        // is the drift itself (15-30 %).
        assert!(rel[2].abs() < 1e-4, "{variant:?} Kpb {rel:?}");
        assert!(rel[1].abs() < 2e-3, "{variant:?} Kvb {rel:?}");
        assert!(rel[0].abs() < 4e-3, "{variant:?} Kab {rel:?}");
        assert_eq!(lp.controller.faults(), 0);
    }
}

#[test]
fn on_a_plant_that_is_its_model_the_estimate_stays_at_the_model() {
    // The plant as its own design model (the 1-DOF and the 2-DOF rig), ideal sensors (no
    // noise, 24-bit converters), a flat 1-80 Hz floor and a falling one with a machinery tone
    // near the band's top drawn here: the payload's equation the estimator regresses holds,
    // so its three gains stay at the model's. What can move them is a term the regression
    // gets wrong: on the rig the actuator's reaction puts the held voltage's images into the
    // base acceleration too (`ff_estimator::loop_alias_correction`; with the 1-DOF images'
    // correction the velocity gain came out 0.86 % low on the rig), and to second order in
    // `w T` the images' `-(T^2 / 12) v''` and the bilinear integrators' warping (left out,
    // they put 1.7e-3 on `Kab` here). The falling floor is synthesised at the plant's node
    // rate: a record at the loop's rate is interpolated linearly between its samples, a base
    // motion with the hold's `(w T)^2 / 12` (2e-3 at 48 Hz) that a smooth floor does not have,
    // and on the 1-DOF plant that alone put 1.1e-3 on `Kab`. Bound: 5e-4 (measured: at most
    // 1.3e-4).
    use havis_sim::family::floors::{draw, synthesise, FloorClass};
    use havis_sim::record::RecordView;
    use havis_sim::source::RecordInput;
    let falling = (0..16)
        .map(|i| draw(FloorClass::Tones, i, 16, 0x5eed_0023, [3e-3, 3e-2]))
        .find(|f| f.slope.is_some_and(|x| x < -0.5))
        .expect("the draw gives a falling floor with tones");
    for model in [havis_sim::config::PlantModel::Linear, havis_sim::config::PlantModel::Rig] {
        let mut s = Scenario::reference();
        s.plant.model = model;
        s.excitation = Excitation::Random { band_hz: [1.0, 80.0], rms_mps2: 0.01 };
        s.evaluate.sensors = SensorPreset::Scenario;
        s.sensors.noise_rms_mps2 = 0.0;
        s.sensors.adc_bits = 24;
        s.sensors.adc_full_scale_mps2 = 1.0;
        s.sensors.dac_bits = 24;
        let setup = Setup::new(&s).unwrap();
        let samples = synthesise(&falling, setup.node_rate_hz(), 61.0);
        for (floor, record) in [("flat 1-80 Hz", None), (falling.description.as_str(), Some(&samples))] {
            let input =
                record.map(|r| RecordInput::Samples(RecordView { accel_mps2: r, rate_hz: setup.node_rate_hz() }));
            let source = build(&s, setup.node_rate_hz(), input).unwrap();
            let mut lp =
                setup.driven_loop(Mode::Hybrid, PlantVariant::Nominal, source, setup.evaluation_sensors()).unwrap();
            lp.run(setup.samples(60.0), |_| {});
            let havis_sim::setup::AnyController::Hybrid(h) = &lp.controller else { panic!("not the default hybrid") };
            let d = *h.estimator().deviation();
            println!("{model:?}, ideal sensors, {floor}: deviations [Kab, Kvb, Kpb] {d:?}");
            assert!(d.iter().all(|x| x.abs() < 5e-4), "{model:?}, {floor}: {d:?}");
            assert_eq!(h.faults(), 0);
        }
    }
}

#[test]
fn on_the_drifted_rig_under_falling_floors_the_per_regressor_loading_estimates_the_drifted_gains() {
    // The drifted 2-DOF rig, the reference sensors (their noise and quantisation), floors
    // drawn here: slope floors whose acceleration PSD falls (f^-0.5 .. f^-2, with and without
    // machinery tones), at the family's levels. Such a floor puts its power at the lowest
    // frequencies, where `Kab`'s regressor (the relative acceleration, ~1e-2 of the
    // voltage) is smallest against the others: `[controller.hybrid.estimator] loading =
    // "uniform"` pins it toward the model, the per-regressor loading (the default) does not.
    // Compared with the closed form of the drifted plant after 150 s (five memories).
    // Bounds: per-regressor, 0.05 on each relative deviation, a sixth of Kab's drift
    // (measured: Kab within 0.021 at the quietest floor, 2.6e-3 m/s^2, within 2.8e-3 at the
    // others; Kvb and Kpb within 2.1e-4); uniform, Kab more than 0.1 off on at least one
    // floor (measured: 0.21-0.25 on every one), the pinning the default avoids.
    use havis_core::controller::ff_estimator::Loading;
    use havis_sim::family::floors::{draw, synthesise, FloorClass};
    use havis_sim::record::RecordView;
    use havis_sim::source::RecordInput;
    let mut s = Scenario::reference();
    s.plant.model = havis_sim::config::PlantModel::Rig;
    let nominal = ModelFeedforward::for_plant(&s.plant.params_for(PlantVariant::Nominal)).unwrap();
    let truth = s.plant.params_for(PlantVariant::Drifted);
    let drifted = ModelFeedforward::for_plant(&truth).unwrap();
    let want = [drifted.kab / nominal.kab - 1.0, drifted.kvb / nominal.kvb - 1.0, drifted.kpb / nominal.kpb - 1.0];
    let seed = 0x5eed_0022;
    let floors: Vec<_> = [FloorClass::Slope, FloorClass::Tones]
        .into_iter()
        .flat_map(|class| (0..8).map(move |i| draw(class, i, 8, seed, [1e-3, 0.3])))
        .filter(|f| f.slope.is_some_and(|x| x < -0.5))
        .take(4)
        .collect();
    assert_eq!(floors.len(), 4, "the draw gives four falling floors");
    let mut uniform_worst = 0.0f64;
    for loading in [Loading::PerRegressor, Loading::Uniform] {
        s.controller.hybrid.estimator.loading = loading;
        let setup = Setup::new(&s).unwrap();
        for spec in &floors {
            let samples = synthesise(spec, setup.fs_hz, 151.0);
            let view = RecordView { accel_mps2: &samples, rate_hz: setup.fs_hz };
            let source = build(&s, setup.node_rate_hz(), Some(RecordInput::Samples(view))).unwrap();
            let mut lp = setup.driven_loop_on(Mode::Hybrid, &truth, source, setup.evaluation_sensors()).unwrap();
            lp.run(setup.samples(150.0), |_| {});
            let havis_sim::setup::AnyController::Hybrid(h) = &lp.controller else { panic!("not the default hybrid") };
            let d = *h.estimator().deviation();
            println!("{loading:?}, {}: deviations [Kab, Kvb, Kpb] {d:?}, closed form {want:?}", spec.description);
            assert_eq!(h.faults(), 0);
            if loading == Loading::Uniform {
                uniform_worst = uniform_worst.max((d[0] as f64 - want[0]).abs());
                continue;
            }
            for (j, (g, w)) in d.iter().zip(&want).enumerate() {
                assert!((*g as f64 - w).abs() < 0.05, "{}: gain {j}: {d:?} against {want:?}", spec.description);
            }
        }
    }
    assert!(uniform_worst > 0.1, "the uniform loading's worst Kab error {uniform_worst}");
}
