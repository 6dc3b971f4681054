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

use havis_core::analysis::lockin::{whole_periods_len, LockIn};
use havis_core::controller::feedforward::ModelFeedforward;
use havis_core::controller::residual::{ResidualHybrid, COMMAND_DELAY_SAMPLES};
use havis_core::controller::{Controller, Mode};
use havis_core::plant::driven::DrivenPlant;
use havis_core::sim::{ClosedLoop, SilRig};
use havis_core::Complex;
use havis_sim::config::{Excitation, PlantVariant, Scenario, SensorPreset};
use havis_sim::evaluate::{evaluate, EvalCurve, EvalOptions};
use havis_sim::mcap_log::LogWriter;
use havis_sim::setup::Setup;
use havis_sim::source::{build, AnySource};
use havis_sim::sweep::{run_sweep, SweepOptions};

type Loop = ClosedLoop<DrivenPlant<AnySource<'static>>, ResidualHybrid>;

/// The four bands of the issue, Hz.
const BANDS: [(f64, f64); 4] = [(1.0, 3.0), (3.0, 10.0), (10.0, 30.0), (30.0, 50.0)];

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn band_medians(c: &EvalCurve) -> [f64; 4] {
    BANDS.map(|(lo, hi)| {
        median(c.freq_hz.iter().zip(&c.h1_abs).filter(|(f, _)| (lo..hi).contains(*f)).map(|(_, h)| *h).collect())
    })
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
    let setup = Setup::new(&s).unwrap();
    let cancel = AtomicBool::new(false);
    let mut progress = |_: usize, _: usize| {};
    let o = run_sweep(
        &setup,
        SweepOptions { cancel: &cancel, progress: &mut progress },
        None::<&mut LogWriter<std::fs::File>>,
    )
    .unwrap();
    assert!(o.completed);
    for plant in ["nominal", "drifted"] {
        let max = |m: &str| {
            let c = o.result.curve(m, plant).unwrap();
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
fn residual_loop(plant: &havis_core::params::PlantParams) -> (Loop, f64) {
    let mut s = Scenario::reference();
    s.excitation = Excitation::Random { band_hz: [1.0, 80.0], rms_mps2: 0.01 };
    let setup = Setup::new(&s).unwrap();
    let fs = setup.fs_hz;
    let source = build(&s, setup.node_rate_hz(), None).unwrap();
    let driven = DrivenPlant::linear(plant, fs, s.evaluate.substeps, source).unwrap();
    let rig = SilRig::new(driven, setup.evaluation_sensors()).unwrap();
    let c = ResidualHybrid::new(&setup.residual, setup.coeffs, &setup.fxlms_gains, &s.plant.params(), &setup.model)
        .unwrap();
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
    let (mut lp, fs) = residual_loop(&nominal);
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

/// The controller's base law `V / a0` at `f_hz` with the mass at rest (no error, so no
/// learning: the law it has learned), by lock-in after the conditioner settles.
fn base_law(mut c: ResidualHybrid, fs: f64, f_hz: f64) -> Complex<f64> {
    let w = 2.0 * std::f64::consts::PI * f_hz;
    // 0.01 m/s^2 (0.11 mm at 1.5 Hz: about 1 V, inside the limit, so the guard never
    // trips), from the top of the stroke (no velocity step for the integrators).
    let a0 = |k: u64| -0.01 * (w * k as f64 / fs).cos();
    let faults = c.faults();
    let settle = (40.0 * fs) as u64;
    for k in 0..settle {
        c.compute(a0(k) as f32, 0.0);
        c.learn();
    }
    let n = whole_periods_len(f_hz, fs, (4.0 * fs) as u64, (40.0 * fs) as u64).unwrap();
    let (mut la, mut lv) = (LockIn::new(f_hz, fs), LockIn::new(f_hz, fs));
    for k in settle..settle + n {
        la.push(a0(k));
        let o = c.compute(a0(k) as f32, 0.0);
        c.learn();
        lv.push((o.v_l + o.v_n) as f64);
    }
    assert_eq!(c.faults(), faults, "the law must be measured as learned, not after a restart");
    lv.amplitude() / la.amplitude()
}

/// The ideal feedforward of plant `p` for a base acceleration, acting 1.5 samples late.
fn ideal(p: &havis_core::params::PlantParams, fs: f64, f_hz: f64) -> Complex<f64> {
    let ff = ModelFeedforward::for_plant(p).unwrap();
    let s = Complex::new(0.0, 2.0 * std::f64::consts::PI * f_hz);
    let th = s.im * COMMAND_DELAY_SAMPLES / fs;
    -(Complex::new(ff.kpb, 0.0) / (s * s) + Complex::new(ff.kvb, 0.0) / s + ff.kab) * Complex::new(th.cos(), th.sin())
}

#[test]
fn on_the_drifted_plant_the_learned_base_law_approaches_the_drifted_feedforward() {
    let s = Scenario::reference();
    let (nominal, drifted) = (s.plant.params(), s.plant.params_for(PlantVariant::Drifted));
    let (mut lp, fs) = residual_loop(&drifted);
    let untrained = lp.controller.clone();
    velocity_rms(&mut lp, fs, 60.0);
    println!("weights {:?}", lp.controller.weights());
    // Up to the resonance, where the spring force (Kpb, Kvb) is the base path and the drift
    // (stiffness -15 %, damping -30 %) is what the fixed law gets wrong. (At 10 Hz the
    // learned law halves the gap to this closed form; the measured H1 there is 0.002, so
    // what is left is what the closed form leaves out, not a learning error.)
    for f in [1.5, 2.5, 4.0] {
        let want = ideal(&drifted, fs, f);
        let rel = |h: Complex<f64>| (h - want).norm() / want.norm();
        let (learned, fixed) = (rel(base_law(lp.controller.clone(), fs, f)), rel(base_law(untrained.clone(), fs, f)));
        let model = rel(ideal(&nominal, fs, f));
        println!("{f} Hz: base law vs the drifted plant's feedforward: learned {learned:.4}, fixed {fixed:.4} (the model's own {model:.4})");
        // The fixed law is the model's (its error is the drift: 18-19 % here); the learning
        // must remove at least two thirds of it at every frequency (measured: 82-93 %).
        assert!(learned < fixed / 3.0, "{f} Hz: learned {learned} vs fixed {fixed}");
    }
}
