//! The paper's hybrid (`hybrid-paper`) in closed loop on the reference plant (paper Figs. 11/12):
//! takeover, re-learning after a disturbance, robust start, and a fault injected mid-run.
//!
//! All runs are the reference scenario (2 kHz, noise on, 16-bit converters, hybrid on at
//! 1 s); "the linear controller alone" is the hybrid's own linear law (the mass terms of the
//! gains tuned at 10 Hz) with the network off, i.e. the same controller minus the network.

use havis_core::controller::hybrid_paper::ReferenceHybridPaper;
use havis_core::controller::linear::LinearLoop;
use havis_core::sim::{ClosedLoop, SilRig};
use havis_sim::config::{Mode, PlantVariant, Scenario};
use havis_sim::setup::Setup;
use havis_sim::trace::{simulate, Trace, TraceSpec};

fn reference() -> Setup {
    Setup::new(&Scenario::reference()).unwrap()
}

fn trace(setup: &Setup, mode: Mode, f: f64, secs: f64, steps: Vec<(f64, f64)>) -> Trace {
    let spec = TraceSpec { mode, plant: PlantVariant::Nominal, freq_hz: f, duration_s: secs, freq_steps: steps };
    simulate(setup, &spec, |_| {}).unwrap()
}

/// The hybrid's linear law alone, in the same rig, for `secs` at `f`: RMS mass acceleration
/// over [t0, t1).
fn linear_law_alone(setup: &Setup, f: f64, secs: f64, t0: f64, t1: f64) -> f64 {
    let plant = setup.plant(PlantVariant::Nominal, setup.excitation(f)).unwrap();
    let ctrl = LinearLoop::new(setup.controllers.coeffs, &setup.controllers.hybrid_paper_gains, 20.0).unwrap();
    let mut cl = ClosedLoop::new(SilRig::new(plant, setup.sensors).unwrap(), ctrl);
    let (mut s, mut n) = (0.0, 0);
    cl.run(setup.samples(secs), |x| {
        if x.t_s >= t0 && x.t_s < t1 {
            s += x.plant.x1_ddot * x.plant.x1_ddot;
            n += 1;
        }
    });
    (s / n as f64).sqrt()
}

#[test]
fn network_takes_over_within_half_a_second_and_isolates_better() {
    let setup = reference();
    let t = trace(&setup, Mode::HybridPaper, 10.0, 3.0, vec![]);
    let (vn, vl) = (t.rms("v_n", 1.5, 3.0), t.rms("v_l", 1.5, 3.0));
    println!("1.5-3.0 s: V_N rms {vn:.4} V, V_L rms {vl:.4} V (ratio {:.1})", vn / vl);
    assert!(vn >= 4.0 * vl, "V_N {vn} vs V_L {vl}");
    // Linear only before the switch at 1 s.
    assert_eq!(t.rms("v_n", 0.0, 0.999), 0.0);
    let a_hybrid = t.rms("x1_ddot", 1.5, 3.0);
    let a_linear = linear_law_alone(&setup, 10.0, 3.0, 1.5, 3.0);
    println!("mass acceleration rms 1.5-3.0 s: hybrid {a_hybrid:.5}, linear law alone {a_linear:.5} m/s^2");
    assert!(a_hybrid < a_linear, "{a_hybrid} vs {a_linear}");
    // Figure 12: the total command keeps the shape of the linear-only command (same
    // frequency, similar size): within a factor 2 in RMS.
    let (v_before, v_after) = (t.rms("v", 0.5, 1.0), t.rms("v", 1.5, 3.0));
    assert!(v_after > 0.5 * v_before && v_after < 2.0 * v_before, "{v_before} {v_after}");
}

