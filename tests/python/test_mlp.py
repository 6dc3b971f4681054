"""havis.Mlp: the core network from Python, and its learning step against a numpy
finite-difference gradient.

The rule (crates/havis-core/src/nn/mlp.rs): one step of gradient descent on
E(w) = 0.5 (t - V_N(w))^2 with t = V_N(w0) + error held fixed, normalised (NLMS):
dw = lr * error * g / ||g||^2 with g = dV_N/dw (w0, x) = -grad E(w0) / error.

The network's first layer runs in q15 fixed point (crates/havis-core/src/nn/fixed.rs):
its output is a staircase in w1, so the finite differences are taken of the same network
in numpy float64 (smooth; central differences with h = 1e-6: truncation ~1e-12, rounding
~1e-16 / 1e-6 = 1e-10, both negligible). The inputs are put on the q15 grid (multiples of
2^-11), so the only difference between the two is the first layer's weight rounding, at
most half a step of each row's scale (about 1e-4 of the row's largest weight here): it moves
each activation by ~1e-4 and the gradient by about as much relative; we require 1e-3.
"""

import numpy as np
import pytest

import havis

SIZES = [(70, 16), (140, 32)]


def random_net(inputs, hidden, seed=0):
    rng = np.random.default_rng(seed)
    m = havis.Mlp(inputs, hidden)
    w1 = rng.uniform(-1, 1, (hidden, inputs)) / np.sqrt(inputs)
    b1 = rng.uniform(-0.1, 0.1, hidden)
    w2 = rng.uniform(-0.5, 0.5, hidden)
    b2 = np.array([0.1])
    m.set_weights(np.concatenate([w1.ravel(), b1, w2, b2]).astype(np.float32))
    x = rng.uniform(-1, 1, inputs).astype(np.float32)
    return m, x


def numpy_forward(w, x, inputs, hidden):
    """V_N of the flat weights w (float64) on x, in float64."""
    w1 = w[: inputs * hidden].reshape(hidden, inputs)
    b1 = w[inputs * hidden : inputs * hidden + hidden]
    w2 = w[inputs * hidden + hidden : inputs * hidden + 2 * hidden]
    return w[-1] + w2 @ np.tanh(w1 @ x + b1)


def fd_gradient_of_error(w0, x, target, inputs, hidden, h=1e-6):
    """Central differences of E(w) = 0.5 (target - V_N(w))^2 of the numpy model at w0."""
    w0 = w0.astype(np.float64)
    x = x.astype(np.float64)
    grad = np.empty_like(w0)
    for i in range(len(w0)):
        wp, wm = w0.copy(), w0.copy()
        wp[i] += h
        wm[i] -= h
        ep = 0.5 * (target - numpy_forward(wp, x, inputs, hidden)) ** 2
        em = 0.5 * (target - numpy_forward(wm, x, inputs, hidden)) ** 2
        grad[i] = (ep - em) / (2 * h)
    return grad


@pytest.mark.parametrize("inputs,hidden", SIZES)
def test_train_step_is_the_nlms_step_on_the_fd_gradient(inputs, hidden):
    m, x = random_net(inputs, hidden)
    x = (np.round(x * 2048.0) / 2048.0).astype(np.float32)  # the q15 input grid
    w0 = m.weights()
    v0 = m.forward(x)
    error, lr = 0.8, 0.1
    grad_e = fd_gradient_of_error(w0, x, v0 + error, inputs, hidden)
    g = -grad_e / error  # dV_N/dw
    predicted = lr * error * g / (g @ g)
    v1 = m.train_step(x, error, lr)
    actual = m.weights().astype(np.float64) - w0.astype(np.float64)
    rel = np.linalg.norm(actual - predicted) / np.linalg.norm(predicted)
    assert rel < 1e-3, rel
    # The output moves towards v0 + error by lr of the error, to first order. Measured
    # within 0.1 % in float32; the fixed-point first layer adds the change of every
    # weight's rounding as the moved weights are quantised again (measured 1.5 % of the
    # step at 140 x 32, where every one of the 4 480 first-layer weights moved), so 3 %.
    assert np.sign(v1 - v0) == np.sign(error)
    assert abs((v1 - v0) - lr * error) < 0.03 * lr * error
    # And the other way.
    v2 = m.train_step(x, -error, lr)
    assert v2 < v1


