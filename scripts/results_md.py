"""Format the files of one `scripts/results.sh` run as docs/results.md (stdout).

Usage: python3 scripts/results_md.py WORKDIR COMMIT ROBUSTNESS_SAMPLES

Reads what the run left in WORKDIR (sweep/sweep.json, evaluate/evaluate.json, digest.txt,
bench.txt, robustness/robustness.json); a section whose files are absent is left out. Only
the standard library: the script runs where the test command runs.
"""

import json
import math
import re
import statistics
import sys
from pathlib import Path

BANDS_HZ = [(1.0, 3.0), (3.0, 10.0), (10.0, 30.0), (30.0, 50.0)]
"""The bands of the evaluate table's medians: below, around and above the passive resonance
(4-7 Hz), and the top of the 1-50 Hz range of the max |H1|."""

BENCH_LABELS = [
    ("uncontrolled", "uncontrolled"),
    ("linear", "linear"),
    ("skyhook", "skyhook"),
    ("feedforward", "feedforward"),
    ("fxlms-64", "fxlms (64 taps)"),
    ("hybrid-70x16", "hybrid-paper (70x16, the reference step)"),
    ("hybrid-140x32", "hybrid-paper at 140x32"),
    ("hybrid", "hybrid (default)"),
    ("hybrid-fixed", "hybrid-fixed"),
]
"""The bench image's labels (firmware/src/bin/havis-qemu-bench.rs) and their names here."""


def sig(x, digits=3):
    """`x` to `digits` significant figures in plain decimals (trailing zeros kept)."""
    if x == 0 or not math.isfinite(x):
        return str(x)
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(x))))
    return f"{x:.{decimals}f}"


def curve_name(c):
    return f"{c['mode']}, {c['plant']}"


def sweep_section(work):
    p = work / "sweep" / "sweep.json"
    if not p.exists():
        return []
    d = json.loads(p.read_text())
    f = d["freq_hz"]
    out = [
        "## Stepped sine (`havis sweep`)",
        "",
        "The reference sweep (continuous form, noise on, `seed = 1`): max |T| over the whole",
        "0.5-50 Hz range and over 3-50 Hz (above the conditioner's low band). The learning",
        "modes' small values (|T| of 0.01 and below) are set by the sensor noise their",
        "adaptation sees: read them to about the spread of the noise realisation. The ratios:",
        "|T| over the oracle's (`hybrid-fixed` designed on the simulated plant) and over the",
        "fixed law's (`hybrid-fixed`), max over the frequencies and per band (1-3 / 3-10 /",
        "10-30 / 30-50 Hz, ratio of the medians).",
        "",
        "| curve | max \\|T\\| 0.5-50 Hz | at | max \\|T\\| 3-50 Hz | stable "
        "| x oracle: max (at); bands | x fixed law: max (at) |",
        "|---|---|---|---|---|---|---|",
    ]

    def ratio(summary):
        if not summary:
            return "-", "-"
        bands = " / ".join(sig(b, 2) for b in summary["band_ratio"])
        return f"{sig(summary['max'], 2)} ({summary['max_hz']:g} Hz)", bands

    for c in d["curves"]:
        t = c["transmissibility"]
        i = max(range(len(t)), key=lambda k: t[k])
        hi = max(t[k] for k in range(len(t)) if f[k] >= 3.0)
        o_max, o_bands = ratio(c.get("oracle_summary"))
        f_max, _ = ratio(c.get("fixed_summary"))
        out.append(
            f"| {curve_name(c)} | {t[i]:.3f} | {f[i]:.1f} Hz | {sig(hi)} | {c['stable']} "
            f"| {o_max}; {o_bands} | {f_max} |"
        )
    return out + [""]


