//! Round trip, crash tolerance and size budget of the MCAP log.

use std::f64::consts::PI;
use std::io::Cursor;

use super::*;
use crate::config::{Decimation, DEFAULT_TOML};

const FS: f64 = 2000.0;

/// One synthetic run: `n` samples of a 1-DOF-looking response at `f` Hz, decimated by the
/// writer, closed by a `/sweep` point and a flush (one chunk per run). Returns samples kept.
fn write_run(log: &mut LogWriter<Cursor<Vec<u8>>>, t0_s: f64, f: f64, n: u64) -> u64 {
    let mut kept = 0;
    let a = 1e-3f64.min(0.5 / (2.0 * PI * f).powi(2));
    let w = 2.0 * PI * f;
    let mut noise = 0x2545_f491_4f6c_dd1du64;
    for i in 0..n {
        let t = i as f64 / FS;
        // xorshift noise at the accelerometer-noise level, so the compression is realistic.
        noise ^= noise << 13;
        noise ^= noise >> 7;
        noise ^= noise << 17;
        let e = (noise as f64 / u64::MAX as f64 - 0.5) * 2e-3;
        let (s, c) = (w * t).sin_cos();
        let plant = PlantSample {
            x0: a * s,
            x0_dot: a * w * c,
            x0_ddot: -a * w * w * s + e,
            x1: 0.5 * a * (w * t - 0.3).sin(),
            x1_dot: 0.5 * a * w * (w * t - 0.3).cos(),
            x1_ddot: -0.5 * a * w * w * (w * t - 0.3).sin() + e,
        };
        let ctrl = ControllerSample { v_l: 0.8 * c, v_n: 0.2 * s, v: 0.8 * c + 0.2 * s, health: 0 };
        let exc = ExcitationSample { kind: "sine", freq_hz: f, amplitude_m: a };
        if log.sample(i, sim_time_ns(t0_s + t), &plant, &ctrl, &exc).unwrap() {
            kept += 1;
        }
    }
    let point = SweepPoint { mode: "hybrid".into(), plant: "nominal".into(), freq_hz: f, transmissibility: 0.5 };
    log.write_sweep_point(sim_time_ns(t0_s + n as f64 / FS), &point).unwrap();
    log.flush().unwrap();
    kept
}

fn three_runs(decimation: Decimation) -> (Vec<u8>, u64) {
    let mut log = LogWriter::new(Cursor::new(Vec::new()), DEFAULT_TOML, decimation).unwrap();
    let kept: u64 = (0..3).map(|k| write_run(&mut log, 1.5 * k as f64, 5.0 + k as f64, 3000)).sum();
    (log.finish().unwrap().into_inner(), kept)
}

#[test]
fn round_trip_counts_fields_and_metadata() {
    let (bytes, kept) = three_runs(Decimation::Every(7));
    // 3000 samples kept at 0, 7, ..., 2996: ceil(3000 / 7) = 429 per run.
    assert_eq!(kept, 3 * 429);
    let data = read_log(&bytes).unwrap();
    assert!(data.complete);
    assert_eq!(data.count(TOPIC_PLANT), kept as usize);
    assert_eq!(data.count(TOPIC_CONTROLLER), kept as usize);
    assert_eq!(data.count(TOPIC_EXCITATION), kept as usize);
    assert_eq!(data.count(TOPIC_SWEEP), 3);
    for f in ["x0", "x0_dot", "x0_ddot", "x1", "x1_dot", "x1_ddot"] {
        assert_eq!(data.column(TOPIC_PLANT, f).len(), kept as usize, "{f}");
    }
    assert_eq!(data.column(TOPIC_CONTROLLER, "health").len(), kept as usize);
    assert_eq!(data.column(TOPIC_SWEEP, "freq_hz"), &[5.0, 6.0, 7.0]);
    assert_eq!(data.text_column(TOPIC_SWEEP, "mode"), &["hybrid", "hybrid", "hybrid"]);
    assert_eq!(data.text_column(TOPIC_SWEEP, "plant").len(), 3);
    // Values survive JSON exactly (shortest round-trip float formatting).
    assert_eq!(data.column(TOPIC_EXCITATION, "freq_hz")[0], 5.0);
    assert_eq!(data.text_column(TOPIC_EXCITATION, "kind")[0], "sine");
    let a = 0.5 / (2.0 * PI * 5.0f64).powi(2);
    assert_eq!(data.column(TOPIC_EXCITATION, "amplitude_m")[0], a);
    // Log time = simulation time: sample 7 of run 0 is at 3.5 ms; run 1 starts at 1.5 s.
    assert_eq!(data.log_time_ns[TOPIC_PLANT][1], 3_500_000);
    assert_eq!(data.log_time_ns[TOPIC_PLANT][429], 1_500_000_000);
    assert_eq!(data.scenario_toml(), Some(DEFAULT_TOML));
}

