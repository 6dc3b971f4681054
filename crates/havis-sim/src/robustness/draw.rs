//! Drawing the population: plant `i` of `[uncertainty]` from its index alone.
//!
//! # Design
//! Parameter `k` of plant `i` comes from its own SplitMix64 seeded with a SplitMix64 hash of
//! (`uncertainty.seed`, `i`, `k`), so a plant depends only on its index (the same plants
//! whatever the number of threads, workers or chunks, plant `i` re-run alone) and another
//! parameter's distribution does not move this one's draws. A truncated normal is redrawn
//! up to [`MAX_REDRAWS`] times, then clamped.

use havis_core::params::PlantParams;
use havis_core::rng::SplitMix64;

use crate::config::{nominal_param, set_param, Dist, Scenario, UNCERTAIN_PARAMS};

/// Number of uncertain parameters.
pub const N_PARAMS: usize = UNCERTAIN_PARAMS.len();

/// Redraws of a truncated normal before its value is clamped to the truncation (with
/// truncation >= 1 sd a draw falls outside with probability <= 0.32: 64 misses in a row is
/// below 1e-31).
pub const MAX_REDRAWS: usize = 64;

/// SplitMix64's output for `state` (one step of the generator from that state).
fn mix(state: u64) -> u64 {
    SplitMix64::new(state).next_u64()
}

/// Seed of parameter `k` of plant `index`.
pub fn param_seed(seed: u64, index: u64, k: usize) -> u64 {
    mix(mix(mix(seed) ^ index) ^ k as u64)
}

/// One offset drawn from `d` with `rng`.
fn draw_offset(d: &Dist, rng: &mut SplitMix64) -> f64 {
    match *d {
        Dist::Fixed => 0.0,
        Dist::Uniform { low, high, .. } => {
            if low == high {
                low
            } else {
                low + (high - low) * rng.uniform()
            }
        }
        Dist::Normal { sd, mean, truncate_sd, .. } => {
            let mut z = 0.0;
            for _ in 0..MAX_REDRAWS {
                z = rng.normal();
                if z.abs() <= truncate_sd {
                    return mean + sd * z;
                }
            }
            mean + sd * z.clamp(-truncate_sd, truncate_sd)
        }
    }
}

/// A drawn plant: the values of [`UNCERTAIN_PARAMS`], in that order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Draw(pub [f64; N_PARAMS]);

impl Draw {
    /// The nominal plant's values.
    pub fn nominal(scenario: &Scenario) -> Self {
        let p = scenario.plant.params();
        let noise = scenario.sensors.noise_rms_mps2;
        Draw(UNCERTAIN_PARAMS.map(|n| nominal_param(&p, noise, n)))
    }

    /// The plant parameters and the accelerometer noise of this draw.
    pub fn apply(&self, scenario: &Scenario) -> (PlantParams, f64) {
        let mut p = scenario.plant.params();
        let mut noise = scenario.sensors.noise_rms_mps2;
        for (name, v) in UNCERTAIN_PARAMS.iter().zip(self.0) {
            set_param(&mut p, &mut noise, name, v);
        }
        (p, noise)
    }
}

/// Plant `index` of the scenario's population.
pub fn draw(scenario: &Scenario, index: u64) -> Draw {
    let u = &scenario.uncertainty;
    let nominal = Draw::nominal(scenario);
    let mut out = nominal;
    for (k, (_, d)) in u.dists().into_iter().enumerate() {
        let mut rng = SplitMix64::new(param_seed(u.seed, index, k));
        out.0[k] = d.value(nominal.0[k], draw_offset(d, &mut rng));
    }
    out
}
