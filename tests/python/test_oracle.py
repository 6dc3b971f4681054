"""havis.evaluate reports every curve against the oracle and the fixed law (the same Rust
function as `havis evaluate`): per-band medians and their ratios."""

import numpy as np

import havis


def floor(seconds=75.0, fs=2000.0, seed=3):
    """A flat-acceleration random floor over 0.7-90 Hz, 0.01 m/s^2 rms (numpy FFT synthesis)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * fs)
    f = np.fft.rfftfreq(n, 1 / fs)
    spectrum = np.where((f >= 0.7) & (f <= 90.0), 1.0, 0.0) * np.exp(2j * np.pi * rng.random(f.size))
    x = np.fft.irfft(spectrum, n)
    return 0.01 * x / np.sqrt(np.mean(x**2))


def test_every_curve_carries_its_ratio_to_the_oracle_and_to_the_fixed_law():
    ev = havis.evaluate(
        base_acceleration=floor(),
        fs_hz=2000.0,
        modes=["hybrid", "hybrid-fixed"],
        plants=["nominal", "drifted"],
    )
    curves = {(c["mode"], c["plant"]): c for c in ev["curves"]}
    for c in curves.values():
        assert c["band_median_h1"].shape == (4,)
        assert c["oracle_ratio"].shape == (4,) and c["fixed_ratio"].shape == (4,)
        assert 0.0 <= c["saturated_fraction"] < 0.01
    # The fixed law against itself: exactly 1 in every band.
    assert np.all(curves[("hybrid-fixed", "drifted")]["fixed_ratio"] == 1.0)
    # On the nominal plant the nominal design is the truth: the fixed law is the oracle, run
    # twice from the same samples, bit for bit.
    assert np.all(curves[("hybrid-fixed", "nominal")]["oracle_ratio"] == 1.0)
    # On the drifted plant the nominal design is far from the oracle above 3 Hz (measured
    # 40-300x); the adaptive hybrid comes within 2x of it there.
    assert np.all(curves[("hybrid-fixed", "drifted")]["oracle_ratio"][1:] > 5.0)
    assert np.all(curves[("hybrid", "drifted")]["oracle_ratio"][1:] < 2.0)
