#!/usr/bin/env bash
# Evaluate finished runs again on episode seeds never used to choose a setting:
#   docs/experiments/heldout_eval.sh RUN_DIR...
# Run seed S is evaluated on episode seed 9000 + S (the run's own final table used S + 1,
# and seeds 2-3's episodes were looked at while screening), 100 episodes per scenario, the
# learned policy beside QLB and random on the same episodes, on the scenarios the run trained
# on (its config's `scenarios`: all four for MAUPG, one for a scenario-specific MADDPG run);
# writes RUN_DIR/heldout/table.md. EPISODES, SEED_BASE and OUT change the 100, the 9000 and
# `heldout`: `EPISODES=1000 SEED_BASE=9100 OUT=heldout1k` is the larger held-out sample
# (episode seeds 9101-9103) of docs/results/maupg-bc-60min.
# It owns both cores while it runs (10-20 s per four-scenario run on a 2-core AMD EPYC).
set -euo pipefail
cd "$(dirname "$0")/../.."
. docs/experiments/eval_lib.sh
episodes=${EPISODES:-100} base=${SEED_BASE:-9000} out=${OUT:-heldout}
for run in "$@"; do
    s=$(run_seed "$run")
    eval_table "$run" "$out" "$episodes" $((base + s)) "$(run_scenarios "$run")"
    echo "$run: $episodes episodes of seed $((base + s)) -> $run/$out"
done
