//! `havis config` as users run it: the default round-trips through --check, errors are located.

use std::process::Command;

fn havis(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_havis")).args(args).output().expect("run havis");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn tmp_file(name: &str, text: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("havis-config-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn printed_default_checks_ok() {
    let (code, toml, err) = havis(&["config", "--print-default"]);
    assert_eq!(code, 0, "{err}");
    assert!(toml.contains("rate_hz = 2000.0"));
    let p = tmp_file("default.toml", &toml);
    let (code, out, err) = havis(&["config", "--check", p.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    // The default sweep runs every mode.
    let modes = havis_core::controller::Mode::ALL.len();
    assert!(out.contains(&format!("ok (100 points 0.5..50 Hz x {modes} modes x 2 plants, fs 2000 Hz)")), "{out}");
}

#[test]
fn check_prints_the_first_error_with_file_line_and_key() {
    let p = tmp_file("bad.toml", "[plant]\nmass_kg = 72.0\ndamping_n_s_per_m = -1.0\nmas_kg = 3\n");
    let (code, out, err) = havis(&["config", "--check", p.to_str().unwrap()]);
    assert_eq!(code, 1, "{out}");
    // Unknown keys are found by the parser, before the range checks.
    assert!(err.contains("bad.toml:4:1: plant.mas_kg: unknown field `mas_kg`"), "{err}");
    let p = tmp_file("range.toml", "[sampling]\nrate_hz = 40000.0\n");
    let (code, _, err) = havis(&["config", "--check", p.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("range.toml:2:11: sampling.rate_hz: = 40000: must be in [1000, 20000] Hz"), "{err}");
    let (code, _, err) = havis(&["config", "--check", "/nonexistent/x.toml"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent/x.toml: cannot read"), "{err}");
}

#[test]
fn config_needs_an_action() {
    let (code, _, _) = havis(&["config"]);
    assert_eq!(code, 2);
}
