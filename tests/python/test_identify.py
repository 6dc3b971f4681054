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


def record(seed, transfer=paths):
    """One record: `transfer(f)` gives the coil and base paths (default the paper's)."""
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
    g_v, g_b = transfer(f)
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
    # The rational fit beside it: the 1-DOF order on both paths (2 mechanical poles; the coil
    # path's third is the coil's R/L), its resonance sqrt(K/M) within 4 of its standard
    # deviations, and the coil pole at R/L / 2 pi (79.6 Hz) likewise (measured: -0.3 and -0.1).
    rational = {x["path"]: x for x in r["rational"]}
    assert set(rational) == {"coil", "base"}
    for x in rational.values():
        assert x["order"] == 2 and x["explained"], x["tried"]
    coil = rational["coil"]
    assert (coil["num_degree"], coil["den_degree"]) == (2, 3)
    res, lr = coil["poles"]
    f_n = np.sqrt(K / M) / (2 * np.pi)
    assert abs(res["frequency_hz"] - f_n) < 4 * res["frequency_std_hz"], (res, f_n)
    assert abs(lr["frequency_hz"] - R / L / (2 * np.pi)) < 4 * lr["frequency_std_hz"], lr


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


def test_record_files_are_read_by_the_clis_reader(tmp_path, havis_cli):
    """havis.read_identify_record reads a CSV, a WAV and the CLI's MCAP record into the
    arrays havis.identify takes: the CSV to the bit, the 16-bit WAV as its codes times the
    full scale, the MCAP as the CSV the CLI wrote beside it."""
    import subprocess
    import wave

    v, b, y = record(11)
    known = {"mass_kg": M, "resistance_ohm": R}
    kw = {"known": known, "band_hz": (2.0, 150.0), "voltage": "sampled"}
    t = np.arange(len(v)) / FS
    csv = tmp_path / "r.csv"
    # repr() of a float64 round-trips, as the CLI's CSV does.
    lines = ["t_s,V,base_accel_mps2,payload_accel_mps2"] + [
        ",".join(repr(float(x)) for x in row) for row in zip(t, v, b, y)
    ]
    csv.write_text("\n".join(lines) + "\n")
    rec = havis.read_identify_record(csv, columns="coil_v=V")
    assert rec["fs_hz"] == FS and "coil_a" not in rec
    np.testing.assert_array_equal(rec["payload_accel_mps2"], y)
    direct = havis.identify(FS, v, b, y, **kw)
    from_csv = havis.identify(rec["fs_hz"], rec["coil_v"], rec["base_accel_mps2"], rec["payload_accel_mps2"], **kw)
    assert from_csv["fit"]["params"] == direct["fit"]["params"]

    # 16-bit WAV, channels payload, coil, base; 5 V and 10 m/s^2 at digital full scale (the
    # floor exceeds 1 m/s^2).
    scale = np.array([10.0, 5.0, 10.0])
    assert np.all(np.abs(np.stack([y / 10.0, v / 5.0, b / 10.0])) < 0.99)
    codes = np.round(np.stack([y, v, b], axis=1) / scale * 32768).astype("<i2")
    with wave.open(str(tmp_path / "r.wav"), "wb") as w:
        w.setnchannels(3)
        w.setsampwidth(2)
        w.setframerate(int(FS))
        w.writeframes(codes.tobytes())
    rec = havis.read_identify_record(
        tmp_path / "r.wav",
        channels="payload_accel_mps2=0,coil_v=1,base_accel_mps2=2",
        wav_full_scale="coil_v=5,base_accel_mps2=10,payload_accel_mps2=10",
    )
    np.testing.assert_array_equal(rec["coil_v"], codes[:, 1] / 32768 * 5.0)
    from_wav = havis.identify(rec["fs_hz"], rec["coil_v"], rec["base_accel_mps2"], rec["payload_accel_mps2"], **kw)
    # The 16-bit rounding (rms 4.4e-5 V and 8.8e-5 m/s^2, an LSB over sqrt(12)) is small
    # against the 1e-3 m/s^2 noise: the WAV's estimate lies within the CSV's intervals.
    for p, q in zip(from_wav["fit"]["params"], direct["fit"]["params"]):
        assert q["ci95"][0] <= p["value"] <= q["ci95"][1], (p, q)
    with pytest.raises(ValueError, match=r"channel 0 \(coil_v\).*--wav-full-scale"):
        havis.read_identify_record(tmp_path / "r.wav")
    with pytest.raises(ValueError, match="channels applies to a WAV record only"):
        havis.read_identify_record(csv, channels="coil_v=0")

    out = tmp_path / "o"
    subprocess.run([havis_cli, "identify", "--simulate", "--no-fit", "--out", out], check=True, capture_output=True)
    a = havis.read_identify_record(out / "identify-record.mcap")
    c = havis.read_identify_record(out / "identify-record.csv")
    assert a.keys() == c.keys()
    for k in c:
        np.testing.assert_array_equal(a[k], c[k])


def test_a_counter_emf_in_a_record_from_the_equations_is_found_through_the_base_path():
    """The same record with the coil's counter-EMF (L i' + R i = v - KE y': every path's
    denominator gains KE^2 s, the base path's numerator no longer cancels L s + R), voltage
    and accelerations only, the mass known: with counter_emf=True the record shows it (the
    likelihood-ratio statistic above 3.84), and KE, R, L, K, C0 and KE^2/R hold the truth in
    their 95 % intervals; the [plant] damping is C0 + KE^2/R (the linear model has no
    counter-EMF). Without the option two knowns are needed and C0 comes out near C0 + KE^2/R,
    with a worse fit."""

    def emf_paths(f):
        s = 2j * np.pi * f
        d = (L * s + R) * (M * s**2 + C0 * s + K) + KE**2 * s
        return KE * s**2 / d, ((L * s + R) * (C0 * s + K) + KE**2 * s) / d

    v, b, y = record(13, emf_paths)
    kw = {"band_hz": (2.0, 150.0), "voltage": "sampled"}
    r = havis.identify(FS, v, b, y, known={"mass_kg": M}, counter_emf=True, **kw)
    c = r["fit"]["counter_emf"]
    print(f"delta chi2 {c['delta_chi2']:.1f}")
    assert c["shown"], c
    rows = {p["name"]: p for p in r["fit"]["params"]}
    cd = KE**2 / R
    truth = {
        "force_constant_n_per_a": KE,
        "resistance_ohm": R,
        "inductance_h": L,
        "stiffness_n_per_m": K,
        "damping_n_s_per_m": C0,
        "counter_emf_damping_n_s_per_m": cd,
    }
    for name, value in truth.items():
        p = rows[name]
        print(f"{name}: {p['value']:.6g} +/- {1.96 * p['std']:.3g} (truth {value:.6g})")
        lo, hi = p["ci95"]
        assert lo <= value <= hi, f"{name}: {value} outside [{lo}, {hi}]"
    assert abs(r["plant"]["damping_n_s_per_m"] / (C0 + cd) - 1) < 0.02, r["plant"]
    without = havis.identify(FS, v, b, y, known={"mass_kg": M, "resistance_ohm": R}, **kw)
    c0 = {p["name"]: p for p in without["fit"]["params"]}["damping_n_s_per_m"]["value"]
    print(f"without: C0 {c0:.1f} (C0 {C0} + KE^2/R {cd:.1f}), chi2/dof {without['fit']['residual_variance']:.2f}")
    assert abs(c0 / (C0 + cd) - 1) < 0.1, c0
    assert without["fit"]["residual_variance"] > r["fit"]["residual_variance"]
