//! Reading inputs through the real binary: a record line is bounded, a non-regular file is
//! refused with its cause said once, flags a combination would ignore are refused, and
//! numbers in messages are compact.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use havis_sim::input::MAX_LINE_BYTES;

const BIN: &str = env!("CARGO_BIN_EXE_havis");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("havis-inputs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(d: &Path, args: &[&str]) -> Output {
    Command::new(BIN).current_dir(d).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A base-motion record of 40 000 samples at 1 kHz with `line` as its third line.
fn record_with_line(d: &Path, name: &str, line: &str) -> PathBuf {
    let mut s = String::from("t_s,accel_mps2\n0,0\n");
    s.push_str(line);
    s.push('\n');
    for i in 2..40_000 {
        s.push_str(&format!("{},{}\n", i as f64 * 1e-3, (i % 7) as f64 * 1e-3));
    }
    let p = d.join(name);
    std::fs::write(&p, s).unwrap();
    p
}

#[test]
fn a_record_line_longer_than_the_cap_is_refused_with_file_line_and_limit() {
    let d = tmp("long-line");
    // Exactly at the cap (the cell's padding is trimmed, so the line is a valid sample) the
    // record is read; one byte more and it is refused at line 3, naming the limit.
    let sample = "0.001,0.001";
    let at_cap = format!("{sample}{}", " ".repeat(MAX_LINE_BYTES - sample.len()));
    record_with_line(&d, "at.csv", &at_cap);
    record_with_line(&d, "over.csv", &format!("{at_cap} "));
    let limit = format!("longer than the {MAX_LINE_BYTES} bytes accepted");
    for cmd in ["evaluate", "simulate"] {
        let o = run(&d, &[cmd, "--record", "over.csv", "--out", "o"]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {e}");
        assert!(e.contains("over.csv:3: line ") && e.contains(&limit), "{cmd}: {e}");
    }
    // The line at the cap passes the record check (`config --check` reads a record
    // excitation as `evaluate` does).
    std::fs::write(d.join("at.toml"), "[excitation]\nkind = \"record\"\nfile = \"at.csv\"\n").unwrap();
    let o = run(&d, &["config", "--check", "at.toml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Identification records, and the scenario check of a record excitation.
    let id = d.join("id.csv");
    std::fs::write(&id, format!("t_s,coil_v,base_accel_mps2,payload_accel_mps2\n0,0,0,0\n{at_cap}x,0\n")).unwrap();
    let o = run(&d, &["identify", "--record", "id.csv", "--out", "o"]);
    let e = stderr(&o);
    assert!(e.contains("record id.csv, line 3: line ") && e.contains(&limit), "{e}");
    std::fs::write(d.join("ex.toml"), "[excitation]\nkind = \"record\"\nfile = \"over.csv\"\n").unwrap();
    let o = run(&d, &["config", "--check", "ex.toml"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("ex.toml: excitation.file: over.csv:3: line ") && e.contains(&limit), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

/// One line of 256 MiB (a sparse file: no disk is written) under a 192 MiB address-space
/// limit: a reader that buffered the line whole (as the readers did) aborts on the
/// allocation (measured: exit 134, "memory allocation of 268124160 bytes failed"); the
/// capped reader refuses the line after its first 64 KiB (peak RSS 7 MB for a 2 GB line).
#[cfg(target_os = "linux")]
#[test]
fn a_huge_line_is_refused_in_bounded_memory() {
    let d = tmp("huge-line");
    for (name, header, cmd) in [
        ("h.csv", "t_s,accel_mps2\n0,0\n", "evaluate"),
        ("h.csv", "t_s,accel_mps2\n0,0\n", "simulate"),
        ("hid.csv", "t_s,coil_v,base_accel_mps2,payload_accel_mps2\n0,0,0,0\n", "identify"),
    ] {
        let p = d.join(name);
        std::fs::write(&p, header).unwrap();
        std::fs::OpenOptions::new().write(true).open(&p).unwrap().set_len(256 << 20).unwrap();
        // 192 MiB of address space: the binary runs in well under it (a valid 30 s record's
        // evaluate runs under 128 MiB), the 256 MiB line does not fit.
        let o = Command::new("sh")
            .current_dir(&d)
            .arg("-c")
            .arg(format!("ulimit -v 196608 && exec \"$0\" {cmd} --record {name} --out o"))
            .arg(BIN)
            .output()
            .unwrap();
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {e}");
        assert!(e.contains("line 3") || e.contains(&format!("{name}:3:")), "{cmd}: {e}");
        assert!(e.contains(&format!("longer than the {MAX_LINE_BYTES} bytes")), "{cmd}: {e}");
    }
    std::fs::remove_dir_all(&d).ok();
}

/// Every reader that opens only regular files, given a FIFO: refused at once (nothing waits
/// for a writer), the cause said exactly once.
#[cfg(target_os = "linux")]
#[test]
fn a_fifo_is_refused_at_once_with_its_cause_said_once() {
    let d = tmp("fifo");
    for f in ["f.toml", "f.csv"] {
        assert!(Command::new("mkfifo").arg(d.join(f)).status().unwrap().success());
    }
    std::fs::write(d.join("model.toml"), "[design]\nmodel = \"f.toml\"\n").unwrap();
    std::fs::write(d.join("ex.toml"), "[excitation]\nkind = \"record\"\nfile = \"f.csv\"\n").unwrap();
    let cases: [&[&str]; 9] = [
        &["config", "--check", "f.toml"],
        &["config", "--check", "model.toml"],
        &["config", "--check", "ex.toml"],
        &["sweep", "--config", "f.toml", "--out", "o"],
        &["evaluate", "--record", "f.csv", "--out", "o"],
        &["evaluate", "--config", "ex.toml", "--out", "o"],
        &["simulate", "--record", "f.csv", "--out", "o"],
        &["identify", "--record", "f.csv", "--out", "o"],
        &["mcap", "recover", "f.csv", "o.mcap"],
    ];
    for args in cases {
        // `timeout` bounds a regression (a blocking open) instead of hanging the suite.
        let o = Command::new("timeout").arg("20").arg(BIN).current_dir(&d).args(args).output().unwrap();
        let e = stderr(&o);
        assert!(matches!(o.status.code(), Some(1 | 2)), "{args:?}: exit {:?}: {e}", o.status.code());
        assert_eq!(e.matches("not a regular file").count(), 1, "{args:?}: {e}");
        assert!(e.contains("FIFO"), "{args:?}: {e}");
        assert!(!e.contains("its default"), "{args:?}: a key in the file is not a default: {e}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn flags_a_combination_would_ignore_are_refused() {
    let d = tmp("flags");
    std::fs::write(d.join("a.csv"), "t_s,accel_mps2\n0,0\n0.001,0\n").unwrap();
    let cases: [(&[&str], &str); 17] = [
        (&["identify", "--plan", "--simulate"], "cannot be used with"),
        (&["identify", "--plan", "--rational-order", "4"], "cannot be used with"),
        (&["identify", "--plan", "--record", "a.csv"], "cannot be used with"),
        (&["identify"], "required"),
        (&["identify", "--record", "a.csv", "--mode", "linear"], "--simulate"),
        (&["identify", "--record", "a.csv", "--no-fit"], "--simulate"),
        (&["identify", "--plan", "--known", "mass_kg=72"], "cannot be used with"),
        (&["identify", "--simulate", "--no-fit", "--coil-only"], "cannot be used with"),
        (&["identify", "--simulate", "--columns", "t_s=time"], "--record"),
        (&["identify", "--record", "a.mcap", "--columns", "t_s=time"], "a CSV --record only"),
        (&["identify", "--record", "a.csv", "--channels", "coil_v=1"], "--channels applies to a WAV --record only"),
        (&["identify", "--record", "a.csv", "--wav-full-scale", "2"], "--wav-full-scale applies to a WAV --record"),
        (&["evaluate", "--record", "a.csv", "--wav-full-scale", "2"], "WAV records only"),
        (&["family", "--record", "a.csv", "--wav-full-scale", "2"], "WAV records only"),
        (&["sweep", "--no-log", "--log-rate", "4"], "cannot be used with"),
        (&["live", "--duration", "1"], "--duration applies to --clock realtime only"),
        (&["live", "--clock", "realtime", "--steps", "10", "--duration", "1"], "cannot be used with"),
    ];
    for (args, want) in cases {
        let o = run(&d, &[args, &["--out", "o"]].concat());
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(want), "{args:?}: {e}");
    }
    // The fit's options with a record pass the flags (and fail on the file's columns).
    let o = run(&d, &["identify", "--record", "a.csv", "--known", "mass_kg=72", "--voltage", "held", "--out", "o"]);
    assert!(stderr(&o).contains("no column `coil_v`"), "{}", stderr(&o));
    // `analyze` has no --out.
    let o = run(&d, &["analyze", "--fs", "1000"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("--fs applies to --loop digital only"), "{e}");
    assert!(run(&d, &["analyze", "--loop", "digital", "--fs", "1000", "--freqs", "1:2:1"]).status.success());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn numbers_in_messages_are_compact_and_blame_the_key_at_fault() {
    let d = tmp("numbers");
    let check = |toml: &str| {
        std::fs::write(d.join("c.toml"), toml).unwrap();
        let o = run(&d, &["config", "--check", "c.toml"]);
        assert_eq!(o.status.code(), Some(1), "{toml}: {}", stderr(&o));
        stderr(&o)
    };
    // The start is at fault, not the default stop; printed as 1e300, not 301 digits.
    let e = check("[sweep]\nstart_hz = 1e300\n");
    assert!(e.contains("sweep.start_hz: = 1e300: must be < rate_hz / 2 (1000) Hz"), "{e}");
    for (toml, key) in [
        ("[evaluate]\nduration_s = 1e300\n", "evaluate.duration_s: = 1e300:"),
        ("[evaluate]\nresolution_hz = 1e-300\n", "evaluate.resolution_hz: = 1e-300:"),
        ("[evaluate]\nh1_band_hz = [1e300, 1e301]\n", "= [1e300, 1e301]:"),
        ("[uncertainty]\nfreq_hz = [5.0, 1e300]\n", "uncertainty.freq_hz[1]: = 1e300:"),
    ] {
        let e = check(toml);
        assert!(e.contains(key), "{toml}: {e}");
        assert!(!e.contains("0000000000"), "{toml}: {e}");
    }
    // A design model whose value is refused: located in the model file, compact.
    std::fs::write(d.join("m.toml"), "[plant]\nmass_kg = -1e300\n").unwrap();
    let e = check("[design]\nmodel = \"m.toml\"\n");
    assert!(e.contains("m.toml:2:11: plant.mass_kg: = -1e300 in the design model"), "{e}");
    // Command-line values too.
    for args in [
        &["simulate", "--freq", "1e300", "--out", "o"][..],
        &["simulate", "--duration", "1e300", "--out", "o"],
        &["simulate", "--freq", "10", "--window", "1e300:1e301", "--out", "o"],
        &["simulate", "--step-to", "1e300", "--step-at", "1", "--out", "o"],
        &["identify", "--plan", "--band", "1e300,1e301", "--out", "o"],
        &["analyze", "--loop", "digital", "--fs", "1e300"],
        &["analyze", "--freqs", "0.5:1e300:0.5"],
    ] {
        let o = run(&d, args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains("1e300") && !e.contains("0000000000"), "{args:?}: {e}");
    }
    std::fs::remove_dir_all(&d).ok();
}

/// `havis identify --simulate` writes the record as CSV and MCAP; `--record` reads either
/// (the same parameters, printed alike), and a WAV without its full scale is refused naming
/// the channel.
#[test]
fn identify_reads_its_own_csv_and_mcap_records_alike() {
    let d = tmp("identify-forms");
    let o = run(&d, &["identify", "--simulate", "--no-fit", "--out", "o"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let params = |rec: &str| {
        let o = run(&d, &["identify", "--record", rec, "--known", "mass_kg=72", "--out", "f"]);
        assert!(o.status.success(), "{rec}: {}", stderr(&o));
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        let rows: Vec<String> =
            text.lines().filter(|l| l.contains("  fit") || l.contains("  known")).map(str::to_owned).collect();
        assert_eq!(rows.len(), 6, "{text}");
        // The rational fit beside the physical one: the linear plant needs no mode more.
        for path in ["coil", "base"] {
            let line = format!("rational fit, {path} path: 2 mechanical poles");
            assert!(text.contains(&line), "{line}: {text}");
        }
        rows
    };
    assert_eq!(params("o/identify-record.csv"), params("o/identify-record.mcap"));
    // An order out of range is refused naming the flag and the range.
    let o =
        run(&d, &["identify", "--record", "o/identify-record.csv", "--known", "mass_kg=72", "--rational-order", "9"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("--rational-order") && e.contains("must be in 2..=8"), "{e}");
    // A WAV record needs its full scale.
    use havis_sim::identify::formats::{write_wav, WavFormat, WavScales};
    let x: Vec<f64> = (0..30_000).map(|i| f64::from(i % 200 - 100) * 1e-3).collect();
    let ch = havis_sim::identify::Channels {
        rate_hz: 2000.0,
        coil_v: x.clone(),
        base_accel_mps2: x.clone(),
        payload_accel_mps2: x,
        ..Default::default()
    };
    write_wav(&d.join("r.wav"), &ch, &WavScales::all(1.0), WavFormat::Int16).unwrap();
    let o = run(&d, &["identify", "--record", "r.wav", "--known", "mass_kg=72,resistance_ohm=3", "--out", "f"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("r.wav") && e.contains("channel 0 (coil_v)") && e.contains("--wav-full-scale"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}
