#!/usr/bin/env bash
# Wall time of `dlepvt prepare` over every shared real set and simulated training scenario
# (the inputs of scripts/make_training_data.sh) and of `dlepvt eval` of the released runs over
# the test scenarios (scripts/test_scenarios.sh), with 1 and with 2 threads (`--threads`);
# checks that both thread counts write the same datasets and print the same tables (docs/RESULTS.md,
# speed section). Needs the simulated scenarios of scripts/make_training_data.sh in $SIM and
# the released runs' model.dleb (scripts/eval.sh exports them). Run from the repository root
# after `cargo build --release -p tools --bin dlepvt` (or DLEPVT=<binary>).
set -euo pipefail
DLEPVT=${DLEPVT:-target/release/dlepvt}
SIM=${SIM:-out/sim-training}
[ -x "$DLEPVT" ] || { echo "$DLEPVT is missing: cargo build --release -p tools --bin dlepvt" >&2; exit 1; }
compgen -G "$SIM/*/scenario.toml" > /dev/null || { echo "no simulated scenarios in $SIM: run scripts/make_training_data.sh" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
real=(data/*/scenario.toml)
for m in scenarios/shared/*.toml; do
  [ -f "../shared/data/$(basename "$m" .toml)/SOURCE.md" ] && real+=("$m")
done
prepared=("${real[@]}" "$SIM"/*/scenario.toml)
mapfile -t tested < <(SIM="$SIM" scripts/test_scenarios.sh)
read -r -a runs <<< "$($DLEPVT released)"
seconds() { awk -v a="$1" -v b="$2" 'BEGIN {printf "%.1f", b - a}'; }
now() { date +%s.%N; }
echo "| command | scenarios | 1 thread (s) | 2 threads (s) | speed-up | outputs equal |"
echo "|---|---:|---:|---:|---:|---|"
for threads in 1 2; do
  t0=$(now)
  "$DLEPVT" prepare "${prepared[@]}" --threads "$threads" --out "$work/prepared-$threads" > "$work/prepare-$threads.txt"
  t1=$(now)
  "$DLEPVT" eval --models "${runs[@]}" --threads "$threads" -- "${tested[@]}" > "$work/eval-$threads.md" 2> /dev/null
  t2=$(now)
  prepare_s[$threads]=$(seconds "$t0" "$t1")
  eval_s[$threads]=$(seconds "$t1" "$t2")
done
same() { if "$@" > /dev/null 2>&1; then echo yes; else echo NO; fi; }
row() {
  awk -v c="$1" -v n="$2" -v a="$3" -v b="$4" -v e="$5" 'BEGIN {printf "| %s | %d | %.1f | %.1f | %.2f× | %s |\n", c, n, a, b, a / b, e}'
}
row "dlepvt prepare (shared real + simulated)" "${#prepared[@]}" "${prepare_s[1]}" "${prepare_s[2]}" "$(same diff -r "$work/prepared-1" "$work/prepared-2")"
row "dlepvt eval (released runs: ${runs[*]}; test scenarios)" "${#tested[@]}" "${eval_s[1]}" "${eval_s[2]}" "$(same diff "$work/eval-1.md" "$work/eval-2.md")"
