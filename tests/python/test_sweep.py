"""havis.sweep: the CLI's sweep from Python, checked against the closed form, against
`havis sweep` itself, and for a released GIL."""

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import havis

# Independent points from rest (settle 5 s, window 2 s: the reference) at 6 frequencies,
# two modes on both plants, the accelerometer noise off: what is compared with the closed
# form is the loop's dynamics, as in tests/tests/sweep_vs_analysis.rs. (With the reference
# noise on, one realisation moves the linear law's 34-42 Hz points by up to 2.5 % against the
# closed form: seeds 1-6, with either noise generator; every point uses the same seed, so the
# error is one smooth curve, not independent per point.)
CLOSED_FORM_TOML = """
[sweep]
start_hz = 2.0
stop_hz = 42.0
step_hz = 8.0
modes = ["uncontrolled", "linear"]
plants = ["nominal", "drifted"]
form = "independent"

[sensors]
noise_rms_mps2 = 0.0
"""

# One continuous hybrid run over the reference grid (100 points x 7 s = 1.4 M steps, ~1.5 s
# on one core), without the oracle's run: one run of the continuous form keeps a single
# rayon worker busy, so a second call in another thread has a core of its own.
ONE_RUN_TOML = """
[sweep]
modes = ["hybrid"]
plants = ["nominal"]
form = "continuous"
oracle = false
"""

# The oracle beside two curves on both plants: 11 points 2-42 Hz (every ratio band holds
# some), 2 s settling, 1 s window; six runs of 33 s, a fraction of a second.
ORACLE_TOML = """
[sweep]
start_hz = 2.0
stop_hz = 42.0
step_hz = 4.0
settle_s = 2.0
window_s = 1.0
modes = ["hybrid", "hybrid-fixed"]
plants = ["nominal", "drifted"]
"""


def test_sweep_agrees_with_the_closed_form():
    # Lock-in estimate vs the digital loop's closed-form |T| (docs/reference-experiment.md asks 1 %).
    # Uncontrolled: no controller, so only the lock-in's residual transient: < 1e-6.
    # Linear: the ADC's and DAC's quantisation through the controller (0.03 % measured at
    # Kv = 500): < 1 %, except where the tuned loop cancels |T| to < 1e-3 (10 Hz, nominal),
    # where the estimate is quantisation over a zero.
    r = havis.sweep(CLOSED_FORM_TOML)
    # 4 curves, 6 points each; the oracle on the 2 plants counted apart.
    assert r["completed"] and r["points_done"] == r["points_total"] == 24
    assert r["oracle_points_done"] == r["oracle_points_total"] == 12 and not r["oracle_notes"]
    f = r["freq_hz"]
    assert np.array_equal(f, [2.0, 10.0, 18.0, 26.0, 34.0, 42.0])
    assert sorted(r["curves"]) == ["linear_drifted", "linear_nominal", "uncontrolled_drifted", "uncontrolled_nominal"]
    assert r["tuned_gains"] is not None and set(r["tuned_gains"]) == {"Kp", "Kv", "Ka", "Kj", "Kpb", "Kvb", "Kab"}
    for name, plant in [("nominal", havis.Plant()), ("drifted", havis.Plant().drifted())]:
        u = havis.analyze(None, f, plant=plant, loop="digital")["transmissibility"]
        assert np.allclose(r["curves"][f"uncontrolled_{name}"], u, rtol=1e-6, atol=0)
        lin = havis.analyze(r["tuned_gains"], f, plant=plant, loop="digital")["transmissibility"]
        keep = lin > 1e-3
        assert keep.sum() >= 5
        assert np.allclose(r["curves"][f"linear_{name}"][keep], lin[keep], rtol=1e-2, atol=0)


