#!/usr/bin/env bash
# Rewrites tests/golden/baseline-outputs.txt, the `dlepvt baseline` outputs (CRC-32 and bytes)
# of every shipped scenario and shared real set in both modes that tools' baseline_cmd test
# compares with. Run only after a change to the baseline's results that is meant (say so in the
# commit), from the repository root with ../shared/data beside it.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
[ -d ../shared/data ] || { echo "../shared/data is missing: the list covers the shared real sets" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
manifests=(data/*/scenario.toml scenarios/shared/*.toml scenarios/pool/*.toml)
$DLEPVT baseline "${manifests[@]}" --out "$work/sd" > /dev/null
$DLEPVT baseline --ud "${manifests[@]}" --out "$work/ud" > /dev/null
python3 - "$work" > tests/golden/baseline-outputs.txt <<'PY'
import os, sys, zlib
work = sys.argv[1]
print("# `dlepvt baseline` outputs (default mode \"sd\": SD where a scenario has a base; \"ud\": --ud) of")
print("# every shipped scenario and every shared real set (scenarios/shared, scenarios/pool): file,")
print("# CRC-32 (ISO-HDLC, Python's zlib.crc32), bytes. Written by scripts/baseline_golden.sh;")
print("# checked by tools' baseline_cmd tests.")
rows = []
for mode in ("sd", "ud"):
    for f in os.listdir(os.path.join(work, mode)):
        data = open(os.path.join(work, mode, f), "rb").read()
        rows.append(f"{mode} {f} {zlib.crc32(data):08x} {len(data)}")
print("\n".join(sorted(rows)))
PY
