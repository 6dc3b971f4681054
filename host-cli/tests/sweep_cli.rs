//! `havis sweep` end to end: files, the MCAP log read back, Ctrl-C, and input errors that
//! must be reported before any work.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use havis_sim::mcap_log::{read_log_file, TOPIC_CONTROLLER, TOPIC_EXCITATION, TOPIC_PLANT, TOPIC_SWEEP};

const SMALL: &str = r#"
[sweep]
start_hz = 1.0
stop_hz = 3.0
step_hz = 0.5
settle_s = 1.0
window_s = 2.0
modes = ["uncontrolled", "hybrid"]
plants = ["nominal"]
[logging]
decimation = 10
"#;

fn havis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_havis"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("havis-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn small_sweep_writes_every_file_and_a_readable_log() {
    let d = tmp("small");
    let cfg = d.join("small.toml");
    std::fs::write(&cfg, SMALL).unwrap();
    let out = havis().args(["sweep", "--config"]).arg(&cfg).arg("--out").arg(d.join("out")).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    for f in ["sweep.csv", "sweep.json", "sweep.png", "sweep.mcap", "tuned_gains.json"] {
        assert!(d.join("out").join(f).metadata().unwrap().len() > 0, "{f}");
    }
    assert!(stdout.contains("max |T| uncontrolled_nominal") && stdout.contains("max |T| hybrid_nominal"), "{stdout}");
    assert!(!stdout.contains("WARNING"), "the tuned reference loops are stable: {stdout}");
    // The table and the summary fit a 100-column terminal (every point is in the files).
    let from_table = stdout.lines().skip_while(|l| !l.starts_with("|T| at selected frequencies"));
    let wide: Vec<&str> = from_table.take_while(|l| !l.starts_with("files:")).filter(|l| l.len() > 100).collect();
    assert!(wide.is_empty(), "lines wider than 100 columns: {wide:?}\n{stdout}");
    // Columns at the points nearest 0.5-1-2-5-10-20-50 Hz, each once: 1, 2 and 3 Hz here.
    assert!(
        stdout.lines().any(|l| l.split_whitespace().collect::<Vec<_>>() == ["curve", "1", "Hz", "2", "Hz", "3", "Hz"]),
        "{stdout}"
    );
    // Steps simulated, from the summary line "... N closed-loop steps ...".
    let steps: u64 = stdout
        .lines()
        .find(|l| l.contains("closed-loop steps"))
        .and_then(|l| l.split_whitespace().nth(4))
        .and_then(|w| w.parse().ok())
        .unwrap();
    let log = read_log_file(&d.join("out").join("sweep.mcap")).unwrap();
    assert!(log.complete);
    assert_eq!(log.count(TOPIC_SWEEP), 10); // 5 points x 2 runs
    let n = log.count(TOPIC_PLANT);
    assert_eq!(n, log.count(TOPIC_CONTROLLER));
    assert_eq!(n, log.count(TOPIC_EXCITATION));
    // Every 10th sample of each run: steps/10 rounded up per run (2 runs).
    assert!((n as f64 - steps as f64 / 10.0).abs() <= 2.0, "{n} messages for {steps} steps");
    for f in ["x0", "x0_dot", "x0_ddot", "x1", "x1_dot", "x1_ddot"] {
        assert_eq!(log.column(TOPIC_PLANT, f).len(), n, "{f}");
    }
    for f in ["v_l", "v_n", "v", "health"] {
        assert_eq!(log.column(TOPIC_CONTROLLER, f).len(), n, "{f}");
    }
    let modes = log.text_column(TOPIC_SWEEP, "mode");
    assert_eq!(modes.iter().filter(|m| *m == "hybrid").count(), 5);
    let t_csv = std::fs::read_to_string(d.join("out").join("sweep.csv")).unwrap();
    assert_eq!(t_csv.lines().count(), 6);
    // The sweep messages carry the same |T| as the CSV.
    let tr = log.column(TOPIC_SWEEP, "transmissibility");
    let first_row: Vec<f64> = t_csv.lines().nth(1).unwrap().split(',').skip(1).map(|x| x.parse().unwrap()).collect();
    assert!((tr[0] - first_row[0]).abs() < 1e-12 * first_row[0].abs().max(1.0), "{tr:?} {first_row:?}");
    // Log time only increases through the file.
    let t = &log.log_time_ns[TOPIC_PLANT];
    assert!(t.windows(2).all(|w| w[1] >= w[0]));
    assert!(log.scenario_toml().is_some_and(|s| s.contains("decimation = 10")));
}

