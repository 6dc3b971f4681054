//! # havis-sim
//!
//! The std side of havis, on top of the `no_std` `havis-core`: analysis reports, scenarios,
//! transmissibility estimation, MCAP logging, plots and result files for the reference
//! experiment of the paper's section 6 (Ahn et al., J. Sound Vib. 192(4), 1996, section 6).
//!
//! # Design
//! - [`analysis_report`]: the closed-form report shared by `havis analyze` and the bindings.
//! - [`config`]: a scenario is TOML, read and validated completely before any work starts.
//! - [`error`]: the crate's one error enum, [`Error`], with the file, key path and line.
//! - [`estimate`]: Welch spectra (H1, coherence), 1/3-octave bands and vibration criteria.
//! - [`lockin`]: |X1/X0| by a single-bin DFT over an integer number of periods.
//! - [`mcap_log`]: per-sample traces and sweep results as JSON messages in MCAP.
//! - [`plot`]: PNG figures like the paper's Figures 10-12, with an embedded font.
//! - [`output`]: CSV/JSON result files and the early `--out DIR` check.
//! - [`tuning`]: linear gains tuned at a target frequency through the digital loop.
//! - [`setup`]: a scenario resolved once into plants, controllers and gains.
//! - [`sweep`]: the stepped-sine sweep, continuous or independent, in parallel.
//! - [`trace`]: one closed-loop time trace, column-wise.
//! - [`record`]: recorded base acceleration from CSV/WAV files, checked before any work.
//! - [`evaluate`]: every mode on every plant under broadband base motion, H1 and 1/3 octaves.
//! - [`family`]: every mode on a drawn family of floors and plants, against the oracle.
//! - [`identify`]: from a record to a model: FRFs, fitted parameters with intervals, `[plant]`.
//! - [`robustness`]: Monte Carlo of the stepped sine over a drawn plant population.
#![forbid(unsafe_code)]

pub mod analysis_report;
pub mod config;
pub mod error;
pub mod estimate;
pub mod evaluate;
pub mod family;
pub mod identify;
pub mod input;
pub mod lockin;
pub mod mcap_log;
pub mod output;
pub mod plot;
pub mod record;
pub mod robustness;
pub mod setup;
pub mod source;
pub mod sweep;
pub mod trace;
pub mod tuning;

pub use error::Error;
