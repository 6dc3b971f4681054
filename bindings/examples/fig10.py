"""Figure 10 of Ahn et al. (1996) from Python: |T| against frequency for every controller
mode on the nominal and the drifted plant, from the reference sweep.

    python bindings/examples/fig10.py fig10.png [--config scenario.toml]

Needs matplotlib (not a dependency of havis: `pip install matplotlib`). The sweep is
`havis.sweep()`, i.e. exactly `havis sweep` (0.5..50 Hz, every mode on both plants).
"""

import argparse
import time

import havis


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("png", help="output PNG path")
    ap.add_argument("--config", help="scenario TOML file (default: the reference experiment)")
    a = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = time.perf_counter()
    r = havis.sweep(a.config)
    print(f"sweep: {r['points_done']} points, {r['steps']} steps in {time.perf_counter() - t0:.1f} s")

    fig, ax = plt.subplots(figsize=(7, 4.5))
    styles = {"uncontrolled": ":", "linear": "--", "hybrid": "-"}
    for name, t in r["curves"].items():
        mode, plant = name.split("_")
        ax.loglog(r["freq_hz"], t, styles.get(mode, "-"), color="C0" if plant == "nominal" else "C3",
                  label=f"{mode}, {plant} plant")
        print(f"{name:24s} max |T| = {t.max():.3f}")
    ax.axhline(0.63, color="k", lw=0.8)
    ax.text(r["freq_hz"][0], 0.7, "0.63 (paper, hybrid)", fontsize=8)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("transmissibility |X1/X0|")
    ax.set_title("Figure 10: stepped-sine sweep (havis.sweep)")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(a.png, dpi=120)
    print(f"wrote {a.png}")


if __name__ == "__main__":
    main()
