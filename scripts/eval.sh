#!/usr/bin/env bash
# DLE-PVT evaluation (docs/RESULTS.md, evaluation section): export every run's weights blob,
# then `dlepvt eval` on the test split (the paper's Table 5), `dlepvt audit` (integer against
# f32) and `dlepvt report` (docs/REPORT.md with figures and trajectories). Needs
# out/prepared-all (scripts/make_training_data.sh) for the integer calibration and the
# simulated test scenarios. Run from the repository root.
# RUNS: run folders, `DIR` or `LABEL=DIR` (default: the released run of each method,
# runs/released.toml, as `dlepvt released` prints them).
set -euo pipefail
# DLEPVT: the command that runs dlepvt (default: cargo run of the release build).
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
DATA=${DATA:-out/prepared-all}
SIM=${SIM:-out/sim-training}
OUT=${OUT:-docs}
RUNS=${RUNS:-$($DLEPVT released)}
for r in $RUNS; do $DLEPVT export --run "${r#*=}" --data "$DATA"; done
mapfile -t present < <(SIM="$SIM" scripts/test_scenarios.sh)
# Every evaluated epoch's fixes as RTKLIB .pos (per run, and the reference fit) into $POS.
POS=${POS:-out/eval-pos}
$DLEPVT eval --models $RUNS --json "$OUT/eval.json" --pos "$POS" "${present[@]}" | tee "$OUT/eval.md"
$DLEPVT audit --models $RUNS --json "$OUT/audit.json" "${present[@]}" | tee "$OUT/audit.md"
# The report (docs/REPORT.md: the tables above, PNG figures, trajectories as GeoJSON/KML),
# after the audit so that it includes its table.
$DLEPVT report --models $RUNS --out "$OUT/REPORT.md" -- "${present[@]}"
