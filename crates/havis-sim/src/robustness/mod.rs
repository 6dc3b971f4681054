//! Monte Carlo over plant uncertainty: the stepped sine on a population of plants drawn from
//! `[uncertainty]`, against the controllers designed for the nominal plant.
//!
//! # Design
//! - **Drawing** ([`draw`]): parameter `k` of plant `i` comes from its own SplitMix64 seeded
//!   with a SplitMix64 hash of (`uncertainty.seed`, `i`, `k`), so a plant depends only on its
//!   index: the same plants whatever the number of threads, workers or chunks, and plant `i`
//!   can be re-run alone.
//! - **One plant** ([`run_plant`]): for each mode of `[sweep] modes`, first the digital-loop
//!   verdict of the mode's linear law on the drawn plant (the rule of
//!   [`crate::sweep::run_verdict`]); an unstable (or unsolvable) loop is not simulated. A
//!   stable one runs the `[sweep]` experiment (settle, lock-in over whole periods, the
//!   amplitude rule, continuous or independent form) exactly as [`crate::sweep::run_sweep`]
//!   does, at `[uncertainty] freq_hz`, with the drawn accelerometer noise (the noise sequence
//!   keeps the scenario's seed: common random numbers across plants). A controller that
//!   counted a fault, or a non-finite |T|, marks the run faulted. The verdict's gains are
//!   those of the controller that runs: designed on the `[design]` model of the drawn plant.
//! - **The oracle** ([`oracle_runs`]): with `[sweep] oracle` (the default), every plant also
//!   runs `hybrid-fixed` designed on that drawn plant
//!   ([`Setup::with_design`](crate::setup::Setup::with_design) with `DesignModel::Truth`,
//!   then the same run path), carried in [`PlantRun::oracle`]; when the design model already
//!   is the truth and `hybrid-fixed` is among the modes, that mode's run is the oracle and
//!   nothing more runs.
//! - **Many plants** ([`run_plants`]): every (plant, mode) in parallel (rayon, all cores or
//!   a given number of threads), finished plants sent to the calling thread (progress);
//!   cancellation is checked before every run and keeps the plants that finished.
//! - **Aggregation** ([`aggregate`]): a pure function of the per-plant results, sorted by
//!   index, so runs split over threads, chunks or Dask workers give the same bits. Per mode:
//!   the 5/50/95 % bands of |T| at each frequency and the distribution of max |T| over
//!   `spec_band_hz` over the plants whose loop was stable and unfaulted ("counted"), the
//!   fraction of all plants run that meet `max |T| <= spec_max_t` (an excluded plant never
//!   does), the worst counted plant and every excluded one with its full parameters; and
//!   against the oracle ([`OracleRatio`]): per plant where both runs are counted, the max
//!   over the frequencies of |T| / |T_oracle|, its percentiles and worst plant, the nominal
//!   plant's, and the bands of the ratio per frequency.
//!   Percentiles interpolate linearly between order statistics (numpy's default).
//! - **Transport** ([`encode_runs`], [`decode_runs`]): per-plant results as JSON with every
//!   float as its IEEE bits (exact through any process boundary), the oracle's run included,
//!   tagged with a fingerprint of the scenario so that results of a different scenario are
//!   refused.
//!
//! The files, by concern: `draw.rs` (the population), `run.rs` (one plant, many plants, the
//! oracle), `report.rs` (the report's types and [`aggregate`]), `write.rs` (JSON and CSV),
//! `wire.rs` (the transport and the scenario's fingerprint).

mod draw;
mod report;
mod run;
mod wire;
mod write;

pub use crate::sweep::oracle_runs;
pub use draw::{draw, param_seed, Draw, MAX_REDRAWS, N_PARAMS};
pub use report::{
    aggregate, aggregate_until, percentile, Excluded, ModeReport, OracleRatio, OracleReport, ParamSpread, PlantRecord,
    Quantiles, RobustnessReport, WorstPlant, WorstRatio, PERCENTILES,
};
pub use run::{
    oracle_setup, run_mode, run_mode_until, run_plant, run_plants, ModeRun, PlantRun, RunOptions, RunOutcome, Status,
};
pub use wire::{decode_runs, encode_runs, fingerprint, scenario_toml};

#[cfg(test)]
mod tests;
