//! `havis simulate` through the real binary: the RMS figures it streams equal those computed
//! here from its own MCAP log read back, for a sine with a frequency step, a `--window` and a
//! streamed record; `--window` and the record's conflicts are refused with the flag named.
//!
//! # Design
//! The binary keeps no trace: it prints the RMS of V_L, V_N, V and the mass and base
//! acceleration from running sums. The log holds every sample (`Decimation::Full`), so the
//! independent figure is the RMS of the logged columns over the same window, selected by the
//! logged time. The tolerance is the print's: half a unit of the last printed digit (4
//! decimals for volts, 5 for m/s^2), plus 1e-12 for the sums' rounding; the two computations
//! must round to the same printed number or differ by that half unit at a rounding edge.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use havis_sim::mcap_log::{read_log_file, sim_time_ns, LogData, TOPIC_CONTROLLER, TOPIC_PLANT};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("havis-simulate-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn havis(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_havis")).args(args).output().expect("run havis")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The printed figures: window `(t0, t1)`, then V_L, V_N, V, mass and base acceleration.
fn printed(stdout: &str) -> ((f64, f64), [f64; 5]) {
    let line = stdout.lines().find(|l| l.starts_with("RMS over ")).unwrap_or_else(|| panic!("{stdout}"));
    let rest = &line["RMS over ".len()..];
    let (win, figs) = rest.split_once(" s: ").unwrap();
    let (a, b) = win.split_once('-').unwrap();
    let num = |s: &str| s.trim().parse::<f64>().unwrap_or_else(|_| panic!("{s:?} in {line}"));
    let mut v = [0.0; 5];
    for (i, key) in ["V_L ", "V_N ", "V ", "mass acceleration ", "base "].iter().enumerate() {
        let at = figs.find(&format!(", {key}")).map(|p| p + 2).or((i == 0).then_some(0)).unwrap();
        let field = &figs[at + key.len()..];
        v[i] = num(field.split_whitespace().next().unwrap());
    }
    ((num(a), num(b)), v)
}

/// Samples the run reports ("N samples, ...").
fn samples(stdout: &str) -> usize {
    stdout.lines().find_map(|l| l.split_once(" samples, ").and_then(|(n, _)| n.parse().ok())).unwrap()
}

/// RMS of a logged column over log times in `[t0, t1)`.
fn log_rms(log: &LogData, topic: &str, field: &str, (t0, t1): (f64, f64)) -> f64 {
    let (lo, hi) = (sim_time_ns(t0), sim_time_ns(t1));
    let t = &log.log_time_ns[topic];
    let x = log.column(topic, field);
    assert_eq!(t.len(), x.len());
    let (mut s, mut n) = (0.0, 0usize);
    for (ns, v) in t.iter().zip(x) {
        if *ns >= lo && *ns < hi {
            s += v * v;
            n += 1;
        }
    }
    assert!(n > 0, "{field}: no logged sample in {t0}-{t1} s");
    (s / n as f64).sqrt()
}