def evaluate_section(work):
    p = work / "evaluate" / "evaluate.json"
    if not p.exists():
        return []
    d = json.loads(p.read_text())
    c0 = d["curves"][0]
    out = [
        f"## Broadband floor (`havis evaluate`, `{d['excitation']}`)",
        "",
        f"{d['duration_s']:g} s measured after {d['settle_s']:g} s settling at {d['fs_hz']:g} Hz,",
        "seismic accelerometers. Max |H1| (Welch) over 1-50 Hz, its median per band, the payload",
        "rms velocity over 1-80 Hz and the VC class it meets. The floor itself:",
        f"{c0['floor_rms_velocity_mps'] * 1e6:.0f} um/s, {c0['floor_class']}.",
        "",
        "| curve | max \\|H1\\| 1-50 Hz | at | median H1 "
        + " / ".join(f"{lo:g}-{hi:g}" for lo, hi in BANDS_HZ)
        + " Hz | payload rms | class |",
        "|---|---|---|---|---|---|",
    ]
    for c in d["curves"]:
        f, h = c["freq_hz"], c["h1_abs"]
        med = [statistics.median(h[k] for k in range(len(f)) if lo <= f[k] < hi) for lo, hi in BANDS_HZ]
        out.append(
            f"| {curve_name(c)} | {sig(c['max_h1'], 2)} | {c['max_h1_hz']:.2f} Hz | "
            + " / ".join(sig(m, 2) for m in med)
            + f" | {sig(c['payload_rms_velocity_mps'] * 1e6)} um/s | {c['payload_class']} |"
        )
    return out + [""]


def wall_line(text):
    """The `N closed-loop steps in T s wall ...` line of a command's output."""
    return next((line for line in text.splitlines() if " s wall" in line), "")


