"""havis.simulate: shapes, dtypes and two physical checks of the returned trace.

1. Newton's law of the linear plant (eq. 15 with the coil force), any mode:
   M x1'' + C0 (x1' - x0') + K (x1 - x0) - KE i = 0 at every sample. The columns are the
   plant's own states, so the residual is rounding only: < 1e-9 of M rms(x1'').
2. Kinematics, uncontrolled at f = 10 Hz: the central second difference of x1 equals x1''.
   For a sinusoid of angular frequency w sampled at T, the second difference is
   x1'' * (2 - 2 cos wT) / (wT)^2 = x1'' (1 - (wT)^2/12 + O((wT)^4)): a relative error of
   (wT)^2/12 = 8.2e-5 at 10 Hz and T = 0.5 ms (the 5.6 Hz free transient adds less). We
   require the relative RMS error to lie within [0.5, 2] x (wT)^2/12 (so it scales as
   predicted, < 1e-3 in any case), which a wrong time base, a lag of one sample (error ~ 2wT
   = 6e-2) or an acceleration of another signal all fail.
"""

import numpy as np
import pytest

import havis

FS = 2000.0
COLUMNS = [
    "t", "x0", "x0_dot", "x0_ddot", "x1", "x1_dot", "x1_ddot", "v_l", "v_n", "v", "health",
    "freq_hz", "amplitude_m", "v_applied", "current_a",
]


@pytest.mark.parametrize("duration_s", [0.5, 3.0])
@pytest.mark.parametrize("mode", ["uncontrolled", "linear", "hybrid"])
def test_columns_lengths_and_dtypes(mode, duration_s):
    s = havis.simulate(mode=mode, freq_hz=10.0, duration_s=duration_s)
    assert list(s) == COLUMNS
    n = round(duration_s * FS)
    for name, col in s.items():
        assert isinstance(col, np.ndarray) and col.dtype == np.float64 and col.shape == (n,), name
        assert np.isfinite(col).all(), name
    assert np.allclose(np.diff(s["t"]), 1 / FS, rtol=1e-9)
    assert (s["freq_hz"] == 10.0).all()


@pytest.mark.parametrize("mode", ["uncontrolled", "linear", "hybrid"])
@pytest.mark.parametrize("plant", ["nominal", "drifted"])
def test_equation_of_motion_holds_at_every_sample(mode, plant):
    s = havis.simulate(mode=mode, freq_hz=10.0, duration_s=3.0, plant=plant)
    p = havis.Plant() if plant == "nominal" else havis.Plant().drifted()
    residual = (
        p.mass_kg * s["x1_ddot"]
        + p.damping_n_s_per_m * (s["x1_dot"] - s["x0_dot"])
        + p.stiffness_n_per_m * (s["x1"] - s["x0"])
        - p.force_constant_n_per_a * s["current_a"]
    )
    scale = p.mass_kg * np.sqrt(np.mean(s["x1_ddot"] ** 2))
    assert np.sqrt(np.mean(residual**2)) < 1e-9 * scale
    if mode != "uncontrolled":
        assert np.abs(s["current_a"]).max() > 0.01  # the actuator term was exercised


def test_second_difference_of_mass_displacement_is_its_acceleration():
    f = 10.0
    s = havis.simulate(mode="uncontrolled", freq_hz=f, duration_s=3.0)
    T = 1 / FS
    x, a = s["x1"], s["x1_ddot"]
    d2 = (x[2:] - 2 * x[1:-1] + x[:-2]) / T**2
    rel = np.sqrt(np.mean((d2 - a[1:-1]) ** 2) / np.mean(a[1:-1] ** 2))
    predicted = (2 * np.pi * f * T) ** 2 / 12
    assert 0.5 * predicted < rel < 2 * predicted, (rel, predicted)
    assert rel < 1e-3


def test_hybrid_network_takes_over_and_frequency_steps_apply():
    # Figures 11/12: linear alone for 1 s, then the network takes most of V within 0.5 s.
    s = havis.simulate(mode="hybrid-paper", freq_hz=10.0, duration_s=3.0, freq_steps=[(2.0, 12.0)])
    t = s["t"]
    assert np.abs(s["v_n"][t < 1.0]).max() == 0.0
    late = (t > 1.5) & (t < 2.0)
    assert np.sqrt(np.mean(s["v_n"][late] ** 2)) > 2 * np.sqrt(np.mean(s["v_l"][late] ** 2))
    assert s["freq_hz"][t < 2.0].max() == 10.0 and s["freq_hz"][-1] == 12.0


def test_config_text_changes_the_sampling_rate():
    s = havis.simulate(mode="linear", duration_s=0.5, config="[sampling]\nrate_hz = 4000.0\n")
    assert len(s["t"]) == 2000 and s["t"][1] == 1 / 4000.0
