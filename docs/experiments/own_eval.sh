#!/usr/bin/env bash
# A finished run's own final table again, with the current binary:
#   docs/experiments/own_eval.sh RUN_DIR...
# What `train` evaluates at its end (its latest checkpoint, the policy's draw, 100 episodes
# per scenario of episode seed = run seed + 1, on the scenarios it trained on, in its own
# simulator, QLB and random on the same episodes), written over RUN_DIR/eval/table.md; the
# table train wrote is kept once as RUN_DIR/eval/table.train.md. For records made before an
# evaluation change (2026-12-18: a policy's draws restart per scenario). It owns both cores
# while it runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
. docs/experiments/eval_lib.sh
for run in "$@"; do
    s=$(run_seed "$run")
    [ -f "$run/eval/table.train.md" ] || cp "$run/eval/table.md" "$run/eval/table.train.md"
    eval_table "$run" eval 100 $((s + 1)) "$(run_scenarios "$run")"
    echo "$run: its final table again, episode seed $((s + 1))"
done
