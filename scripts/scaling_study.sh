#!/usr/bin/env bash
# The unlabelled-data scaling study (docs/RESULTS.md section 16): SSL pretraining of the
# default model on 1x, 4x and 16x unlabelled data (config/split.toml's training split, then
# with the pools of scripts/make_pretraining_pools.sh: config/experiments/scaling-*.toml), the
# same number of steps for each (config/train-cpu.toml: 10 epochs of 4000 sequences); each
# encoder finetuned on the same labelled set (config/split.toml's training split), exported and
# evaluated on the test split, seeds pooled → docs/scaling.md, docs/scaling.json. SEEDS
# (default "0") picks the seeds. Finished runs are kept, interrupted ones resumed. Needs out/prepared-all and out/prepared-pools. Run from the
# repository root.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
CONFIG=${CONFIG:-config/train-cpu.toml}
DATA=${DATA:-out/prepared-all}
POOLS=${POOLS:-out/prepared-pools}
OUT=${OUT:-runs/scaling}
SEEDS=${SEEDS:-0}
source scripts/train_run.sh
models=()
for seed in $SEEDS; do
  for size in 1x 4x 16x; do
    if [ $size = 1x ]; then pretraining=(--data "$DATA"); else pretraining=(--data "$DATA" "$POOLS" --split config/experiments/scaling-$size.toml); fi
    run=$OUT/unl$size-s$seed
    train_run ssl "$run-ssl" "${pretraining[@]}" --seed "$seed"
    train_run fnt "$run-fnt" --data "$DATA" --encoder "$run-ssl/model.bpk" --seed "$seed"
    [ -f "$run-fnt/model.dleb" ] || $DLEPVT export --run "$run-fnt" --data "$DATA"
    models+=("unlabelled $size=$run-fnt")
  done
done
mapfile -t tests < <(scripts/test_scenarios.sh)
$DLEPVT eval --models "${models[@]}" --json docs/scaling.json -- "${tests[@]}" | tee docs/scaling.md
