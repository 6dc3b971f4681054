#!/usr/bin/env bash
# Every test of havis: Rust (host), Python bindings, firmware in QEMU.
# Installs what it needs first (idempotent): the thumbv7em target, qemu-system-arm,
# a Python venv with maturin, numpy, pytest, mcap and dask[distributed] (the Dask tests of
# havis.robustness; an optional extra of the Python package, not a Rust dependency).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

log() { printf '\n== %s ==\n' "$*"; }
SUMMARY=$(mktemp)
trap 'rm -f "$SUMMARY"' EXIT

log "toolchain"
rustup target add thumbv7em-none-eabihf >/dev/null
if ! command -v qemu-system-arm >/dev/null; then
    if [ "$(id -u)" = 0 ]; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq qemu-system-arm >/dev/null
    else
        sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq qemu-system-arm >/dev/null
    fi
fi
qemu-system-arm --version | head -1

log "gates: cargo fmt --check, clippy -D warnings, rustdoc (broken links denied), core on the MCU target"
rustup component add rustfmt clippy >/dev/null 2>&1 || true
cargo fmt --all --check
cargo clippy --workspace --all-targets -- -D warnings
# The bindings crate's lib is named `havis` like the CLI binary (rustdoc would write both to
# doc/havis); its doc comments are Python docstrings, not rustdoc.
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --workspace --exclude havis-py
cargo build --release --target thumbv7em-none-eabihf -p havis-core

# The MSRV (`rust-version` in Cargo.toml) with its own toolchain, where rustup can install
# it; clippy's `incompatible_msrv` (denied in [workspace.lints]) has already checked the
# standard-library items against it above.
MSRV=$(sed -n 's/^rust-version = "\(.*\)"/\1/p' Cargo.toml)
log "MSRV $MSRV: cargo +$MSRV check --workspace --all-targets"
if rustup toolchain install "$MSRV" --profile minimal >/dev/null 2>&1; then
    cargo "+$MSRV" check --workspace --all-targets
else
    echo "rustup could not install $MSRV here: the MSRV is checked by clippy's incompatible_msrv only"
fi

log "cargo test (host, release; includes the firmware image in QEMU)"
cargo test --release 2>&1 | tee -a "$SUMMARY"

log "firmware images build (QEMU mps2-an386 and STM32F407)"
cargo build --release --target thumbv7em-none-eabihf -p havis-firmware --bins

if [ -f bindings/pyproject.toml ]; then
    log "python bindings"
    VENV=${HAVIS_VENV:-$ROOT/.venv}
    [ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q --upgrade pip >/dev/null
    "$VENV/bin/pip" install -q maturin numpy pytest mcap ruff "dask[distributed]" >/dev/null
    log "python lint gate (ruff, ruff.toml)"
    "$VENV/bin/ruff" check $(git ls-files '*.py')
    "$VENV/bin/pip" install -q ./bindings
    "$VENV/bin/python" -m pytest -q tests/python 2>&1 | tee -a "$SUMMARY"
fi
# One closing line over every runner: cargo's "test result: ok. N passed; M failed" lines
# and pytest's "N passed" line.
count() { # count WORD: sum the numbers before WORD on the runners' summary lines
    awk -v w="$1" '/^test result:/ || / passed| failed/ && /^[0-9=]/ {
        for (i = 2; i <= NF; i++) { f = $i; gsub(/[;,]/, "", f); if (f == w && $(i-1) ~ /^[0-9]+$/) s += $(i-1) } }
        END { print s + 0 }' "$SUMMARY"
}
passed=$(count passed)
failed=$(count failed)
log "all tests passed"
echo "total: ${passed:-0} passed, ${failed:-0} failed"
