#!/usr/bin/env bash
# The data-diversity experiment (the paper's Table 6; docs/RESULTS.md section 15): SSL+FNT of
# the default model (config/train-cpu.toml; the paper's 500k variant cannot run through the
# statically sized engine, see section 15) with pretraining data and finetuning data each
# the basis set (config/experiments/diversity-basis.toml) or a mixed set (pretraining:
# config/split.toml; finetuning: config/experiments/diversity-mixed-finetuning.toml). As in the
# paper, pretraining is repeated per seed and each pretrained encoder is finetuned once on
# each finetuning set. Finished runs are kept, interrupted ones resumed; then export and
# evaluation on the test split of every combination, seeds pooled → docs/diversity.md,
# docs/diversity.json, and per run → docs/diversity-seeds.md. SEEDS (default "0 1 2") picks the seeds. Needs out/prepared-all. Run
# from the repository root.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
CONFIG=${CONFIG:-config/train-cpu.toml}
DATA=${DATA:-out/prepared-all}
OUT=${OUT:-runs/diversity}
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
$DLEPVT eval --models "${models[@]}" --json docs/diversity.json -- "${tests[@]}" | tee docs/diversity.md
# The same evaluation with one row per run: the spread between seeds.
$DLEPVT eval --models "${per_seed[@]}" -- "${tests[@]}" > docs/diversity-seeds.md
