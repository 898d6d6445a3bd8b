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
#                       [--flood listed|unlisted] [--flood-rate MSGS_PER_S] [--train]
#
# With --train the learner trains with the defaults (MAUPG) instead, so credit paces the
# actors to what the learner takes in: the delivered rate is then a real run's, and
# --flood-rate can be set to a multiple of the actor host's real message rate.
#
# With --flood, the two modes are instead tls and tls with a hostile peer (`bodyguard bench
# flood`, host c, a certificate of the same CA) publishing bad transition batches as fast as
# it can for the whole run: `listed` names c in hosts.toml and gives it the run's nonce (its
# batches reach the bridge's rate limit and checks), `unlisted` does not (Zenoh's access
# control denies them at ingress). The ratio is then what the authorised actors keep under the flood. --flood-rate
# paces the flooder (default 0: as fast as it can, which on one machine also takes a core
# from the hosts it attacks).
#
# Prints one line per run (with how often each host's bridge died and was restarted: a healthy
# link has none) and a final JSON object {tcp, tls, ratio} (medians over rounds).
set -euo pipefail
cd "$(dirname "$0")/.."

budget=60s actors=2 rounds=2 warmup=15 build=1 flood=none flood_rate=0 train=0
while [ $# -gt 0 ]; do
    case "$1" in
        --budget) budget=$2; shift 2 ;;
        --actors) actors=$2; shift 2 ;;
        --rounds) rounds=$2; shift 2 ;;
        --warmup) warmup=$2; shift 2 ;;
        --no-build) build=0; shift ;;
        --flood) flood=$2; shift 2 ;;
        --flood-rate) flood_rate=$2; shift 2 ;;
        --train) train=1; shift ;;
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
"$bin" certs issue "$work/ca" --host c --role actors >/dev/null
case "$flood" in
    none) modes="tcp tls" ;;
    listed|unlisted) modes="tls flood" ;;
    *) echo "--flood takes listed or unlisted, not $flood" >&2; exit 2 ;;
esac
if [ "$train" = 1 ]; then
    : >"$work/train.toml" # the defaults
else
    cat >"$work/train.toml" <<EOF
# Transport only: no updates, so the learner never throttles the actors.
[learn]
learning_starts = 1000000000
EOF
fi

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
    for mode in $modes; do
        port=$((port + 1))
        run="$work/run-$mode-$r"
        hosts="$work/hosts-$mode-$r.toml"
        proto=$mode
        [ "$mode" = flood ] && proto=tls
        {
            echo "run_id = \"benchtls$mode$r$$\""
            echo "listen = \"$proto/127.0.0.1:$port\""
            echo "local_actors = 0"
            if [ "$proto" = tls ]; then
                printf '[tls]\nca = "ca/ca.pem"\ncert = "ca/a.pem"\nkey = "ca/a.key"\n'
            fi
            printf '[[remote]]\nname = "b"\nactors = %s\n' "$actors"
            if [ "$flood" = listed ]; then
                printf '[[remote]]\nname = "c"\nactors = 1\n'
            fi
        } >"$hosts"
        if [ "$proto" = tls ]; then
            learner_flags=() actor_flags=(--ca "$work/ca/ca.pem" --cert "$work/ca/b.pem" --key "$work/ca/b.key")
        else
            learner_flags=(--insecure) actor_flags=(--insecure --name b)
        fi
        "$bin" train --quiet --no-eval --budget "$budget" --config "$work/train.toml" \
            --hosts "$hosts" --run-dir "$run" "${learner_flags[@]}" 2>"$work/learner-$mode-$r.log" &
        learner=$!
        "$bin" actors --run "benchtls$mode$r$$" --connect "$proto/127.0.0.1:$port" \
            --first-id 0 --count "$actors" --wait-s 60 --dir "$work/remote-$mode-$r" \
            "${actor_flags[@]}" 2>"$work/actors-$mode-$r.log" &
        remote=$!
        flooder=
        if [ "$mode" = flood ]; then
            # A listed flooder knows the run's nonce, so its batches reach every check.
            nonce=()
            if [ "$flood" = listed ]; then
                for _ in $(seq 100); do [ -s "$run/run_nonce" ] && break; sleep 0.1; done
                nonce=(--nonce "$(cat "$run/run_nonce")")
            fi
            "$bin" bench flood --run "benchtls$mode$r$$" --connect "tls/127.0.0.1:$port" \
                --host c --ca "$work/ca/ca.pem" --cert "$work/ca/c.pem" --key "$work/ca/c.key" \
                "${nonce[@]}" --secs "${budget%s}" --rate "$flood_rate" \
                >"$work/flood-$r.json" 2>"$work/flood-$r.log" &
            flooder=$!
        fi
        wait "$learner"
        [ -n "$flooder" ] && { kill "$flooder" 2>/dev/null || true; wait "$flooder" || true; }
        wait "$remote" || true
        v=$(rate "$run")
        results[$mode]="${results[$mode]:-} $v"
        restarts=$(python3 -c 'import json, sys
s = json.load(open(sys.argv[1])); p = json.load(open(sys.argv[2]))
b = s.get("bridge") or {}
print(b.get("restarts", "?"), p.get("bridge_restarts", "?"), round(b.get("cpu_s") or 0, 1))' \
            "$run/summary.json" "$work/remote-$mode-$r/processes.json" 2>/dev/null || echo "? ? ?")
        read -r r_learner r_actor bridge_cpu <<<"$restarts"
        echo "round $r $mode: $v env steps/s delivered (actors $actors, after ${warmup}s;" \
            "bridge restarts: learner host $r_learner, actor host $r_actor;" \
            "learner host's bridge CPU ${bridge_cpu} s)"
        if [ "$mode" = flood ]; then
            python3 -c 'import json, sys
s = json.load(open(sys.argv[1])); r = ((s.get("bridge") or {}).get("security") or {}).get("refusals") or {}
f = open(sys.argv[2]).read().strip()
print("  flood:", f or "(flooder printed nothing)", "| refused by the learner host:", r.get("refused_total"), r.get("refused"))' \
                "$run/summary.json" "$work/flood-$r.json" || true
        fi
    done
done
median() { tr ' ' '\n' | grep -v '^$' | sort -n | awk '{ a[NR] = $1 } END { print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2 }'; }
# The two modes compared: tcp and tls, or tls and flood; the second over the first.
set -- $modes
base=$(echo "${results[$1]}" | median)
other=$(echo "${results[$2]}" | median)
awk -v t="$base" -v s="$other" -v a="$actors" -v r="$rounds" -v f="$flood" -v m1="$1" -v m2="$2" 'BEGIN {
    printf "{\"actors\": %d, \"rounds\": %d, \"flood\": \"%s\", \"%s_env_steps_per_s\": %d, \"%s_env_steps_per_s\": %d, \"%s_over_%s\": %.3f}\n", a, r, f, m1, t, m2, s, m2, m1, (t > 0 ? s / t : 0) }'
