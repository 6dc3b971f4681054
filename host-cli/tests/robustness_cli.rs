//! `havis robustness` end to end: the files, the same bits on 1 thread and on all of them,
//! a plant re-run alone, Ctrl-C keeping the finished plants, and bad input refused before any
//! work.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Four frequencies, 1 s settle and 1 s window: tens of milliseconds a plant.
const SMALL: &str = r#"
[sweep]
start_hz = 1.0
step_hz = 1.0
settle_s = 1.0
window_s = 1.0
[uncertainty]
samples = 12
freq_hz = [1.0, 5.0, 10.0, 30.0]
spec_band_hz = [1.0, 30.0]
spec_max_t = 0.5
"#;

fn havis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_havis"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("havis-cli-robustness-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&str], cfg: &std::path::Path, out: &std::path::Path) -> String {
    let o = havis().arg("robustness").args(args).arg("--config").arg(cfg).arg("--out").arg(out).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    stdout
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn one_thread_and_every_thread_write_the_same_files() {
    let d = tmp("threads");
    let cfg = d.join("small.toml");
    std::fs::write(&cfg, SMALL).unwrap();
    let stdout = run(&["--threads", "1"], &cfg, &d.join("one"));
    assert!(stdout.contains("on 1 thread(s)"), "{stdout}");
    run(&[], &cfg, &d.join("all"));
    for f in ["robustness.json", "robustness.csv"] {
        let (a, b) = (std::fs::read(d.join("one").join(f)).unwrap(), std::fs::read(d.join("all").join(f)).unwrap());
        assert!(!a.is_empty());
        assert!(a == b, "{f} differs between 1 thread and all threads");
    }
    assert!(std::fs::metadata(d.join("all").join("robustness.png")).unwrap().len() > 10_000);
    let r = json(&d.join("all").join("robustness.json"));
    assert_eq!(r["plants_done"], 12);
    assert_eq!(r["completed"], true);
    let csv = std::fs::read_to_string(d.join("all").join("robustness.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "a header and one row per frequency");
    assert!(csv.starts_with("freq_hz,p5_uncontrolled,p50_uncontrolled,p95_uncontrolled,nominal_uncontrolled,"));
    for m in r["modes"].as_array().unwrap() {
        let name = m["mode"].as_str().unwrap();
        // Every plant is counted or listed as excluded, with its reason.
        let excluded = m["excluded"].as_array().unwrap();
        assert_eq!(m["counted"].as_u64().unwrap() + excluded.len() as u64, 12, "{name}");
        if name == "fxlms" {
            // The FIR adapts from a nominal secondary path within this test's 1 s settling:
            // on some drawn plants its divergence guard trips; those are listed as faulted
            // (measured: 6 of 12), never averaged into the bands.
            assert!(excluded.iter().all(|x| x["reason"] == "faulted"), "{excluded:?}");
        } else {
            assert_eq!(m["counted"], 12, "{name}: the default spread keeps every tuned loop stable");
        }
        let (p5, p50, p95) = (m["p5"].as_array().unwrap(), m["p50"].as_array().unwrap(), m["p95"].as_array().unwrap());
        for i in 0..4 {
            let (a, b, c) = (p5[i].as_f64().unwrap(), p50[i].as_f64().unwrap(), p95[i].as_f64().unwrap());
            assert!(a <= b && b <= c && a > 0.0, "{name} at {i}: {a} {b} {c}");
        }
        assert_eq!(m["max_t"].as_array().unwrap().len() as u64, m["counted"].as_u64().unwrap());
        let q = &m["max_t_quantiles"];
        assert!(q["p50"].as_f64().unwrap() <= q["p95"].as_f64().unwrap());
        assert!(stdout.contains(&format!("{name:<13} max |T|")), "{stdout}");
    }
    // The passive plant never meets |T| <= 0.5 over 1-30 Hz; the hybrid does on every plant here.
    let by_name = |n: &str| r["modes"].as_array().unwrap().iter().find(|m| m["mode"] == n).unwrap().clone();
    assert_eq!(by_name("uncontrolled")["pass_fraction"], 0.0);
    assert_eq!(by_name("hybrid")["pass_fraction"], 1.0);
}

#[test]
fn the_worst_plant_re_runs_alone_with_the_same_numbers() {
    let d = tmp("worst");
    let cfg = d.join("small.toml");
    std::fs::write(&cfg, SMALL).unwrap();
    run(&[], &cfg, &d.join("all"));
    let r = json(&d.join("all").join("robustness.json"));
    let worst = &r["modes"][2]["worst"];
    let i = worst["index"].as_u64().unwrap();
    let stdout = run(&["--plant", &i.to_string()], &cfg, &d.join("one"));
    assert!(stdout.contains("1 plant(s)"), "{stdout}");
    let one = json(&d.join("one").join("robustness.json"));
    assert_eq!(one["first_index"], i);
    assert_eq!(one["modes"][2]["worst"]["params"], worst["params"]);
    assert_eq!(one["modes"][2]["p50"], worst["transmissibility"], "a single plant's band is its own curve");
}

#[test]
fn ctrl_c_keeps_the_finished_plants() {
    let d = tmp("sigint");
    let cfg = d.join("many.toml");
    std::fs::write(&cfg, SMALL.replace("samples = 12", "samples = 5000")).unwrap();
    let mut child = havis()
        .arg("robustness")
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(d.join("out"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The population line is printed just before the plants start.
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let t0 = Instant::now();
    for l in lines.by_ref() {
        if l.unwrap().contains("plant(s) from seed") || t0.elapsed() > Duration::from_secs(60) {
            break;
        }
    }
    std::thread::sleep(Duration::from_millis(800));
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let status = child.wait().unwrap();
    let stdout = rest.join("\n");
    assert_eq!(status.code(), Some(130), "{stdout}");
    // Interrupted: the partial files, saying so; nothing final-named.
    assert!(!d.join("out").join("robustness.json").exists());
    let r = json(&d.join("out").join("robustness.partial.json"));
    assert_eq!((r["complete"].clone(), r["interrupted_by"].clone()), (false.into(), "SIGINT".into()));
    let done = r["plants_done"].as_u64().unwrap();
    assert!(done > 0 && done < 5000, "{done}");
    assert_eq!(r["completed"], false);
    assert_eq!(r["modes"][1]["max_t"].as_array().unwrap().len() as u64, done);
    assert!(stdout.contains(&format!("INTERRUPTED after {done} of 5000 plants")), "{stdout}");
}

#[test]
fn bad_input_is_refused_before_any_work() {
    let d = tmp("bad");
    let t0 = Instant::now();
    let out = havis().args(["robustness", "--samples", "0", "--out"]).arg(d.join("o")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--samples 0") && err.contains("uncertainty.samples") && err.contains("[1, 1000000]"),
        "{err}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).is_empty(), "no work may start");

    // A distribution that can reach a negative payload: refused by key and line.
    let cfg = d.join("negative.toml");
    std::fs::write(&cfg, "[uncertainty]\nmass_kg = { dist = \"normal\", sd = 40.0, unit = \"absolute\" }\n").unwrap();
    let out = havis().args(["robustness", "--config"]).arg(&cfg).arg("--out").arg(d.join("o")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("negative.toml:2:") && err.contains("uncertainty.mass_kg.sd"), "{err}");
    assert!(err.contains("must be finite and > 0"), "{err}");

    let blocker = d.join("a-file");
    std::fs::write(&blocker, "x").unwrap();
    let out = havis().args(["robustness", "--out"]).arg(blocker.join("out")).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("a-file"));
    assert!(String::from_utf8_lossy(&out.stdout).is_empty(), "no work may start");
    assert!(t0.elapsed() < Duration::from_secs(10));
}
