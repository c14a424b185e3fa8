#!/usr/bin/env bash
# Prints the test scenarios' manifests, one per line (used by scripts/eval.sh and the
# experiment scripts): the real sets of the test split that are present (the Berlin excerpt
# only when the full drive is absent: it is a part of it) and the simulated test seeds of
# $SIM (default out/sim-training). Run from the repository root.
SIM=${SIM:-out/sim-training}
for m in scenarios/shared/ucr_riverside_dgnss_20200712.toml scenarios/shared/urbannav_hk_tst_static_20200603.toml scenarios/shared/smartloc_berlin_potsdamer_platz.toml; do
  [ -f "../shared/data/$(basename "$m" .toml)/SOURCE.md" ] && echo "$m"
done
[ -f ../shared/data/smartloc_berlin_potsdamer_platz/SOURCE.md ] || echo data/smartloc_berlin_excerpt/scenario.toml
ls "$SIM"/simtest_*/scenario.toml