#[test]
fn ctrl_c_finishes_the_log_and_says_how_far_it_got() {
    let d = tmp("sigint");
    let child = havis()
        .args(["sweep", "--log-rate", "full", "--out"])
        .arg(d.join("out"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Let it start sweeping (tuning takes well under a second), then interrupt.
    let log_path = d.join("out").join("sweep.partial.mcap");
    let t0 = Instant::now();
    while !log_path.exists() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let pid = child.id().to_string();
    assert!(Command::new("kill").args(["-INT", &pid]).status().unwrap().success());
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(130), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("INTERRUPTED (SIGINT) after"), "{stdout}");
    let log = read_log_file(&log_path).unwrap();
    assert!(log.complete, "the summary must be written on Ctrl-C");
    let points = log.count(TOPIC_SWEEP);
    // The default sweep: every point x every mode x both plants.
    let sw = havis_sim::config::Scenario::default().sweep;
    let total = sw.point_count() * sw.modes.len() * sw.plants.len();
    assert!(points > 0 && points < total, "{points} points");
    assert!(stdout.contains(&format!("INTERRUPTED (SIGINT) after {points} of {total} points")), "{stdout}");
    assert!(Path::new(&d.join("out").join("sweep.partial.csv")).exists());
    assert!(!d.join("out").join("sweep.csv").exists(), "an interrupted sweep leaves no file under a final name");
}

#[test]
fn unwritable_output_and_bad_config_fail_before_any_work() {
    let d = tmp("bad");
    let blocker = d.join("a-file");
    std::fs::write(&blocker, "x").unwrap();
    let t0 = Instant::now();
    let out = havis().args(["sweep", "--out"]).arg(blocker.join("out")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("a-file"), "{err}");
    assert!(String::from_utf8_lossy(&out.stdout).is_empty(), "no work may start");
    assert!(t0.elapsed() < Duration::from_secs(10));

    let cfg = d.join("bad.toml");
    std::fs::write(&cfg, "[plant]\nmass_kg = -72.0\n").unwrap();
    let out = havis().args(["sweep", "--config"]).arg(&cfg).arg("--out").arg(d.join("o2")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("plant.mass_kg") && err.contains("bad.toml:2"), "{err}");
    assert!(!d.join("o2").join("sweep.mcap").exists());

    std::fs::write(&cfg, "[sweep]\nsettle = 3.0\n").unwrap();
    let out = havis().args(["sweep", "--config"]).arg(&cfg).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("sweep.settle"));

    let out = havis().args(["sweep", "--log-rate", "0", "--out"]).arg(d.join("o3")).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--log-rate"));
}

#[test]
fn an_unstable_gain_set_is_shouted_about() {
    let d = tmp("unstable");
    let cfg = d.join("unstable.toml");
    // The paper's Figure 5 set, jerk included: unstable on the reference plant.
    std::fs::write(
        &cfg,
        "[sweep]\nstart_hz = 5.0\nstop_hz = 5.0\nsettle_s = 1.0\nwindow_s = 2.0\nmodes = [\"linear\"]\nplants = [\"nominal\"]\n\
         [controller.gains]\nKp = 1.0\nKv = 1000.0\nKa = 10.0\nKj = 50.0\nKpb = 10285.0\nKvb = 10.0\nKab = -10.0\n",
    )
    .unwrap();
    let out =
        havis().args(["sweep", "--no-log", "--config"]).arg(&cfg).arg("--out").arg(d.join("out")).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("!!! WARNING: the linear loop is UNSTABLE on the nominal plant"), "{stdout}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("UNSTABLE"));
    // The oracle (hybrid-fixed on these gains) cannot be built: left out with the reason,
    // and the curves swept all the same.
    assert!(stdout.contains("!!! no oracle on the nominal plant: controller.hybrid.secondary_path"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("out").join("sweep.json")).unwrap()).unwrap();
    assert_eq!(json["oracle"].as_array().map(Vec::len), Some(0));
    assert_eq!(json["oracle_notes"].as_array().map(Vec::len), Some(1), "{json}");
}
