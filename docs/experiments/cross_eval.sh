#!/usr/bin/env bash
# The paper's Experiment 1 at the long runs' scale: each finished scenario-specific MADDPG run
# (docs/experiments/matched_maddpg.sh) evaluated on all four scenarios:
#   docs/experiments/cross_eval.sh RUN_DIR...
# 100 episodes per scenario of episode seed = run seed + 1, the episodes of the MAUPG run's
# own final table of the same seed (a scenario's episodes do not depend on the other scenarios
# evaluated), the learned policy beside QLB and random on the same episodes. Writes
# RUN_DIR/cross/table.md; `python3 docs/experiments/long_table.py --confusion SOURCES` makes
# the confusion matrix of them. It owns both cores while it runs (10-20 s per run).
set -euo pipefail
cd "$(dirname "$0")/../.."
. docs/experiments/eval_lib.sh
for run in "$@"; do
    s=$(run_seed "$run")
    eval_table "$run" cross 100 $((s + 1)) all
    echo "$run: all four scenarios, episode seed $((s + 1))"
done
