#!/usr/bin/env python3
"""Probe: does `havis config --check` accept exactly what the commands accept?

Every numeric key of the reference scenario (`havis config --print-default`, inline tables of
`[uncertainty]` included) is set, one at a time, to extreme-but-finite values (huge, tiny,
zero, negative) in a small scenario; each case runs `config --check` and the command(s) that
use the key's section (sweep for every key, evaluate for `[evaluate]`, `[excitation]`,
`[sensors]`, robustness for `[uncertainty]`). An outcome is bad when

- check-ok/run-fails: the check accepts and the run exits non-zero (or panics, 101);
- check-ok/run-garbage: the check accepts, the run exits 0, but its JSON holds a non-number
  (null where a number belongs) or it ran past the time bound;
- check-refuses/run-ok: the check refuses what the run accepts;
- crash: any exit 101/134 or a signal;
- unnamed: a refusal whose message does not name the key.

Usage: scripts/validation_probe.py [--bin target/release/havis] [--values N] [--only SECTION]
Prints one line per bad case and the counts per class.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import tomllib

BASE = {
    "sweep": {
        "start_hz": 5.0,
        "stop_hz": 6.0,
        "step_hz": 0.5,
        "window_s": 2.0,
        "settle_s": 1.0,
        "modes": ["linear"],
        "plants": ["nominal"],
        "oracle": False,
    },
    "logging": {"mcap": False},
    "evaluate": {
        "settle_s": 1.0,
        "duration_s": 12.5,
        "resolution_hz": 0.2,
        "sensors": "scenario",
        "modes": ["linear"],
        "plants": ["nominal"],
    },
    "uncertainty": {"samples": 2, "freq_hz": [5.0, 6.0]},
}

FLOATS = [1e300, -1e300, 1e-300, -1e-300, 0.0, -1.0, 1e30, 1e-30, 1e9, 1e-9]
INTS = [0, -1, 9223372036854775807, 1000000000, 4294967297]


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def dump(doc):
    lines = []
    tables = []

    def walk(prefix, d):
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict) or prefix == "uncertainty"}
        subs = {k: v for k, v in d.items() if isinstance(v, dict) and prefix != "uncertainty"}
        if prefix:
            tables.append((prefix, scalars))
        else:
            for k, v in scalars.items():
                lines.append(f"{k} = {toml_value(v)}")
        for k, v in subs.items():
            walk(f"{prefix}.{k}" if prefix else k, v)

    walk("", doc)
    for name, kv in tables:
        lines.append(f"[{name}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in kv.items()]
    return "\n".join(lines) + "\n"


def numeric_keys(doc, prefix=()):
    for k, v in doc.items():
        if isinstance(v, bool):
            continue
        if isinstance(v, dict):
            yield from numeric_keys(v, prefix + (k,))
        elif isinstance(v, (int, float)):
            yield prefix + (k,), v
        elif isinstance(v, list) and v and all(isinstance(x, (int, float)) for x in v):
            for i in range(len(v)):
                yield prefix + (k, i), v[i]


def merged(default):
    doc = json.loads(json.dumps(default))
    for sec, kv in BASE.items():
        doc.setdefault(sec, {}).update(kv)
    return doc


def set_key(doc, path, value):
    d = doc
    for p in path[:-1]:
        d = d[p]
    d[path[-1]] = value


def has_null(x):
    if x is None:
        return True
    if isinstance(x, list):
        return any(has_null(y) for y in x)
    if isinstance(x, dict):
        # null where a reference did not run (sweep.oracle = false) is the report's way of
        # saying so, not a missing number.
        skip = ("interrupted_by", "oracle", "oracle_ratio")
        return any(has_null(v) for k, v in x.items() if not k.endswith("_summary") and k not in skip)
    return False


def run(cmd, timeout):
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        return p.returncode, p.stderr
    except subprocess.TimeoutExpired:
        return "timeout", ""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "havis"))
    ap.add_argument("--only", default=None, help="only keys under this section")
    ap.add_argument("--timeout", type=float, default=60.0)
    a = ap.parse_args()
    default = tomllib.loads(subprocess.run([a.bin, "config", "--print-default"], capture_output=True, text=True).stdout)
    base = merged(default)
    keys = [(p, v) for p, v in numeric_keys(base) if a.only is None or p[0] == a.only]
    counts = {}
    cases = 0
    with tempfile.TemporaryDirectory() as d:
        for path, orig in keys:
            name = ".".join(str(p) for p in path)
            values = INTS if isinstance(orig, int) and not isinstance(orig, bool) else FLOATS
            for v in values:
                doc = json.loads(json.dumps(base))
                set_key(doc, path, v)
                cfg = os.path.join(d, "s.toml")
                with open(cfg, "w") as f:
                    f.write(dump(doc))
                cmds = [("sweep", ["sweep"], "sweep.json")]
                if path[0] in ("evaluate", "excitation", "sensors"):
                    cmds.append(("evaluate", ["evaluate"], "evaluate.json"))
                if path[0] == "uncertainty":
                    cmds.append(("robustness", ["robustness"], "robustness.json"))
                crc, cerr = run([a.bin, "config", "--check", cfg], a.timeout)
                # The key as messages name it: the dotted path, without a list index.
                key = ".".join(str(p) for p in path if not isinstance(p, int))
                # A distribution's bound may be refused by its sibling ("high: must be >= low (1e300)").
                key_named = key in cerr or (path[0] == "uncertainty" and ".".join(path[:2]) + "." in cerr)
                for label, sub, js in cmds:
                    cases += 1
                    out = os.path.join(d, "o")
                    subprocess.run(["rm", "-rf", out])
                    rrc, rerr = run([a.bin, *sub, "--config", cfg, "--out", out], a.timeout)
                    cls = None
                    if rrc == "timeout" or crc == "timeout":
                        cls = "check-ok/run-garbage (timeout)" if crc == 0 else "timeout"
                    elif rrc in (101, 134) or (isinstance(rrc, int) and rrc < 0) or crc in (101, 134):
                        cls = "crash"
                    elif crc == 0 and rrc != 0:
                        cls = "check-ok/run-fails"
                    elif crc != 0 and rrc == 0:
                        cls = "check-refuses/run-ok"
                    elif crc == 0 and rrc == 0:
                        try:
                            with open(os.path.join(out, js)) as f:
                                if has_null(json.load(f)):
                                    cls = "check-ok/run-garbage (null in JSON)"
                        except (OSError, ValueError):
                            cls = "check-ok/run-garbage (no JSON)"
                    elif not key_named:
                        cls = "unnamed"
                    counts[cls] = counts.get(cls, 0) + 1
                    if cls:
                        msg = (rerr or cerr).strip().splitlines()
                        msg = msg[0][:160] if msg else ""
                        print(f"{cls}: {label} {name} = {v!r}: check {crc}, run {rrc}: {msg}", flush=True)
    bad = sum(n for c, n in counts.items() if c)
    print(f"\n{cases} cases ({len(keys)} numeric keys), {bad} bad")
    for c, n in sorted(counts.items(), key=lambda x: str(x[0])):
        print(f"  {c or 'agree'}: {n}")
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
