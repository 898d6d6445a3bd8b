#!/usr/bin/env python3
"""One table of several seeds' runs against QLB and random, from each run's eval/table.md.

For run directories, `bodyguard compare NAME=RUN,RUN ...` does this on fresh held-out
episodes with rliable's statistics; this script stays for the committed CSV records of
docs/results (which outlive their run directories) and the tables the notebook made with it.

    python3 docs/experiments/long_table.py [--table SUBDIR] experiments/long/mappo-60m-seed{1,2,3}
    python3 docs/experiments/long_table.py [--table SUBDIR] docs/results/mappo-60min/seeds.csv
    python3 docs/experiments/long_table.py --csv NAME RUN_DIR   # RUN_DIR's tables as CSV rows
    python3 docs/experiments/long_table.py --arms experiments/long/maupg{,-decomposed}-30m-seed{1,2}
    python3 docs/experiments/long_table.py --arms --runs '^maupg-' A/seeds.csv B/seeds.csv
    python3 docs/experiments/long_table.py --confusion [--runs REGEX] docs/results/maupg-bc-60min/seeds.csv

SUBDIR (default `eval`) is where each run's table.md is: `eval` is the run's own final
table (episodes of seed + 1); `heldout` is one written by heldout_eval.sh on episode seeds
that no setting was chosen on (`heldout1k`: 1000 episodes of seed 9100 + run seed); `fixed9`
is one written by fixed_eval.sh on the authors' nine fixed layouts (its samples are the
layouts: pool those over seeds with care, every seed plays the same nine); `cross` is one
written by cross_eval.sh, a scenario-specific run evaluated on all four scenarios (episode
seed = run seed + 1); `random-layouts` one of a fixed-layout run on random layouts (`eval
--layouts 0`). A source ending in `.csv` holds several runs' tables, one row per cell
(run,table,scenario,controller,episodes,mean,ci; `#` lines are comments): the committed
record, which outlives the run directories. `--csv NAME RUN_DIR` prints RUN_DIR's eval,
heldout, heldout1k, fixed9, cross and random-layouts tables in that form, to append to it.

Each run's final table evaluates the learned policy, QLB and random on the same episodes
(those of the run's evaluation seed), 100 episodes each. Two 95% CIs per cell:
- over seeds: the mean of the per-seed means, Student t over the seeds (what varies between
  training runs);
- pooled: all seeds' episodes as one sample (n = seeds x episodes), the per-seed standard
  deviations recovered from their CIs (t with n - 1 degrees of freedom) plus the spread of
  the seed means.
A cell is "apart" when the learned policy's CI and QLB's do not overlap. Each learned
controller's rows take the runs that evaluated it on that scenario (with QLB and random on the
same episodes), so MAUPG runs and scenario-specific MADDPG runs can be read together; with two
learned controllers a last table sets them side by side, pooled over the seeds both have.

`--arms` compares settings of one algorithm (a lever against the defaults): each run's learned
controller is named after its run, less the `-seedN` suffix (`maupg-30m`,
`maupg-decomposed-30m`), so the arms get their own rows and the side-by-side table.
`--runs REGEX` keeps the runs whose name matches REGEX (Python `re.search`), e.g. the MAUPG
runs of a CSV that also holds scenario-specific MADDPG runs.

`--confusion` is the paper's Experiment 1: rows are the scenario-specific MADDPG runs
(`maddpg-matched-<scenario>-seedN`, their `cross` tables) by the scenario trained on, columns
the scenario evaluated on, each cell pooled over the seeds that have every row; below them, on
the same episodes, the universal runs' own final tables (`eval`, learned controller `maupg`;
`--runs REGEX` picks them where several runs share a seed) and QLB and random. Then the
paper's claim that specialists do not transfer: how many off-diagonal cells are worse than the
diagonal cell of their column.
"""
import math
import os
import re
import sys

# scenario, controller (one or two words), episodes [(N layouts)], mean ± ci
ROW = re.compile(r'^(\S+)\s+(.+?)\s+(\d+)(?: \((\d+) layouts\))?\s+([\d.]+) ± ([\d.]+)')

