#!/usr/bin/env python3
"""A run's training curve, binned: mean recent RT / cover per scenario per `bin` env steps.

    python3 docs/experiments/curve.py RUN/metrics.csv [bin, default 1e6]

(The lab notebook's "training curve" lines; 2026-12-19 to 2026-12-20 used a copy under experiments/.)
"""
import csv
import sys
from collections import defaultdict


def main():
    path = sys.argv[1]
    width = float(sys.argv[2]) if len(sys.argv) > 2 else 1e6
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{path}: no rows")
    scenarios = [k[3:] for k in rows[0] if k.startswith("rt_")]
    bins = defaultdict(lambda: defaultdict(list))
    for r in rows:
        b = int(float(r["env_steps"]) // width)
        for s in scenarios:
            for m in ("rt", "cover"):
                v = r.get(f"{m}_{s}", "")
                if v not in ("", "nan"):
                    bins[b][f"{m}_{s}"].append(float(v))
    print("bin (env steps)      " + "  ".join(f"{s[:14]:>14}" for s in scenarios))
    for b in sorted(bins):
        cells = []
        for s in scenarios:
            rt, cov = bins[b][f"rt_{s}"], bins[b][f"cover_{s}"]
            mean = lambda xs: sum(xs) / len(xs) if xs else float("nan")
            cells.append(f"{mean(rt):.3f} / {mean(cov):.2f}")
        lo, hi = b * width, (b + 1) * width
        print(f"{lo / 1e6:4.1f}M-{hi / 1e6:4.1f}M       " + "  ".join(f"{c:>14}" for c in cells))


if __name__ == "__main__":
    main()
