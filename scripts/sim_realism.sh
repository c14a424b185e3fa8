#!/usr/bin/env bash
# Simulated presets side by side with the real drives (docs/RESULTS.md, docs/figures/sim_realism.svg).
# Berlin-matched simulations use the shipped smartLoc broadcast files (GPS + GLONASS, the
# constellations of the Berlin drive) at its place and time; the default-nav ones use the
# shipped Nagoya file (GPS, Galileo, BeiDou, GLONASS). Run from the repository root.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
OUT=${OUT:-out/sim-realism}
B=data/smartloc_berlin_excerpt
for preset in open medium deep; do
  for seed in 1 2 3; do
    $DLEPVT simulate --preset $preset --seed $seed --duration 600 --out $OUT/berlin_${preset}_$seed \
      --name sim_${preset}_${seed}_gps_glo --nav $B/brdc1580.16n --nav $B/brdc1580.16g \
      --lat 52.51 --lon 13.37 --start-tow 126600 > /dev/null
    $DLEPVT simulate --preset $preset --seed $seed --duration 600 --out $OUT/default_${preset}_$seed \
      --name sim_${preset}_${seed}_4const > /dev/null
  done
done
real=()
for m in scenarios/shared/smartloc_berlin_potsdamer_platz.toml scenarios/shared/ucr_riverside_dgnss_20200712.toml scenarios/shared/urbannav_hk_tst_static_20200603.toml; do
  [ -f "$(dirname $m)/../../../shared/data/$(basename $m .toml)/SOURCE.md" ] && real+=("$m")
done
$DLEPVT realism "${real[@]}" $OUT/berlin_*/scenario.toml $OUT/default_*/scenario.toml --figure docs/figures/sim_realism.svg
# Each real urban set against its simulated twins (scripts/make_site_twins.sh, out/sim-twins)
# and, before the twins, against the presets that trained the released models (out/sim-training,
# UD seeds 1-4: deep for Berlin, medium for TST), statistic by statistic with the tolerances
# of `realism --twin` → docs/realism-twins.md.
TWINS=${TWINS:-out/sim-twins}
TRAINING=${TRAINING:-out/sim-training}
if [ -d "$TWINS" ] && [ -d "$TRAINING" ] && [ ${#real[@]} -gt 0 ]; then
  $DLEPVT realism "${real[@]}" "$TWINS"/simsite_{berlin,hk2020,ucr}_*/scenario.toml "$TRAINING"/simtrain_{deep,medium,open}_?_ud/scenario.toml \
    --figure docs/figures/sim_realism_twins.svg \
    --twin smartloc_berlin_potsdamer_platz=simtrain_deep_ --twin smartloc_berlin_potsdamer_platz=simsite_berlin_ \
    --twin urbannav_hk_tst_static_20200603=simtrain_medium_ --twin urbannav_hk_tst_static_20200603=simsite_hk2020_ \
    --twin ucr_riverside_dgnss_20200712=simtrain_open_ --twin ucr_riverside_dgnss_20200712=simsite_ucr_ > docs/realism-twins.md
fi