# The controllers every table evaluates beside the learned one, on the same episodes.
BASELINES = ('qlb', 'random', 'none')
# A run's seed: its name's `-seedN` suffix.
SEED = re.compile(r'-seed(\d+)$')

T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
       9: 2.262, 10: 2.228, 20: 2.086, 30: 2.042, 60: 2.000, 99: 1.984, 120: 1.980}


def t95(df):
    """Two-sided 95% Student t quantile (the nearest tabulated df at or below, else 1.96)."""
    if df <= 0:
        return float('nan')
    keys = [k for k in sorted(T95) if k <= df]
    return T95[keys[-1]] if df <= 120 else 1.96


def read(run, sub):
    """{(scenario, controller): (samples, mean, ci)} from RUN/SUB/table.md. Samples are the
    episodes, or with fixed layouts (`100 (9 layouts)`) the layouts: the CI is over them."""
    out = {}
    with open(os.path.join(run, sub, 'table.md')) as f:
        for line in f.read().splitlines()[2:]:
            m = ROW.match(line)
            if not m:
                continue
            ctl = m[2].strip()
            if ctl.startswith('policy ('):  # `bodyguard eval`'s name for a checkpoint's policy
                ctl = ctl[len('policy ('):-1]
            out[(m[1], ctl)] = (int(m[4] or m[3]), float(m[5]), float(m[6]))
    return out


def read_csv(path, sub):
    """[(run name, {(scenario, controller): (episodes, mean, ci)})] of SUB's rows in PATH."""
    import csv
    runs = {}
    with open(path) as f:
        rows = csv.DictReader(line for line in f if not line.startswith('#'))
        for r in rows:
            if r['table'] != sub:
                continue
            ci = float(r['ci']) if r['ci'] else float('nan')
            cells = runs.setdefault(r['run'], {})
            cells[(r['scenario'], r['controller'])] = (int(r['episodes']), float(r['mean']), ci)
    return list(runs.items())


def sources(args, sub, missing_ok=False):
    """[(name, table)] for every run directory or CSV file among ARGS, in order; with
    MISSING_OK, a run directory without a SUB table is left out."""
    out = []
    for a in args:
        if not os.path.exists(a):
            sys.exit(f"{a}: no such run directory or CSV file (flags go before the sources)")
        if a.endswith('.csv'):
            out.extend(read_csv(a, sub))
        elif not missing_ok or os.path.exists(os.path.join(a, sub, 'table.md')):
            out.append((os.path.basename(a.rstrip('/')), read(a, sub)))
    return out


def dump_csv(name, run):
    for sub in ('eval', 'heldout', 'heldout1k', 'fixed9', 'cross', 'random-layouts'):
        if not os.path.exists(os.path.join(run, sub, 'table.md')):
            continue
        for (s, c), (n, m, ci) in read(run, sub).items():
            print(f"{name},{sub},{s},{c},{n},{m:.4f},{ci:.4f}")


def over_seeds(cells):
    means = [m for _, m, _ in cells]
    k = len(means)
    mu = sum(means) / k
    if k < 2:
        return mu, cells[0][2]
    sd = math.sqrt(sum((m - mu) ** 2 for m in means) / (k - 1))
    return mu, t95(k - 1) * sd / math.sqrt(k)


def pooled(cells):
    n_tot = sum(n for n, _, _ in cells)
    mu = sum(n * m for n, m, _ in cells) / n_tot
    ss = 0.0
    for n, m, ci in cells:
        sd = ci / t95(n - 1) * math.sqrt(n)
        ss += (n - 1) * sd * sd + n * (m - mu) ** 2
    var = ss / (n_tot - 1)
    return mu, t95(n_tot - 1) * math.sqrt(var / n_tot)


def as_arms(named):
    """Each run's learned controller renamed after the run, less its `-seedN` suffix."""
    out = []
    for name, table in named:
        arm = SEED.sub('', name)
        out.append((name, {(s, c if c in BASELINES else arm): v
                           for (s, c), v in table.items()}))
    return out


