#!/usr/bin/env bash
# Ingest + baseline of the UCR drive (63.5 min, 1 Hz), `dlepvt baseline` against RTKLIB's
# `rnx2rtkp` side by side in one run (docs/RESULTS.md, speed section): SD (rover + base;
# rnx2rtkp -p 1, DGPS) and UD (single point, -p 0); L1, 15° mask, broadcast ephemeris,
# Klobuchar, Saastamoinen, forward, GPS + GLONASS + Galileo + BeiDou. Both read the same
# decompressed RINEX files (RTKLIB would decompress a .gz beside its input, which is read-only).
# RUNS (default 5) paired runs, alternating; medians of the wall time and of the peak resident
# memory (GNU time). Installs Debian's rtklib package (and GNU time) when missing and prints its
# version beside the numbers. Needs ../shared/data; run from the repository root after
# `cargo build --release -p tools --bin dlepvt` (or DLEPVT=<binary>).
set -euo pipefail
DLEPVT=${DLEPVT:-target/release/dlepvt}
RUNS=${RUNS:-5}
DATA=../shared/data/ucr_riverside_dgnss_20200712/unpacked_gz
[ -d "$DATA" ] || { echo "$DATA is missing" >&2; exit 1; }
[ -x "$DLEPVT" ] || { echo "$DLEPVT is missing: cargo build --release -p tools --bin dlepvt" >&2; exit 1; }
if ! command -v rnx2rtkp >/dev/null || [ ! -x /usr/bin/time ]; then
  apt-get update -qq && apt-get install -y -qq rtklib time >/dev/null
fi
version=$(dpkg-query -W -f '${Version}' rtklib 2>/dev/null || echo unknown)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for f in COM3_200712.obs COM3_200712.nav rbst0711base.obs; do gzip -dc "$DATA/$f.gz" > "$work/$f"; done
base_ecef="-2430697.636 -4704189.056 3544329.070"
cat > "$work/sd.toml" <<TOML
name = "ucr_bench"
category = "in_distribution"
rover = "COM3_200712.obs"
navigation = ["COM3_200712.nav"]
[base]
observations = "rbst0711base.obs"
position_ecef = [${base_ecef// /, }]
TOML
# RTKLIB options: the baseline's configuration (docs/RESULTS.md section 1).
cat > "$work/rtklib.conf" <<CONF
pos1-frequency     =l1
pos1-soltype       =forward
pos1-elmask        =15
pos1-ionoopt       =brdc
pos1-tropopt       =saas
pos1-sateph        =brdc
pos1-navsys        =45
CONF
# measure LABEL CMD...: appends "LABEL seconds kbytes" of one run to $work/runs.
measure() {
  local label=$1
  shift
  /usr/bin/time -f "$label %e %M" -a -o "$work/runs" "$@" > /dev/null 2>&1
}
for _ in $(seq "$RUNS"); do
  measure dlepvt-sd "$DLEPVT" baseline "$work/sd.toml" --out "$work/out"
  measure rtklib-sd rnx2rtkp -k "$work/rtklib.conf" -p 1 -r $base_ecef -o "$work/sd.pos" "$work/COM3_200712.obs" "$work/rbst0711base.obs" "$work/COM3_200712.nav"
  measure dlepvt-ud "$DLEPVT" baseline --ud "$work/sd.toml" --out "$work/out"
  measure rtklib-ud rnx2rtkp -k "$work/rtklib.conf" -p 0 -o "$work/ud.pos" "$work/COM3_200712.obs" "$work/COM3_200712.nav"
done
# Fixes each program wrote (rnx2rtkp: its .pos lines; dlepvt: its CSV rows with status ok).
fixes() { grep -vc '^%' "$1"; }
count_ours() { grep -c ',ok,' "$work/out/ucr_bench.csv"; }
median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
stat() { awk -v l="$1" -v c="$2" '$1 == l {print $c}' "$work/runs" | median; }
declare -A rtklib_fixes ours_fixes
rtklib_fixes[sd]=$(fixes "$work/sd.pos")
rtklib_fixes[ud]=$(fixes "$work/ud.pos")
"$DLEPVT" baseline "$work/sd.toml" --out "$work/out" > /dev/null 2>&1
ours_fixes[sd]=$(count_ours)
"$DLEPVT" baseline --ud "$work/sd.toml" --out "$work/out" > /dev/null 2>&1
ours_fixes[ud]=$(count_ours)
echo "UCR drive, $RUNS paired runs, medians; RTKLIB = Debian rtklib $version (rnx2rtkp)"
echo
echo "| mode | dlepvt baseline (s) | rnx2rtkp (s) | ratio (wall) | peak memory dlepvt / rnx2rtkp (MiB) | fixes dlepvt / rnx2rtkp |"
echo "|---|---:|---:|---:|---:|---:|"
for mode in sd ud; do
  ours=$(stat "dlepvt-$mode" 2)
  theirs=$(stat "rtklib-$mode" 2)
  awk -v m="${mode^^}" -v a="$ours" -v b="$theirs" -v ma="$(stat "dlepvt-$mode" 3)" -v mb="$(stat "rtklib-$mode" 3)" -v fa="${ours_fixes[$mode]}" -v fb="${rtklib_fixes[$mode]}" \
    'BEGIN {printf "| %s | %.3f | %.3f | %.1f× faster | %.0f / %.0f | %d / %d |\n", m, a, b, b / a, ma / 1024, mb / 1024, fa, fb}'
done
