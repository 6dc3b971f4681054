#!/usr/bin/env bash
# Re-measure the current results and write them to docs/results.md (the only place they are
# written: README.md and the other docs link to it).
#
# Sections (each runs the release binary and reads the files it writes):
#   sweep       `havis sweep --no-log`: max |T| per curve, and over 3-50 Hz        (~10 s)
#   evaluate    `havis evaluate --no-log`: VC-A floor, H1 per band, payload class  (~15-80 s)
#   family      `havis family`: 10 drawn floors x nominal, drifted (~20 s), then the same on
#               the rig and nonlinear models (~2 min), every ratio to the oracle, and the
#               rig with the estimator's per-regressor loading (~10 s)
#   digest      `havis digest`                                                     (~1 s)
#   firmware    `havis-qemu-bench` in QEMU: instructions per step, RAM per mode     (~1-3 min
#               with its build; only when qemu-system-arm is installed)
#   robustness  `havis robustness --samples N` (off by default: 1 000 plants take minutes)
#
# Usage: scripts/results.sh [--no-sweep] [--no-evaluate] [--no-family] [--no-digest] [--no-firmware]
#                           [--robustness N] [--out FILE] [--help]
# The default run (sweep, evaluate, digest, firmware when QEMU is there) takes a few minutes
# on 2 cores. A section left out keeps nothing of an earlier file: the output is what was
# measured by this run, with the commands and the commit it was measured at.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

SWEEP=1 EVALUATE=1 FAMILY=1 DIGEST=1 FIRMWARE=auto ROBUST=0 OUT=docs/results.md
usage() { sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
    case "$1" in
        --no-sweep) SWEEP=0 ;;
        --no-evaluate) EVALUATE=0 ;;
        --no-family) FAMILY=0 ;;
        --no-digest) DIGEST=0 ;;
        --no-firmware) FIRMWARE=0 ;;
        --firmware) FIRMWARE=1 ;;
        --robustness)
            [ $# -ge 2 ] || { echo "results.sh: --robustness takes a number of plants (1 or more)" >&2; exit 2; }
            ROBUST=$2
            shift ;;
        --out)
            [ $# -ge 2 ] || { echo "results.sh: --out takes a file name" >&2; exit 2; }
            OUT=$2
            shift ;;
        -h | --help) usage; exit 0 ;;
        *) echo "results.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
    esac
    shift
done
case "$ROBUST" in
    '' | *[!0-9]*) echo "results.sh: --robustness takes a whole number of plants, got '$ROBUST'" >&2; exit 2 ;;
esac
if [ "$FIRMWARE" = auto ]; then
    if command -v qemu-system-arm >/dev/null; then FIRMWARE=1; else
        FIRMWARE=0
        echo "results.sh: qemu-system-arm not found: the firmware section is left out" >&2
    fi
elif [ "$FIRMWARE" = 1 ] && ! command -v qemu-system-arm >/dev/null; then
    echo "results.sh: --firmware needs qemu-system-arm (apt-get install -y qemu-system-arm)" >&2
    exit 2
fi

WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cargo build --release -q -p havis-cli
BIN=$ROOT/target/release/havis

if [ "$SWEEP" = 1 ]; then
    echo "results.sh: havis sweep" >&2
    "$BIN" sweep --no-log --out "$WORK/sweep" >"$WORK/sweep.txt"
fi
if [ "$EVALUATE" = 1 ]; then
    echo "results.sh: havis evaluate" >&2
    "$BIN" evaluate --no-log --out "$WORK/evaluate" >"$WORK/evaluate.txt"
fi
if [ "$FAMILY" = 1 ]; then
    echo "results.sh: havis family (linear, rig, nonlinear)" >&2
    "$BIN" family --out "$WORK/family" >"$WORK/family.txt"
    for model in rig nonlinear; do
        "$BIN" config --print-default | sed "0,/^model = \"linear\"/s//model = \"$model\"/" >"$WORK/$model.toml"
        "$BIN" family --config "$WORK/$model.toml" --out "$WORK/family-$model" >"$WORK/family-$model.txt"
    done
    # The ablation: the estimator's uniform loading on the rig, the hybrid alone (its references
    # run too).
    sed 's/^loading = "per-regressor"/loading = "uniform"/' "$WORK/rig.toml" >"$WORK/rig-uniform.toml"
    grep -q '^loading = "uniform"' "$WORK/rig-uniform.toml"
    "$BIN" family --config "$WORK/rig-uniform.toml" --modes hybrid --out "$WORK/family-rig-uniform" \
        >"$WORK/family-rig-uniform.txt"
fi
if [ "$DIGEST" = 1 ]; then
    "$BIN" digest >"$WORK/digest.txt"
fi
if [ "$FIRMWARE" = 1 ]; then
    echo "results.sh: havis-qemu-bench (builds the image first)" >&2
    rustup target add thumbv7em-none-eabihf >/dev/null 2>&1 || true
    # QEMU 7.2 prints semihosting output on stderr with the runner of firmware/.cargo/config.toml.
    (cd firmware && CARGO_TARGET_DIR="$ROOT/target/qemu-it" cargo run -q --release --bin havis-qemu-bench) \
        >"$WORK/bench.txt" 2>&1
fi
if [ "$ROBUST" -gt 0 ]; then
    echo "results.sh: havis robustness --samples $ROBUST" >&2
    "$BIN" robustness --samples "$ROBUST" --out "$WORK/robustness" >"$WORK/robustness.txt"
fi

COMMIT=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)
DIRTY=$(git status --porcelain --untracked-files=no 2>/dev/null | head -1)
python3 scripts/results_md.py "$WORK" "$COMMIT${DIRTY:+ (with uncommitted changes)}" "$ROBUST" >"$OUT.tmp"
mv "$OUT.tmp" "$OUT"
echo "results.sh: wrote $OUT" >&2