def test_weights_layout_and_seeded_start():
    m = havis.Mlp()
    assert (m.inputs, m.hidden, m.params) == (70, 16, 16 * 70 + 2 * 16 + 1)
    w = m.weights()
    assert w.dtype == np.float32 and w.shape == (1153,)
    w1, rest = w[: 16 * 70].reshape(16, 70), w[16 * 70 :]
    assert np.all(np.abs(w1) <= 1 / np.sqrt(70)) and np.any(w1 != 0)
    assert np.all(rest == 0)  # b1, w2, b2 zero: output 0 when the hybrid switches on
    assert m.forward(np.ones(70)) == 0.0
    assert np.array_equal(havis.Mlp(seed=7).weights(), havis.Mlp(seed=7).weights())
    assert not np.array_equal(havis.Mlp(seed=7).weights(), havis.Mlp(seed=8).weights())
    # Layout: output = b2 + sum_j w2[j] tanh(b1[j] + w1[j] . x); check against numpy.
    rng = np.random.default_rng(3)
    w = rng.uniform(-0.3, 0.3, 1153).astype(np.float32)
    m.set_weights(w)
    x = rng.uniform(-1, 1, 70).astype(np.float32)
    w64 = w.astype(np.float64)
    w1, b1, w2, b2 = w64[:1120].reshape(16, 70), w64[1120:1136], w64[1136:1152], w64[1152]
    expected = b2 + w2 @ np.tanh(w1 @ x + b1)
    # Within the network's own (worst-case) bound for its fixed-point first layer, plus
    # 1e-5 for the float32 rest of the pass; and, as it happens on random weights, well
    # below the DAC's step at the coil (6.1e-4 V) though visibly not a float32 pass.
    bound = m.forward_error_bound(x)
    err = abs(m.forward(x) - expected)
    assert err <= bound + 1e-5, (err, bound)
    assert 1e-6 < err < 6.1e-4, (err, bound)
    assert np.array_equal(m.weights(), w)


def test_bias_learning_switch():
    m, x = random_net(70, 16)
    b_before = m.weights()[1120:1136].copy()
    m.train_step(x, 1.0, 0.1)
    assert np.any(m.weights()[1120:1136] != b_before)  # core default: biases learn
    frozen = havis.Mlp(learn_biases=False)
    frozen.set_weights(m.weights())
    b = frozen.weights()[1120:].copy()
    frozen.train_step(x, 1.0, 0.1)
    after = frozen.weights()
    assert np.array_equal(after[1120:1136], b[:16]) and after[-1] == b[-1]


def test_bad_sizes_and_lengths_are_value_errors():
    with pytest.raises(ValueError, match=r"\(70, 16\), \(140, 32\)"):
        havis.Mlp(10, 3)
    m = havis.Mlp()
    with pytest.raises(ValueError, match="expected 70"):
        m.forward(np.ones(69))
    with pytest.raises(ValueError, match="expected 70"):
        m.train_step(np.ones(71), 1.0, 0.1)
    with pytest.raises(ValueError, match="expected 1153"):
        m.set_weights(np.zeros(1152, dtype=np.float32))
    with pytest.raises(ValueError, match="weight_max"):
        m.set_weights(np.full(1153, 100.0))
    with pytest.raises(ValueError, match="non-finite"):
        m.train_step(np.ones(70), float("nan"), 0.1)
    with pytest.raises(ValueError, match="non-finite"):
        m.train_step(np.full(70, np.inf), 1.0, 0.1)
    with pytest.raises(ValueError, match="weight_max"):
        havis.Mlp(weight_max=-1.0)
    assert np.isnan(m.forward(np.full(70, np.nan)))
