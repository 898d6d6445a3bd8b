#!/usr/bin/env bash
# Hunt flaky tests: run some of the suite N times in a row, optionally with busy-loop
# processes beside it, and stop at the first failure (its output is kept).
#
#   deploy/flakes.sh [--repeat N] [--load K] [--keep-going] [-- CARGO TEST ARGS...]
#
# Default: the process-level tests (the real binaries over iceoryx2), 10 times, no load:
#   deploy/flakes.sh --repeat 30 -- -p bodyguard-tests --test faults a_killed_actor
#   deploy/flakes.sh --repeat 10 --load 2 -- -p bodyguard-tests --test faults a_killed_actor
# The binaries are built once first; each round's log is in $FLAKES_DIR (default
# target/flakes/), and the last line printed is "flakes: P passed, F failed".
set -euo pipefail
cd "$(dirname "$0")/.."

repeat=10
load=0
keep_going=0
args=()
while (($#)); do
    case "$1" in
        --repeat) repeat="$2"; shift 2 ;;
        --load) load="$2"; shift 2 ;;
        --keep-going) keep_going=1; shift ;;
        --) shift; args=("$@"); break ;;
        *) echo "flakes: unknown argument $1 (see the comment at the top of $0)" >&2; exit 2 ;;
    esac
done
if ((${#args[@]} == 0)); then
    args=(-p bodyguard-tests --test faults --test train)
fi
[[ "$repeat" =~ ^[0-9]+$ ]] && ((repeat > 0)) || { echo "flakes: --repeat takes a count" >&2; exit 2; }
[[ "$load" =~ ^[0-9]+$ ]] || { echo "flakes: --load takes a count" >&2; exit 2; }

dir="${FLAKES_DIR:-target/flakes}"
mkdir -p "$dir"
rm -f "$dir"/round-*.log "$dir/measured.txt"
cargo build --workspace --bins -q
cargo test "${args[@]}" --no-run -q 2>/dev/null

busy=()
stop_load() { for p in "${busy[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap stop_load EXIT
for ((i = 0; i < load; i++)); do
    (while :; do :; done) &
    busy+=("$!")
done
((load)) && echo "flakes: $load busy-loop process(es) running beside the tests" >&2

passed=0
failed=0
for ((r = 1; r <= repeat; r++)); do
    log="$dir/round-$r.log"
    start=$(date +%s)
    if cargo test "${args[@]}" -q -- --nocapture >"$log" 2>&1; then
        passed=$((passed + 1))
        echo "flakes: round $r/$repeat passed in $(($(date +%s) - start)) s" >&2
    else
        failed=$((failed + 1))
        echo "flakes: round $r/$repeat FAILED in $(($(date +%s) - start)) s; log: $log" >&2
        grep -E "panicked|FAILED|failures:" "$log" | head -20 >&2 || true
        ((keep_going)) || break
    fi
done
# What the tests measured (restart and stop durations, ...), every round, one file.
grep -h "^measured:" "$dir"/round-*.log >"$dir/measured.txt" 2>/dev/null || true
echo "flakes: durations the tests measured, every round: $dir/measured.txt" >&2
echo "flakes: $passed passed, $failed failed"
((failed == 0))
