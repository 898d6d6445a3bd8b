#!/usr/bin/env bash
# Evaluate finished runs again on episode seeds never used to choose a setting:
#   docs/experiments/heldout_eval.sh RUN_DIR...
# Run seed S is evaluated on episode seed 9000 + S (the run's own final table used S + 1,
# and seeds 2-3's episodes were looked at while screening), 100 episodes per scenario, the
# learned policy beside QLB and random on the same episodes, on the scenarios the run trained
# on (its config's `scenarios`: all four for MAUPG, one for a scenario-specific MADDPG run);
# writes RUN_DIR/heldout/table.md.
# It owns both cores while it runs (10-20 s per four-scenario run on a 2-core AMD EPYC).
set -euo pipefail
cd "$(dirname "$0")/../.."
export OPENBLAS_NUM_THREADS=1
for run in "$@"; do
    s=$(sed -n 's/^seed = \([0-9]*\)$/\1/p' "$run/config.toml")
    sc=$(sed -n 's/^scenarios = "\(.*\)"$/\1/p' "$run/config.toml")
    mkdir -p "$run/heldout"
    ./target/release/bodyguard eval --controller policy,qlb,random --checkpoint "$run" \
        --scenario "${sc:-all}" --episodes 100 --seed $((9000 + s)) >"$run/heldout/table.md"
    echo "$run: episode seed $((9000 + s))"
done
