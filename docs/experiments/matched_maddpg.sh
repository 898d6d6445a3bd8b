#!/usr/bin/env bash
# Scenario-specific MADDPG beside a finished universal (MAUPG) run, one run per scenario:
#   docs/experiments/matched_maddpg.sh MAUPG_RUN_DIR [SCENARIOS] [extra train flags...]
# The budget rule: each MADDPG gets as many env steps of its scenario as the MAUPG
# run received of it (its summary.json, learner.env_steps_by_scenario), with the MAUPG run's
# config.toml otherwise (same seed, reward and learner settings; algo maddpg, one scenario).
# Its final table is on the same episodes as the MAUPG run's row of that scenario (episode
# seed = run seed + 1, scenes independent of the other scenarios evaluated). Runs go to
# experiments/long/maddpg-matched-<scenario>-seed<S>/ (OUT=DIR: DIR/ instead, for a second
# MAUPG run of the same seed), one log each; a finished one
# (eval/table.md exists and its summary.json shows the whole budget received) is skipped.
# One run at a time: each owns both cores.
set -euo pipefail
cd "$(dirname "$0")/../.."
src=$1
scenarios=${2:-"random-landmark shopping-mall street pie-in-the-face"}
shift $(($# >= 2 ? 2 : 1))
. docs/experiments/eval_lib.sh
seed=$(run_seed "$src")
out=${OUT:-experiments/long}
mkdir -p "$out"
for sc in $scenarios; do
    steps=$(python3 -c 'import json, sys
print(json.load(open(sys.argv[1]))["learner"]["env_steps_by_scenario"][sys.argv[2]])' \
        "$src/summary.json" "$sc")
    run="$out/maddpg-matched-$sc-seed$seed"
    if run_finished "$run" "$steps"; then
        echo "skip $run (finished)"
        continue
    fi
    rm -rf "$run"
    # The MAUPG run's per-scenario cloning settings, as one scenario's run takes them: a
    # `[learn.bc_policy]` teacher of this scenario (its `scenarios` narrowed to it; dropped if
    # it taught others only), and this scenario's `[learn.bc_coef_by_scenario]` weight as
    # `bc_coef` (the table is MAUPG's).
    python3 - "$src/config.toml" "$sc" >"$run.toml" <<'PY'
import re, sys, tomllib
text, sc = open(sys.argv[1]).read(), sys.argv[2]
learn = tomllib.loads(text).get("learn", {})
sections = re.split(r"(?m)^(?=\[)", text)
out = []
for sec in sections:
    head = sec.split("\n", 1)[0].strip()
    if head == "[learn.bc_policy]":
        p = learn["bc_policy"]
        if sc in p["scenarios"]:
            out.append(f'[learn.bc_policy]\ncheckpoint = "{p["checkpoint"]}"\nscenarios = ["{sc}"]\n\n')
        continue
    if head == "[learn.bc_coef_by_scenario]":
        continue
    if head == "[learn]" and sc in learn.get("bc_coef_by_scenario", {}):
        sec = re.sub(r"(?m)^bc_coef = .*$", f"bc_coef = {learn['bc_coef_by_scenario'][sc]}", sec)
    out.append(sec)
print("".join(out), end="")
PY
    echo "$(date -u +%FT%TZ) start $run ($steps env steps)"
    # No teacher stage of its own: the MAUPG run's teacher (above) or QLB, as `experiment
    # paper` does.
    ./target/release/bodyguard train --config "$run.toml" --algo maddpg --teacher none \
        --scenarios "$sc" --budget "$steps" --seed "$seed" --eval-episodes 100 \
        --run-dir "$run" "$@" >"$run.log" 2>&1
    echo "$(date -u +%FT%TZ) end $run"
done
