//! The monitor process: both streams to one MCAP file.
//!
//! # Design
//! Subscribes to the sensor and command services with the largest buffer (a whole lockstep
//! digest run fits, so nothing is lost there; in realtime a slow disk costs counted gaps,
//! never a stall of the loop). Writes the sweep topics `/plant`, `/excitation` (from sensor
//! samples) and `/controller` (from commands) with the schemas and message types of
//! `havis_sim::mcap_log`, plus `/live` (`seq`, `latency_ns`, `latency_seq`, `missed`,
//! `controller_lost`, `gaps`) per sensor sample. `havis_sim::mcap_log::LogWriter` has a fixed
//! channel set, so this module drives the `mcap` writer itself with the same options (zstd
//! chunks, JSON Schema + JSON, log time = simulation time); `havis_sim::mcap_log::read_log`
//! reads the file. Stops at the plant's end marker, on SIGINT/SIGTERM, or at `max_wall`.

use core::time::Duration;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::Instant;

use havis_sim::mcap_log::{topic_schemas, ControllerSample, ExcitationSample, PlantSample};
use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use serde::Serialize;

use crate::transport::{self, GapCounter, IpcError};
use crate::{FLAG_CONTROLLER_LOST, FLAG_END};

/// Topic of the live loop's transport figures.
pub const TOPIC_LIVE: &str = "/live";

/// One `/live` message.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct LiveSample {
    /// Sensor sample number.
    pub seq: u64,
    /// Round trip of command `latency_seq`, ns (as measured by the plant).
    pub latency_ns: u64,
    /// The command that latency belongs to (usually `seq - 1`).
    pub latency_seq: u64,
    /// Deadline misses so far.
    pub missed: u32,
    /// 1 while the plant applies 0 V for a lost controller.
    pub controller_lost: u32,
    /// Sensor samples the monitor missed so far.
    pub gaps: u64,
}

fn live_schema() -> String {
    let n = |d: &str| serde_json::json!({ "type": "integer", "minimum": 0, "description": d });
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "havis.Live",
        "type": "object",
        "properties": {
            "seq": n("sensor sample number"),
            "latency_ns": n("round trip of command latency_seq, ns"),
            "latency_seq": n("command the latency belongs to"),
            "missed": n("deadline misses so far"),
            "controller_lost": n("1 while the plant applies 0 V for a lost controller"),
            "gaps": n("sensor samples missed by the monitor so far"),
        },
        "required": ["seq", "latency_ns", "latency_seq", "missed", "controller_lost", "gaps"],
    })
    .to_string()
}

/// What a monitor run wrote.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonitorReport {
    /// Sensor samples logged.
    pub sensor: u64,
    /// Commands logged.
    pub commands: u64,
    /// Sensor sequence gaps.
    pub sensor_gaps: u64,
    /// Command sequence gaps.
    pub command_gaps: u64,
    /// The plant's end marker was seen.
    pub ended: bool,
}

impl core::fmt::Display for MonitorReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "monitor: sensor={} commands={} sensor_gaps={} command_gaps={} ended={}",
            self.sensor, self.commands, self.sensor_gaps, self.command_gaps, self.ended
        )
    }
}

struct Log {
    w: Writer<BufWriter<File>>,
    ch: [u16; 4],
    seq: u32,
    buf: Vec<u8>,
}

impl Log {
    fn create(path: &Path, meta: BTreeMap<String, String>) -> Result<Self, IpcError> {
        let e = |what: &'static str| move |x: mcap::McapError| IpcError(format!("mcap {what}: {x}"));
        let f = File::create(path).map_err(|x| IpcError(format!("create {}: {x}", path.display())))?;
        let mut w = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(1 << 20))
            .compression_threads(0)
            .profile("")
            .library(concat!("havis-live/", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(f))
            .map_err(e("create"))?;
        w.write_metadata(&mcap::records::Metadata { name: "live".to_owned(), metadata: meta }).map_err(e("metadata"))?;
        let mut ch = [0u16; 4];
        let [p, c, x, _sweep] = topic_schemas();
        for (slot, (topic, name, schema)) in
            ch.iter_mut().zip([p, c, x, (TOPIC_LIVE, "havis.Live", live_schema())])
        {
            let sid = w.add_schema(name, "jsonschema", schema.as_bytes()).map_err(e("schema"))?;
            *slot = w.add_channel(sid, topic, "json", &BTreeMap::new()).map_err(e("channel"))?;
        }
        Ok(Self { w, ch, seq: 0, buf: Vec::with_capacity(256) })
    }

