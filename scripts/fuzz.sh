#!/usr/bin/env bash
# The long fuzzing campaign (docs/RESULTS.md, hostile streams): EXECUTIONS of each decoder
# target (default 10 000 000), ENGINE_EXECUTIONS stream-engine runs (default 100 000) and
# BLOB_EXECUTIONS blob parses (default 20 000), RINEX_EXECUTIONS reads of damaged RINEX text
# (default 1 000 000), from SEED (default 1), with overflow checks
# (the dev profile). Findings are written to tests/fuzz-regressions/ (replayed by
# `cargo test -p system-tests --test fuzz`); exit status 1 when there are any.
# Run from the repository root; `cargo xtask test` runs a short campaign.
set -euo pipefail
EXECUTIONS=${EXECUTIONS:-10000000}
ENGINE_EXECUTIONS=${ENGINE_EXECUTIONS:-100000}
BLOB_EXECUTIONS=${BLOB_EXECUTIONS:-20000}
SEED=${SEED:-1}
fuzz() { cargo run -q -p system-tests --bin fuzz -- --seed "$SEED" "$@"; }
status=0
fuzz ubx rtcm --executions "$EXECUTIONS" || status=1
fuzz engine --executions "$ENGINE_EXECUTIONS" || status=1
fuzz blob --executions "$BLOB_EXECUTIONS" || status=1
fuzz rinex --executions "${RINEX_EXECUTIONS:-1000000}" || status=1
exit $status