def main(args, sub, arms=False, keep=None):
    named = sources(args, sub)
    if keep is not None:
        named = [(n, t) for n, t in named if keep.search(n)]
        if not named:
            sys.exit(f"--runs {keep.pattern}: no run matches")
    if arms:
        named = as_arms(named)
    runs = [n for n, _ in named]
    tables = [t for _, t in named]
    learned = sorted({c for t in tables for (_, c) in t if c not in BASELINES})
    scenarios = []
    for t in tables:
        for (s, _) in t:
            if s not in scenarios:
                scenarios.append(s)
    print(f"{len(runs)} runs ({sub} tables): " + ", ".join(runs))
    print()
    apart = lambda x, y: x[0] + x[1] < y[0] - y[1]
    for algo in learned:
        print(f"| scenario | {algo} (over seeds) | QLB (over seeds) | random (over seeds) | "
              f"{algo} (pooled) | QLB (pooled) | per-seed {algo} | below QLB, CIs apart "
              "(seeds / pooled) |")
        print("|---|---|---|---|---|---|---|---|")
        for s in scenarios:
            # The runs that evaluated this algorithm on this scenario, with the baselines of
            # the same episodes.
            with_algo = [t for t in tables if (s, algo) in t]
            cell = {c: [t[(s, c)] for t in with_algo if (s, c) in t] for c in (algo, 'qlb', 'random')}
            if not with_algo or any(len(v) != len(with_algo) for v in cell.values()):
                continue
            a, q, r = (over_seeds(cell[c]) for c in (algo, 'qlb', 'random'))
            ap, qp = pooled(cell[algo]), pooled(cell['qlb'])
            yes = lambda b: 'yes' if b else 'no'
            per = " / ".join(f"{m:.4f}" for _, m, _ in cell[algo])
            print(f"| {s} | {a[0]:.4f} ± {a[1]:.4f} | {q[0]:.4f} ± {q[1]:.4f} | "
                  f"{r[0]:.4f} ± {r[1]:.4f} | {ap[0]:.4f} ± {ap[1]:.4f} | "
                  f"{qp[0]:.4f} ± {qp[1]:.4f} | {per} | {yes(apart(a, q))} / {yes(apart(ap, qp))} |")
        print()
    # Two learned algorithms evaluated on the same scenarios (MAUPG and scenario-specific
    # MADDPG on its env steps): side by side, pooled over the seeds both have.
    if len(learned) == 2:
        x, y = learned
        seed_of = lambda name: (SEED.search(name) or [None, name])[1]
        print(f"| scenario | seeds | {x} (pooled) | {y} (pooled) | verdict |")
        print("|---|---|---|---|---|")
        for s in scenarios:
            by = {c: {seed_of(n): t[(s, c)] for n, t in named if (s, c) in t} for c in (x, y)}
            common = sorted(set(by[x]) & set(by[y]))
            if not common:
                continue
            px, py = (pooled([by[c][k] for k in common]) for c in (x, y))
            verdict = (f"{x} better" if apart(px, py) else f"{y} better" if apart(py, px)
                       else "level (CIs overlap)")
            print(f"| {s} | {', '.join(common)} | {px[0]:.4f} ± {px[1]:.4f} | "
                  f"{py[0]:.4f} ± {py[1]:.4f} | {verdict} |")
        print()


# A scenario-specific run beside a universal one: docs/experiments/matched_maddpg.sh's names.
MATCHED = re.compile(r'^maddpg-matched-(.+)-seed(\d+)$')


