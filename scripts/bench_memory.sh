#!/usr/bin/env bash
# Peak memory of `dlepvt baseline` against the drive's length (docs/RESULTS.md, speed
# section): simulated drives of 0.5, 2 and 8 hours (`dlepvt simulate --preset medium`, 1 Hz,
# rover + base RINEX and truth; about 0.6 GB of files for the three, in a temporary folder),
# each run in SD and UD mode; prints the peak resident memory (GNU time, installed when
# missing) and the wall time of each. Run from the repository root after
# `cargo build --release -p tools --bin dlepvt` (or DLEPVT=<binary>).
set -euo pipefail
DLEPVT=${DLEPVT:-target/release/dlepvt}
HOURS=${HOURS:-"0.5 2 8"}
[ -x "$DLEPVT" ] || { echo "$DLEPVT is missing: cargo build --release -p tools --bin dlepvt" >&2; exit 1; }
[ -x /usr/bin/time ] || { apt-get update -qq && apt-get install -y -qq time >/dev/null; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "| drive | epochs | mode | peak memory (MiB) | wall (s) |"
echo "|---|---:|---|---:|---:|"
for h in $HOURS; do
  seconds=$(awk -v h="$h" 'BEGIN {print int(h * 3600)}')
  "$DLEPVT" simulate --preset medium --seed 1 --duration "$seconds" --out "$work/drive" > /dev/null
  for mode in SD UD; do
    flag=$([ "$mode" = UD ] && echo --ud || true)
    /usr/bin/time -f "%M %e" -o "$work/time" "$DLEPVT" baseline $flag "$work/drive/scenario.toml" --out "$work/out" > /dev/null
    read -r kbytes wall < "$work/time"
    epochs=$(($(wc -l < "$work/out/sim_medium_1.csv") - 1))
    awk -v h="$h" -v n="$epochs" -v m="$mode" -v k="$kbytes" -v w="$wall" 'BEGIN {printf "| %s h | %d | %s | %.1f | %.2f |\n", h, n, m, k / 1024, w}'
  done
  rm -rf "$work/drive"
done
