//! MCAP logs of simulations and sweeps: per-sample traces and sweep results.
//!
//! # Design
//! - One channel per topic, JSON messages described by a JSON Schema (schema encoding
//!   `jsonschema`, message encoding `json`), so Foxglove and the Python `mcap` reader open
//!   the files without any havis code. zstd-compressed chunks.
//! - Log time (and publish time) = simulation time in ns. A sweep runs its points one after
//!   another on one time axis (the runner offsets each run), so log time only increases.
//! - Topics and their fields are an interface (Python bindings and tests read them by name):
//!
//!   | topic | fields |
//!   |---|---|
//!   | `/plant` | `x0`, `x0_dot`, `x0_ddot`, `x1`, `x1_dot`, `x1_ddot` (f64, SI) |
//!   | `/controller` | `v_l`, `v_n`, `v` (V), `health` (fault count) |
//!   | `/excitation` | `freq_hz`, `amplitude_m` |
//!   | `/sweep` | `mode`, `plant` (strings), `freq_hz`, `transmissibility` (one per point) |
//!
//!   The scenario (TOML text) is the metadata record [`SCENARIO_METADATA`] with key `toml`;
//!   how the run ended is the metadata record [`RUN_METADATA`], written by
//!   [`LogWriter::finish_run`].
//! - Per-sample topics are decimated ([`crate::config::Decimation`]); `/sweep` never is.
//! - Crash tolerance: [`LogWriter::flush`] closes the current chunk (the runner calls it after
//!   each sweep point); [`read_log`] reads every complete message of a file cut short (whole
//!   chunks and the readable part of the chunk being written when the writer died) and says
//!   so ([`LogData::complete`]); [`recover_file`] (`havis mcap recover`) rewrites such a file
//!   as a valid MCAP with summary and footer.

mod reader;
mod recover;
mod scan;
mod writer;

pub use reader::{read_file, read_log, read_log_file, LogData};
pub use recover::{recover_file, recover_to, RecoverError, RecoverReport, RECOVERED_METADATA};
pub use scan::MAX_CHUNK_BYTES;
pub use writer::{sim_time_ns, LogWriter};

use core::fmt;

use serde::{Deserialize, Serialize};

/// Topic of the plant's motion.
pub const TOPIC_PLANT: &str = "/plant";
/// Topic of the controller's outputs.
pub const TOPIC_CONTROLLER: &str = "/controller";
/// Topic of the base excitation.
pub const TOPIC_EXCITATION: &str = "/excitation";
/// Topic of the sweep results, one message per point.
pub const TOPIC_SWEEP: &str = "/sweep";
/// Name of the metadata record holding the scenario; its key is `toml`.
pub const SCENARIO_METADATA: &str = "scenario";
/// Name of the metadata record written when a log is finished: how its run ended, the keys
/// of [`crate::output::RunStatus`] (`complete` = `"true"`/`"false"`, `interrupted_by`,
/// `interrupted_at`). A log without it was not finished by its writer (killed, or recovered).
pub const RUN_METADATA: &str = "run";

/// One sample of the plant's motion (true states, not sensor readings), SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantSample {
    /// Base displacement, m.
    pub x0: f64,
    /// Base velocity, m/s.
    pub x0_dot: f64,
    /// Base acceleration, m/s^2.
    pub x0_ddot: f64,
    /// Mass displacement, m.
    pub x1: f64,
    /// Mass velocity, m/s.
    pub x1_dot: f64,
    /// Mass acceleration, m/s^2.
    pub x1_ddot: f64,
}

/// One sample of the controller's outputs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerSample {
    /// Linear controller output V_L, V.
    pub v_l: f64,
    /// Neural network output V_N, V.
    pub v_n: f64,
    /// Applied command V = V_L + V_N after saturation, V.
    pub v: f64,
    /// Faults counted so far (network resets, non-finite values).
    pub health: u32,
}

/// The base motion in force at a sample: its kind, and for the sine its frequency and
/// amplitude (0 for any other kind; the base acceleration itself is on `/plant`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ExcitationSample {
    /// Kind of base motion: `sine`, `multisine`, `random`, `vc`, `record`.
    pub kind: &'static str,
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Displacement amplitude, m.
    pub amplitude_m: f64,
}

/// One point of a sweep.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    /// Controller mode (`uncontrolled`, `linear`, `hybrid`).
    pub mode: String,
    /// Plant variant (`nominal`, `drifted`).
    pub plant: String,
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Estimated |X1/X0|.
    pub transmissibility: f64,
}