def confusion(args, keep=None):
    cross = sources(args, 'cross', missing_ok=True)
    rows = {}  # scenario trained on -> {seed: cross table}
    for name, t in cross:
        m = MATCHED.match(name)
        if m:
            rows.setdefault(m[1], {})[m[2]] = t
    if not rows:
        sys.exit("--confusion: no `cross` table of a maddpg-matched-<scenario>-seedN run "
                 "(docs/experiments/cross_eval.sh writes them)")
    scenarios = []
    for _, t in cross:
        for (s, _) in t:
            if s not in scenarios:
                scenarios.append(s)
    order = [s for s in scenarios if s in rows] + sorted(set(rows) - set(scenarios))
    # The seeds every row has, so each column compares the rows on the same episodes.
    seeds = sorted(set.intersection(*(set(v) for v in rows.values())), key=int)
    if not seeds:
        sys.exit("--confusion: no seed has a cross table of every scenario-specific run")
    left = sorted(f"{r} seed {k}" for r, v in rows.items() for k in v if k not in seeds)
    rows = {r: {k: t for k, t in v.items() if k in seeds} for r, v in rows.items()}
    # The references on the same episodes: universal runs of the specialists' seeds, and the
    # baselines of the specialists' cross tables.
    ref, universal = {}, {}
    for name, t in sources(args, 'eval', missing_ok=True):
        m = SEED.search(name)
        if not m or m[1] not in seeds or MATCHED.match(name) or (keep and not keep.search(name)):
            continue
        if not any(c == 'maupg' for (_, c) in t):
            continue
        if m[1] in universal:
            sys.exit(f"--confusion: two universal runs of seed {m[1]} ({universal[m[1]]}, {name}): "
                     "choose with --runs REGEX")
        universal[m[1]] = name
        for (s, c), v in t.items():
            if c == 'maupg':
                ref.setdefault(('maupg', s), {})[m[1]] = v
    show = lambda x: f"{x[0]:.4f} ± {x[1]:.4f}"
    print(f"Rows: trained on (seeds {', '.join(seeds)}, those with every row); columns: "
          "evaluated on; pooled over the seeds, 95% CI." +
          (f" Left out (no full set of rows on their seed): {', '.join(left)}." if left else ""))
    print()
    print("| trained on \\ evaluated on | seeds | " + " | ".join(scenarios) + " |")
    print("|---|---|" + "---|" * len(scenarios))
    cell = {}
    for r in order:
        got = []
        for s in scenarios:
            v = [t[(s, 'maddpg')] for t in rows[r].values() if (s, 'maddpg') in t]
            if v:
                cell[(r, s)] = pooled(v)
                got.append(('**' if r == s else '') + show(cell[(r, s)]) + ('**' if r == s else ''))
            else:
                got.append('-')
        print(f"| {r} | {', '.join(sorted(rows[r], key=int))} | " + " | ".join(got) + " |")
    for c in ('qlb', 'random'):
        for r in order:
            for k, t in rows[r].items():
                for s in scenarios:
                    if (s, c) in t:
                        ref.setdefault((c, s), {})[k] = t[(s, c)]
    for c in ('maupg', 'qlb', 'random'):
        got = []
        for s in scenarios:
            v = ref.get((c, s), {})
            got.append(show(pooled(list(v.values()))) if v else '-')
        have = sorted({k for s in scenarios for k in ref.get((c, s), {})}, key=int)
        print(f"| *{c} (reference)* | {', '.join(have)} | " + " | ".join(got) + " |")
    print()
    worse = apart = total = 0
    for s in scenarios:
        d = cell.get((s, s))
        if d is None:
            continue
        for r in order:
            if r == s or (r, s) not in cell:
                continue
            total += 1
            x = cell[(r, s)]
            worse += x[0] > d[0]
            apart += x[0] - x[1] > d[0] + d[1]
    print(f"Specialists do not transfer: {worse} of {total} off-diagonal cells worse than the "
          f"diagonal cell of their column, {apart} of them with CIs apart.")


if __name__ == '__main__':
    args = sys.argv[1:]
    if args[:1] == ['--confusion']:
        args, keep = args[1:], None
        if args[:1] == ['--runs'] and len(args) >= 2:
            keep, args = re.compile(args[1]), args[2:]
        if not args:
            sys.exit(__doc__)
        confusion(args, keep)
        sys.exit(0)
    if args[:1] == ['--csv'] and len(args) == 3:
        dump_csv(args[1], args[2])
        sys.exit(0)
    sub, arms, keep = 'eval', False, None
    while args and args[0] in ('--arms', '--table', '--runs'):
        flag = args.pop(0)
        if flag == '--arms':
            arms = True
        elif not args:
            sys.exit(f"{flag} needs a value\n{__doc__}")
        elif flag == '--table':
            sub = args.pop(0)
        else:
            keep = re.compile(args.pop(0))
    if not args:
        sys.exit(__doc__)
    main(args, sub, arms, keep)
