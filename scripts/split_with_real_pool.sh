#!/usr/bin/env bash
# The test split's Table 5 (docs/RESULTS.md, evaluation and leave-one-site-out sections)
# re-run with the generalization issue's training data (config/experiments/split-twins.toml:
# config/split.toml plus the real pool of scenarios/pool/ and the twins of the sites without
# test data), side by side with the runs trained without it. Per seed: SPRVO and SSL+FNT on the
# scaled schedule ($CONFIG), SSL+FNT finetuned on the pretrained encoder $ENCODER; exported;
# then `dlepvt eval` of the old and the new runs on the present test scenarios →
# docs/split-twins.md/.json. Finished runs are kept, interrupted ones resumed.
# Needs out/prepared-all (scripts/make_training_data.sh), out/prepared-pool and
# out/prepared-twins (made by scripts/leave_one_site_out.sh when missing). Run from the
# repository root.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
CONFIG=${CONFIG:-config/train-cpu.toml}
SPLIT=config/experiments/split-twins.toml
DATA=(out/prepared-all out/prepared-pool out/prepared-twins)
OUT=${OUT:-runs/split-twins}
SEEDS=${SEEDS:-0}
ENCODER=${ENCODER:-runs/ssl-full/model.bpk}
# The runs trained on config/split.toml without the new data, on the same schedule.
OLD=${OLD:-"SPRVO-old=runs/sprvo SSL+FNT-old=runs/fnt"}
source scripts/train_run.sh
for d in "${DATA[@]}"; do
  [ -f "$d/stats.json" ] || { echo "$d is missing: run scripts/make_training_data.sh and scripts/leave_one_site_out.sh first" >&2; exit 1; }
done
models=($OLD)
for seed in $SEEDS; do
  train_run sprvo "$OUT/sprvo-s$seed" --data "${DATA[@]}" --split "$SPLIT" --seed "$seed"
  train_run fnt "$OUT/fnt-s$seed" --data "${DATA[@]}" --split "$SPLIT" --encoder "$ENCODER" --seed "$seed"
  models+=("SPRVO-new=$OUT/sprvo-s$seed" "SSL+FNT-new=$OUT/fnt-s$seed")
done
for m in "${models[@]}"; do
  [ -f "${m#*=}/model.dleb" ] || $DLEPVT export --run "${m#*=}" --data "${DATA[@]}" --split "$SPLIT"
done
mapfile -t present < <(scripts/test_scenarios.sh)
$DLEPVT eval --split "$SPLIT" --models "${models[@]}" --json docs/split-twins.json -- "${present[@]}" | tee docs/split-twins.md
