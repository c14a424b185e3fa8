#!/usr/bin/env bash
# Unlabelled pretraining pools for the data-scaling study (docs/RESULTS.md section 15), beside
# out/prepared-all (scripts/make_training_data.sh): more simulated scenarios of the same three
# presets, each 600 s at 1 Hz, SD and UD, prepared with out/prepared-all's statistics
# (`prepare --stats`) so that they standardize exactly like the training set they extend.
# Pool simpool4_ (seeds 5-18) with the training split is about 4x its tokens, simpool16_
# (seeds 19-71) on top about 16x (the real sets cannot grow: the growth is simulated).
# Each seed is prepared on its own (memory), two at a time. Run from the repository root.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
SIM=${SIM:-out/sim-pools}
BASE=${BASE:-out/prepared-all}
OUT=${OUT:-out/prepared-pools}
pool_seed() {
  local seed=$1 pool=simpool4
  [ "$seed" -ge 19 ] && pool=simpool16
  local manifests=()
  for preset in open medium deep; do
    for mode in sd ud; do
      local name=${pool}_${preset}_${seed}_$mode flag=""
      [ $mode = ud ] && flag=--ud
      [ -f "$SIM/$name/scenario.toml" ] || $DLEPVT simulate --preset $preset --seed "$seed" --duration 600 --out "$SIM/$name" --name "$name" $flag > /dev/null
      manifests+=("$SIM/$name/scenario.toml")
    done
  done
  [ -f "$OUT/${pool}_deep_${seed}_ud.dleds" ] || $DLEPVT prepare "${manifests[@]}" --stats "$BASE/stats.json" --out "$OUT" > /dev/null
  echo "seed $seed: $pool"
}
mkdir -p "$OUT"
export -f pool_seed
export DLEPVT SIM BASE OUT
seq 5 71 | xargs -P 2 -I{} bash -c 'pool_seed {}'
