#!/usr/bin/env python3
"""Summarise screen runs: python3 summarize.py DIR... -> one line per run and scenario."""
import sys, glob, os, csv
for d in sys.argv[1:]:
    for run in sorted(glob.glob(os.path.join(d, '*-s*'))):
        t = os.path.join(run, 'eval', 'table.md')
        if not os.path.exists(t):
            continue
        m = list(csv.DictReader(open(os.path.join(run, 'metrics.csv'))))
        last = m[-1] if m else {}
        for line in open(t).read().splitlines()[2:]:
            f = line.split()
            if f[1] in ('qlb', 'random'):
                continue
            # scenario ctl eps rt ± ci tt goal len ring cover ret ± ci
            print(f"{os.path.basename(run):28s} {f[0]:16s} RT {f[3]} ± {f[5]}  ring {f[9]}  cover {f[10]}  ret {f[11]}"
                  f"  H {float(last.get('entropy_move', 'nan')):.2f}/{float(last.get('entropy_msg', 'nan')):.2f}"
                  f"  Q {float(last.get('q_mean', 'nan')):.1f}")