#[test]
fn a_sudden_change_of_frequency_brings_v_l_back_until_relearned() {
    let setup = reference();
    let t = trace(&setup, Mode::HybridPaper, 10.0, 5.0, vec![(3.0, 6.0)]);
    // The step happens at the first upper turning point after 3 s (within one 10 Hz period).
    let f = t.column("freq_hz").unwrap();
    let time = t.column("t").unwrap();
    let ts = time[f.iter().position(|&x| x == 6.0).unwrap()];
    assert!((3.0..3.1).contains(&ts), "step at {ts}");
    let before = t.rms("v_l", ts - 0.5, ts);
    let just_after = t.rms("v_l", ts, ts + 0.2);
    let one_s_after = t.rms("v_l", ts + 0.8, ts + 1.0);
    println!("V_L rms: before {before:.4}, 0-0.2 s after {just_after:.4}, 0.8-1.0 s after {one_s_after:.4} V");
    assert!(just_after > 3.0 * before, "{just_after} vs {before}");
    // Relearned: the transient is gone within a second. V_L settles at the 6 Hz level, about
    // twice the 10 Hz one (the leak's residual depends on the frequency), within 0.2-0.4 s;
    // one_s_after / just_after measured 0.29-0.33 over seeds 1-12 with either noise generator
    // (Box-Muller, ziggurat); a network that kept its 10 Hz weights would leave V_L near the
    // transient's level (ratio near 1). The bound was 0.3, inside that spread (seed 1 passed
    // with Box-Muller, seeds 5-9, 11 and 12 did not).
    assert!(one_s_after < 0.5 * just_after, "{one_s_after} vs {just_after}");
    // And back near the level before the step: one_s_after / before measured 2.1-2.4 over
    // seeds 1-12 (ziggurat noise; the 6 Hz residual), against 6.8-7.8 just after.
    assert!(one_s_after < 3.0 * before, "{one_s_after} vs {before}");
}

#[test]
fn robust_start_with_a_huge_learning_rate_and_ten_times_the_excitation() {
    let mut s = Scenario::reference();
    s.controller.hybrid_paper.config.learning_rate = 1.0; // the largest allowed (NLMS limit is 2)
    s.sweep.max_amplitude_m *= 10.0;
    s.sweep.max_accel_mps2 *= 10.0;
    let setup = Setup::new(&s).unwrap();
    for f in [2.0, 5.5, 10.0, 40.0] {
        let t = trace(&setup, Mode::HybridPaper, f, 3.0, vec![]);
        for name in ["v", "v_n", "v_l", "x1"] {
            assert!(t.column(name).unwrap().iter().all(|x| x.is_finite()), "{name} at {f} Hz");
        }
        for name in ["v", "v_n"] {
            let m = t.column(name).unwrap().iter().fold(0.0f64, |a, x| a.max(x.abs()));
            assert!(m <= 20.0, "{name} peak {m} V at {f} Hz");
        }
    }
}

#[test]
fn nan_in_a_weight_mid_run_resets_counts_and_learning_resumes() {
    let setup = reference();
    let plant = setup.plant(PlantVariant::Nominal, setup.excitation(10.0)).unwrap();
    let ctrl = ReferenceHybridPaper::new(
        &setup.controllers.settings.hybrid_paper,
        setup.controllers.coeffs,
        &setup.controllers.hybrid_paper_gains,
    )
    .unwrap();
    let mut cl = ClosedLoop::new(SilRig::new(plant, setup.sensors).unwrap(), ctrl);
    cl.run(setup.samples(2.0), |_| {});
    assert_eq!(cl.controller.faults(), 0);
    cl.controller.network_mut().weights_mut().w2[3] = f32::NAN;
    let mut vn_hold = 0.0f64;
    let mut all_finite = true;
    let hold = setup.controllers.settings.hybrid_paper.hold_off_s as f64;
    cl.run(setup.samples(hold), |s| {
        all_finite &= s.control.v.is_finite() && s.control.v_n.is_finite();
        vn_hold = vn_hold.max((s.control.v_n as f64).abs());
    });
    assert_eq!(cl.controller.faults(), 1);
    assert!(all_finite);
    assert_eq!(vn_hold, 0.0, "linear only during the hold-off");
    // After the hold-off the network learns again and takes over.
    let (mut vn, mut vl, mut n) = (0.0, 0.0, 0);
    cl.run(setup.samples(2.0), |s| {
        all_finite &= s.control.v.is_finite();
        if s.t_s > 2.0 + hold + 1.0 {
            vn += (s.control.v_n as f64).powi(2);
            vl += (s.control.v_l as f64).powi(2);
            n += 1;
        }
    });
    assert!(all_finite && n > 0);
    assert!(vn > 4.0 * vl, "after re-learning: V_N^2 {vn} vs V_L^2 {vl}");
    assert_eq!(cl.controller.faults(), 1);
    assert!(cl.controller.network().weights().is_finite());
}

#[test]
fn hybrid_is_deterministic() {
    let setup = reference();
    let a = trace(&setup, Mode::HybridPaper, 7.5, 2.0, vec![]);
    let b = trace(&setup, Mode::HybridPaper, 7.5, 2.0, vec![]);
    assert_eq!(a.column("v").unwrap(), b.column("v").unwrap());
    // And the noise seed matters.
    let mut s = Scenario::reference();
    s.seed = 2;
    let c = trace(&Setup::new(&s).unwrap(), Mode::HybridPaper, 7.5, 2.0, vec![]);
    assert_ne!(a.column("v").unwrap(), c.column("v").unwrap());
}
