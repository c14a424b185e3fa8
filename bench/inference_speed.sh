#!/usr/bin/env bash
# Host inference speed, one core: shared-model f32 and integer passes of a weights blob, and
# the same model in PyTorch eager (1 thread), side by side (docs/RESULTS.md). Needs
# `pip install torch` and a blob from `dlepvt export`.
set -euo pipefail
BLOB=${BLOB:-runs/sprvo/model.dleb}
STEPS=${STEPS:-20}
cargo run --release -q -p tools --bin dlepvt -- bench --inference "$BLOB" --steps "$STEPS"
python3 "$(dirname "$0")/torch_reference.py" --inference --threads 1 --steps "$STEPS"
