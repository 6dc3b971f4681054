//! The time-domain sweep against the closed-form digital loop: every point of the
//! reference sweep for the linear controller within 1 %, uncontrolled within 0.5 %, and
//! continuous and independent sweeps of the linear controller and of the fixed laws
//! (feedforward, hybrid-fixed) agreeing.
//!
//! The sweeps run the reference scenario (16-bit ADC and DAC, f32 controller) with the
//! accelerometer noise off, so that what is compared is the loop's dynamics. The one
//! exception to the relative bound is the tuning frequency itself, where the closed form of
//! the tuned loop is an exact zero (|T| ~ 1e-16): there the bound is absolute, 5e-4, about the
//! level the quantised loop reaches (one ADC step, 6.1e-4 m/s^2, over the 0.5 m/s^2 tone is
//! 1.2e-3). The sweep locks in on the sampled accelerations, so the closed form is the digital
//! loop's for those (`DigitalLoop::acceleration_transmissibility`).

use havis_core::analysis::digital::{DigitalLoop, LoopPlant};
use havis_core::controller::gains::Gains;
use havis_sim::config::{Mode, PlantVariant, Scenario, SweepForm};
use havis_sim::output::SweepResult;
use havis_sim::setup::Setup;

/// Absolute bound at the tuned notch (see the module doc).
const NOTCH_FLOOR: f64 = 5e-4;

fn sweep(s: &Scenario) -> SweepResult {
    let setup = Setup::new(s).unwrap();
    havis_tests::complete_sweep(&setup)
}

fn scenario(modes: Vec<Mode>, form: SweepForm) -> Scenario {
    let mut s = Scenario::reference();
    s.sweep.modes = modes;
    s.sweep.form = form;
    s.sensors.noise_rms_mps2 = 0.0;
    // Curves against the closed form: the oracle's runs would only cost.
    s.sweep.oracle = false;
    s
}

fn within(t: f64, expect: f64, f: f64, tuned_hz: f64, rel: f64) -> bool {
    if (f - tuned_hz).abs() < 1e-9 {
        (t - expect).abs() < NOTCH_FLOOR
    } else {
        (t / expect - 1.0).abs() < rel
    }
}

#[test]
fn linear_and_uncontrolled_sweeps_match_the_digital_loop() {
    let s = scenario(vec![Mode::Uncontrolled, Mode::Linear], SweepForm::Continuous);
    let setup = Setup::new(&s).unwrap();
    let tuned_hz = setup.tuned.as_ref().unwrap().target_hz;
    let r = sweep(&s);
    for variant in [PlantVariant::Nominal, PlantVariant::Drifted] {
        let p = s.plant.params_for(variant);
        for (mode, gains, tol) in
            [(Mode::Uncontrolled, Gains::ZERO, 0.005), (Mode::Linear, setup.controllers.linear_gains, 0.01)]
        {
            let d = DigitalLoop::new(&LoopPlant::OneDof(p), &setup.controllers.coeffs, &gains).unwrap();
            assert!(d.stability().stable);
            let c = r.curve(mode.as_str(), variant.as_str()).unwrap();
            let mut worst = (0.0f64, 0.0);
            for (&f, &t) in r.freq_hz.iter().zip(&c.transmissibility) {
                // The sweep locks in on the sampled accelerations: their closed form.
                let expect = d.acceleration_transmissibility(f);
                // The drifted plant is not tuned: its notch is elsewhere, no exception.
                let notch = if variant == PlantVariant::Nominal && mode == Mode::Linear { tuned_hz } else { f64::NAN };
                assert!(
                    within(t, expect, f, notch, tol),
                    "{} {} at {f} Hz: {t} vs {expect}",
                    mode.as_str(),
                    variant.as_str()
                );
                let rel = (t / expect - 1.0).abs();
                // NaN notch (no tuned zero on this curve): never at it.
                let at_notch = (f - notch).abs() < 1e-9;
                if !at_notch && rel > worst.0 {
                    worst = (rel, f);
                }
            }
            println!("{} {}: worst relative error {:.2e} at {} Hz", mode.as_str(), variant.as_str(), worst.0, worst.1);
        }
    }
}

#[test]
fn continuous_and_independent_linear_sweeps_agree() {
    let a = sweep(&scenario(vec![Mode::Linear], SweepForm::Continuous));
    let b = sweep(&scenario(vec![Mode::Linear], SweepForm::Independent));
    assert_eq!(a.freq_hz, b.freq_hz);
    for (ca, cb) in a.curves.iter().zip(&b.curves) {
        for ((&f, &x), &y) in a.freq_hz.iter().zip(&ca.transmissibility).zip(&cb.transmissibility) {
            // No learning: both settle to the same steady state; they differ by the
            // residual start-up transients (5 s settle against the 3.2 s filter corners).
            let notch = if ca.plant == "nominal" { 10.0 } else { f64::NAN };
            assert!(within(x, y, f, notch, 0.005), "{} at {f} Hz: {x} vs {y}", ca.name());
        }
    }
}

/// The compensated fixed law and the plain feedforward, every point from rest against the
/// continuous sweep: no learning, so both must settle to the same steady state at every
/// frequency. Noise off, 16-bit converters as the reference: the two histories leave the
/// quantised loop's deterministic error at the tone (|T| 3-6e-4 where the fixed law is
/// best, about one ADC step of 6.1e-4 m/s^2 over the 0.5 m/s^2 tone) differently, so the
/// bound is 10 % plus 2e-4 absolute (measured: within 9 % and 3e-4 at 2 Hz, 1.8e-4 at 8 Hz).
/// Locked in on displacements, the slow drift after a start read the fixed law 10-100x
/// too high at 10-50 Hz from rest (0.057 against 6e-4 at 39.5 Hz): this test fails on it.
#[test]
fn fixed_laws_from_rest_and_continuous_agree() {
    let modes = vec![Mode::Feedforward, Mode::HybridFixed];
    let a = sweep(&scenario(modes.clone(), SweepForm::Continuous));
    let b = sweep(&scenario(modes, SweepForm::Independent));
    for (ca, cb) in a.curves.iter().zip(&b.curves) {
        let mut worst = (0.0f64, 0.0);
        for ((&f, &x), &y) in a.freq_hz.iter().zip(&ca.transmissibility).zip(&cb.transmissibility) {
            let bound = 0.1 * x.max(y) + 2e-4;
            assert!((x - y).abs() <= bound, "{} at {f} Hz: continuous {x:.3e}, from rest {y:.3e}", ca.name());
            if (x - y).abs() / bound > worst.0 {
                worst = ((x - y).abs() / bound, f);
            }
        }
        println!("{}: worst difference {:.2} of the bound at {} Hz", ca.name(), worst.0, worst.1);
    }
}
