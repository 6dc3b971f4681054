//! Reliability through the real binary: validation that agrees with the run, stops honoured
//! inside long points, the one output rule, one run per `--out`, flags used or refused.
//! Every child is bounded in time and killed and reaped at the end of its test.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_havis");

/// How long a signalled run may take to exit: 10 s. The runs below would take hours without
/// the stop checks inside their points (a 3600 s settling per point); 10 s leaves room for a
/// loaded CI machine, where the measured exit is 20-60 ms.
const STOP_BOUND: Duration = Duration::from_secs(10);

fn havis() -> Command {
    Command::new(BIN)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("havis-rel-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

struct Proc(Option<Child>);

impl Proc {
    fn start(cmd: &mut Command) -> Self {
        Self(Some(cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()))
    }
    fn running(&mut self) -> bool {
        self.0.as_mut().unwrap().try_wait().unwrap().is_none()
    }
    fn signal(&self, sig: &str) {
        let pid = self.0.as_ref().unwrap().id().to_string();
        assert!(Command::new("kill").args([&format!("-{sig}"), &pid]).status().unwrap().success());
    }
    fn finish(mut self, limit: Duration) -> Output {
        let t = Instant::now();
        while self.running() && t.elapsed() < limit {
            std::thread::sleep(Duration::from_millis(10));
        }
        let overran = self.running();
        let mut ch = self.0.take().unwrap();
        let _ = ch.kill();
        let out = ch.wait_with_output().unwrap();
        assert!(!overran, "still running after {limit:?}; stderr:\n{}", text(&out.stderr));
        out
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(ch) = self.0.as_mut() {
            let _ = ch.kill();
            let _ = ch.wait();
        }
    }
}

/// A scenario: the small sweep below with extra TOML lines in `[sweep]` and `[plant]`.
fn scenario(d: &Path, name: &str, sweep_extra: &str, plant_extra: &str) -> PathBuf {
    let p = d.join(name);
    let text = format!(
        "[sweep]\nstart_hz = 5.0\nstop_hz = 6.0\nwindow_s = 1.0\nmodes = [\"linear\"]\n\
         plants = [\"nominal\"]\n{sweep_extra}\n[plant]\n{plant_extra}\n[uncertainty]\nsamples = 2\n\
         freq_hz = [5.0, 6.0]\n"
    );
    std::fs::write(&p, text).unwrap();
    p
}

/// Wait until `path` exists (the run took its lock / started writing), bounded.
fn wait_for(p: &mut Proc, path: &Path) {
    let t = Instant::now();
    while !path.exists() {
        assert!(p.running(), "{} never appeared: the process ended first", path.display());
        assert!(t.elapsed() < Duration::from_secs(60), "{} never appeared", path.display());
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn config_check_accepts_exactly_what_sweep_accepts() {
    let d = tmp("agree");
    // Seeded choices of keys the issue found disagreeing, and plain ones; 14 scenarios.
    // One value in four of each key is one the issue found mishandled.
    let step = ["1.0", "1e-20", "1.0", "-1.0"];
    let settle = ["1.0", "2.0", "1e7", "0.5"];
    let mass = ["72.0", "1e300", "80.0", "60.0"];
    let pressure = ["219000.0", "1e300", "250000.0", "200000.0"];
    let mut x = 0x2545_f491_4f6c_dd1du64;
    let mut pick = |n: usize| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % n as u64) as usize
    };
    let (mut accepted, mut refused) = (0, 0);
    for case in 0..14 {
        let (st, se, m, p) = (step[pick(4)], settle[pick(4)], mass[pick(4)], pressure[pick(4)]);
        let cfg = scenario(
            &d,
            &format!("c{case}.toml"),
            &format!("step_hz = {st}\nsettle_s = {se}"),
            &format!("mass_kg = {m}\npressure_pa = {p}"),
        );
        let check = havis().args(["config", "--check"]).arg(&cfg).output().unwrap();
        let out = d.join(format!("o{case}"));
        let run = Proc::start(havis().args(["sweep", "--no-log", "--config"]).arg(&cfg).arg("--out").arg(&out));
        let run = run.finish(Duration::from_secs(120));
        let what = format!("step {st}, settle {se}, mass {m}, pressure {p}");
        assert_eq!(
            check.status.success(),
            run.status.success(),
            "{what}: check {:?} ({}{}), sweep {:?} ({})",
            check.status,
            text(&check.stdout),
            text(&check.stderr),
            run.status,
            text(&run.stderr)
        );
        if check.status.success() {
            accepted += 1;
        } else {
            refused += 1;
            // A refusal is an error naming a key, never a crash (101 is a panic).
            assert_eq!(run.status.code(), Some(2), "{what}: {}", text(&run.stderr));
            let err = text(&check.stderr);
            assert!(err.contains("sweep.") || err.contains("plant.") || err.contains("controller."), "{what}: {err}");
            assert!(!err.contains("00000000000"), "{what}: numbers printed compactly: {err}");
        }
    }
    assert!(accepted > 0 && refused > 0, "both outcomes exercised: {accepted} accepted, {refused} refused");
    std::fs::remove_dir_all(&d).ok();
}

/// Every numeric key of the reference scenario (inline tables and arrays included), as a
/// path of table keys and array indices, with its reference value.
fn numeric_keys(v: &toml::Value, path: &mut Vec<String>, out: &mut Vec<(Vec<String>, toml::Value)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                path.push(k.clone());
                numeric_keys(x, path, out);
                path.pop();
            }
        }
        toml::Value::Array(a) if a.iter().all(|x| x.is_integer() || x.is_float()) => {
            for (i, x) in a.iter().enumerate() {
                path.push(i.to_string());
                numeric_keys(x, path, out);
                path.pop();
            }
        }
        toml::Value::Integer(_) | toml::Value::Float(_) => out.push((path.clone(), v.clone())),
        _ => {}
    }
}

