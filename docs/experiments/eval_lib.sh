# Sourced by the evaluation scripts (heldout_eval.sh, fixed_eval.sh, own_eval.sh,
# cross_eval.sh), matched_maddpg.sh and distill.sh, from the repository root: a finished
# run's seed and scenarios from its config.toml, whether a run finished its budget, and one
# `bodyguard eval` of its policy beside QLB and random on the same episodes, written to
# RUN/SUBDIR/table.md. Each evaluation owns both cores while it runs.
export OPENBLAS_NUM_THREADS=1

# The run's seed (`seed = N` in RUN/config.toml).
run_seed() { sed -n 's/^seed = \([0-9]*\)$/\1/p' "$1/config.toml"; }

# The scenarios the run trained on (its `scenarios`; `all` when absent).
run_scenarios() {
    local sc
    sc=$(sed -n 's/^scenarios = "\(.*\)"$/\1/p' "$1/config.toml")
    echo "${sc:-all}"
}

# eval_table RUN SUBDIR EPISODES EPISODE_SEED SCENARIOS [more `eval` flags...]
eval_table() {
    local run=$1 sub=$2 episodes=$3 seed=$4 scenarios=$5
    shift 5
    mkdir -p "$run/$sub"
    ./target/release/bodyguard eval --controller policy,qlb,random --checkpoint "$run" \
        --scenario "$scenarios" --episodes "$episodes" --seed "$seed" "$@" >"$run/$sub/table.md"
}

# run_finished RUN STEPS: whether RUN finished a budget of STEPS env steps: its final table
# exists and it received them all (a run stopped early, by a signal or the end of a session,
# also writes a final table, of a shorter run).
run_finished() {
    [ -f "$1/eval/table.md" ] && python3 -c 'import json, sys
sys.exit(json.load(open(sys.argv[1]))["learner"]["env_steps_received"] < int(sys.argv[2]))' \
        "$1/summary.json" "$2" 2>/dev/null
}