#[test]
fn standard_reader_sees_json_schema_channels() {
    // The mcap crate's own summary-based reader (what other tools use) accepts the file.
    let (bytes, kept) = three_runs(Decimation::Every(50));
    let mut per_topic = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(s["type"], "object");
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
    }
    assert_eq!(per_topic[TOPIC_PLANT], kept as usize);
    assert_eq!(per_topic[TOPIC_SWEEP], 3);
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.channels.len(), 4);
}

#[test]
fn truncated_file_reads_every_complete_message_before_the_cut() {
    let (bytes, _) = three_runs(Decimation::Every(4));
    let full = read_log(&bytes).unwrap();
    let n_full = full.count(TOPIC_PLANT);
    let mut seen_partial_chunk = false;
    let mut last = 0;
    // Cut at 1 % .. 99 % of what follows the metadata (the embedded scenario, which sits
    // before the first chunk), in 1 % steps: each cut must read, keep a prefix of the full
    // file's messages (never an invented or altered one) and lose at most what the cut
    // chunk's bytes could not hold. Relative to the metadata's end and in 1 % steps, so that
    // where the chunks fall does not move with the size of `DEFAULT_TOML` (with cuts at
    // 5 % steps of the whole file, a grown default scenario put a cut inside the metadata and
    // every other one on a chunk boundary).
    let toml = DEFAULT_TOML.as_bytes();
    let meta_end =
        bytes.windows(toml.len()).position(|w| w == toml).expect("the scenario in the metadata") + toml.len();
    for pct in 1..100 {
        let cut = meta_end + (bytes.len() - meta_end) * pct / 100;
        let data = read_log(&bytes[..cut]).unwrap();
        assert!(!data.complete && data.stopped.is_some(), "cut at {pct} %");
        let n = data.count(TOPIC_PLANT);
        assert!(n >= last, "monotonic in the cut: {n} < {last} at {pct} %");
        last = n;
        for (topic, field) in [(TOPIC_PLANT, "x1"), (TOPIC_CONTROLLER, "v"), (TOPIC_EXCITATION, "freq_hz")] {
            let c = data.column(topic, field);
            assert_eq!(c, &full.column(topic, field)[..c.len()], "{topic}.{field} at {pct} %");
        }
        seen_partial_chunk |= data.cut_chunk_messages > 0 && !n.is_multiple_of(n_full / 3);
        assert_eq!(data.scenario_toml(), Some(DEFAULT_TOML), "metadata sits before the first chunk");
    }
    assert!(seen_partial_chunk, "some cut must keep part of a chunk");
    assert!(read_log(b"not an mcap file").is_err());
}

/// A log as a killed writer leaves it: `runs` flushed runs, then `extra` samples in a chunk
/// never closed, the writer neither finished nor dropped (its buffers lost, as at SIGKILL).
fn killed_log(dir: &std::path::Path, runs: usize, extra: u64) -> Vec<u8> {
    let path = dir.join(format!("killed-{runs}-{extra}.mcap"));
    let mut log = LogWriter::create(&path, DEFAULT_TOML, Decimation::Full).unwrap();
    let mut kept = 0;
    for k in 0..runs {
        let mut mem = LogWriter::new(Cursor::new(Vec::new()), DEFAULT_TOML, Decimation::Full).unwrap();
        kept += write_run(&mut mem, 1.5 * k as f64, 5.0 + k as f64, 3000);
        for i in 0..3000 {
            let p = PlantSample { x1: (k * 3000 + i) as f64, ..PlantSample::default() };
            log.write_plant(sim_time_ns(1.5 * k as f64 + i as f64 / FS), &p).unwrap();
        }
        log.flush().unwrap();
    }
    assert!(kept > 0);
    // Noisy values, as real samples are: the compressed stream reaches the file.
    let mut noise = 0x2545_f491_4f6c_dd1du64;
    for i in 0..extra {
        noise ^= noise << 13;
        noise ^= noise >> 7;
        noise ^= noise << 17;
        let x0 = noise as f64 / u64::MAX as f64;
        let p = PlantSample { x0, x0_dot: x0 * 3.0, x1: (runs as u64 * 3000 + i) as f64, ..PlantSample::default() };
        log.write_plant(sim_time_ns(10.0 + i as f64 / FS), &p).unwrap();
    }
    std::mem::forget(log);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    bytes
}

