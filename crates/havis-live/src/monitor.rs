//! The monitor process: both streams to one MCAP file.
//!
//! # Design
//! Subscribes to the sensor and command services with the largest buffer (a whole lockstep
//! digest run fits, so nothing is lost there; in realtime a slow disk costs counted gaps,
//! never a stall of the loop). Writes the sweep topics `/plant`, `/excitation` (from sensor
//! samples) and `/controller` (from commands) with the schemas and message types of
//! `havis_sim::mcap_log`, plus `/live` (`seq`, `latency_ns`, `latency_seq`, `missed`,
//! `controller_lost`, `gaps`) per sensor sample, all through `havis_sim::mcap_log::LogWriter`
//! (the sweep's writer, with `/live` as an extra JSON channel; log time = simulation time).
//! The run's settings (clock, rate, service) are the scenario metadata, one `key = value`
//! line each. Stops at the plant's end marker, on the stop flag (a signal), at `max_wall`, or
//! when no sample came within `start_timeout` (a monitor with nothing to record).
//!
//! With `identify` (`havis live --identify`) it also writes the identification record on
//! `havis_sim::identify::formats::TOPIC_IDENTIFY`, what the controller measured and
//! commanded, as `havis identify --simulate` records it: row `k` is stamped with sample `k`'s
//! time and holds its two ADC readings (the codes scaled by the rig's
//! `SensorConfig::REFERENCE`) and, as `coil_v`, the voltage the plant applies from sample
//! `k + 1` on (sample `k + 1`'s `v_applied`: the command latched at `k`, as the DAC
//! quantised it). A row is written only when sample `k + 1` follows `k` without a gap, so a
//! lost sample leaves a gap in log time that the reader refuses.
//!
//! The file is `live.mcap` in the output directory, written as `live.partial.mcap`
//! (`havis_sim::output::OutputFiles`), a chunk closed every 2000 sensor samples (a killed
//! monitor loses at most that; `havis mcap recover` repairs the rest), finished with the `run`
//! record and renamed to `live.mcap` only when the plant's end marker was seen: a run that was
//! interrupted, timed out or recorded nothing leaves `live.partial.mcap`.

use core::time::Duration;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

use havis_sim::config::Decimation;
use havis_sim::mcap_log::{ControllerSample, ExcitationSample, LogError, LogWriter, PlantSample};
use havis_sim::output::{OutputFiles, RunStatus};
use serde::Serialize;

use crate::transport::{self, stopped, GapCounter, IpcError, Stop};

/// Name of the monitor's file in its output directory.
pub const FILE: &str = "live.mcap";

/// Sensor samples per closed chunk.
const FLUSH_EVERY: u64 = 2000;

/// Options of the monitor process.
#[derive(Clone, Debug)]
pub struct MonitorOpts {
    /// Service prefix.
    pub prefix: String,
    /// Output directory (prepared, and the earlier run's file removed, by the caller or here).
    pub out_dir: PathBuf,
    /// Upper bound of the run's wall time.
    pub max_wall: Duration,
    /// Give up when no sensor sample came within this long.
    pub start_timeout: Duration,
    /// The run's settings, stored as the log's scenario text.
    pub meta: BTreeMap<String, String>,
    /// Set to stop (signal).
    pub stop: Stop,
    /// The name of the signal, for the `run` record, once `stop` is set.
    pub stop_reason: fn() -> &'static str,
    /// Kind of the plant's base motion, for `/excitation` (`"sine"`, `"vc"`, ...).
    pub base_kind: &'static str,
    /// Also write the identification record (see the module doc).
    pub identify: bool,
}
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
#[derive(Clone, Debug, Default)]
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
    /// Stopped by the stop flag.
    pub interrupted: bool,
    /// Stopped because no sample came within the start timeout.
    pub no_plant: bool,
    /// The file left: `live.mcap`, or `live.partial.mcap` for an incomplete run.
    pub file: PathBuf,
}

impl core::fmt::Display for MonitorReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "monitor: sensor={} commands={} sensor_gaps={} command_gaps={} ended={} interrupted={} file={}",
            self.sensor,
            self.commands,
            self.sensor_gaps,
            self.command_gaps,
            self.ended,
            self.interrupted,
            self.file.display()
        )
    }
}

struct Log {
    w: LogWriter<BufWriter<File>>,
    live: u16,
    identify: Option<u16>,
}

impl Log {
    fn create(path: &Path, meta: BTreeMap<String, String>, identify: bool) -> Result<Self, IpcError> {
        use havis_sim::identify::formats::{identify_schema, TOPIC_IDENTIFY};
        let e = |x: LogError| IpcError::output(path.display().to_string(), x);
        let text: String = meta.iter().map(|(k, v)| format!("{k} = {v:?}\n")).collect();
        let mut w = LogWriter::create(path, &text, Decimation::Full).map_err(e)?;
        let live = w.add_json_channel(TOPIC_LIVE, "havis.Live", &live_schema()).map_err(e)?;
        let identify = if identify {
            Some(w.add_json_channel(TOPIC_IDENTIFY, "havis.IdentifySample", &identify_schema()).map_err(e)?)
        } else {
            None
        };
        Ok(Self { w, live, identify })
    }
}

