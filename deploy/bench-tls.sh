#!/usr/bin/env bash
# Delivered env steps/s between two "hosts" over mutual TLS beside plain TCP, measured in one
# run of this script on one machine (loopback): a learner host (`train --hosts`, no local
# actors) and an actor host (`bodyguard actors`) with N actors, once per mode and round,
# alternating tcp, tls, tcp, tls, ... The learner does not train (learning_starts is past the
# budget), so nothing throttles the actors and the number is the link's: batches encoded,
# encrypted (tls), sent through Zenoh, decrypted, checked and copied into iceoryx2 by the
# learner host's bridge. Both hosts share this machine's cores, so TLS's CPU cost is paid
# twice out of the same budget (a pessimistic measure for two real hosts).
#
#   deploy/bench-tls.sh [--budget 60s] [--actors 2] [--rounds 2] [--warmup 15] [--no-build]
#
# Prints one line per run and a final JSON object {tcp, tls, ratio} (medians over rounds).
set -euo pipefail
cd "$(dirname "$0")/.."

budget=60s actors=2 rounds=2 warmup=15 build=1
while [ $# -gt 0 ]; do
    case "$1" in
        --budget) budget=$2; shift 2 ;;
        --actors) actors=$2; shift 2 ;;
        --rounds) rounds=$2; shift 2 ;;
        --warmup) warmup=$2; shift 2 ;;
        --no-build) build=0; shift ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done
if [ "$build" = 1 ]; then
    cargo build --release --bins
fi
bin=target/release/bodyguard
work=$(mktemp -d /tmp/bench-tls.XXXXXX)
trap 'rm -rf "$work"' EXIT
"$bin" certs init "$work/ca" >/dev/null
"$bin" certs issue "$work/ca" --host a --role learner --san 127.0.0.1 >/dev/null
"$bin" certs issue "$work/ca" --host b --role actors >/dev/null
cat >"$work/train.toml" <<EOF
# Transport only: no updates, so the learner never throttles the actors.
[learn]
learning_starts = 1000000000
EOF

# Env steps/s from a run's metrics.csv, from the first row at or after the warm-up.
rate() {
    awk -F, -v warm="$warmup" 'NR == 1 { next }
        $1 >= warm && !w { w = $1; e = $2 }
        { lw = $1; le = $2 }
        END { if (lw > w) printf "%.0f\n", (le - e) / (lw - w); else print 0 }' "$1/metrics.csv"
}

declare -A results
port=17447
for r in $(seq 1 "$rounds"); do
    for mode in tcp tls; do
        port=$((port + 1))
        run="$work/run-$mode-$r"
        hosts="$work/hosts-$mode-$r.toml"
        {
            echo "run_id = \"benchtls$mode$r$$\""
            echo "listen = \"$mode/127.0.0.1:$port\""
            echo "local_actors = 0"
            if [ "$mode" = tls ]; then
                printf '[tls]\nca = "ca/ca.pem"\ncert = "ca/a.pem"\nkey = "ca/a.key"\n'
            fi
            printf '[[remote]]\nname = "b"\nactors = %s\n' "$actors"
        } >"$hosts"
        if [ "$mode" = tls ]; then
            learner_flags=() actor_flags=(--ca "$work/ca/ca.pem" --cert "$work/ca/b.pem" --key "$work/ca/b.key")
        else
            learner_flags=(--insecure) actor_flags=(--insecure --name b)
        fi
        "$bin" train --quiet --no-eval --budget "$budget" --config "$work/train.toml" \
            --hosts "$hosts" --run-dir "$run" "${learner_flags[@]}" 2>"$work/learner-$mode-$r.log" &
        learner=$!
        "$bin" actors --run "benchtls$mode$r$$" --connect "$mode/127.0.0.1:$port" \
            --first-id 0 --count "$actors" --wait-s 60 --dir "$work/remote-$mode-$r" \
            "${actor_flags[@]}" 2>"$work/actors-$mode-$r.log" &
        remote=$!
        wait "$learner"
        wait "$remote" || true
        v=$(rate "$run")
        results[$mode]="${results[$mode]:-} $v"
        echo "round $r $mode: $v env steps/s delivered (actors $actors, after ${warmup}s)"
    done
done
median() { tr ' ' '\n' | grep -v '^$' | sort -n | awk '{ a[NR] = $1 } END { print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2 }'; }
tcp=$(echo "${results[tcp]}" | median)
tls=$(echo "${results[tls]}" | median)
awk -v t="$tcp" -v s="$tls" -v a="$actors" -v r="$rounds" 'BEGIN {
    printf "{\"actors\": %d, \"rounds\": %d, \"tcp_env_steps_per_s\": %d, \"tls_env_steps_per_s\": %d, \"tls_over_tcp\": %.3f}\n", a, r, t, s, (t > 0 ? s / t : 0) }'