#[test]
fn killed_writer_reads_and_recovers_to_a_valid_file() {
    let dir = std::env::temp_dir().join(format!("havis-mcap-killed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // 2 closed chunks, then 5 000 samples (~0.7 MB of JSON, under the 1 MiB chunk size, so
    // all in one chunk never closed; several compressor blocks of it reach the file).
    let bytes = killed_log(&dir, 2, 5_000);
    let data = read_log(&bytes).unwrap();
    assert!(!data.complete);
    assert!(data.cut_chunk_messages > 0, "{:?}", data.stopped);
    let x1 = data.column(TOPIC_PLANT, "x1");
    assert!(x1.len() > 6000 && x1.len() < 11_000, "{}", x1.len());
    assert!(x1.iter().enumerate().all(|(i, v)| *v == i as f64), "every message, in order, none invented");
    assert_eq!(data.count(TOPIC_PLANT) as u64, 6000 + data.cut_chunk_messages);

    let (out, r) = recover_to(&bytes, "killed.mcap", Cursor::new(Vec::new())).unwrap();
    let out = out.into_inner();
    assert_eq!(r.messages as usize, x1.len(), "{r}");
    assert!(!r.footer_found && r.stopped.is_some());
    // The standard summary-based reader accepts the result and sees every message.
    let summary = mcap::Summary::read(&out).unwrap().expect("a summary");
    assert_eq!(summary.stats.as_ref().unwrap().message_count, r.messages);
    let n = mcap::MessageStream::new(&out).unwrap().filter(|m| m.is_ok()).count();
    assert_eq!(n as u64, r.messages);
    let back = read_log(&out).unwrap();
    assert!(back.complete);
    assert_eq!(back.column(TOPIC_PLANT, "x1"), x1);
    assert_eq!(back.scenario_toml(), Some(DEFAULT_TOML));
    assert_eq!(back.run_status().map(|s| s.complete), Some(false), "a recovered run is not a complete one");
    assert_eq!(back.metadata[RECOVERED_METADATA]["source"], "killed.mcap");

    // A complete file recovers to the same messages.
    let (full, _) = three_runs(Decimation::Every(9));
    let (again, r) = recover_to(&full, "full.mcap", Cursor::new(Vec::new())).unwrap();
    assert!(r.footer_found && r.stopped.is_none() && r.cut_chunk_messages == 0);
    let (a, b) = (read_log(&full).unwrap(), read_log(&again.into_inner()).unwrap());
    assert_eq!((a.numbers, a.strings, a.log_time_ns), (b.numbers, b.strings, b.log_time_ns));
    // Truncated inside the header: nothing but the header is lost, still a valid result.
    let (tiny, r) = recover_to(&bytes[..20], "tiny.mcap", Cursor::new(Vec::new())).unwrap();
    assert_eq!(r.messages, 0);
    assert!(mcap::Summary::read(&tiny.into_inner()).unwrap().is_some());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn finish_run_records_how_the_run_ended() {
    let log = LogWriter::new(Cursor::new(Vec::new()), DEFAULT_TOML, Decimation::Full).unwrap();
    let st = crate::output::RunStatus::interrupted("SIGTERM", "3 of 9 points");
    let data = read_log(&log.finish_run(&st).unwrap().into_inner()).unwrap();
    assert!(data.complete, "the file itself is whole");
    assert_eq!(data.run_status(), Some(st));
    let log = LogWriter::new(Cursor::new(Vec::new()), DEFAULT_TOML, Decimation::Full).unwrap();
    assert_eq!(read_log(&log.finish().unwrap().into_inner()).unwrap().run_status(), None);
}

#[test]
fn default_decimation_keeps_the_default_sweep_under_50_mb() {
    // One run of the default sweep: settle 5 s + window 2 s at 2 kHz = 14 000 samples.
    // The default sweep is 100 points x 6 modes x 2 plants = 1 200 such runs.
    // Measured: ~146 bytes per kept sample (three topics), 26 kB per run, 31 MB in all.
    let dec = crate::config::Logging::default().decimation;
    let log = LogWriter::new(Cursor::new(Vec::new()), DEFAULT_TOML, dec).unwrap();
    let before = log.finish().unwrap().into_inner().len();
    let mut log = LogWriter::new(Cursor::new(Vec::new()), DEFAULT_TOML, dec).unwrap();
    write_run(&mut log, 0.0, 5.5, 14_000);
    let one_run = log.finish().unwrap().into_inner().len() - before;
    let sw = crate::config::Sweep::default();
    let estimate = sw.point_count() * sw.modes.len() * sw.plants.len() * one_run;
    assert!(estimate < 50_000_000, "estimated default sweep log {estimate} bytes ({one_run} per run)");
    // Half the decimation would not fit: the budget is what sets the default.
    assert!(estimate * 2 > 50_000_000, "{estimate}");
}

#[test]
fn a_write_error_of_the_mcap_crate_shows_the_os_error() {
    // The crate's own text for its I/O variant has no cause in it; ours shows the OS's.
    let e = LogError::from(mcap::McapError::Io(std::io::Error::from_raw_os_error(28)));
    let m = e.to_string();
    assert!(m.contains("No space left on device (os error 28)"), "{m}");
    assert!(!m.contains("reading a compression stream"), "{m}");
}
