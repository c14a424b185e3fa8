#!/usr/bin/env bash
# Simulated twins of the real sites (docs/RESULTS.md, leave-one-site-out section): drives at each
# real site's coordinates and date with its own broadcast navigation files (its sky and
# constellation mix: Berlin GPS+GLONASS 2016, Hong Kong TST 2020 and Kowloon Tong 2021 with
# BeiDou GEO/IGSO, Riverside GPS+Galileo+BeiDou 2020, Nagoya four constellations 2024), each a
# domain-randomised city and receiver (`simulate --randomize`: buildings up to 240 m, street
# widths, blocks, glass facades, trees, correlator spacing, tracking threshold). Per site 4
# drives of 600 s at 1 Hz with seeds of their own (site n: 10n+1..10n+4, so no two sites share
# a city), starting 15 min apart from the real drive's start, deep and medium in turn, UD (the
# real urban drives have no base). Prepared with
# out/prepared-all's statistics into out/prepared-twins. Needs ../shared/data. Run from the
# repository root.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
SIM=${SIM:-out/sim-twins}
BASE=${BASE:-out/prepared-all}
OUT=${OUT:-out/prepared-twins}
D=../shared/data
# site: latitude longitude start (GPS seconds of week of the real drive) navigation files
site_args() {
  case $1 in
    berlin) echo "52.5096 13.3759 126641.7 $D/smartloc_berlin_potsdamer_platz/brdc1580.16n $D/smartloc_berlin_potsdamer_platz/brdc1580.16g" ;;
    hk2020) echo "22.2975 114.1722 270147 $(ls $D/urbannav_hk_tst_static_20200603/hksc155?.20?)" ;;
    hk2021) echo "22.3367 114.1760 358554 $D/klt1_hk_f9p_base_20210610/hksc1610.nav" ;;
    ucr) echo "33.9750 -117.3260 5784 $D/ucr_riverside_dgnss_20200712/unpacked_gz/COM3_200712.nav.gz" ;;
    nagoya) echo "35.1347 136.9776 $(ls data/matrtklib_static_nagoya/*.nav | head -1)" ;;
  esac
}
manifests=()
n=0
for site in berlin hk2020 hk2021 ucr nagoya; do
  read -r -a a <<< "$(site_args $site)"
  for k in 1 2 3 4; do
    seed=$((10 * n + k))
    preset=deep; [ $((k % 2)) = 0 ] && preset=medium
    name=simsite_${site}_${preset}_${seed}_ud
    if [ $site = nagoya ]; then
      start=(); navs=("${a[@]:2}")
    else
      start=(--start-tow "$(awk -v t="${a[2]}" -v k="$k" 'BEGIN { printf "%.1f", t + 900 * (k - 1) }')"); navs=("${a[@]:3}")
    fi
    nav_args=(); for f in "${navs[@]}"; do nav_args+=(--nav "$f"); done
    [ -f "$SIM/$name/scenario.toml" ] || $DLEPVT simulate --preset $preset --seed $seed --randomize --duration 600 --lat="${a[0]}" --lon="${a[1]}" "${start[@]}" "${nav_args[@]}" --ud --out "$SIM/$name" --name "$name"
    manifests+=("$SIM/$name/scenario.toml")
  done
  n=$((n + 1))
done
$DLEPVT prepare "${manifests[@]}" --stats "$BASE/stats.json" --out "$OUT"
