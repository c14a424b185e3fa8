#!/usr/bin/env bash
# Training speed of the default model, burn (default flex backend; one worker and the default
# two data-parallel workers) and PyTorch eager (1 and 2 threads), side by side on the same
# machine, same batch shape, interleaved REPEAT times so that drifting machine load hits all
# alike (docs/RESULTS.md). Needs `pip install torch`.
set -euo pipefail
BATCH=${BATCH:-64}
STEPS=${STEPS:-15}
REPEAT=${REPEAT:-3}
cargo build --release -q -p tools --bin dlepvt
DLEPVT=${CARGO_TARGET_DIR:-target}/release/dlepvt
for _ in $(seq "$REPEAT"); do
  "$DLEPVT" bench --train --batch "$BATCH" --steps "$STEPS" --workers 1
  "$DLEPVT" bench --train --batch "$BATCH" --steps "$STEPS"
  python3 "$(dirname "$0")/torch_reference.py" --threads 1 --batch "$BATCH" --steps "$STEPS"
  python3 "$(dirname "$0")/torch_reference.py" --threads 2 --batch "$BATCH" --steps "$STEPS"
done
