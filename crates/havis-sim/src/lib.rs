//! # havis-sim
//!
//! The std side of havis: analysis reports, scenarios, sweeps, transmissibility estimation
//! and MCAP logging, on top of the `no_std` `havis-core`.

pub mod analysis_report;