fn set_path(v: &mut toml::Value, path: &[String], x: toml::Value) {
    let slot = path.iter().fold(v, |v, k| match v {
        toml::Value::Array(a) => &mut a[k.parse::<usize>().unwrap()],
        v => v.get_mut(k).unwrap(),
    });
    *slot = x;
}

/// Any JSON null outside the references that did not run (`oracle`, `oracle_ratio` with
/// `sweep.oracle = false`): a NaN or infinity the writer could not write as a number.
fn null_at(v: &serde_json::Value, at: &str) -> Option<String> {
    match v {
        serde_json::Value::Null => Some(at.to_owned()),
        serde_json::Value::Array(a) => a.iter().enumerate().find_map(|(i, x)| null_at(x, &format!("{at}[{i}]"))),
        // A curve that says why it measures nothing (`unresolved`) has no numbers to hold.
        serde_json::Value::Object(o) if o.get("unresolved").is_some_and(|u| u.is_string()) => None,
        serde_json::Value::Object(o) => o
            .iter()
            .filter(|(k, _)| {
                !matches!(k.as_str(), "oracle" | "oracle_ratio" | "interrupted_by") && !k.ends_with("_summary")
            })
            .find_map(|(k, x)| null_at(x, &format!("{at}.{k}"))),
        _ => None,
    }
}