def family_section(work):
    p = work / "family" / "family.json"
    if not p.exists():
        return []
    d = json.loads(p.read_text())
    pair = lambda w, m: "-" if w is None else f"{sig(w, 2)} / {sig(m, 2)}"  # noqa: E731
    out = [
        "## Floor family (`havis family`)",
        "",
        f"{len(d['floors'])} drawn floors x {len(d['plants'])} plants, {d['settle_s']:g} s settled and "
        f"{d['duration_s']:g} s measured per curve; median |H1| per band (1-3 / 3-10 / 10-30 / 30-50 Hz)",
        "as a ratio to the oracle, to the fixed law (`hybrid-fixed`) and to the plain feedforward on the",
        "same floor and plant: worst / median over the bands counted (inside the coil's authority, above",
        "the sensors' noise; counts in the table). Floors:",
        "",
    ]
    out += [f"- {f['class']}: {f['description']}" for f in d["floors"]]
    out += [
        "",
        "| floors | plant | mode | cases inside | bands | x oracle | x fixed law | x feedforward |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in d["summary"]:
        if r["mode"] == "hybrid-fixed" and r["class"] != "all":
            continue
        out.append(
            f"| {r['class']} | {r['plant_kind']} | {r['mode']} | {r['inside']}/{r['cases']} | {r['bands']} | "
            f"{pair(r['oracle_worst'], r['oracle_median'])} | {pair(r['fixed_worst'], r['fixed_median'])} | "
            f"{pair(r['feedforward_worst'], r['feedforward_median'])} |"
        )
    out += ["", "The default hybrid's criteria:", ""] + [f"- {c}" for c in d["criteria"]]
    out += ["", f"Wall time: {wall_line((work / 'family.txt').read_text())}.", ""]
    loading = ' with `[controller.hybrid.estimator] loading = "uniform"` (the ablation: the hybrid alone)'
    for model, label in (("rig", "rig"), ("nonlinear", "nonlinear"), ("rig-uniform", "rig")):
        q = work / f"family-{model}" / "family.json"
        if not q.exists():
            continue
        m = json.loads(q.read_text())
        how = loading if model.endswith("uniform") else ""
        out += [f"The same family on the `{label}` plant model{how} (all floors):", ""]
        out += [
            "| plant | mode | cases inside | bands | x oracle | x fixed law | x feedforward |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in m["summary"]:
            if r["class"] == "all":
                out.append(
                    f"| {r['plant_kind']} | {r['mode']} | {r['inside']}/{r['cases']} | {r['bands']} | "
                    f"{pair(r['oracle_worst'], r['oracle_median'])} | {pair(r['fixed_worst'], r['fixed_median'])} | "
                    f"{pair(r['feedforward_worst'], r['feedforward_median'])} |"
                )
        out += [""] + [f"- {c}" for c in m["criteria"]]
        out += ["", f"Wall time: {wall_line((work / f'family-{model}.txt').read_text())}.", ""]
    return out


def digest_section(work):
    p = work / "digest.txt"
    if not p.exists():
        return []
    line = p.read_text().strip()
    return [
        "## Digest (`havis digest`)",
        "",
        "The reference scenario's hash of every command and weight; the QEMU image and",
        "`havis live` print the same line (`tests/tests/firmware_qemu.rs`, `host-cli/tests/live_cli.rs`).",
        "",
        f"    {line}",
        "",
    ]


def bench_section(work):
    p = work / "bench.txt"
    if not p.exists():
        return []
    text = p.read_text()
    rows = []
    for label, name in BENCH_LABELS:
        m = re.search(rf"^{re.escape(label)} instructions/step 0-1 s, linear only: mean (\d+)", text, re.M)
        a = re.search(rf"^{re.escape(label)} instructions/step 1-3 s, hybrid: mean (\d+) max (\d+)", text, re.M)
        w = re.search(rf"^{re.escape(label)} instructions/step: mean \d+ max (\d+)", text, re.M)
        dg = re.search(rf"^{re.escape(label)} digest: ([0-9a-f]+)", text, re.M)
        if not a:
            continue
        rows.append(
            f"| {name} | {m.group(1) if m else '-'} | {a.group(1)} | {w.group(1) if w else '-'} | "
            f"`{dg.group(1) if dg else '-'}` |"
        )
    if not rows:
        return ["## Cortex-M4F (`havis-qemu-bench`)", "", "The bench image printed no step counts:", "",
                "```", text[-2000:], "```", ""]
    return [
        "## Cortex-M4F (`havis-qemu-bench` in QEMU)",
        "",
        "Instructions per control step (QEMU `mps2-an386`, `-icount shift=5`, SysTick x 5/4): mean",
        "over the first second (before the adaptive modes start) and over 1-3 s, the worst step of",
        "the whole run (0-3 s, every step from the first); the mode's digest (checked against the",
        "host by `tests/tests/firmware_qemu.rs`, which also holds every mode's worst step to its",
        "budget: 2 500, `hybrid-paper` 6 000, `fxlms` 10 000; the 140x32 network is a size, not a",
        "mode, and has none).",
        "Cycle estimates: `python3 scripts/m4_cycles.py`.",
        "",
        "| controller | 0-1 s mean | 1-3 s mean | max, any step | digest |",
        "|---|---|---|---|---|",
        *rows,
        "",
        "RAM (the bench's `ram:` lines):",
        "",
        *[f"- {line[len('ram: '):].strip()}" for line in text.splitlines() if line.startswith("ram: ")],
        "",
    ]


def robustness_section(work, samples):
    p = work / "robustness" / "robustness.json"
    if not p.exists():
        return []
    d = json.loads(p.read_text())
    out = [
        f"## Robustness (`havis robustness --samples {samples}`)",
        "",
        f"Max |T| over {d['spec_band_hz'][0]:g}-{d['spec_band_hz'][1]:g} Hz per plant of the drawn population"
        f" (seed {d['seed']}), against the controllers",
        f"designed for the nominal plant; the plants meeting the spec max |T| <= {d['spec_max_t']:g}.",
        "",
        "| mode | median | 95th percentile | worst | plants within spec |",
        "|---|---|---|---|---|",
    ]
    for m in d["modes"]:
        q, worst = m["max_t_quantiles"], m["worst"]
        out.append(
            f"| {m['mode']} | {sig(q['p50'])} | {sig(q['p95'])} | {sig(worst['max_t'])} (#{worst['index']}, "
            f"at {worst['at_hz']:g} Hz) | {100 * m['pass_fraction']:.1f} % ({m['passed']} of {m['counted']}) |"
        )
    return out + [""]


def main():
    work, commit, samples = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    body = (
        sweep_section(work)
        + evaluate_section(work)
        + family_section(work)
        + digest_section(work)
        + bench_section(work)
        + robustness_section(work, samples)
    )
    head = [
        "# Results",
        "",
        "<!-- Generated by scripts/results.sh: do not edit by hand, run the script again. -->",
        "",
        f"Measured at commit `{commit}` by `scripts/results.sh` (the release build of this tree;",
        "`scripts/results.sh --help` for the sections). How these figures came about, and the",
        "figures of earlier builds: [CHANGELOG.md](../CHANGELOG.md). What the modes are:",
        "[modes.md](modes.md).",
        "",
    ]
    print("\n".join(head + body).rstrip("\n"))


if __name__ == "__main__":
    main()