/// Run `args`, then check every printed figure against the log over `window` (the printed
/// window must be it) and return the stdout.
fn check_against_log(args: &[&str], out: &Path, window: (f64, f64)) -> String {
    let o = havis(&[args, &["--out", out.to_str().unwrap()]].concat());
    let stdout = text(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", text(&o.stderr));
    let (w, figs) = printed(&stdout);
    assert_eq!(w, window, "{stdout}");
    let log = read_log_file(&out.join("simulate.mcap")).unwrap();
    assert_eq!(log.run_status().map(|s| s.complete), Some(true));
    assert_eq!(log.count(TOPIC_PLANT), samples(&stdout), "every sample logged");
    let from_log = [
        (log_rms(&log, TOPIC_CONTROLLER, "v_l", window), 0.5e-4),
        (log_rms(&log, TOPIC_CONTROLLER, "v_n", window), 0.5e-4),
        (log_rms(&log, TOPIC_CONTROLLER, "v", window), 0.5e-4),
        (log_rms(&log, TOPIC_PLANT, "x1_ddot", window), 0.5e-5),
        (log_rms(&log, TOPIC_PLANT, "x0_ddot", window), 0.5e-5),
    ];
    for (i, ((want, tol), got)) in from_log.iter().zip(figs).enumerate() {
        assert!((got - want).abs() <= tol + 1e-12, "figure {i}: printed {got}, from the log {want}\n{stdout}");
    }
    assert!(out.join("simulate.png").exists());
    stdout
}

#[test]
fn streamed_rms_equals_the_logged_trace_for_a_stepped_sine_and_a_window() {
    let d = tmp("sine");
    // Hybrid on the drifted plant, 7 Hz stepped to 12 Hz: every column moves, the network
    // adapts, and the step's turning-point wait shifts the samples after it.
    let args =
        ["simulate", "--plant", "drifted", "--freq", "7", "--duration", "4", "--step-at", "1.7", "--step-to", "12"];
    let s = check_against_log(&args, &d.join("half"), (2.0, 4.0));
    assert_eq!(samples(&s), 8000);
    check_against_log(&[&args[..], &["--window", "1.25:3.5"]].concat(), &d.join("win"), (1.25, 3.5));
    // Before the hybrid switch-on (1 s) the network is silent: V_N's RMS is 0 exactly.
    let s = check_against_log(&[&args[..], &["--window", "0:0.9"]].concat(), &d.join("early"), (0.0, 0.9));
    assert_eq!(printed(&s).1[1], 0.0, "{s}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_record_streams_from_its_file_and_its_figures_equal_the_log() {
    let d = tmp("record");
    let rec = d.join("floor.csv");
    // 2.5 s at 2 kHz: a 6 Hz and a 23 Hz tone.
    let mut csv = String::from("t_s,accel_mps2\n");
    for k in 0..5000 {
        let t = k as f64 / 2000.0;
        let a =
            0.2 * (2.0 * std::f64::consts::PI * 6.0 * t).sin() + 0.05 * (2.0 * std::f64::consts::PI * 23.0 * t).cos();
        csv.push_str(&format!("{t},{a}\n"));
    }
    std::fs::write(&rec, csv).unwrap();
    // 5 000 samples span 2.4995 s: 4 999 sample periods (the second half would start at
    // 1.24975 s, printed 1.25: a window given exactly is compared instead).
    let args = ["simulate", "--mode", "linear", "--record", rec.to_str().unwrap(), "--window", "1:2.4"];
    let s = check_against_log(&args, &d.join("o"), (1.0, 2.4));
    assert_eq!(samples(&s), 4999, "{s}");
    // The base is the record: 0.2 and 0.05 m/s^2 tones, rms sqrt(0.02 + 0.00125) = 0.1458
    // (mean removed and played linearly between samples: within 1 %).
    let base = printed(&s).1[4];
    assert!((base / (0.02f64 + 0.00125).sqrt() - 1.0).abs() < 0.01, "{s}");
    // The same record named by a scenario streams the same run.
    let cfg = d.join("rec.toml");
    std::fs::write(&cfg, format!("[excitation]\nkind = \"record\"\nfile = {:?}\n", rec.to_str().unwrap())).unwrap();
    let by_scenario = ["simulate", "--mode", "linear", "--config", cfg.to_str().unwrap(), "--window", "1:2.4"];
    let s2 = check_against_log(&by_scenario, &d.join("o2"), (1.0, 2.4));
    assert_eq!(printed(&s2).1, printed(&s).1);
    // A sine's flags make no sense with a record: refused, naming them.
    let o = havis(&[&args[..], &["--duration", "3"]].concat());
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("--duration"), "{}", text(&o.stderr));
    let o =
        havis(&["simulate", "--config", cfg.to_str().unwrap(), "--freq", "5", "--out", d.join("o3").to_str().unwrap()]);
    assert!(!o.status.success() && text(&o.stderr).contains("--freq"), "{}", text(&o.stderr));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_bad_window_is_refused_before_any_work_naming_the_flag_and_range() {
    let d = tmp("window");
    let out = d.join("out");
    for (w, want) in [
        ("2:1", "--window 2:1: must satisfy 0 <= START, START + 0.1 <= END <= 3 s"),
        ("-1:2", "--window -1:2"),
        ("1:4", "END <= 3 s"),
        ("1:1.05", "at least one period of the excitation, 1/10 Hz"),
        ("nan:2", "--window NaN:2"),
    ] {
        let o = havis(&["simulate", "--mode", "linear", &format!("--window={w}"), "--out", out.to_str().unwrap()]);
        assert!(!o.status.success() && text(&o.stderr).contains(want), "{w}: {}", text(&o.stderr));
        assert!(!out.exists(), "{w}: refused before the output directory is touched");
    }
    let o = havis(&["simulate", "--window", "1-2", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("--window") && text(&o.stderr).contains("START:END"), "{}", text(&o.stderr));
    std::fs::remove_dir_all(&d).ok();
}