fn logged(r: Result<(), LogError>) -> Result<(), IpcError> {
    r.map_err(|x| IpcError::output("mcap write", x))
}

/// Run the monitor until the plant's end marker, the stop flag, `max_wall`, or no sample
/// within `start_timeout`.
pub fn run(o: &MonitorOpts) -> Result<MonitorReport, IpcError> {
    let files = OutputFiles::prepare(&o.out_dir, &[FILE]).map_err(|e| IpcError::output("monitor", e))?;
    let (node, cleaned) = transport::node("havis-monitor")?;
    if cleaned > 0 {
        eprintln!("monitor: cleaned up {cleaned} dead node(s)");
    }
    let sensor = transport::open_sensor(&node, &o.prefix)?;
    let command = transport::open_command(&node, &o.prefix)?;
    // The log first (file, header, compressor), so that draining starts at once.
    let path = files.partial(FILE);
    let mut log = Log::create(&path, o.meta.clone(), o.identify)?;
    // The previous sensor sample, for the identification row it completes.
    let mut prev: Option<crate::SensorSample> = None;
    let sensors = havis_core::sim::SensorConfig::REFERENCE;
    // The command subscriber first: the plant starts once it sees this process's sensor
    // subscriber, and the controller's first command must already find this one (a
    // subscriber only gets what is published after it exists).
    let csub = command
        .data
        .subscriber_builder()
        .buffer_size(transport::MAX_BUFFER)
        .create()
        .map_err(|e| IpcError::ipc("command subscriber", e))?;
    let ssub = sensor
        .data
        .subscriber_builder()
        .buffer_size(transport::MAX_BUFFER)
        .create()
        .map_err(|e| IpcError::ipc("sensor subscriber", e))?;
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
            logged(log.w.write_plant(s.t_ns, &PlantSample { x0, x0_dot, x0_ddot, x1, x1_dot, x1_ddot }))?;
            logged(log.w.write_excitation(
                s.t_ns,
                &ExcitationSample { kind: o.base_kind, freq_hz: s.freq_hz, amplitude_m: s.amplitude_m },
            ))?;
            let live = LiveSample {
                seq: s.seq,
                latency_ns: s.latency_ns,
                latency_seq: s.latency_seq,
                missed: s.missed,
                controller_lost: u32::from(s.flags & FLAG_CONTROLLER_LOST != 0),
                gaps: sg.gaps,
            };
            logged(log.w.write_json(log.live, s.t_ns, &live))?;
            if let Some(c) = log.identify {
                if let Some(p) = prev.filter(|p| p.seq + 1 == s.seq) {
                    let row = havis_sim::identify::formats::IdentifySample {
                        coil_v: s.v_applied,
                        base_accel_mps2: f64::from(sensors.accel_mps2(havis_core::io::AdcCode(p.adc[0]))),
                        payload_accel_mps2: f64::from(sensors.accel_mps2(havis_core::io::AdcCode(p.adc[1]))),
                        coil_a: None,
                        excitation_v: None,
                    };
                    logged(log.w.write_json(c, p.t_ns, &row))?;
                }
                prev = Some(s);
            }
            if r.sensor % FLUSH_EVERY == 0 {
                logged(log.w.flush())?;
            }
        }
        while let Ok(Some(c)) = csub.receive() {
            idle = false;
            let c = *c;
            cg.see(c.seq);
            r.commands += 1;
            let m = ControllerSample { v_l: c.v_l as f64, v_n: c.v_n as f64, v: c.v as f64, health: c.health };
            logged(log.w.write_controller(c.t_ns, &m))?;
        }
        if end_at.is_some_and(|t| Instant::now() >= t) || start.elapsed() > o.max_wall {
            break;
        }
        if stopped(o.stop) {
            r.interrupted = true;
            break;
        }
        if r.sensor == 0 && !r.ended && start.elapsed() > o.start_timeout {
            r.no_plant = true;
            eprintln!(
                "monitor: no sample on service '{}' within {:.1} s: nothing to record",
                o.prefix,
                o.start_timeout.as_secs_f64()
            );
            break;
        }
        if idle {
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    r.sensor_gaps = sg.gaps;
    r.command_gaps = cg.gaps;
    let status = if r.ended && !r.interrupted {
        RunStatus::complete()
    } else if r.interrupted {
        RunStatus::interrupted((o.stop_reason)(), format!("{} sensor samples recorded", r.sensor))
    } else {
        RunStatus {
            complete: false,
            interrupted_by: None,
            interrupted_at: Some(if r.no_plant {
                "no sample from a plant".to_owned()
            } else {
                format!("time bound reached after {} sensor samples, no end marker", r.sensor)
            }),
        }
    };
    log.w.finish_run(&status).map_err(|x| IpcError::output("mcap finish", x))?;
    let left = files.finish(&status).map_err(|e| IpcError::output("monitor", e))?;
    r.file = left.into_iter().next().unwrap_or(path);
    Ok(r)
}
