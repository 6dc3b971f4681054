//! Per-plant results across process boundaries (Dask workers), and the scenario's fingerprint.
//!
//! # Design
//! JSON with every float as its IEEE bits, so results are exact through any process
//! boundary, the oracle's run included; tagged with a format name and a fingerprint of the
//! scenario (FNV-1a 64, [`havis_core::digest::Fnv1a64`], of its TOML without
//! `uncertainty.samples` and the spec), so that results of another scenario are refused
//! and results can be aggregated again against another spec.

use serde::{Deserialize, Serialize};

use super::draw::{Draw, N_PARAMS};
use super::run::{ModeRun, PlantRun, Status};
use crate::config::Scenario;
use crate::Error;

/// Fingerprint of everything a plant's results depend on: the scenario without
/// `uncertainty.samples` and the spec (FNV-1a 64 of its TOML), so that results can be
/// aggregated again against another spec without running them again.
pub fn fingerprint(scenario: &Scenario) -> u64 {
    let mut s = scenario.clone();
    s.uncertainty.samples = 1;
    s.uncertainty.spec_max_t = 1.0;
    s.uncertainty.spec_band_hz = [0.0, 0.0];
    let mut h = havis_core::digest::Fnv1a64::new();
    h.write(toml::to_string(&s).unwrap_or_default().as_bytes());
    h.finish()
}

/// The scenario as TOML text (what a Dask worker receives).
pub fn scenario_toml(scenario: &Scenario) -> Result<String, Error> {
    toml::to_string(scenario).map_err(|e| Error::Encode { what: "the scenario", source: e.into() })
}

#[derive(Serialize, Deserialize)]
struct WireMode {
    status: Status,
    t: Vec<u64>,
    radius: u64,
    faults: u32,
    steps: u64,
    detail: String,
}

impl WireMode {
    fn of(m: &ModeRun) -> Self {
        Self {
            status: m.status.clone(),
            t: m.transmissibility.iter().map(|x| x.to_bits()).collect(),
            radius: m.spectral_radius.to_bits(),
            faults: m.faults,
            steps: m.steps,
            detail: m.detail.clone(),
        }
    }

    fn run(self) -> ModeRun {
        ModeRun {
            status: self.status,
            transmissibility: self.t.into_iter().map(f64::from_bits).collect(),
            spectral_radius: f64::from_bits(self.radius),
            faults: self.faults,
            steps: self.steps,
            detail: self.detail,
        }
    }
}

#[derive(Serialize, Deserialize)]
struct WirePlant {
    index: u64,
    draw: Vec<u64>,
    modes: Vec<WireMode>,
    oracle: Option<WireMode>,
}

#[derive(Serialize, Deserialize)]
struct Wire {
    format: String,
    fingerprint: u64,
    plants: Vec<WirePlant>,
}

const WIRE_FORMAT: &str = "havis-robustness-runs/2";

/// Per-plant results as bytes (JSON, floats as their IEEE bits): exact across processes.
pub fn encode_runs(scenario: &Scenario, runs: &[PlantRun]) -> Vec<u8> {
    let wire = Wire {
        format: WIRE_FORMAT.into(),
        fingerprint: fingerprint(scenario),
        plants: runs
            .iter()
            .map(|r| WirePlant {
                index: r.index,
                draw: r.draw.0.iter().map(|x| x.to_bits()).collect(),
                modes: r.modes.iter().map(WireMode::of).collect(),
                oracle: r.oracle.as_ref().map(WireMode::of),
            })
            .collect(),
    };
    serde_json::to_vec(&wire).unwrap_or_default()
}

/// [`encode_runs`] back; refuses bytes of another format or another scenario.
pub fn decode_runs(scenario: &Scenario, bytes: &[u8]) -> Result<Vec<PlantRun>, Error> {
    let wire: Wire =
        serde_json::from_slice(bytes).map_err(|e| Error::Transport(format!("not robustness results: {e}")))?;
    if wire.format != WIRE_FORMAT {
        return Err(Error::Transport(format!("results in format {:?}, expected {WIRE_FORMAT:?}", wire.format)));
    }
    if wire.fingerprint != fingerprint(scenario) {
        return Err(Error::Transport(
            "results of a different scenario (fingerprint differs): run and aggregate with the same config".into(),
        ));
    }
    wire.plants
        .into_iter()
        .map(|p| {
            let draw: [f64; N_PARAMS] =
                p.draw.iter().map(|b| f64::from_bits(*b)).collect::<Vec<_>>().try_into().map_err(|_| {
                    Error::Transport(format!("plant {}: {} parameters, expected {N_PARAMS}", p.index, p.draw.len()))
                })?;
            Ok(PlantRun {
                index: p.index,
                draw: Draw(draw),
                modes: p.modes.into_iter().map(WireMode::run).collect(),
                oracle: p.oracle.map(WireMode::run),
            })
        })
        .collect()
}
