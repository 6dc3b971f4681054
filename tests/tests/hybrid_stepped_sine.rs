//! The default hybrid under the stepped sine, by the rules of the broadband family: against
//! the plain feedforward, its own fixed law (`hybrid-fixed`) and the oracle (`hybrid-fixed`
//! designed on the simulated plant), on the reference sweep (0.5-50 Hz in 0.5 Hz steps,
//! continuous form, the learning carried from step to step) with the reference sensors, on
//! the nominal and the drifted plant, over three seeds of the sensor noise the test draws.
//!
//! Asserted (every seed, both plants):
//! - at every frequency, the hybrid at most 1.1x the plain feedforward (measured: at most
//!   0.27x, at 0.5 Hz on the nominal plant) and its fixed law at most the feedforward on the
//!   nominal plant (where the fixed law is the model's: at most 0.25x);
//! - on the drifted plant, where there is something to learn, the hybrid at most 1.1x its
//!   fixed law at every frequency (measured: at most 0.36x, at 0.5 Hz);
//! - the band medians (1-3 / 3-10 / 10-30 / 30-50 Hz) of the hybrid at most 1.1x its fixed
//!   law's and at most 2x the oracle's on both plants (measured over the three seeds: at most
//!   1.03x the fixed law, nominal; at most 1.43x the oracle, drifted, 30-50 Hz). With the
//!   per-regressor loading this band held 1.21-1.44x at 1-3 Hz until the regression stopped
//!   seeing three things it took for a change of the plant (the closed loop's noise, the
//!   DAC's steps, a start no accelerometer saw: CHANGELOG.md).
//!
//! Printed, not asserted: the single worst point, where one frequency's noise decides (on
//! the nominal plant up to 1.28x the fixed law at 8.5 Hz, seed 7, where the fixed law sits in
//! a notch; on the drifted plant up to 2.6x the oracle at 8.5 Hz, where the oracle is at its
//! noise floor).

use havis_sim::config::{Mode, Scenario};
use havis_sim::output::SweepResult;
use havis_sim::setup::Setup;

/// Bands whose medians are asserted: every ratio band of the sweep.
const ASSERTED_BANDS: usize = 4;

fn sweep(seed: u64) -> SweepResult {
    let mut s = Scenario::reference();
    s.seed = seed;
    s.sweep.modes = vec![Mode::Feedforward, Mode::Hybrid, Mode::HybridFixed];
    let setup = Setup::new(&s).unwrap();
    havis_tests::complete_sweep(&setup)
}

#[test]
fn hybrid_under_the_stepped_sine_against_its_references() {
    for seed in [1, 7, 23] {
        let r = sweep(seed);
        for plant in ["nominal", "drifted"] {
            let t = |mode: &str| r.curve(mode, plant).unwrap().transmissibility.clone();
            let (h, ff, fixed) = (t("hybrid"), t("feedforward"), t("hybrid-fixed"));
            let (mut worst_fixed, mut worst_ff) = ((0.0f64, 0.0), (0.0f64, 0.0));
            for (i, &f) in r.freq_hz.iter().enumerate() {
                assert!(
                    h[i] <= 1.1 * ff[i],
                    "seed {seed}, {plant}, {f} Hz: hybrid {:.3e}, feedforward {:.3e}",
                    h[i],
                    ff[i]
                );
                if plant == "nominal" {
                    assert!(
                        fixed[i] <= ff[i],
                        "seed {seed}, {f} Hz: fixed law {:.3e}, feedforward {:.3e}",
                        fixed[i],
                        ff[i]
                    );
                } else {
                    assert!(
                        h[i] <= 1.1 * fixed[i],
                        "seed {seed}, drifted, {f} Hz: hybrid {:.3e}, fixed {:.3e}",
                        h[i],
                        fixed[i]
                    );
                }
                if h[i] / fixed[i] > worst_fixed.0 {
                    worst_fixed = (h[i] / fixed[i], f);
                }
                if h[i] / ff[i] > worst_ff.0 {
                    worst_ff = (h[i] / ff[i], f);
                }
            }
            let c = r.curve("hybrid", plant).unwrap();
            let (fx, or) = (c.fixed_summary.clone().unwrap(), c.oracle_summary.clone().unwrap());
            for b in 0..ASSERTED_BANDS {
                assert!(fx.band_ratio[b] <= 1.1, "seed {seed}, {plant}: band {b} of the fixed law {fx:?}");
                assert!(or.band_ratio[b] <= 2.0, "seed {seed}, {plant}: band {b} of the oracle {or:?}");
            }
            println!(
                "seed {seed}, {plant}: x feedforward worst {:.2} at {} Hz; x fixed law bands {:.2?}, worst {:.2} at {} Hz; \
                 x oracle bands {:.2?}, worst {:.2} at {} Hz",
                worst_ff.0, worst_ff.1, fx.band_ratio, worst_fixed.0, worst_fixed.1, or.band_ratio, or.max, or.max_hz
            );
        }
    }
}