def test_sweep_equals_the_cli_sweep(havis_cli, small_sweep_toml, tmp_path):
    out = tmp_path / "out"
    subprocess.run([str(havis_cli), "sweep", "--config", str(small_sweep_toml), "--out", str(out), "--no-log"],
                   check=True, capture_output=True)
    cli = json.loads((out / "sweep.json").read_text())
    tuned = json.loads((out / "tuned_gains.json").read_text())
    py = havis.sweep(small_sweep_toml)
    assert list(py["freq_hz"]) == cli["freq_hz"]
    for c in cli["curves"]:
        # Same Rust function, deterministic (seeded noise): identical to JSON rounding.
        np.testing.assert_allclose(py["curves"][f"{c['mode']}_{c['plant']}"], c["transmissibility"], rtol=1e-15)
    assert py["tuned_gains"] == pytest.approx(tuned["by_name"], rel=1e-15)


def test_the_oracle_ratios_are_the_cli_sweeps(havis_cli, tmp_path):
    cfg = tmp_path / "oracle.toml"
    cfg.write_text(ORACLE_TOML)
    out = tmp_path / "out"
    subprocess.run([str(havis_cli), "sweep", "--config", str(cfg), "--out", str(out), "--no-log"],
                   check=True, capture_output=True)
    cli = json.loads((out / "sweep.json").read_text())
    py = havis.sweep(ORACLE_TOML)
    assert (py["points_total"], py["oracle_points_total"]) == (4 * 11, 2 * 11)
    assert py["ratio_bands_hz"] == [[1.0, 3.0], [3.0, 10.0], [10.0, 30.0], [30.0, 50.0]]
    assert sorted(py["oracle"]) == ["drifted", "nominal"]
    for o in cli["oracle"]:
        assert o["mode"] == "hybrid-fixed"
        np.testing.assert_array_equal(py["oracle"][o["plant"]], o["transmissibility"])
    names = sorted(f"{c['mode']}_{c['plant']}" for c in cli["curves"])
    assert sorted(py["oracle_ratio"]) == sorted(py["fixed_ratio"]) == names
    for c in cli["curves"]:
        name = f"{c['mode']}_{c['plant']}"
        # The same Rust result through JSON (shortest round-trip floats): equal bits.
        np.testing.assert_array_equal(py["oracle_ratio"][name], c["oracle_ratio"])
        np.testing.assert_array_equal(py["fixed_ratio"][name], c["fixed_ratio"])
        for key in ("oracle_summary", "fixed_summary"):
            s, want = py[key][name], c[key]
            assert (s["max"], s["max_hz"]) == (want["max"], want["max_hz"]), (name, key)
            np.testing.assert_array_equal(s["band_ratio"], want["band_ratio"])
        # Consistent with the curves: the ratio is |T| over the oracle's on the same plant.
        np.testing.assert_array_equal(
            py["oracle_ratio"][name], py["curves"][name] / py["oracle"][c["plant"]]
        )
    # On the nominal plant the nominal design is the truth: hybrid-fixed is the oracle.
    assert np.all(py["oracle_ratio"]["hybrid-fixed_nominal"] == 1.0)
    assert py["oracle_summary"]["hybrid-fixed_nominal"]["max"] == 1.0
    # On the drifted plant it is not (measured 22.7x at 22 Hz here; asserted > 2 somewhere).
    assert py["oracle_summary"]["hybrid-fixed_drifted"]["max"] > 2.0
    # The CSV carries the same per frequency.
    rows = (out / "sweep.csv").read_text().splitlines()
    header = rows[0].split(",")
    col = [float(r.split(",")[header.index("oracle_ratio_hybrid_drifted")]) for r in rows[1:]]
    np.testing.assert_array_equal(col, py["oracle_ratio"]["hybrid_drifted"])
    assert "T_oracle_nominal" in header and "fixed_ratio_hybrid_nominal" in header


