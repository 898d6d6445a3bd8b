#!/usr/bin/env bash
# MAUPG cloning a long universal MAPPO team on all four scenarios (2026-12-24, lab notebook):
#   docs/experiments/distill.sh "TEACHER_SEED:STUDENT_SEED ..." [TEACHER_STEPS [STUDENT_STEPS]]
# e.g. `docs/experiments/distill.sh "3:2 1:1"`. For each pair, the teacher
# (`train --algo mappo --budget TEACHER_STEPS --seed T`, default 40M env steps) goes to
# experiments/long/mappo-teacher-seedT/ unless a finished one is there, then the student
# (`train --config docs/experiments/mappo-teacher-all.toml`, its checkpoint set to that teacher,
# STUDENT_STEPS env steps, default 2.57M, seed S) to experiments/long/maupg-distill-tT-seedS/.
# One run at a time (each owns both cores); a finished run is skipped, so the script can be
# rerun after an interruption. Then `docs/experiments/heldout_eval.sh` on each student, and
# `docs/experiments/matched_maddpg.sh STUDENT_RUN` for the scenario-specific MADDPG of the
# same settings. Write each result into the lab notebook when it ends.
set -euo pipefail
cd "$(dirname "$0")/../.."
pairs=$1 teacher_steps=${2:-40000000} student_steps=${3:-2570000}
. docs/experiments/eval_lib.sh
out=experiments/long
mkdir -p "$out"
for pair in $pairs; do
    t=${pair%%:*} s=${pair##*:}
    teacher="$out/mappo-teacher-seed$t"
    if run_finished "$teacher" "$teacher_steps"; then
        echo "skip $teacher (finished)"
    else
        rm -rf "$teacher"
        echo "$(date -u +%FT%TZ) start $teacher"
        ./target/release/bodyguard train --algo mappo --budget "$teacher_steps" --seed "$t" \
            --eval-episodes 100 --run-dir "$teacher" >"$teacher.log" 2>&1
    fi
    student="$out/maupg-distill-t$t-seed$s"
    if run_finished "$student" "$student_steps"; then
        echo "skip $student (finished)"
        continue
    fi
    rm -rf "$student"
    sed "s#^checkpoint = .*#checkpoint = \"$teacher\"#" docs/experiments/mappo-teacher-all.toml \
        >"$student.toml"
    echo "$(date -u +%FT%TZ) start $student"
    ./target/release/bodyguard train --config "$student.toml" --budget "$student_steps" \
        --seed "$s" --eval-episodes 100 --run-dir "$student" >"$student.log" 2>&1
    echo "$(date -u +%FT%TZ) end $student"
done
