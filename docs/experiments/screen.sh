#!/usr/bin/env bash
# Superseded by `bodyguard sweep --file SWEEP.toml` ([[points]] with name and set, `--config`
# the base): this script is kept for the serial screens the notebook records.
# Usage: [ALGO=maupg] screen.sh OUTDIR SCENARIOS BUDGET SEEDS "name|toml" ...  (serial screens;
# ALGO defaults to maddpg)
# Each config is the fast base (batch 256, replay ratio 4, learning_starts 5000) plus its toml.
set -u
out=$1; scn=$2; budget=$3; seeds=$4; shift 4
mkdir -p "$out"
export OPENBLAS_NUM_THREADS=1
for spec in "$@"; do
  name=${spec%%|*}; toml=${spec#*|}
  for seed in $seeds; do
    d="$out/$name-s$seed"
    [ -f "$d/eval/table.md" ] && continue
    printf '[learn]\nbatch_size = 256\nreplay_ratio = 4.0\nlearning_starts = 5000\n' > "$out/$name.toml"
    printf '%b\n' "$toml" >> "$out/$name.toml"
    python3 - "$out/$name.toml" <<'PY'
import sys,re
# merge duplicate [learn] tables: move lines under a second [learn] into the first
p=sys.argv[1]; t=open(p).read().split('\n'); sec=None; tabs={}; order=[]
for l in t:
    m=re.match(r'\s*\[(.+)\]\s*$',l)
    if m: sec=m.group(1); 
    if m:
        if sec not in tabs: tabs[sec]=[]; order.append(sec)
        continue
    if l.strip(): tabs.setdefault(sec,[]).append(l)
    if sec is None and None not in order and l.strip(): order.insert(0,None)
s=''
for k in order:
    if k is not None: s+='[%s]\n'%k
    s+='\n'.join(tabs[k])+'\n'
open(p,'w').write(s)
PY
    start=$(date +%s)
    nice -n 19 ./target/release/bodyguard train --serial --algo "${ALGO:-maddpg}" --scenarios "$scn" --budget "$budget" --seed "$seed" --eval-episodes 100 --run-dir "$d" --quiet --config "$out/$name.toml" > "$d.log" 2>&1
    echo "$name seed $seed: $(( $(date +%s) - start )) s" >> "$out/times.txt"
  done
done