    fn put<T: Serialize>(&mut self, slot: usize, t_ns: u64, m: &T) -> Result<(), IpcError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, m).map_err(|x| IpcError(format!("json: {x}")))?;
        self.seq = self.seq.wrapping_add(1);
        let h = MessageHeader { channel_id: self.ch[slot], sequence: self.seq, log_time: t_ns, publish_time: t_ns };
        self.w.write_to_known_channel(&h, &self.buf).map_err(|x| IpcError(format!("mcap write: {x}")))
    }
}

/// Run the monitor until the plant's end marker, a termination signal or `max_wall`.
pub fn run(prefix: &str, out: &Path, max_wall: Duration, meta: BTreeMap<String, String>) -> Result<MonitorReport, IpcError> {
    let (node, cleaned) = transport::node("havis-monitor")?;
    if cleaned > 0 {
        eprintln!("monitor: cleaned up {cleaned} dead node(s)");
    }
    let sensor = transport::open_sensor(&node, prefix)?;
    let command = transport::open_command(&node, prefix)?;
    let ssub = sensor
        .subscriber_builder()
        .buffer_size(transport::MAX_BUFFER)
        .create()
        .map_err(|e| IpcError(format!("sensor subscriber: {e:?}")))?;
    let csub = command
        .subscriber_builder()
        .buffer_size(transport::MAX_BUFFER)
        .create()
        .map_err(|e| IpcError(format!("command subscriber: {e:?}")))?;
    let mut log = Log::create(out, meta)?;
    let (mut sg, mut cg) = (GapCounter::default(), GapCounter::default());
    let mut r = MonitorReport::default();
    let start = Instant::now();
    let mut end_at: Option<Instant> = None;
    loop {
        let mut idle = true;
        while let Ok(Some(s)) = ssub.receive() {
            idle = false;
            let s = *s;
            if s.flags & FLAG_END != 0 {
                r.ended = true;
                end_at.get_or_insert(Instant::now() + Duration::from_millis(50));
                continue;
            }
            sg.see(s.seq);
            r.sensor += 1;
            let [x0, x0_dot, x0_ddot, x1, x1_dot, x1_ddot] = s.state;
            log.put(0, s.t_ns, &PlantSample { x0, x0_dot, x0_ddot, x1, x1_dot, x1_ddot })?;
            log.put(2, s.t_ns, &ExcitationSample { freq_hz: s.freq_hz, amplitude_m: s.amplitude_m })?;
            let live = LiveSample {
                seq: s.seq,
                latency_ns: s.latency_ns,
                latency_seq: s.latency_seq,
                missed: s.missed,
                controller_lost: u32::from(s.flags & FLAG_CONTROLLER_LOST != 0),
                gaps: sg.gaps,
            };
            log.put(3, s.t_ns, &live)?;
        }
        while let Ok(Some(c)) = csub.receive() {
            idle = false;
            let c = *c;
            cg.see(c.seq);
            r.commands += 1;
            let m = ControllerSample { v_l: c.v_l as f64, v_n: c.v_n as f64, v: c.v as f64, health: c.health };
            log.put(1, c.t_ns, &m)?;
        }
        if end_at.is_some_and(|t| Instant::now() >= t) || start.elapsed() > max_wall {
            break;
        }
        if idle && node.wait(Duration::from_micros(500)).is_err() {
            break;
        }
    }
    r.sensor_gaps = sg.gaps;
    r.command_gaps = cg.gaps;
    log.w.finish().map_err(|x| IpcError(format!("mcap finish: {x}")))?;
    Ok(r)
}
