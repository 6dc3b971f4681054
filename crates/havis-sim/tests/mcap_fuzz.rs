//! Seeded fuzzing of the MCAP readers (`read_log`, what `havis.read_mcap` runs, and
//! `recover_to`, what `havis mcap recover` runs) over damaged copies of two real logs: a
//! sweep's (complete, CRC-checked chunks) and a live-style one (one extra channel, every
//! sample, its writer killed inside a chunk).
//!
//! Each case changes 1-16 random bytes to random values, or cuts the file at a random length,
//! or both. Every case must end in a readable prefix (`Ok`, the messages a prefix of the
//! intact file's, except those of a chunk without CRC) or a clear refusal (`Err`, only for a
//! damaged magic); no panic, no abort, bounded memory (peak RSS below [`MAX_RSS_KB`]).
//! `HAVIS_FUZZ_CASES=N` runs N cases per log instead of the CI default [`CI_CASES`]; the
//! counts are printed (`cargo test --release -p havis-sim --test mcap_fuzz -- --nocapture`).

use std::io::Cursor;
use std::sync::atomic::AtomicBool;

use havis_core::controller::Mode;
use havis_sim::config::{Decimation, PlantVariant, Scenario, DEFAULT_TOML};
use havis_sim::mcap_log::{read_log, recover_to, LogData, LogWriter, PlantSample, TOPIC_PLANT, TOPIC_SWEEP};

/// Cases per log in CI: 200, a few seconds in release.
const CI_CASES: usize = 200;

/// Peak resident memory allowed for the whole test, kB: 1 GiB. Both logs are under 1 MB and
/// a reader bounded by the bytes present needs a few times that; an allocation taken from a
/// damaged length field (the bug this guards: 6e18 bytes) aborts or exceeds this.
const MAX_RSS_KB: u64 = 1 << 20;

fn sweep_log() -> Vec<u8> {
    let mut sc = Scenario::from_toml(DEFAULT_TOML, None).expect("scenario");
    let sw = &mut sc.sweep;
    (sw.start_hz, sw.stop_hz, sw.step_hz, sw.settle_s, sw.window_s) = (5.0, 7.0, 1.0, 1.0, 1.0);
    sw.modes = vec![Mode::Uncontrolled, Mode::Hybrid];
    sw.plants = vec![PlantVariant::Nominal];
    let toml = DEFAULT_TOML;
    let setup = havis_sim::setup::Setup::new(&sc).expect("setup");
    let mut log = LogWriter::new(Cursor::new(Vec::new()), toml, Decimation::Every(5)).unwrap();
    let cancel = AtomicBool::new(false);
    let mut progress = |_: usize, _: usize| {};
    let opts = havis_sim::sweep::SweepOptions { cancel: &cancel, progress: &mut progress };
    let out = havis_sim::sweep::run_sweep(&setup, opts, Some(&mut log)).expect("sweep");
    assert!(out.completed);
    log.finish_run(&havis_sim::output::RunStatus::complete()).unwrap().into_inner()
}

