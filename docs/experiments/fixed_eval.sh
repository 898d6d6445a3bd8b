#!/usr/bin/env bash
# Evaluate finished random-layout runs on the authors' protocol, the nine fixed layouts:
#   docs/experiments/fixed_eval.sh RUN_DIR...
# The run's own simulator with `eval --layouts 9` (layout_seed 0, the set
# docs/experiments/fixed-layouts.toml trains on), 100 episodes per scenario of episode seed =
# run seed + 1, the learned policy beside QLB and random on the same layouts, on the scenarios
# the run trained on (its config's `scenarios`, as heldout_eval.sh); means and CIs are over
# the nine layouts (an episode replays its layout exactly). Writes RUN_DIR/fixed9/table.md.
# It owns both cores while it runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
. docs/experiments/eval_lib.sh
for run in "$@"; do
    s=$(run_seed "$run")
    eval_table "$run" fixed9 100 $((s + 1)) "$(run_scenarios "$run")" --layouts 9
    echo "$run: 9 fixed layouts, episode seed $((s + 1))"
done
