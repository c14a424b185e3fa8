#!/usr/bin/env bash
# The unlabelled-data scaling study (docs/RESULTS.md section 16): SSL pretraining of the
# default model on 1x, 4x and 16x unlabelled data (config/split.toml's training split, then
# with the pools of scripts/make_pretraining_pools.sh: config/experiments/scaling-*.toml), the
# same number of steps for each (config/train-cpu.toml: 10 epochs of 4000 sequences); each
# encoder finetuned on the same labelled set (config/split.toml's training split), exported and
# evaluated on the test split → docs/scaling.md, docs/scaling.json. Finished runs are kept,
# interrupted ones resumed. Needs out/prepared-all and out/prepared-pools. Run from the
# repository root.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
CONFIG=${CONFIG:-config/train-cpu.toml}
DATA=${DATA:-out/prepared-all}
POOLS=${POOLS:-out/prepared-pools}
OUT=${OUT:-runs/scaling}
source scripts/train_run.sh
models=()
for size in 1x 4x 16x; do
  if [ $size = 1x ]; then pretraining=(--data "$DATA"); else pretraining=(--data "$DATA" "$POOLS" --split config/experiments/scaling-$size.toml); fi
  train_run ssl "$OUT/unl$size-ssl" "${pretraining[@]}"
  train_run fnt "$OUT/unl$size-fnt" --data "$DATA" --encoder "$OUT/unl$size-ssl/model.bpk"
  [ -f "$OUT/unl$size-fnt/model.dleb" ] || $DLEPVT export --run "$OUT/unl$size-fnt" --data "$DATA"
  models+=("unlabelled $size=$OUT/unl$size-fnt")
done
mapfile -t tests < <(scripts/test_scenarios.sh)
$DLEPVT eval --models "${models[@]}" --json docs/scaling.json -- "${tests[@]}" | tee docs/scaling.md
