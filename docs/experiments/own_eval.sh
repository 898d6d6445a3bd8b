#!/usr/bin/env bash
# A finished run's own final table again, with the current binary:
#   docs/experiments/own_eval.sh RUN_DIR...
# What `train` evaluates at its end (its latest checkpoint, the policy's draw, 100 episodes
# per scenario of episode seed = run seed + 1, on the scenarios it trained on, in its own
# simulator, QLB and random on the same episodes), written over RUN_DIR/eval/table.md; the
# table train wrote is kept once as RUN_DIR/eval/table.train.md. For records made before an
# evaluation change (session 19: a policy's draws restart per scenario). It owns both cores
# while it runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
export OPENBLAS_NUM_THREADS=1
for run in "$@"; do
    s=$(sed -n 's/^seed = \([0-9]*\)$/\1/p' "$run/config.toml")
    sc=$(sed -n 's/^scenarios = "\(.*\)"$/\1/p' "$run/config.toml")
    [ -f "$run/eval/table.train.md" ] || cp "$run/eval/table.md" "$run/eval/table.train.md"
    ./target/release/bodyguard eval --controller policy,qlb,random --checkpoint "$run" \
        --scenario "${sc:-all}" --episodes 100 --seed $((s + 1)) >"$run/eval/table.md"
    echo "$run: its final table again, episode seed $((s + 1))"
done
