"""havis.identify on a record made outside havis: the paper's two transfer functions written
here from its equations, evaluated with numpy, and this test's own noise.

Design: every signal is periodic over the record (8 periods of the coil multisine), so the
steady-state response is exact in the frequency domain: Y = G_v(jw) V + G_b(jw) B on the
record's DFT grid, back to time by an inverse FFT (no scipy, no time stepping). The coil
voltage is a continuous multisine sampled (voltage="sampled": no hold, no delay); the floor is
a random-phase multisine on the record's fine grid, which the 1/8-as-fine Welch bins see as
a random input. Noise: white, 1 mm/s^2 rms on both accelerometers.
"""

import numpy as np
import pytest

import havis

FS = 1000.0
N = 4096  # Welch segment = multisine period: 8 fs / 2 Hz rounded up to a power of two.
PERIODS = 8
M, C0, K, KE, R, L = 60.0, 500.0, 7.0e4, 20.0, 2.5, 5.0e-3


def paths(f):
    s = 2j * np.pi * f
    g_v = KE * s**2 / ((L * s + R) * (M * s**2 + C0 * s + K))
    g_b = (C0 * s + K) / (M * s**2 + C0 * s + K)
    return g_v, g_b


def record(seed):
    rng = np.random.default_rng(seed)
    n = N * PERIODS
    # Schroeder multisine on every third bin of the period from 2 to 150 Hz, 4 V peak.
    k = np.arange(int(np.ceil(2.0 * N / FS)), int(150.0 * N / FS) + 1, 3)
    j = np.arange(len(k))
    phase = -np.pi * j * (j + 1) / len(k)
    t = np.arange(N)
    v1 = np.cos(2 * np.pi * np.outer(t, k) / N + phase).sum(axis=1)
    v = np.tile(v1 * 4.0 / np.abs(v1).max(), PERIODS)
    # Floor: 0.02 m/s^2 per tone on the record's grid, 1-200 Hz, random phases.
    f = np.fft.rfftfreq(n, 1.0 / FS)
    bspec = np.zeros(len(f), complex)
    band = (f >= 1.0) & (f <= 200.0)
    bspec[band] = 0.02 * n / 2 * np.exp(2j * np.pi * rng.random(band.sum()))
    b = np.fft.irfft(bspec, n)
    g_v, g_b = paths(f)
    y = np.fft.irfft(g_v * np.fft.rfft(v) + g_b * bspec, n)
    noise = 1e-3
    return v, b + noise * rng.standard_normal(n), y + noise * rng.standard_normal(n)


def test_a_record_from_the_papers_equations_is_identified_within_its_intervals():
    v, b, y = record(11)
    r = havis.identify(
        FS, v, b, y, known={"mass_kg": M, "resistance_ohm": R}, band_hz=(2.0, 150.0), voltage="sampled"
    )
    rows = {p["name"]: p for p in r["fit"]["params"]}
    truth = {"force_constant_n_per_a": KE, "inductance_h": L, "stiffness_n_per_m": K, "damping_n_s_per_m": C0}
    for name, value in truth.items():
        p = rows[name]
        z = (p["value"] - value) / p["std"]
        print(f"{name}: {p['value']:.6g} +/- {1.96 * p['std']:.3g} (truth {value:.6g}, z = {z:+.2f})")
        lo, hi = p["ci95"]
        assert lo <= value <= hi, f"{name}: {value} outside [{lo}, {hi}]"
    assert rows["mass_kg"]["source"] == "known"
    assert "[plant]" in r["toml"] and "mass_kg = 60.0" in r["toml"]
    assert r["fit"]["periodic"], "the multisine's lines are found"


def test_bad_records_raise_naming_the_column_or_band():
    v, b, y = record(12)
    y_nan = y.copy()
    y_nan[10] = np.nan
    with pytest.raises(ValueError, match="payload_accel_mps2: sample 10"):
        havis.identify(FS, v, b, y_nan, known={"mass_kg": M, "resistance_ohm": R})
    with pytest.raises(ValueError, match="no excitation in 128.000-256.000 Hz"):
        havis.identify(FS, v, b, y, known={"mass_kg": M, "resistance_ohm": R}, band_hz=(2.0, 400.0), voltage="sampled")
    with pytest.raises(ValueError, match="give 2 known parameters"):
        havis.identify(FS, v, b, y, band_hz=(2.0, 150.0))
    with pytest.raises(ValueError, match="unknown parameter `mass`"):
        havis.identify(FS, v, b, y, known={"mass": M})
