#!/usr/bin/env bash
# Long wall-clock runs, one at a time (each owns both cores): a thin wrapper over
# `bodyguard sweep` (one point, several seeds):
#   docs/experiments/long_runs.sh ALGO BUDGET "SEEDS" [more sweep flags...]
# e.g. `docs/experiments/long_runs.sh mappo 60m "1 2 3"` is
#   bodyguard sweep --out experiments/long/mappo-60m --set algo=mappo --seeds 1,2,3 --budget 60m
# Runs go to experiments/long/NAME-BUDGET/runs/ (ignored by git; NAME defaults to ALGO), each
# evaluated on the sweep's held-out episodes (episode seed 3000000, 100 per scenario) beside
# QLB; a run whose summary.json shows its whole budget trained is skipped, one with a
# checkpoint continued, so the script can be rerun after an interruption. A lever's runs get
# their own NAME, e.g. `NAME=maupg-decomposed docs/experiments/long_runs.sh maupg 30m "1 2"
# --config docs/experiments/decomposed.toml`; `--set teacher.algo=none` repeats the runs of
# the reports made before the teacher stage. (Runs before 2026-12-25 were made by an earlier
# form of this script, one directory per seed under experiments/long/NAME-BUDGET-seedS, each
# with its own final table of episode seed S + 1.) Write each result into the lab notebook.
set -euo pipefail
cd "$(dirname "$0")/../.."
algo=$1 budget=$2 seeds=$3
shift 3
export OPENBLAS_NUM_THREADS=1
exec ./target/release/bodyguard sweep --out "experiments/long/${NAME:-$algo}-$budget" \
    --set "algo=$algo" --seeds "$(echo $seeds | tr ' ' ',')" --budget "$budget" "$@"
