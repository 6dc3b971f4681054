//! The numerical safety of the real binary: huge or non-finite gains are refused instead of
//! hanging, the stability verdict of large gains is the state-space model's (computed here
//! independently), and every refusal names what the user can change with its range.
//!
//! # Design
//! Every case runs the real binary. Each run has a 10 s guard so that a regression (a loop
//! that spins again) fails the test instead of hanging CI; nothing else is timed. The
//! eigenvalues the verdicts are checked against are computed here from the plant equations
//! (characteristic polynomial of the closed-loop state matrix, Durand-Kerner), sharing no
//! code with the binary's Routh-Hurwitz or eigen-solver.

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use havis_core::params::PlantParams;

/// Longest any single run may take before it is called a hang.
const GUARD: Duration = Duration::from_secs(10);

struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

fn havis(args: &[&str]) -> Run {
    let mut child = Command::new(env!("CARGO_BIN_EXE_havis"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run havis");
    // Drain the pipes on threads so a chatty child cannot block on a full pipe.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > GUARD {
            let _ = child.kill();
            let _ = child.wait();
            panic!("havis {args:?} did not return within {GUARD:?}: it hangs");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    Run { code: status.code().unwrap_or(-1), stdout: t_out.join().unwrap(), stderr: t_err.join().unwrap() }
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("havis-numerics-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

// ---- an independent eigenvalue computation of the analog closed loop ----

#[derive(Clone, Copy, Debug, PartialEq)]
struct C(f64, f64);

impl C {
    fn add(self, o: C) -> C {
        C(self.0 + o.0, self.1 + o.1)
    }
    fn sub(self, o: C) -> C {
        C(self.0 - o.0, self.1 - o.1)
    }
    fn mul(self, o: C) -> C {
        C(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
    }
    fn div(self, o: C) -> C {
        let d = o.0 * o.0 + o.1 * o.1;
        C((self.0 * o.0 + self.1 * o.1) / d, (self.1 * o.0 - self.0 * o.1) / d)
    }
    fn abs(self) -> f64 {
        self.0.hypot(self.1)
    }
}

/// The closed-loop state matrix over `[x1, x1', i]`, derived here from the plant equations
/// `M x1'' = -K x1 - C0 x1' + KE i`, `L i' = V - R i` and the law
/// `V = -(Kp x1 + Kv x1' + Ka x1'' + Kj x1''')` (mass gains; base gains move no pole).
fn closed_loop(p: &PlantParams, kp: f64, kv: f64, ka: f64, kj: f64) -> [[f64; 3]; 3] {
    let (m, c0, k) = (p.mass_kg, p.damping_n_s_per_m, p.stiffness_n_per_m());
    let (ke, r, l) = (p.force_constant_n_per_a, p.resistance_ohm, p.inductance_h);
    let acc = [-k / m, -c0 / m, ke / m]; // x1'' as a row over the state
                                         // x1''' = (-K x1' - C0 x1'' + KE (V - R i) / L) / M, so with V on both sides:
                                         // V (1 + Kj KE / (L M)) = -(Kp x1 + Kv x1' + Ka x1'' + Kj (-K x1' - C0 x1'' - KE R i / L) / M).
    let jerk_wo_v = [-c0 * acc[0] / m, (-k - c0 * acc[1]) / m, (-c0 * acc[2] - ke * r / l) / m];
    let d = 1.0 + kj * ke / (l * m);
    let g: [f64; 3] = std::array::from_fn(|j| {
        let direct = [kp, kv, 0.0][j];
        -(direct + ka * acc[j] + kj * jerk_wo_v[j]) / d
    });
    [[0.0, 1.0, 0.0], acc, [g[0] / l, g[1] / l, (g[2] - r) / l]]
}

/// Eigenvalues of a 3x3 matrix: its characteristic polynomial from trace, principal minors
/// and determinant, then Durand-Kerner iterations and Newton polishing.
fn eigenvalues(a: [[f64; 3]; 3]) -> [C; 3] {
    let tr = a[0][0] + a[1][1] + a[2][2];
    let minor = |i: usize, j: usize| a[i][i] * a[j][j] - a[i][j] * a[j][i];
    let m2 = minor(0, 1) + minor(0, 2) + minor(1, 2);
    let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
    let b = [-det, m2, -tr]; // s^3 + b2 s^2 + b1 s + b0
    let p = |z: C| z.mul(z).mul(z).add(z.mul(z).mul(C(b[2], 0.0))).add(z.mul(C(b[1], 0.0))).add(C(b[0], 0.0));
    let dp = |z: C| z.mul(z).mul(C(3.0, 0.0)).add(z.mul(C(2.0 * b[2], 0.0))).add(C(b[1], 0.0));
    let radius = 2.0 * b[2].abs().max(b[1].abs().sqrt()).max(b[0].abs().cbrt());
    let mut z: [C; 3] = std::array::from_fn(|k| {
        let th = 0.4 + 2.0 * std::f64::consts::PI * k as f64 / 3.0;
        C(0.5 * radius * th.cos(), 0.5 * radius * th.sin())
    });
    for _ in 0..2000 {
        for i in 0..3 {
            let mut den = C(1.0, 0.0);
            for j in 0..3 {
                if j != i {
                    den = den.mul(z[i].sub(z[j]));
                }
            }
            z[i] = z[i].sub(p(z[i]).div(den));
        }
    }
    for zi in z.iter_mut() {
        for _ in 0..3 {
            let d = dp(*zi);
            if d.abs() > 0.0 {
                *zi = zi.sub(p(*zi).div(d));
            }
        }
    }
    z
}

fn gains_arg(kp: f64, kv: f64, ka: f64, kj: f64) -> String {
    format!("Kp={kp:e},Kv={kv:e},Ka={ka:e},Kj={kj:e}")
}

/// `havis analyze --json` for the mass gains; `(stable, poles)`.
fn analyze(kp: f64, kv: f64, ka: f64, kj: f64) -> (bool, Vec<C>) {
    let g = gains_arg(kp, kv, ka, kj);
    let r = havis(&["analyze", "--gains", &g, "--freqs", "1:2:1", "--json"]);
    assert_eq!(r.code, 0, "{g}: {}", r.stderr);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    let poles = v["poles"].as_array().unwrap().iter().map(|p| C(p[0].as_f64().unwrap(), p[1].as_f64().unwrap()));
    (v["stable"].as_bool().unwrap(), poles.collect())
}

/// The binary's verdict and poles against the independent eigenvalues; returns the verdict.
fn check_against_state_space(kp: f64, kv: f64, ka: f64, kj: f64) -> bool {
    let p = PlantParams::REFERENCE;
    let ev = eigenvalues(closed_loop(&p, kp, kv, ka, kj));
    let (stable, poles) = analyze(kp, kv, ka, kj);
    let g = gains_arg(kp, kv, ka, kj);
    assert_eq!(poles.len(), 3, "{g}: every pole is reported: {poles:?}");
    assert_eq!(stable, ev.iter().all(|z| z.0 < 0.0), "{g}: verdict {stable}, state-space eigenvalues {ev:?}");
    let big = ev.iter().map(|z| z.abs()).fold(0.0, f64::max);
    for z in &poles {
        let d = ev.iter().map(|w| w.sub(*z).abs()).fold(f64::INFINITY, f64::min);
        assert!(d <= 1e-6 * big, "{g}: pole {z:?} is not an eigenvalue of the state-space model {ev:?}");
    }
    stable
}

#[test]
fn huge_and_non_finite_gains_are_refused_by_name_with_their_range_not_hung_on() {
    for gain in
        ["Kv=1e305", "Kv=-1e305", "Kp=1e300", "Ka=-1e200", "Kj=1e308", "Kpb=1e305", "Kvb=1e100", "Kab=-1e30", "Kv=1e20"]
    {
        let name = gain.split('=').next().unwrap();
        for lp in ["analog", "digital"] {
            let r = havis(&["analyze", "--loop", lp, "--gains", gain, "--freqs", "1:5:1"]);
            assert_eq!(r.code, 2, "{gain} ({lp}): {}{}", r.stdout, r.stderr);
            assert!(r.stdout.is_empty(), "{gain} ({lp}) printed a result: {}", r.stdout);
            assert!(r.stderr.contains(&format!("gain {name} = ")), "{gain} ({lp}): {}", r.stderr);
            // The range, as two numbers in brackets, with the gain's unit.
            assert!(r.stderr.contains("must be finite and in [-") && r.stderr.contains(" V"), "{}", r.stderr);
        }
    }
    // Non-finite values are refused by the parser, by name.
    for gain in ["Kv=inf", "Kp=-inf", "Ka=nan"] {
        let r = havis(&["analyze", "--loop", "digital", "--gains", gain]);
        assert_eq!(r.code, 2, "{gain}");
        assert!(r.stderr.contains(&gain[..2]) && r.stdout.is_empty(), "{gain}: {}", r.stderr);
    }
}

#[test]
fn config_check_and_sweep_refuse_huge_gains_without_starting() {
    let d = tmp("huge");
    for (key, value) in [("Kv", "1e305"), ("Kp", "-1e300"), ("Ka", "1e7"), ("Kj", "1e6"), ("Kab", "inf")] {
        let cfg = d.join(format!("{key}.toml"));
        std::fs::write(&cfg, format!("[controller.gains]\n{key} = {value}\n")).unwrap();
        let r = havis(&["config", "--check", cfg.to_str().unwrap()]);
        assert_eq!(r.code, 1, "{key} = {value}: {}", r.stdout);
        assert!(r.stderr.contains(&format!("controller.gains.{key}")), "{}", r.stderr);
        assert!(r.stderr.contains("must be"), "{}", r.stderr);
        if value != "inf" {
            assert!(r.stderr.contains("must be in [-"), "the range: {}", r.stderr);
        }
        let out = d.join(format!("out-{key}"));
        let r = havis(&["sweep", "--no-log", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(r.code, 2, "{key} = {value}: {}", r.stdout);
        assert!(r.stderr.contains(&format!("controller.gains.{key}")), "{}", r.stderr);
        assert!(!out.join("sweep.json").exists(), "no sweep may start");
    }
}

#[test]
fn verdict_of_large_gains_is_that_of_the_state_space_eigenvalues() {
    let sets = [
        (2e12, 0.0, 0.0, 0.0),
        (0.0, 1e9, 0.0, 0.0),
        (0.0, 0.0, -1e6, 0.0),
        (0.0, 0.0, 1e6, 0.0),
        (-2e12, 0.0, 0.0, 0.0),
        (0.0, -1e9, 0.0, 0.0),
        (2e12, 1e9, 0.0, 0.0),
        (2e12, 1e9, 1e5, 0.0),
        (2e12, 1e9, -1e6, 0.0),
        (1e15, 1e11, 1e5, 0.0),
        (3e18, 1e12, 0.0, 0.0),
        (0.0, 0.0, 0.0, 1e4),
        (0.0, 1000.0, 10.0, 50.0),
    ];
    let verdicts: Vec<bool> = sets.iter().map(|&(kp, kv, ka, kj)| check_against_state_space(kp, kv, ka, kj)).collect();
    // Kp = 2e12 alone is the case that was reported STABLE with two of its three poles.
    assert!(!verdicts[0]);
    assert!(verdicts.iter().any(|v| *v) && verdicts.iter().any(|v| !*v), "{verdicts:?}");
}

#[test]
fn verdict_agrees_with_the_state_space_eigenvalues_over_a_grid_of_gains() {
    let mut stable = 0;
    let mut total = 0;
    for kp in [-1e9, 0.0, 1e6, 2e12] {
        for kv in [-100.0, 0.0, 500.0, 1e9] {
            for ka in [-1e6, -40.0, 0.0, 10.0, 1e5] {
                for kj in [0.0, 0.05, 1.0] {
                    total += 1;
                    stable += usize::from(check_against_state_space(kp, kv, ka, kj));
                }
            }
        }
    }
    assert!(stable > 0 && stable < total, "{stable} of {total} stable: a one-sided grid");
}

#[test]
fn digital_sampling_rate_error_names_fs_and_its_range() {
    for fs in ["100", "50", "444", "200000", "nan"] {
        let r = havis(&["analyze", "--loop", "digital", "--fs", fs]);
        assert_eq!(r.code, 2, "--fs {fs}");
        assert!(r.stdout.is_empty());
        assert!(r.stderr.contains("--fs = ") && r.stderr.contains("[444.5, 100000] Hz"), "--fs {fs}: {}", r.stderr);
        assert!(!r.stderr.contains("jerk_bandwidth_hz"), "names a setting analyze has no option for: {}", r.stderr);
    }
    let r = havis(&["analyze", "--loop", "digital", "--fs", "444.5", "--freqs", "1:2:1", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}

#[test]
fn simulate_refuses_a_meaningless_duration_with_its_range() {
    let d = tmp("duration");
    for dur in ["1e-9", "0", "0.1", "-3", "4000", "nan"] {
        let out = d.join("out");
        let dur_arg = format!("--duration={dur}");
        let r = havis(&["simulate", "--mode", "linear", "--freq", "10", &dur_arg, "--out", out.to_str().unwrap()]);
        assert_eq!(r.code, 2, "--duration {dur}: {}", r.stdout);
        assert!(r.stderr.contains("duration") && r.stderr.contains("[0.2, 3600] s"), "{}", r.stderr);
        assert!(!r.stdout.contains("NaN") && !out.join("simulate.mcap").exists(), "{}", r.stdout);
    }
    // The minimum scales with the excitation: two periods.
    let r = havis(&["simulate", "--freq", "1", "--duration", "1.5", "--out", d.join("o").to_str().unwrap()]);
    assert!(r.code == 2 && r.stderr.contains("[2, 3600] s at 1 Hz"), "{}", r.stderr);
}

#[test]
fn simulate_warns_about_an_unstable_loop_as_sweep_does() {
    let d = tmp("simulate-unstable");
    let cfg = d.join("fig5.toml");
    std::fs::write(&cfg, "[controller.gains]\nKp = 1.0\nKv = 1000.0\nKa = 10.0\nKj = 50.0\n").unwrap();
    let out = d.join("out");
    let args = ["simulate", "--mode", "linear", "--duration", "0.5", "--config", cfg.to_str().unwrap()];
    let r = havis(&[&args[..], &["--out", out.to_str().unwrap()]].concat());
    assert_eq!(r.code, 0, "{}", r.stderr);
    let line = "!!! WARNING: the linear loop is UNSTABLE on the nominal plant";
    assert!(r.stdout.contains(line) && r.stderr.contains(line), "{}\n{}", r.stdout, r.stderr);
    // A stable set is not warned about.
    std::fs::write(&cfg, "[controller.gains]\nKv = 500.0\n").unwrap();
    let r = havis(&[&args[..], &["--out", out.to_str().unwrap()]].concat());
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(!r.stdout.contains("WARNING") && !r.stderr.contains("WARNING"), "{}", r.stdout);
}

#[test]
fn sweep_curves_carry_the_verdict_and_the_table_says_unstable() {
    let d = tmp("sweep-stable");
    let sweep = "[sweep]\nstart_hz = 5.0\nstop_hz = 5.0\nsettle_s = 1.0\nwindow_s = 2.0\n\
                 modes = [\"uncontrolled\", \"linear\"]\nplants = [\"nominal\"]\n";
    for (gains, linear_stable) in [("Kp = 1.0\nKv = 1000.0\nKa = 10.0\nKj = 50.0\n", false), ("Kv = 500.0\n", true)] {
        let cfg = d.join("s.toml");
        std::fs::write(&cfg, format!("{sweep}[controller.gains]\n{gains}")).unwrap();
        let out = d.join(format!("out-{linear_stable}"));
        let r = havis(&["sweep", "--no-log", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
        let curves = json["curves"].as_array().unwrap();
        assert_eq!(curves.len(), 2);
        for c in curves {
            let expect = c["mode"] == "uncontrolled" || linear_stable;
            assert_eq!(c["stable"], expect, "{c}");
        }
        let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let row: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("{name}: {header:?}"));
        assert_eq!(row[col("stable_uncontrolled_nominal")], "1");
        assert_eq!(row[col("stable_linear_nominal")], if linear_stable { "1" } else { "0" });
        // The printed table (a row per curve): UNSTABLE on the unstable loop's row only.
        let row_of = |name: &str| {
            r.stdout
                .lines()
                .find(|l| l.split_whitespace().next() == Some(name))
                .unwrap_or_else(|| panic!("a table row of {name}: {}", r.stdout))
        };
        let linear = row_of("linear_nominal");
        assert_eq!(linear.contains("UNSTABLE"), !linear_stable, "{linear}");
        assert!(!row_of("uncontrolled_nominal").contains("UNSTABLE"), "{}", r.stdout);
    }
}
