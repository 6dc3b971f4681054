"""Ctrl-C (SIGINT) during havis.robustness, havis.evaluate and havis.simulate.

Design: each call runs in a fresh interpreter (a subprocess: the issue's PanicException came
from a fresh one, before numpy was initialised), long enough that it could not finish
during the test (200 plants; a 3600 s evaluation; a 3600 s trace of the hybrid, 5 s or more
of wall time, where the signal comes within 1.5 s). The parent sends SIGINT at a seeded
random moment after the child says it is entering the call, and requires: the child's
KeyboardInterrupt arrives within STOP_BOUND of the signal, it is a KeyboardInterrupt (not
a PanicException), and its `partial` attribute holds what finished, consistent with itself
(the plants done and counted, each curve's measured samples, a trace that is an exact
prefix of the time axis).
"""

import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest

# The calls below take minutes to hours uninterrupted; the stop checks honour a signal
# within milliseconds (4096 samples). 10 s leaves room for a loaded machine and for the
# partial result's conversion, and is far below any of the calls' own length.
STOP_BOUND = 10.0

CHILD = r"""
import json, sys, time
import havis
which = sys.argv[1]
calls = {
    "robustness": lambda: havis.robustness(samples=200, threads=2),
    "evaluate": lambda: havis.evaluate(
        modes=["linear"], plants=["nominal"], duration_s=3600.0),
    "simulate": lambda: havis.simulate(mode="hybrid", duration_s=3600.0),
}
print("calling", flush=True)
try:
    calls[which]()
    print(json.dumps({"outcome": "returned"}), flush=True)
except KeyboardInterrupt as e:
    t = time.monotonic()
    p = getattr(e, "partial", None)
    out = {"outcome": "KeyboardInterrupt", "t": t, "has_partial": p is not None}
    if which == "robustness" and p is not None:
        out["completed"] = bool(p["completed"])
        out["plants_done"] = int(p["plants_done"])
        out["counted"] = [int(m["counted"]) + len(m["excluded"]) for m in p["modes"]]
    if which == "evaluate" and p is not None:
        out["complete"] = bool(p["complete"])
        out["samples"] = [int(c["samples"]) for c in p["curves"]]
    if which == "simulate" and p is not None:
        tt = p["t"]
        out["n"] = int(len(tt))
        out["prefix"] = bool(len(tt) == 0 or abs(tt[-1] - (len(tt) - 1) / 2000.0) < 1e-9)
        out["columns_equal"] = len({len(v) for v in p.values()}) == 1
    print(json.dumps(out), flush=True)
except BaseException as e:
    print(json.dumps({"outcome": type(e).__name__, "msg": str(e)[:300]}), flush=True)
"""


@pytest.mark.parametrize("which,seed", [("robustness", 1), ("evaluate", 2), ("simulate", 3)])
def test_sigint_raises_keyboard_interrupt_with_what_finished(which, seed):
    rng = random.Random(seed)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen(
        [sys.executable, "-c", CHILD, which],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert p.stdout.readline().strip() == "calling"
        # A random moment inside the call: setup, the first plants or samples, or later.
        time.sleep(rng.uniform(0.2, 1.5))
        assert p.poll() is None, "the call ended before the signal"
        sent = time.monotonic()
        p.send_signal(signal.SIGINT)
        try:
            out, err = p.communicate(timeout=STOP_BOUND + 20)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{which}: still running {STOP_BOUND + 20} s after SIGINT")
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    r = json.loads(out.strip().splitlines()[-1])
    assert r["outcome"] == "KeyboardInterrupt", f"{which}: {r} {err[-2000:]}"
    # time.monotonic is system-wide (CLOCK_MONOTONIC), so the child's stamp compares.
    assert r["t"] - sent < STOP_BOUND, f"{which}: KeyboardInterrupt {r['t'] - sent:.1f} s after SIGINT"
    assert r["has_partial"], f"{which}: the exception carries no partial result"
    if which == "robustness":
        assert not r["completed"]
        assert 0 <= r["plants_done"] < 200
        # Every finished plant is in every mode's statistics, counted or excluded.
        assert all(c == r["plants_done"] for c in r["counted"]), r
    if which == "evaluate":
        assert not r["complete"]
        # Each curve measured part of its 3600 s (7.2 M samples at 2 kHz), not all of it.
        assert all(0 <= n < 7_200_000 for n in r["samples"]), r
    if which == "simulate":
        assert 0 <= r["n"] < 7_200_000
        assert r["prefix"] and r["columns_equal"], r
