"""havis.robustness: the same report on one thread, on every thread, from chunks and through
a 2-worker Dask LocalCluster, equal to `havis robustness`'s JSON; zero-width distributions
against havis.sweep; unstable plants against havis.analyze's digital-loop verdict."""

import json
import subprocess

import numpy as np
import pytest

import havis

# Four frequencies, 1 s settle and 1 s window: tens of milliseconds a plant. The three
# original modes: fxlms faults on some drawn plants within a 1 s settling (listed as excluded;
# `host-cli/tests/robustness_cli.rs` checks that), which these exact-count tests do not model.
SMALL = """
[sweep]
start_hz = 1.0
step_hz = 1.0
settle_s = 1.0
window_s = 1.0
modes = ["uncontrolled", "linear", "hybrid"]
[uncertainty]
samples = 8
freq_hz = [1.0, 5.0, 10.0, 30.0]
spec_band_hz = [1.0, 30.0]
"""

ZERO_WIDTH = """
mass_kg = { dist = "uniform", low = 0.0, high = 0.0 }
pressure_pa = { dist = "normal", sd = 0.0 }
damping_n_s_per_m = { dist = "uniform", low = 0.0, high = 0.0, unit = "absolute" }
force_constant_n_per_a = { dist = "normal", sd = 0.0 }
resistance_ohm = { dist = "fixed" }
inductance_h = { dist = "uniform", low = 0.0, high = 0.0 }
noise_rms_mps2 = { dist = "uniform", low = 0.0, high = 0.0 }
"""

PLANT_FIELDS = set(havis.Plant().to_dict())


