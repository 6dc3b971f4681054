//! Writing a log: one channel per topic, zstd chunks, decimated per-sample topics.
//!
//! # Design
//! Channels and schemas are declared once at creation and messages go through
//! `write_to_known_channel` (no per-message lookups). The scenario is written as a metadata
//! record right after the header, so even a log cut short in its first chunk says what ran.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions, Writer};
use serde::Serialize;

use super::{
    topic_schemas, ControllerSample, ExcitationSample, LogError, PlantSample, SweepPoint, RUN_METADATA,
    SCENARIO_METADATA,
};
use crate::config::Decimation;
use crate::output::RunStatus;

/// Target uncompressed chunk size, bytes. 1 MiB holds ~5 000 JSON samples of all three
/// per-sample topics; a crash loses at most that much (and [`LogWriter::flush`] less).
pub const CHUNK_SIZE_BYTES: u64 = 1 << 20;

/// zstd level. Measured on a synthetic 7 s run (noisy float JSON, decimation 20): level 1
/// 102 kB, 3 104 kB, 9 99 kB, 15 94 kB, at 1x, 1.2x, 1.4x, 3x the time. Float digits are
/// near-incompressible, so zstd's own default (3) it is.
pub const COMPRESSION_LEVEL: u32 = 3;

/// Simulation time in s to MCAP log time in ns (rounded; negative and NaN give 0).
pub fn sim_time_ns(t_s: f64) -> u64 {
    let ns = (t_s * 1e9).round();
    if ns.is_finite() && ns > 0.0 {
        ns as u64
    } else {
        0
    }
}

/// An open log. Call [`LogWriter::finish_run`] (or [`LogWriter::finish`]) to write the
/// summary; a dropped writer is finished by the `mcap` crate, without a `run` record; a
/// killed process leaves a file that [`super::read_log`] reads up to its last complete
/// message and [`super::recover_file`] repairs.
pub struct LogWriter<W: Write + Seek> {
    mcap: Writer<W>,
    channels: [u16; 4],
    sequence: u32,
    decimation: Decimation,
    /// The first error's text: the `mcap` writer refuses every write after a failed one with
    /// "attempted another write after a write method failed", which hid the cause (a full
    /// disk: `No space left on device`) behind whichever later call reported; every call after
    /// the first failure returns the first's text instead ([`LogError::AfterFailure`]).
    failed: Option<String>,
}

impl LogWriter<BufWriter<File>> {
    /// Create (truncate) `path` and start a log of `scenario_toml`.
    pub fn create(path: &Path, scenario_toml: &str, decimation: Decimation) -> Result<Self, LogError> {
        Self::new(BufWriter::new(File::create(path)?), scenario_toml, decimation)
    }
}

impl<W: Write + Seek> LogWriter<W> {
    /// Start a log on `w`: header, scenario metadata, schemas and channels.
    pub fn new(w: W, scenario_toml: &str, decimation: Decimation) -> Result<Self, LogError> {
        Self::with_level(w, scenario_toml, decimation, COMPRESSION_LEVEL)
    }

