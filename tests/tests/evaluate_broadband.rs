//! The broadband evaluation against independent computations: the uncontrolled plant's H1
//! under random base motion against the closed-form |T| of eq. (24), and a multi-sine's H1 at
//! its tones against the stepped-sine lock-in of the same plant.

use std::sync::atomic::{AtomicBool, AtomicU64};

use havis_core::analysis::abs;
use havis_core::analysis::continuous::ContinuousLoop;
use havis_core::analysis::lockin::{whole_periods_len, LockIn};
use havis_core::controller::gains::Gains;
use havis_core::controller::Mode;
use havis_sim::config::{Excitation, PlantVariant, Scenario, SensorPreset, Tone};
use havis_sim::evaluate::{evaluate, EvalOptions};
use havis_sim::setup::Setup;

fn scenario(excitation: Excitation, duration_s: f64) -> Scenario {
    let mut s = Scenario::reference();
    s.excitation = excitation;
    s.evaluate.modes = vec![Mode::Uncontrolled];
    s.evaluate.plants = vec![PlantVariant::Nominal];
    s.evaluate.settle_s = 5.0;
    s.evaluate.duration_s = duration_s;
    s.evaluate.sensors = SensorPreset::Seismic;
    s.validate().unwrap();
    s
}

#[test]
fn uncontrolled_h1_under_random_motion_matches_the_closed_form_within_half_a_db() {
    let s = scenario(Excitation::Random { band_hz: [0.5, 90.0], rms_mps2: 0.05 }, 100.0);
    let setup = Setup::new(&s).unwrap();
    let (p, stop) = (AtomicU64::new(0), AtomicBool::new(false));
    let ev = evaluate(&setup, None, &EvalOptions { progress: &p, stop: &stop, log: None }).unwrap();
    let c = &ev.curves[0];
    let closed = ContinuousLoop::new(&s.plant.params(), &Gains::ZERO).unwrap();
    let (mut worst_db, mut checked) = (0.0f64, 0);
    for (k, &f) in c.freq_hz.iter().enumerate() {
        if !(1.0..=50.0).contains(&f) || c.coherence[k] <= 0.99 {
            continue;
        }
        let db = 20.0 * (c.h1_abs[k] / closed.transmissibility(f)).log10();
        worst_db = worst_db.max(db.abs());
        checked += 1;
    }
    println!("H1 vs eq. (24): worst {worst_db:.3} dB over {checked} bins with coherence > 0.99");
    // The bound. Bias sources: the first-order hold (< 1e-4), Hann leakage at the
    // 5.5 Hz resonance (0.12 Hz bins against a 1.4 Hz half-power width), estimator scatter.
    assert!(worst_db < 0.5, "worst {worst_db} dB");
    // Most of the band must be checked, not skipped for low coherence.
    assert!(checked > 300, "{checked} bins");
}