fn number(description: &str) -> serde_json::Value {
    serde_json::json!({ "type": "number", "description": description })
}

fn object_schema(title: &str, fields: &[(&str, serde_json::Value)]) -> String {
    let props: serde_json::Map<String, serde_json::Value> =
        fields.iter().map(|(k, v)| ((*k).to_owned(), v.clone())).collect();
    let required: Vec<&str> = fields.iter().map(|(k, _)| *k).collect();
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": required,
    })
    .to_string()
}

/// `(topic, schema name, JSON Schema text)` of every topic, in channel order.
pub fn topic_schemas() -> [(&'static str, &'static str, String); 4] {
    [
        (
            TOPIC_PLANT,
            "havis.Plant",
            object_schema(
                "havis.Plant",
                &[
                    ("x0", number("base displacement, m")),
                    ("x0_dot", number("base velocity, m/s")),
                    ("x0_ddot", number("base acceleration, m/s^2")),
                    ("x1", number("mass displacement, m")),
                    ("x1_dot", number("mass velocity, m/s")),
                    ("x1_ddot", number("mass acceleration, m/s^2")),
                ],
            ),
        ),
        (
            TOPIC_CONTROLLER,
            "havis.Controller",
            object_schema(
                "havis.Controller",
                &[
                    ("v_l", number("linear controller output V_L, V")),
                    ("v_n", number("neural network output V_N, V")),
                    ("v", number("applied command V, V")),
                    ("health", serde_json::json!({ "type": "integer", "minimum": 0, "description": "fault count" })),
                ],
            ),
        ),
        (
            TOPIC_EXCITATION,
            "havis.Excitation",
            object_schema(
                "havis.Excitation",
                &[
                    (
                        "kind",
                        serde_json::json!({
                            "type": "string",
                            "enum": ["sine", "multisine", "random", "vc", "record"],
                            "description": "kind of base motion",
                        }),
                    ),
                    ("freq_hz", number("sine frequency, Hz (0 for other kinds)")),
                    ("amplitude_m", number("sine displacement amplitude, m (0 for other kinds)")),
                ],
            ),
        ),
        (
            TOPIC_SWEEP,
            "havis.SweepPoint",
            object_schema(
                "havis.SweepPoint",
                &[
                    (
                        "mode",
                        serde_json::json!({ "type": "string", "enum": havis_core::controller::Mode::ALL.map(|m| m.as_str()) }),
                    ),
                    ("plant", serde_json::json!({ "type": "string", "enum": ["nominal", "drifted"] })),
                    ("freq_hz", number("frequency, Hz")),
                    ("transmissibility", number("|X1/X0| by lock-in")),
                ],
            ),
        ),
    ]
}

/// Why writing or reading a log failed.
#[derive(Debug)]
pub enum LogError {
    /// The file could not be opened, written or read.
    Io(std::io::Error),
    /// The `mcap` crate refused a record (or the file is not MCAP).
    Mcap(mcap::McapError),
    /// A message could not be encoded or decoded as JSON.
    Json(serde_json::Error),
    /// A message arrived on a channel never declared.
    UnknownChannel(u16),
    /// A write after an earlier one failed: that first failure's text (the `mcap` writer's
    /// own error for such a write names no cause).
    AfterFailure(String),
}

impl fmt::Display for LogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io(e) => write!(f, "MCAP log I/O: {e}"),
            // The crate's I/O variant's text leaves out the OS error ("I/O error from
            // writing, ..."): show the OS's (`No space left on device (os error 28)`).
            Self::Mcap(mcap::McapError::Io(e)) => write!(f, "MCAP log I/O: {e}"),
            Self::Mcap(e) => write!(f, "MCAP: {e}"),
            Self::Json(e) => write!(f, "MCAP message JSON: {e}"),
            Self::UnknownChannel(c) => write!(f, "MCAP message on undeclared channel {c}"),
            Self::AfterFailure(first) => f.write_str(first),
        }
    }
}

impl std::error::Error for LogError {}

impl From<std::io::Error> for LogError {
    fn from(e: std::io::Error) -> Self {
        Self::Io(e)
    }
}

impl From<mcap::McapError> for LogError {
    fn from(e: mcap::McapError) -> Self {
        Self::Mcap(e)
    }
}

impl From<serde_json::Error> for LogError {
    fn from(e: serde_json::Error) -> Self {
        Self::Json(e)
    }
}

#[cfg(test)]
mod tests;