/// A log as `havis live`'s monitor writes it (an extra JSON channel, every sample), its
/// writer killed after two closed chunks and inside a third.
fn live_log() -> Vec<u8> {
    let dir = std::env::temp_dir().join(format!("havis-fuzz-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("live.partial.mcap");
    let mut log = LogWriter::create(&path, "clock = \"lockstep\"\n", Decimation::Full).unwrap();
    let schema = r#"{"type":"object","properties":{"seq":{"type":"integer"},"v":{"type":"number"}}}"#;
    let live = log.add_json_channel("/live", "havis.Live", schema).unwrap();
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    for i in 0..9000u64 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let v = x as f64 / u64::MAX as f64;
        log.write_plant(i * 500_000, &PlantSample { x0: v, x1: i as f64, ..PlantSample::default() }).unwrap();
        log.write_json(live, i * 500_000, &serde_json::json!({ "seq": i, "v": v })).unwrap();
        if i == 3000 || i == 6000 {
            log.flush().unwrap();
        }
    }
    std::mem::forget(log);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    bytes
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        // splitmix64
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

#[derive(Default, Debug)]
struct Counts {
    cases: usize,
    read_complete: usize,
    read_prefix: usize,
    refused: usize,
    recovered: usize,
    recover_refused: usize,
}

fn peak_rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// `got` must be a prefix of `full` on `topic`'s x1 column, up to `trusted` values.
fn assert_prefix(got: &LogData, full: &LogData, topic: &str, field: &str, trusted: usize, what: &str) {
    let g = got.column(topic, field);
    let f = full.column(topic, field);
    let n = g.len().min(trusted);
    assert!(g.len() <= f.len() + 1, "{what}: {} values on {topic}, the intact file has {}", g.len(), f.len());
    let same = g[..n].iter().zip(&f[..n]).all(|(a, b)| a.to_bits() == b.to_bits());
    assert!(same, "{what}: {topic}.{field} is not a prefix of the intact file's");
}

fn fuzz(name: &str, original: &[u8], topic: &str, field: &str, cases: usize, seed: u64) -> Counts {
    let full = read_log(original).unwrap();
    // Messages of chunks with a CRC: those outside the chunk the killed writer never closed.
    let trusted = full.count(topic) - if full.complete { 0 } else { full.cut_chunk_messages as usize / 2 };
    let mut rng = Rng(seed);
    let mut c = Counts::default();
    for case in 0..cases {
        let mut bytes = original.to_vec();
        let kind = rng.below(3);
        if kind != 1 {
            for _ in 0..1 + rng.below(16) {
                let at = rng.below(bytes.len());
                bytes[at] = rng.next() as u8;
            }
        }
        if kind != 0 {
            bytes.truncate(rng.below(original.len()));
        }
        let what = format!("{name} case {case} (seed {seed})");
        c.cases += 1;
        let magic_ok = bytes.starts_with(mcap::MAGIC);
        match read_log(&bytes) {
            Ok(d) => {
                assert!(magic_ok, "{what}: read a file without the magic");
                assert!(d.complete || d.stopped.is_some(), "{what}: incomplete without a reason");
                if d.complete && d.count(topic) == full.count(topic) {
                    c.read_complete += 1;
                } else {
                    c.read_prefix += 1;
                }
                // Messages sit in CRC-checked chunks: what reads is the intact file's
                // (a corrupted cut chunk has no CRC, so only the trusted part is compared).
                if full.complete {
                    assert_prefix(&d, &full, topic, field, trusted, &what);
                } else {
                    assert_prefix(&d, &full, topic, field, trusted.min(d.count(topic)), &what);
                }
            }
            Err(e) => {
                assert!(!magic_ok, "{what}: refused a file with its magic intact: {e}");
                assert!(e.to_string().contains("magic"), "{what}: {e}");
                c.refused += 1;
            }
        }
        match recover_to(&bytes, "fuzz.mcap", Cursor::new(Vec::new())) {
            Ok((out, r)) => {
                let out = out.into_inner();
                let back = read_log(&out).unwrap_or_else(|e| panic!("{what}: recovered file unreadable: {e}"));
                // Whole: its footer read, unless a message the cut chunk (no CRC) decoded wrong
                // is not JSON, which the reader reports as where it stopped.
                let json = back.stopped.as_deref().is_some_and(|s| s.contains("JSON"));
                assert!(back.complete || json, "{what}: recovered file without footer: {:?} ({r})", back.stopped);
                let n = mcap::MessageStream::new(&out).map_or(0, |m| m.filter(|m| m.is_ok()).count());
                assert_eq!(n as u64, r.messages, "{what}: recovered file holds another message count");
                assert!(mcap::Summary::read(&out).is_ok_and(|s| s.is_some()), "{what}: no summary");
                c.recovered += 1;
            }
            Err(e) => {
                assert!(!magic_ok, "{what}: recover refused a file with its magic intact: {e}");
                c.recover_refused += 1;
            }
        }
    }
    c
}

#[test]
fn damaged_logs_read_as_a_prefix_or_are_refused() {
    let cases = std::env::var("HAVIS_FUZZ_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(CI_CASES);
    let sweep = sweep_log();
    let live = live_log();
    assert!(read_log(&sweep).unwrap().count(TOPIC_SWEEP) == 6);
    let l = read_log(&live).unwrap();
    assert!(!l.complete && l.cut_chunk_messages > 0, "{:?}", l.stopped);
    let a = fuzz("sweep", &sweep, TOPIC_SWEEP, "transmissibility", cases, 25);
    let b = fuzz("live", &live, TOPIC_PLANT, "x1", cases, 2025);
    println!("sweep log ({} bytes): {a:?}", sweep.len());
    println!("live log ({} bytes): {b:?}", live.len());
    for c in [&a, &b] {
        assert_eq!(c.cases, c.read_complete + c.read_prefix + c.refused);
        assert_eq!(c.cases, c.recovered + c.recover_refused);
        assert!(c.read_prefix > c.cases / 4, "most damage must cost data: {c:?}");
    }
    if let Some(kb) = peak_rss_kb() {
        println!("peak RSS {kb} kB");
        assert!(kb < MAX_RSS_KB, "peak RSS {kb} kB");
    }
}
