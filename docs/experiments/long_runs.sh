#!/usr/bin/env bash
# Long wall-clock runs, one at a time (each owns both cores), for the 60-minute targets:
#   docs/experiments/long_runs.sh ALGO BUDGET "SEEDS" [extra train flags...]
# e.g. `docs/experiments/long_runs.sh mappo 60m "1 2 3"`. Runs go to experiments/long/
# (ignored by git), one directory and log per seed; a seed whose run finished (eval/table.md
# exists) is skipped, so the script can be rerun after an interruption. Write each result
# into the lab notebook (docs/experiments/README.md) when it ends.
set -euo pipefail
cd "$(dirname "$0")/../.."
algo=$1 budget=$2 seeds=$3
shift 3
out=experiments/long
mkdir -p "$out"
export OPENBLAS_NUM_THREADS=1
for s in $seeds; do
    run="$out/$algo-$budget-seed$s"
    if [ -f "$run/eval/table.md" ]; then
        echo "skip $run (finished)"
        continue
    fi
    rm -rf "$run"
    echo "$(date -u +%FT%TZ) start $run"
    ./target/release/bodyguard train --algo "$algo" --budget "$budget" --seed "$s" \
        --eval-episodes 100 --run-dir "$run" "$@" >"$run.log" 2>&1
    echo "$(date -u +%FT%TZ) end $run"
done
