"""havis.analyze against `havis analyze --json` (the same Rust function, so agreement is
to rounding: 1e-12 relative on every pole and every |T|; they are in fact bit-identical
unless a float is printed or parsed inexactly, which serde_json/Python do not do)."""

import json
import subprocess

import numpy as np
import pytest

import havis

FIG5 = {"Kp": 1, "Kv": 1000, "Ka": 10, "Kj": 50, "Kpb": 10285, "Kvb": 10, "Kab": -10}
FIG5_NO_JERK = {**FIG5, "Kj": 0}
REL = 1e-12


def cli_analyze(exe, gains, loop, fs=2000.0, freqs="0.5:50:0.5"):
    # The CLI refuses --fs for the analog loop, which has no sampling rate.
    rate = ["--fs", str(fs)] if loop == "digital" else []
    args = [str(exe), "analyze", "--json", "--loop", loop, *rate, "--freqs", freqs]
    if gains:
        args += ["--gains", ",".join(f"{k}={v}" for k, v in gains.items())]
    r = subprocess.run(args, capture_output=True, text=True, check=True)
    return json.loads(r.stdout)


def assert_close(a, b, what):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, what
    scale = np.maximum(np.abs(a), np.abs(b))
    bad = np.abs(a - b) > REL * np.maximum(scale, 1e-300)
    assert not bad.any(), f"{what}: {a[bad]} vs {b[bad]}"


@pytest.mark.parametrize("loop", ["analog", "digital"])
@pytest.mark.parametrize(
    "gains", [None, FIG5, FIG5_NO_JERK, {"kv": 500, "KAB": -5}], ids=["none", "fig5", "fig5_kj0", "mixed_case"]
)
def test_analyze_agrees_with_cli_json(havis_cli, gains, loop):
    cli = cli_analyze(havis_cli, gains, loop)
    py = havis.analyze(gains, np.array(cli["freq_hz"]), loop=loop, fs=2000.0)
    assert py["stable"] is cli["stable"]
    assert py["loop"] == cli["loop"] == loop
    assert py["poles"].dtype == np.complex128 and py["transmissibility"].dtype == np.float64
    cli_poles = np.array([complex(re, im) for re, im in cli["poles"]])
    assert_close(py["poles"].real, cli_poles.real, "pole real parts")
    assert_close(py["poles"].imag, cli_poles.imag, "pole imaginary parts")
    assert_close(py["transmissibility"], cli["transmissibility"], "|T|")
    assert py["peak_hz"] == cli["peak_hz"]
    assert_close(py["peak_transmissibility"], cli["peak_transmissibility"], "peak")
    assert py["gains"] == cli["gains"]


def test_known_verdicts_of_design_section_4():
    # docs/plant.md: Figure 5's set is unstable (RHP pair near 2.2 +/- 6.2j rad/s);
    # without jerk it is stable with a peak |T| of about 0.55 near 37 Hz.
    r = havis.analyze(FIG5)
    assert not r["stable"]
    assert np.any((np.abs(r["poles"].real - 2.2) < 0.1) & (np.abs(np.abs(r["poles"].imag) - 6.2) < 0.1))
    r = havis.analyze(FIG5_NO_JERK)
    assert r["stable"] and abs(r["peak_transmissibility"] - 0.55) < 0.03 and abs(r["peak_hz"] - 37) < 3
    # Default grid = the CLI's 0.5:50:0.5; uncontrolled peak 4.05 at 5.5 Hz.
    u = havis.analyze()
    assert len(u["freq_hz"]) == 100 and u["freq_hz"][0] == 0.5 and u["freq_hz"][-1] == 50.0
    assert u["stable"] and u["peak_hz"] == 5.5 and abs(u["peak_transmissibility"] - 4.05) < 0.03


def test_plant_argument_is_used():
    # Drifted plant: K * 0.85, M * 1.25 -> natural frequency * sqrt(0.85 / 1.25) = 4.61 Hz.
    f = np.linspace(3, 7, 401)
    nominal = havis.analyze(None, f)
    drifted = havis.analyze(None, f, plant=havis.Plant().drifted())
    assert abs(nominal["peak_hz"] - 5.51) < 0.02
    assert abs(drifted["peak_hz"] - 5.51 * np.sqrt(0.85 / 1.25)) < 0.05