#[test]
fn multisine_h1_at_its_tones_matches_the_stepped_sine_lockin() {
    let freqs = [2.0, 5.5, 12.0, 31.0];
    let tones: Vec<Tone> = freqs.iter().map(|&f| Tone { freq_hz: f, amplitude_mps2: 0.2, phase_rad: f }).collect();
    let s = scenario(Excitation::Multisine { tones }, 60.0);
    let setup = Setup::new(&s).unwrap();
    let (p, stop) = (AtomicU64::new(0), AtomicBool::new(false));
    let ev = evaluate(&setup, None, &EvalOptions { progress: &p, stop: &stop, log: None }).unwrap();
    let c = &ev.curves[0];
    for f in freqs {
        let k = c.freq_hz.iter().enumerate().min_by(|a, b| (a.1 - f).abs().total_cmp(&(b.1 - f).abs())).unwrap().0;
        // The stepped sine at f through the same setup: settle 5 s, lock-in over >= 2 s of
        // whole periods on the two accelerations.
        let fs = setup.fs_hz;
        let mut cl = setup.closed_loop(Mode::Uncontrolled, PlantVariant::Nominal, setup.excitation(f)).unwrap();
        cl.run((5.0 * fs) as u64, |_| {});
        let n = whole_periods_len(f, fs, (2.0 * fs) as u64, (20.0 * fs) as u64).unwrap();
        let (mut l0, mut l1) = (LockIn::new(f, fs), LockIn::new(f, fs));
        cl.run(n, |s| {
            l0.push(s.plant.x0_ddot);
            l1.push(s.plant.x1_ddot);
        });
        let lock = abs(l1.amplitude()) / abs(l0.amplitude());
        let r = c.h1_abs[k] / lock - 1.0;
        println!("{f} Hz: H1 {:.5} vs lock-in {lock:.5} ({:+.3} %)", c.h1_abs[k], r * 100.0);
        // H1 = S_x0x1 / S_x0x0 is a ratio: off a bin centre both spectra leak alike, so the
        // tone's own |T| is read; what is left is the seismic sensors' noise and the other
        // tones' leakage into the bin (Hann sidelobes < -31 dB, 4 bins or more away): 1 %.
        assert!(r.abs() < 0.01, "{f} Hz: {r}");
    }
}

#[test]
fn a_record_below_the_adcs_resolution_is_reported_not_measured() {
    // The evaluation measures with the scenario's sensors; under a full scale too coarse for
    // the motion the payload's record is a constant code, which gave |H1| = 0 and the best VC
    // class. Full scales drawn here (log-uniform, 300..1e4 m/s^2 at 16 bits) under a VC floor
    // (a few mm/s^2): the payload of a good isolator stays within a few codes, the
    // uncontrolled payload (its resonance amplifying the floor) does not at the finest.
    // Asserted: a curve is unresolved exactly when a record spans fewer than MIN_CODE_SPAN
    // codes (the two computed independently: the message's span against the threshold),
    // its |H1| and that sensor's figures are NaN / None, and at least one curve of the draws
    // is unresolved.
    let mut rng = havis_core::rng::SplitMix64::new(25);
    let mut unresolved = 0;
    for _ in 0..3 {
        let full_scale = 300.0 * (1.0e4f64 / 300.0).powf(rng.uniform());
        let mut s = scenario(Excitation::Vc { class: "VC-A".into() }, 15.0);
        s.evaluate.modes = vec![Mode::Uncontrolled, Mode::Feedforward];
        s.evaluate.sensors = SensorPreset::Scenario;
        s.sensors.adc_full_scale_mps2 = full_scale;
        let setup = Setup::new(&s).unwrap();
        let (p, stop) = (AtomicU64::new(0), AtomicBool::new(false));
        let ev = evaluate(&setup, None, &EvalOptions { progress: &p, stop: &stop, log: None }).unwrap();
        for c in &ev.curves {
            let Some(why) = &c.unresolved else {
                assert!(c.max_h1.is_finite() && c.payload_class.is_some(), "{full_scale}: {:?}", c.mode);
                continue;
            };
            unresolved += 1;
            println!("full scale {full_scale:.0} m/s^2, {}: {why}", c.mode);
            let span: i64 = why.split(" spans ").nth(1).and_then(|t| t.split(' ').next()).unwrap().parse().unwrap();
            assert!(span < havis_sim::evaluate::MIN_CODE_SPAN as i64, "{why}");
            assert!(why.contains("sensors.adc_full_scale_mps2"), "{why}");
            let (class, rms) = if why.starts_with("the base") {
                (c.floor_class, c.floor_rms_velocity_mps)
            } else {
                (c.payload_class, c.payload_rms_velocity_mps)
            };
            assert!(c.max_h1.is_nan() && class.is_none() && rms.is_nan(), "{c:?}");
            assert!(c.band_median_h1.iter().all(|x| x.is_nan()), "{c:?}");
        }
    }
    assert!(unresolved > 0, "no draw below the resolution");
}
