#!/usr/bin/env bash
# Evaluate finished runs again on episode seeds never used to choose a setting:
#   docs/experiments/heldout_eval.sh RUN_DIR...
# Run seed S is evaluated on episode seed 9000 + S (the run's own final table used S + 1,
# and seeds 2-3's episodes were looked at while screening), 100 episodes per scenario, the
# learned policy beside QLB and random on the same episodes; writes RUN_DIR/heldout/table.md.
# It owns both cores while it runs (about 2.5 minutes per run on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/../.."
export OPENBLAS_NUM_THREADS=1
for run in "$@"; do
    s=$(sed -n 's/^seed = \([0-9]*\)$/\1/p' "$run/config.toml")
    mkdir -p "$run/heldout"
    ./target/release/bodyguard eval --controller policy,qlb,random --checkpoint "$run" \
        --scenario all --episodes 100 --seed $((9000 + s)) >"$run/heldout/table.md"
    echo "$run: episode seed $((9000 + s))"
done
