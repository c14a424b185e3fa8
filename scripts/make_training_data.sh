#!/usr/bin/env bash
# Simulated + real training data for `dlepvt train` (docs/RESULTS.md, training section).
# Per preset: 4 training seeds, 1 validation and 1 test seed, each 600 s at 1 Hz with the
# shipped Nagoya ephemerides (4 constellations); every seed both as an SD and as a UD scenario,
# since the real test drives have no base. Then one `prepare` over all of it and the real sets
# (split: config/split.toml, simulated scenarios by name prefix). Run from the repository root.
set -euo pipefail
# DLEPVT: the command that runs dlepvt (default: cargo run of the release build).
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
SIM=${SIM:-out/sim-training}
OUT=${OUT:-out/prepared-all}
manifests=()
for preset in open medium deep; do
  for seed in 1 2 3 4 101 201; do
    case $seed in 101) split=simval ;; 201) split=simtest ;; *) split=simtrain ;; esac
    for mode in sd ud; do
      name=${split}_${preset}_${seed}_$mode
      flag=""; [ $mode = ud ] && flag=--ud
      $DLEPVT simulate --preset $preset --seed $seed --duration 600 --out $SIM/$name --name $name $flag > /dev/null
      manifests+=("$SIM/$name/scenario.toml")
    done
  done
done
real=(data/*/scenario.toml)
for m in scenarios/shared/*.toml; do
  [ -f "$(dirname $m)/../../../shared/data/$(basename $m .toml)/SOURCE.md" ] && real+=("$m")
done
$DLEPVT prepare "${real[@]}" "${manifests[@]}" --out $OUT
