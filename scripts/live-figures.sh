#!/usr/bin/env bash
# The README's "Live loop over iceoryx2" figures: one `havis live` realtime run, its plant,
# controller and monitor report lines, the CPU time of each role and the load average.
#
#   scripts/live-figures.sh BIN RATE SECONDS [havis live options...]
#   e.g. scripts/live-figures.sh target/release/havis 10000 30 --rt
#
# CPU time is read from /proc/<pid>/stat (utime + stime) of each child every 0.2 s; the last
# reading before the child exits is kept (it then only lingers 200 ms, idle), so the figure
# is the same for any build, whether or not it reports `cpu_s` itself.
set -euo pipefail
BIN=$1 RATE=$2 SECS=$3
shift 3
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
TCK=$(getconf CLK_TCK)
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
"$BIN" live --clock realtime --rate "$RATE" --duration "$SECS" --out "$OUT" "$@" 2>"$OUT/err" &
LIVE=$!
declare -A CPU ROLE
while kill -0 "$LIVE" 2>/dev/null; do
    for kid in $(pgrep -P "$LIVE" || true); do
        stat=$(cat "/proc/$kid/stat" 2>/dev/null) || continue
        # Fields 14 and 15 (utime, stime) counted after the ")" that ends the command name.
        rest=${stat##*) }
        read -r -a f <<<"$rest"
        CPU[$kid]=$((f[11] + f[12]))
        [ -n "${ROLE[$kid]:-}" ] || ROLE[$kid]=$(tr '\0' ' ' <"/proc/$kid/cmdline" 2>/dev/null | awk '{print $3}')
    done
    sleep 0.2
done
wait "$LIVE" && rc=0 || rc=$?
echo "rate=$RATE s=$SECS options='$*' exit=$rc load_before='$load_before' load_after='$(cut -d' ' -f1-3 /proc/loadavg)'"
grep -E '^(plant: samples=|controller: steps=|monitor: sensor=|[a-z]+: rt:)' "$OUT/err" || true
for kid in "${!CPU[@]}"; do
    awk -v r="${ROLE[$kid]}" -v t="${CPU[$kid]}" -v h="$TCK" -v s="$SECS" \
        'BEGIN { printf "cpu %s: %.2f s (%.0f %% of %s s)\n", r, t / h, 100 * t / h / s, s }'
done | sort
