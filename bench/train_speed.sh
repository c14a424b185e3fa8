#!/usr/bin/env bash
# Training speed of the default model, burn (default flex backend) and PyTorch eager (2 threads),
# side by side on the same machine, same batch shape (docs/RESULTS.md). Needs `pip install torch`.
set -euo pipefail
BATCH=${BATCH:-64}
STEPS=${STEPS:-30}
cargo run --release -q -p tools --bin dlepvt -- bench --train --batch "$BATCH" --steps "$STEPS"
python3 "$(dirname "$0")/torch_reference.py" --threads 2 --batch "$BATCH" --steps "$STEPS"
