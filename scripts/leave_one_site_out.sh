#!/usr/bin/env bash
# Leave-one-site-out evaluation (docs/RESULTS.md, leave-one-site-out section): each real urban
# site held out in turn (folds in config/experiments/$EXPERIMENT-<fold>.toml: "berlin" = the
# smartLoc Berlin drive, "tst" = the UrbanNav TST static set); every other real set (urban and
# open sky, with the pool of scenarios/pool/) and the simulated scenarios train, validation comes
# from the training sites only, and the UCR drive keeps its time blocks (its test block is
# evaluated in every fold). EXPERIMENT: loso-twins (default, the primary variant: with the
# simulated twins of the other sites, scripts/make_site_twins.sh) or loso (without twins).
# Per fold and seed: SPRVO, SSL pretraining and SSL+FNT on the scaled schedule ($CONFIG),
# exported; then per fold `dlepvt eval` on the held-out site and the UCR test block, seeds
# pooled → docs/$EXPERIMENT-<fold>.md/.json, one row per run → docs/$EXPERIMENT-<fold>-seeds.md.
# Finished runs are kept, interrupted ones resumed (run it again after an interruption).
# Needs ../shared/data and out/prepared-all (scripts/make_training_data.sh); prepares
# scenarios/pool/ with out/prepared-all's statistics into out/prepared-pool, and the twins into
# out/prepared-twins, when missing.
# SEEDS (default "0 1 2") and FOLDS (default "berlin tst") pick the runs. ENCODER=<ssl run>/model.bpk
# finetunes every FNT run on that one pretrained encoder instead of pretraining per fold and seed
# (valid only for an encoder whose pretraining split held out every fold's site, as
# runs/ssl-full's config/split.toml does; FNT runs are then named <fold>-s<seed>-fnt-<ssl run>).
# Run from the repository root.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
CONFIG=${CONFIG:-config/train-cpu.toml}
BASE=${BASE:-out/prepared-all}
POOL=${POOL:-out/prepared-pool}
TWINS=${TWINS:-out/prepared-twins}
EXPERIMENT=${EXPERIMENT:-loso-twins}
OUT=${OUT:-runs/$EXPERIMENT}
DOCS=${DOCS:-docs/$EXPERIMENT}
SEEDS=${SEEDS:-"0 1 2"}
FOLDS=${FOLDS:-"berlin tst"}
source scripts/train_run.sh
[ -f "$BASE/stats.json" ] || { echo "$BASE is missing: run scripts/make_training_data.sh first" >&2; exit 1; }
[ -d ../shared/data ] || { echo "../shared/data is missing: the folds train and test on the shared real sets" >&2; exit 1; }
[ -f "$POOL/stats.json" ] || $DLEPVT prepare scenarios/pool/*.toml --stats "$BASE/stats.json" --out "$POOL"
[ -f "$TWINS/stats.json" ] || DLEPVT="$DLEPVT" BASE="$BASE" OUT="$TWINS" scripts/make_site_twins.sh
# Every prepared folder goes in; the fold's split says which scenarios train.
DATA=("$BASE" "$POOL" "$TWINS")
held_out() {
  case $1 in
    berlin) echo scenarios/shared/smartloc_berlin_potsdamer_platz.toml ;;
    tst) echo scenarios/shared/urbannav_hk_tst_static_20200603.toml ;;
  esac
}
fnt_name() {
  if [ -n "${ENCODER:-}" ]; then echo "fnt-$(basename "$(dirname "$ENCODER")")"; else echo fnt; fi
}
for seed in $SEEDS; do
  for fold in $FOLDS; do
    split=config/experiments/$EXPERIMENT-$fold.toml
    run=$OUT/$fold-s$seed
    train_run sprvo "$run-sprvo" --data "${DATA[@]}" --split "$split" --seed "$seed"
    if [ -z "${ENCODER:-}" ]; then
      train_run ssl "$run-ssl" --data "${DATA[@]}" --split "$split" --seed "$seed"
    fi
    train_run fnt "$run-$(fnt_name)" --data "${DATA[@]}" --split "$split" --encoder "${ENCODER:-$run-ssl/model.bpk}" --seed "$seed"
    for method in sprvo "$(fnt_name)"; do
      [ -f "$run-$method/model.dleb" ] || $DLEPVT export --run "$run-$method" --data "${DATA[@]}" --split "$split"
    done
  done
done
for fold in $FOLDS; do
  models=()
  per_seed=()
  for seed in $SEEDS; do
    models+=("SPRVO=$OUT/$fold-s$seed-sprvo" "SSL+FNT=$OUT/$fold-s$seed-$(fnt_name)")
    per_seed+=("SPRVO-s$seed=$OUT/$fold-s$seed-sprvo" "SSL+FNT-s$seed=$OUT/$fold-s$seed-$(fnt_name)")
  done
  scenarios=("$(held_out "$fold")" scenarios/shared/ucr_riverside_dgnss_20200712.toml)
  $DLEPVT eval --split "config/experiments/$EXPERIMENT-$fold.toml" --models "${models[@]}" --json "$DOCS-$fold.json" -- "${scenarios[@]}" | tee "$DOCS-$fold.md"
  if [ "$(wc -w <<< "$SEEDS")" -gt 1 ]; then
    $DLEPVT eval --split "config/experiments/$EXPERIMENT-$fold.toml" --models "${per_seed[@]}" -- "${scenarios[@]}" > "$DOCS-$fold-seeds.md"
  fi
done