    /// As [`LogWriter::new`] with a given zstd level (1..=22; 0 is zstd's default, 3).
    pub fn with_level(w: W, scenario_toml: &str, decimation: Decimation, level: u32) -> Result<Self, LogError> {
        let opts = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE_BYTES))
            .compression_level(level)
            // Compress on the calling thread: sweeps already use every core.
            .compression_threads(0)
            .profile("")
            .library(concat!("havis-sim/", env!("CARGO_PKG_VERSION")));
        let mut mcap = opts.create(w)?;
        let mut meta = BTreeMap::new();
        meta.insert("toml".to_owned(), scenario_toml.to_owned());
        mcap.write_metadata(&Metadata { name: SCENARIO_METADATA.to_owned(), metadata: meta })?;
        let mut channels = [0u16; 4];
        for (slot, (topic, name, schema)) in channels.iter_mut().zip(topic_schemas()) {
            let schema_id = mcap.add_schema(name, "jsonschema", schema.as_bytes())?;
            *slot = mcap.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        }
        Ok(Self { mcap, channels, sequence: 0, decimation, failed: None })
    }

    /// `r`, or the first failure's error once one happened (see `failed`).
    fn guard<T>(&mut self, r: Result<T, LogError>) -> Result<T, LogError> {
        first_failure(&mut self.failed, r)
    }

    /// The decimation applied by [`LogWriter::sample`].
    pub fn decimation(&self) -> Decimation {
        self.decimation
    }

    /// Add a topic beyond the four standard ones, with its JSON Schema (same encodings);
    /// returns the channel to give [`LogWriter::write_json`].
    pub fn add_json_channel(&mut self, topic: &str, schema_name: &str, schema: &str) -> Result<u16, LogError> {
        let r = (|| {
            let schema_id = self.mcap.add_schema(schema_name, "jsonschema", schema.as_bytes())?;
            Ok(self.mcap.add_channel(schema_id, topic, "json", &BTreeMap::new())?)
        })();
        self.guard(r)
    }

    /// Write one message on a channel from [`LogWriter::add_json_channel`].
    pub fn write_json<T: Serialize>(&mut self, channel: u16, t_ns: u64, msg: &T) -> Result<(), LogError> {
        self.write_channel(channel, t_ns, msg)
    }

    fn write<T: Serialize>(&mut self, slot: usize, t_ns: u64, msg: &T) -> Result<(), LogError> {
        self.write_channel(self.channels[slot], t_ns, msg)
    }

    fn write_channel<T: Serialize>(&mut self, channel_id: u16, t_ns: u64, msg: &T) -> Result<(), LogError> {
        let data = serde_json::to_vec(msg)?;
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader { channel_id, sequence: self.sequence, log_time: t_ns, publish_time: t_ns };
        let r = self.mcap.write_to_known_channel(&header, &data).map_err(LogError::from);
        self.guard(r)
    }

    /// Write one `/plant` message (no decimation).
    pub fn write_plant(&mut self, t_ns: u64, m: &PlantSample) -> Result<(), LogError> {
        self.write(0, t_ns, m)
    }

    /// Write one `/controller` message (no decimation).
    pub fn write_controller(&mut self, t_ns: u64, m: &ControllerSample) -> Result<(), LogError> {
        self.write(1, t_ns, m)
    }

    /// Write one `/excitation` message (no decimation).
    pub fn write_excitation(&mut self, t_ns: u64, m: &ExcitationSample) -> Result<(), LogError> {
        self.write(2, t_ns, m)
    }

    /// Write one `/sweep` result.
    pub fn write_sweep_point(&mut self, t_ns: u64, m: &SweepPoint) -> Result<(), LogError> {
        self.write(3, t_ns, m)
    }

    /// Log sample number `index` (counted from 0 within a run) on the three per-sample
    /// topics if the decimation keeps it; returns whether it was written.
    pub fn sample(
        &mut self,
        index: u64,
        t_ns: u64,
        plant: &PlantSample,
        controller: &ControllerSample,
        excitation: &ExcitationSample,
    ) -> Result<bool, LogError> {
        if !self.decimation.keeps(index) {
            return Ok(false);
        }
        self.write_plant(t_ns, plant)?;
        self.write_controller(t_ns, controller)?;
        self.write_excitation(t_ns, excitation)?;
        Ok(true)
    }

    /// Close the current chunk and flush: everything written so far survives a crash.
    pub fn flush(&mut self) -> Result<(), LogError> {
        let r = self.mcap.flush().map_err(LogError::from);
        self.guard(r)
    }

    /// Write a metadata record `name` (keys and values as text).
    pub fn write_metadata(&mut self, name: &str, metadata: BTreeMap<String, String>) -> Result<(), LogError> {
        let r = self.mcap.write_metadata(&Metadata { name: name.to_owned(), metadata }).map_err(LogError::from);
        self.guard(r)
    }

    /// Write how the run ended (the metadata record [`RUN_METADATA`]), then the summary and
    /// footer; returns the underlying writer.
    pub fn finish_run(mut self, status: &RunStatus) -> Result<W, LogError> {
        self.write_metadata(RUN_METADATA, status.to_map())?;
        self.finish()
    }

    /// Write the summary and footer; returns the underlying writer.
    pub fn finish(mut self) -> Result<W, LogError> {
        let r = self.mcap.finish().map_err(LogError::from);
        self.guard(r)?;
        let mut w = self.mcap.into_inner();
        first_failure(&mut self.failed, w.flush().map_err(LogError::from))?;
        Ok(w)
    }
}

/// `r`, or, once `failed` holds a first failure's text, that text; the first error is kept.
fn first_failure<T>(failed: &mut Option<String>, r: Result<T, LogError>) -> Result<T, LogError> {
    match (r, &failed) {
        (Ok(v), _) => Ok(v),
        (Err(_), Some(first)) => Err(LogError::AfterFailure(first.clone())),
        (Err(e), None) => {
            *failed = Some(e.to_string());
            Err(e)
        }
    }
}
