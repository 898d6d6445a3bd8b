#!/usr/bin/env bash
# Long wall-clock runs, one at a time (each owns both cores), for the 60-minute targets:
#   docs/experiments/long_runs.sh ALGO BUDGET "SEEDS" [extra train flags...]
# e.g. `docs/experiments/long_runs.sh mappo 60m "1 2 3"`. Runs go to experiments/long/
# (ignored by git), one directory and log per seed; a seed whose run finished (eval/table.md
# exists and summary.json shows the whole budget trained) is skipped, so the script can be
# rerun after an interruption. Write each result
# into the lab notebook (docs/experiments/README.md) when it ends. A lever's runs get their own
# directories with NAME, e.g. `NAME=maupg-decomposed docs/experiments/long_runs.sh maupg 30m
# "1 2" --config docs/experiments/decomposed.toml` (default NAME: ALGO). Since session 28 a
# MADDPG or MAUPG run of 30 minutes or more has a teacher stage by default (README, "The
# teacher stage"; the budget then covers teacher and student); the runs of the reports made
# before it had none: add `--teacher none` to repeat them.
set -euo pipefail
cd "$(dirname "$0")/../.."
algo=$1 budget=$2 seeds=$3
shift 3
out=experiments/long
mkdir -p "$out"
export OPENBLAS_NUM_THREADS=1
for s in $seeds; do
    run="$out/${NAME:-$algo}-$budget-seed$s"
    # Finished: its final table exists and it trained for its whole budget, its teacher
    # stage's included (a run stopped early, by a signal or the end of a session, also writes
    # a final table).
    if [ -f "$run/eval/table.md" ] && python3 -c 'import json, os, sys
b, run = sys.argv[2], sys.argv[1]
s = float(b[:-1]) * {"s": 1, "m": 60, "h": 3600}[b[-1]]
wall = lambda d: json.load(open(os.path.join(d, "summary.json")))["training_wall_s"]
t = os.path.join(run, "teacher")
sys.exit(wall(run) + (wall(t) if os.path.exists(os.path.join(t, "pick.json")) else 0) < 0.99 * s)' \
        "$run" "$budget" 2>/dev/null; then
        echo "skip $run (finished)"
        continue
    fi
    rm -rf "$run"
    echo "$(date -u +%FT%TZ) start $run"
    ./target/release/bodyguard train --algo "$algo" --budget "$budget" --seed "$s" \
        --eval-episodes 100 --run-dir "$run" "$@" >"$run.log" 2>&1
    echo "$(date -u +%FT%TZ) end $run"
done