def same(a, b, path="report"):
    """Exact equality: dicts, lists, numpy arrays (dtype and every bit), numbers."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, path
        assert np.array_equal(a, b, equal_nan=True), f"{path}: {a} != {b}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def as_arrays(v, key=""):
    """robustness.json as havis.robustness returns it (lists of numbers as numpy arrays)."""
    if isinstance(v, dict):
        return {k: as_arrays(x, k) for k, x in v.items()}
    if isinstance(v, list) and key not in ("parameters", "modes", "excluded"):
        ints = len(v) > 0 and all(isinstance(x, int) for x in v)
        return np.array(v, dtype=np.int64 if ints else np.float64)
    if isinstance(v, list):
        return [as_arrays(x) for x in v]
    return v


@pytest.fixture(scope="module")
def local():
    return havis.robustness(SMALL)


def test_report_content(local):
    r = local
    assert r["samples"] == 8 and r["plants_done"] == 8 and r["completed"]
    np.testing.assert_array_equal(r["freq_hz"], [1.0, 5.0, 10.0, 30.0])
    assert [m["mode"] for m in r["modes"]] == ["uncontrolled", "linear", "hybrid"]
    for m in r["modes"]:
        assert m["counted"] == 8 and not m["excluded"]
        assert m["p5"].shape == (4,) and np.all(m["p5"] <= m["p50"]) and np.all(m["p50"] <= m["p95"])
        assert m["max_t_index"].dtype == np.int64 and list(m["max_t_index"]) == list(range(8))
        # The bands are percentiles (linear interpolation, numpy's default) of the per-plant
        # maxima's population: the max |T| quantiles agree with numpy on the same values.
        q = m["max_t_quantiles"]
        assert q["p50"] == pytest.approx(np.percentile(m["max_t"], 50), rel=1e-12)
        assert q["p95"] == pytest.approx(np.percentile(m["max_t"], 95), rel=1e-12)
        assert m["pass_fraction"] == np.mean(m["max_t"] <= r["spec_max_t"])
        w = m["worst"]
        assert w["max_t"] == m["max_t"].max() and w["index"] == m["max_t_index"][m["max_t"].argmax()]
        assert not any(np.isnan(x).any() for x in (m["p5"], m["p50"], m["p95"], m["max_t"]))
        # Against the oracle (hybrid-fixed designed on each drawn plant): every plant counted,
        # the quantiles numpy's of the per-plant max ratios, the worst their max.
        o = m["oracle_ratio"]
        assert list(o["index"]) == list(range(8)) and o["max_ratio"].shape == (8,)
        assert o["quantiles"]["p50"] == pytest.approx(np.percentile(o["max_ratio"], 50), rel=1e-12)
        assert o["worst"]["max_ratio"] == o["max_ratio"].max()
        assert o["worst"]["at_hz"] in r["freq_hz"] and o["worst"]["ratio"].max() == o["worst"]["max_ratio"]
        assert np.all(o["p5"] <= o["p50"]) and np.all(o["p50"] <= o["p95"])
        assert np.isfinite(o["nominal_max_ratio"]) and o["nominal_max_ratio"] > 0
    assert r["oracle"]["counted"] == 8 and not r["oracle"]["excluded"]
    assert r["oracle"]["nominal_transmissibility"].shape == (4,)


def test_one_thread_chunks_and_a_dask_cluster_give_the_same_bits(local):
    distributed = pytest.importorskip("dask.distributed")
    same(local, havis.robustness(SMALL, threads=1))
    # Chunks run by hand, aggregated out of order.
    parts = [havis.robustness_run(a, b, SMALL, threads=1) for a, b in [(5, 8), (0, 2), (2, 5)]]
    same(local, havis.robustness_aggregate(SMALL, parts))
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        same(local, havis.robustness(SMALL, client=client))
        same(local, havis.robustness(SMALL, client=client, chunk_size=3))


def test_python_report_is_the_cli_json(local, havis_cli, tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    r = subprocess.run(
        [str(havis_cli), "robustness", "--config", str(cfg), "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    cli = as_arrays(json.loads((tmp_path / "out" / "robustness.json").read_text()))
    # The file carries the output rule's `complete` flag (every command's files do); the
    # report itself is the same.
    assert cli.pop("complete") is True
    same(cli, local)


def test_zero_width_distributions_give_the_nominal_curve():
    r = havis.robustness(SMALL.replace("samples = 8", "samples = 3") + ZERO_WIDTH)
    for m in r["modes"]:
        for band in ("p5", "p50", "p95"):
            np.testing.assert_array_equal(m[band], m["nominal_transmissibility"])
        assert np.all(m["max_t"] == m["nominal_max_t"]) and m["counted"] == 3
        assert m["worst"]["params"] == r["nominal"]


def test_zero_width_independent_form_is_exactly_the_nominal_sweep():
    # Independent points from rest: each frequency alone, so the sweep at the same points is
    # the same computation, bit for bit.
    cfg = (
        SMALL.replace("samples = 8", "samples = 2")
        .replace(
            "start_hz = 1.0\nstep_hz = 1.0",
            "start_hz = 5.0\nstop_hz = 10.0\nstep_hz = 5.0\nform = \"independent\"",
        )
        .replace(
            "freq_hz = [1.0, 5.0, 10.0, 30.0]\nspec_band_hz = [1.0, 30.0]",
            "freq_hz = [5.0, 10.0]\nspec_band_hz = [5.0, 10.0]",
        )
        + ZERO_WIDTH
    )
    r = havis.robustness(cfg)
    s = havis.sweep(cfg, plants=["nominal"])
    for m in r["modes"]:
        np.testing.assert_array_equal(m["p50"], s["curves"][f"{m['mode']}_nominal"])
        np.testing.assert_array_equal(m["nominal_transmissibility"], s["curves"][f"{m['mode']}_nominal"])


def test_unstable_plants_are_reported_not_averaged():
    # The tuned linear loop loses stability between 3x and 5x the nominal force constant.
    cfg = SMALL + 'force_constant_n_per_a = { dist = "uniform", low = 0.0, high = 500.0 }\n'
    r = havis.robustness(cfg)
    one_point = SMALL.replace("[uncertainty]", "stop_hz = 1.0\n[uncertainty]", 1)
    gains = havis.sweep(one_point, modes=["linear"])["tuned_gains"]
    lin = next(m for m in r["modes"] if m["mode"] == "linear")
    assert 0 < len(lin["excluded"]) < 8
    for e in lin["excluded"]:
        assert e["reason"] == "unstable" and e["spectral_radius"] > 1.0
        p = havis.Plant.from_dict({k: v for k, v in e["params"].items() if k in PLANT_FIELDS})
        assert not havis.analyze(gains, [10.0], plant=p, loop="digital")["stable"]
        assert e["index"] not in lin["max_t_index"]
    assert lin["counted"] == 8 - len(lin["excluded"])
    assert lin["max_t"].shape == (lin["counted"],) and not np.isnan(lin["max_t"]).any()
    # Counted plants are stable by the same independent verdict.
    assert lin["worst"] is not None
    p = havis.Plant.from_dict({k: v for k, v in lin["worst"]["params"].items() if k in PLANT_FIELDS})
    assert havis.analyze(gains, [10.0], plant=p, loop="digital")["stable"]
    assert lin["passed"] <= lin["counted"]


def test_bad_input_is_refused_by_key():
    with pytest.raises(ValueError, match=r"uncertainty\.mass_kg\.low.*must be finite and > 0"):
        havis.robustness(SMALL + 'mass_kg = { dist = "uniform", low = -80.0, high = 0.0, unit = "absolute" }\n')
    with pytest.raises(ValueError, match=r"uncertainty\.samples"):
        havis.robustness(SMALL, samples=0)
    with pytest.raises(ValueError, match="different scenario"):
        havis.robustness_aggregate(SMALL.replace("samples = 8", "seed = 5"), [havis.robustness_run(0, 2, SMALL)])
    with pytest.raises(ValueError, match="stop > start"):
        havis.robustness_run(3, 3, SMALL)