def test_default_scenario_is_the_reference():
    # sweep() uses the reference grid 0.5..50 Hz (100 points); one cheap mode to keep it short.
    r = havis.sweep(modes=["uncontrolled"], plants=["nominal"], form="independent")
    f = r["freq_hz"]
    assert len(f) == 100 and f[0] == 0.5 and f[-1] == 50.0
    u = havis.analyze(None, f, loop="digital")["transmissibility"]
    assert np.allclose(r["curves"]["uncontrolled_nominal"], u, rtol=1e-6)


def test_fixed_gains_give_no_tuning():
    cfg = CLOSED_FORM_TOML + "\n[controller.gains]\nKv = 500.0\n"
    r = havis.sweep(cfg, modes=["linear"], plants=["nominal"])
    assert r["tuned_gains"] is None
    lin = havis.analyze({"Kv": 500.0}, r["freq_hz"], loop="digital")["transmissibility"]
    assert np.allclose(r["curves"]["linear_nominal"], lin, rtol=1e-2)


def test_a_python_thread_runs_while_a_sweep_runs():
    # With the GIL held for the whole call, the main thread could not run a single
    # bytecode until the sweep returned (a Rust call never yields the GIL). Released, the
    # main thread keeps most of its idle rate (measured 0.63-0.71 on 2 cores at a
    # load average of 5; held, it could only run the ~5 ms before the call and one 10 ms
    # chunk after it: < 0.02 of a 1.5 s call). Asserted: > 0.2.
    def spin(seconds):
        """(loop iterations, elapsed s) of a busy Python loop of about `seconds`."""
        n, t0 = 0, time.perf_counter()
        end = t0 + seconds
        while time.perf_counter() < end:
            n += 1
        return n, time.perf_counter() - t0

    n, dt = spin(0.3)
    idle_rate = n / dt
    worker = threading.Thread(target=havis.sweep, args=(ONE_RUN_TOML,))
    worker.start()
    n_busy, dt_busy = 0, 0.0
    while worker.is_alive():
        n, dt = spin(0.01)
        n_busy, dt_busy = n_busy + n, dt_busy + dt
    worker.join()
    busy_rate = n_busy / dt_busy
    print(f"main-thread rate during the sweep: {busy_rate / idle_rate:.2f} of idle")
    assert busy_rate > 0.2 * idle_rate, (busy_rate, idle_rate)


def _processes_wall_s(n):
    """Wall time of `n` concurrent processes each running one ONE_RUN_TOML sweep."""
    code = f"import havis; havis.sweep({ONE_RUN_TOML!r})"
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]
    assert all(p.wait() == 0 for p in procs)
    return time.perf_counter() - t0


def test_two_sweeps_in_threads_beat_two_in_a_row():
    # Each call keeps one core busy (see ONE_RUN_TOML), so two threads on a machine with
    # two free cores take about half the sequential time. Asserted: < 0.85 of it, best of
    # three attempts. Control first: two *processes* (no GIL to share) must get a speedup of
    # 1.5 over one; if not, the machine is too busy for a timing test and it is skipped
    # with the figures (test_a_python_thread_runs_while_a_sweep_runs still checks the GIL).
    if (os.cpu_count() or 1) < 2:
        pytest.skip("needs 2 cores")
    capacity = 2 * _processes_wall_s(1) / _processes_wall_s(2)
    if capacity < 1.5:
        pytest.skip(f"!!! machine busy: 2 processes ran only {capacity:.2f}x as fast as 1; timing comparison skipped")

    def sequential():
        t0 = time.perf_counter()
        havis.sweep(ONE_RUN_TOML)
        havis.sweep(ONE_RUN_TOML)
        return time.perf_counter() - t0

    def threaded():
        threads = [threading.Thread(target=havis.sweep, args=(ONE_RUN_TOML,)) for _ in range(2)]
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return time.perf_counter() - t0

    ratios = []
    for _ in range(3):
        ratios.append(threaded() / sequential())
        if ratios[-1] < 0.85:
            break
    print(f"two processes: {capacity:.2f}x; threaded / sequential sweeps: {[round(r, 3) for r in ratios]}")
    assert min(ratios) < 0.85, (ratios, capacity)
