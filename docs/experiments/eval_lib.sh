# Sourced by the evaluation scripts (heldout_eval.sh, fixed_eval.sh, own_eval.sh,
# cross_eval.sh) and matched_maddpg.sh, from the repository root: a finished run's seed and
# scenarios from its config.toml, and one `bodyguard eval` of its policy beside QLB and random
# on the same episodes, written to RUN/SUBDIR/table.md. Each evaluation owns both cores while it runs.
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