/// The property of the issue, over every numeric key: set one key of a small valid scenario
/// to an extreme-but-finite value (huge, tiny, zero, negative; two seeded picks a key, and
/// the `[sensors] adc_full_scale_mps2 = 1e300` of the issue), run `config --check` and the
/// commands that read the key's table (sweep always; evaluate for `[sensors]`, `[evaluate]`,
/// `[excitation]`; robustness for `[uncertainty]`), and require: both accept or both refuse;
/// a refusal is exit 2 with the key (or, for a distribution's bound, its sibling; for a plant
/// no gain tuning can hold, the plant key or `controller.gains.tune_at_hz`) named; an
/// accepted run's JSON holds no null where a number belongs (the 1e300 ADC crashed evaluate,
/// 1e30 gave NaN), except in a curve that says why it measures nothing (`unresolved`).
#[test]
fn config_check_agrees_with_the_commands_on_extremes_of_every_numeric_key() {
    let d = tmp("extremes");
    let default: toml::Value =
        toml::from_str(&text(&havis().args(["config", "--print-default"]).output().unwrap().stdout)).unwrap();
    let base_overlay: toml::Value = toml::from_str(
        "[sweep]\nstart_hz = 5.0\nstop_hz = 6.0\nstep_hz = 0.5\nwindow_s = 2.0\nsettle_s = 1.0\n\
         modes = [\"linear\"]\nplants = [\"nominal\"]\noracle = false\n[logging]\nmcap = false\n\
         [evaluate]\nsettle_s = 1.0\nduration_s = 12.5\nsensors = \"scenario\"\nmodes = [\"linear\"]\n\
         plants = [\"nominal\"]\n[uncertainty]\nsamples = 2\nfreq_hz = [5.0, 6.0]\n",
    )
    .unwrap();
    let mut base = default.clone();
    for (sec, t) in base_overlay.as_table().unwrap() {
        for (k, v) in t.as_table().unwrap() {
            base[sec.as_str()].as_table_mut().unwrap().insert(k.clone(), v.clone());
        }
    }
    let mut keys = Vec::new();
    numeric_keys(&base, &mut Vec::new(), &mut keys);
    assert!(keys.len() > 80, "every numeric key: {}", keys.len());
    let floats = [1e300, -1e300, 1e-300, -1e-300, 0.0, -1.0, 1e30, 1e-30, 1e9, 1e-9];
    let ints = [0i64, -1, i64::MAX, 1_000_000_000, 4_294_967_297];
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let mut pick = |n: usize| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % n as u64) as usize
    };
    let mut cases: Vec<(Vec<String>, toml::Value)> = Vec::new();
    for (path, v) in &keys {
        for _ in 0..2 {
            let value = if v.is_integer() {
                toml::Value::Integer(ints[pick(ints.len())])
            } else {
                toml::Value::Float(floats[pick(floats.len())])
            };
            cases.push((path.clone(), value));
        }
    }
    cases.push((vec!["sensors".into(), "adc_full_scale_mps2".into()], toml::Value::Float(1e300)));
    let (mut runs, mut refused) = (0, 0);
    for (n, (path, value)) in cases.iter().enumerate() {
        let mut doc = base.clone();
        set_path(&mut doc, path, value.clone());
        let cfg = d.join(format!("c{n}.toml"));
        std::fs::write(&cfg, toml::to_string(&doc).unwrap()).unwrap();
        let key: Vec<&str> = path.iter().map(String::as_str).filter(|k| k.parse::<usize>().is_err()).collect();
        let key = key.join(".");
        let what = format!("{key} = {value}");
        let check = havis().args(["config", "--check"]).arg(&cfg).output().unwrap();
        let mut commands = vec![("sweep", "sweep.json")];
        match path[0].as_str() {
            "sensors" | "evaluate" | "excitation" => commands.push(("evaluate", "evaluate.json")),
            "uncertainty" => commands.push(("robustness", "robustness.json")),
            _ => {}
        }
        for (cmd, json) in commands {
            runs += 1;
            let out = d.join(format!("o{n}-{cmd}"));
            let run = Proc::start(havis().arg(cmd).arg("--config").arg(&cfg).arg("--out").arg(&out))
                .finish(Duration::from_secs(120));
            assert_eq!(
                check.status.success(),
                run.status.success(),
                "{what}: check {:?} ({}{}), {cmd} {:?} ({})",
                check.status,
                text(&check.stdout),
                text(&check.stderr),
                run.status,
                text(&run.stderr)
            );
            if run.status.success() {
                let j: serde_json::Value =
                    serde_json::from_str(&std::fs::read_to_string(out.join(json)).unwrap()).unwrap();
                assert_eq!(null_at(&j, ""), None, "{what}: {cmd} wrote a null (NaN or inf) where a number belongs");
            } else {
                refused += 1;
                assert_eq!(run.status.code(), Some(2), "{what}: {cmd}: {}", text(&run.stderr));
                let err = text(&check.stderr);
                let sibling = key.starts_with("uncertainty.") && err.contains(&format!("{}.", path[..2].join(".")));
                assert!(
                    err.contains(&key) || sibling || err.contains("controller.gains.tune_at_hz"),
                    "{what}: the refusal names the key: {err}"
                );
                assert!(!err.contains("00000000000"), "{what}: numbers printed compactly: {err}");
            }
            std::fs::remove_dir_all(&out).ok();
        }
    }
    assert!(refused > 0 && refused < runs, "both outcomes exercised: {refused} of {runs} refused");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_signal_inside_a_long_point_stops_every_command_and_keeps_the_complete_run() {
    let d = tmp("long");
    // Long single steps: a 3600 s settling per point (7.2 M samples), the most validation
    // allows; simulate and evaluate with their longest durations.
    let long = scenario(&d, "long.toml", "step_hz = 1.0\nsettle_s = 3600.0", "");
    let small = scenario(&d, "small.toml", "step_hz = 1.0\nsettle_s = 1.0", "");
    let cases: [(&str, Vec<&str>, &[&str], &str); 4] = [
        ("sweep", vec!["sweep"], &["sweep.json", "sweep.csv"], "sweep.partial.json"),
        ("robustness", vec!["robustness"], &["robustness.json", "robustness.csv"], "robustness.partial.json"),
        ("simulate", vec!["simulate"], &["simulate.mcap"], "simulate.partial.mcap"),
        ("evaluate", vec!["evaluate"], &["evaluate.mcap"], "evaluate.partial.mcap"),
    ];
    for (i, (name, args, finals, partial)) in cases.into_iter().enumerate() {
        let out = d.join(name);
        // A complete run first: its files must survive the interrupted one.
        let mut first = havis();
        first.args(&args).arg("--config").arg(&small).arg("--out").arg(&out);
        if name == "simulate" {
            first.args(["--duration", "1"]);
        }
        if name == "evaluate" {
            first.args(["--duration", "20"]);
        }
        let o = Proc::start(&mut first).finish(Duration::from_secs(300));
        assert!(o.status.success(), "{name}: {}", text(&o.stderr));
        let before: Vec<Vec<u8>> = finals.iter().map(|f| std::fs::read(out.join(f)).unwrap()).collect();
        let mut cmd = havis();
        cmd.args(&args).arg("--config").arg(&long).arg("--out").arg(&out);
        if name == "simulate" {
            cmd.args(["--duration", "3600"]);
        }
        if name == "evaluate" {
            cmd.args(["--duration", "86400"]);
        }
        let mut p = Proc::start(&mut cmd);
        wait_for(&mut p, &out.join(".havis.lock"));
        std::thread::sleep(Duration::from_millis(300));
        let sig = ["TERM", "INT", "HUP", "TERM"][i];
        p.signal(sig);
        let o = p.finish(STOP_BOUND);
        let code = o.status.code();
        assert!(matches!(code, Some(143 | 130 | 129)), "{name}: {code:?} {}", text(&o.stderr));
        for (f, b) in finals.iter().zip(&before) {
            assert_eq!(&std::fs::read(out.join(f)).unwrap(), b, "{name}: the complete run's {f} was replaced");
        }
        assert!(out.join(partial).exists(), "{name}: no {partial}: {:?}", names(&out));
        assert!(!out.join(".havis.lock").exists(), "{name}: the lock outlived its run");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_second_run_on_one_out_is_refused_by_name_and_pid() {
    let d = tmp("two");
    let long = scenario(&d, "long.toml", "step_hz = 1.0\nsettle_s = 3600.0", "");
    for cmd in ["sweep", "robustness", "evaluate", "simulate"] {
        let out = d.join(cmd);
        let extra: &[&str] = match cmd {
            "simulate" => &["--duration", "3600"],
            "evaluate" => &["--duration", "86400"],
            _ => &[],
        };
        let mut p = Proc::start(havis().arg(cmd).args(extra).arg("--config").arg(&long).arg("--out").arg(&out));
        wait_for(&mut p, &out.join(".havis.lock"));
        let o = havis().arg(cmd).args(extra).arg("--config").arg(&long).arg("--out").arg(&out).output().unwrap();
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {err}");
        assert!(err.contains(&out.display().to_string()) && err.contains("pid "), "{cmd}: {err}");
        assert!(!err.contains("probe"), "{cmd}: {err}");
        p.signal("TERM");
        let o = p.finish(STOP_BOUND);
        assert!(o.status.code() == Some(143), "{cmd}: the first run goes on untouched: {}", text(&o.stderr));
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn flags_that_would_do_nothing_or_be_ignored_are_refused() {
    let d = tmp("flags");
    let cfg = scenario(&d, "small.toml", "step_hz = 1.0\nsettle_s = 1.0", "");
    let cases: [(&[&str], &str); 4] = [
        (&["robustness", "--plant", "18446744073709551615"], "must be in [0, 1]"),
        (&["live", "--subscribers", "100"], "--subscribers 100"),
        (&["live", "--clock", "realtime", "--duration", "0.0001"], "a run of 0 samples"),
        (&["live", "plant", "--subscribers", "0"], "must be in [1, "),
    ];
    for (args, want) in cases {
        let mut c = havis();
        c.args(args).arg("--out").arg(d.join("o"));
        if args[0] == "robustness" {
            c.arg("--config").arg(&cfg);
        }
        if args[1] == "plant" {
            c = havis();
            c.args(args);
        }
        let o = c.output().unwrap();
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn live_that_fails_leaves_no_final_log_and_no_digest() {
    let d = tmp("live-fail");
    // A complete run first, then one whose plant gives up at once.
    let o = havis().args(["live", "--steps", "200", "--out"]).arg(&d).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let before = std::fs::read(d.join("live.mcap")).unwrap();
    let p = Proc::start(havis().args(["live", "--timeout-ms", "0", "--out"]).arg(&d));
    let o = p.finish(Duration::from_secs(120));
    if !o.status.success() {
        assert!(!text(&o.stdout).contains("digest: "), "a failed run prints no digest: {}", text(&o.stdout));
        assert_eq!(std::fs::read(d.join("live.mcap")).unwrap(), before, "the complete run's log was replaced");
    }
    assert!(!names(&d).iter().any(|n| n.starts_with(".live-")), "staging left: {:?}", names(&d));
    std::fs::remove_dir_all(&d).ok();
}
