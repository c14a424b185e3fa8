#!/usr/bin/env bash
# The data-diversity experiment (the paper's Table 6; docs/RESULTS.md section 15): SSL+FNT
# with pretraining data and finetuning data each the basis set
# (config/experiments/diversity-basis.toml) or a mixed set (pretraining: config/split.toml;
# finetuning: config/experiments/diversity-mixed-finetuning.toml). As in the paper,
# pretraining is repeated per seed and each pretrained encoder is finetuned once on each
# finetuning set. Finished runs are kept, interrupted ones resumed; then export and
# evaluation on the test split of every combination, seeds pooled → $DOCS.md, $DOCS.json,
# and per run → $DOCS-seeds.md (several seeds). SEEDS (default "0 1 2") picks the seeds. Needs
# out/prepared-all. Run from the repository root.
# Default: the 91k model on the scaled schedule (config/train-cpu.toml). The paper's 500k
# variant: WIDE=1 (config/train-500k-cpu.toml, dlepvt built with `wide-network`, runs under
# runs/diversity-500k, docs/diversity-500k*).
set -euo pipefail
if [ -n "${WIDE:-}" ]; then
  DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --features wide-network --bin dlepvt --"}
  CONFIG=${CONFIG:-config/train-500k-cpu.toml}
  OUT=${OUT:-runs/diversity-500k}
  DOCS=${DOCS:-docs/diversity-500k}
fi
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
CONFIG=${CONFIG:-config/train-cpu.toml}
DATA=${DATA:-out/prepared-all}
OUT=${OUT:-runs/diversity}
DOCS=${DOCS:-docs/diversity}
SEEDS=${SEEDS:-"0 1 2"}
source scripts/train_run.sh
split_of() {
  case $1-$2 in
    basis-*) echo config/experiments/diversity-basis.toml ;;
    mixed-pretraining) echo config/split.toml ;;
    mixed-finetuning) echo config/experiments/diversity-mixed-finetuning.toml ;;
  esac
}
models=()
per_seed=()
for seed in $SEEDS; do
  for pre in basis mixed; do
    train_run ssl "$OUT/$pre-s$seed-ssl" --data "$DATA" --split "$(split_of $pre pretraining)" --seed "$seed"
    for fine in basis mixed; do
      run=$OUT/$pre-$fine-s$seed-fnt
      train_run fnt "$run" --data "$DATA" --split "$(split_of $fine finetuning)" --encoder "$OUT/$pre-s$seed-ssl/model.bpk" --seed "$seed"
      [ -f "$run/model.dleb" ] || $DLEPVT export --run "$run" --data "$DATA"
      models+=("$pre/$fine=$run")
      per_seed+=("$pre-$fine-s$seed=$run")
    done
  done
done
mapfile -t tests < <(scripts/test_scenarios.sh)
$DLEPVT eval --models "${models[@]}" --json "$DOCS.json" -- "${tests[@]}" | tee "$DOCS.md"
# The same evaluation with one row per run: the spread between seeds (with several).
if [ "$(wc -w <<< "$SEEDS")" -gt 1 ]; then
  $DLEPVT eval --models "${per_seed[@]}" -- "${tests[@]}" > "$DOCS-seeds.md"
fi
