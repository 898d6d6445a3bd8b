"""Check that a trained team loaded in Python plays as `bodyguard eval` plays it.

    bodyguard eval --controller policy --checkpoint RUN_DIR [--acting A] [--as-scenario S] \
        --scenario all --episodes N --seed SEED --json > rows.json
    python python/tests/match_policy.py rows.json SEED RUN_DIR [A [S]]

For every row, `bodyguard_env.evaluate` with `Policy.load(RUN_DIR, acting=A, as_scenario=S)`
on the same scenario, episodes and seed must give the same value for every key (numbers
within 1e-9, relative), as a `controller` and as `policy=`. Also: `Policy.act` answers a
parallel env's `{agent: obs}` as it answers the same rows as an array, with `seed`
restarting its draws; wrong observation widths and a run directory without a checkpoint
are errors naming the problem. Prints one line per check and `N passed, N failed`; exits
non-zero on any mismatch.
"""

from __future__ import annotations

import json
import sys
import tempfile

import numpy as np

import bodyguard_env as be


def close(got, want) -> bool:
    if isinstance(want, str) or isinstance(got, str):
        return got == want
    return abs(got - want) <= 1e-9 * max(abs(want), 1e-300) or got == want


def main(argv: list[str]) -> int:
    rows = json.load(open(argv[1]))
    seed, run = int(argv[2]), argv[3]
    acting = argv[4] if len(argv) > 4 else "sample"
    as_scenario = argv[5] if len(argv) > 5 else None
    policy = be.Policy.load(run, acting=acting, as_scenario=as_scenario)
    print(f"loaded {policy!r}: {policy.label}, obs_dim {policy.obs_dim}")
    passed = failed = 0

    def verdict(what: str, bad: list[str]) -> None:
        nonlocal passed, failed
        if bad:
            failed += 1
            print(f"FAIL {what}: " + "; ".join(bad))
        else:
            passed += 1
            print(f"ok   {what}")

    for r in rows:
        for how, got in [
            ("controller", be.evaluate(r["scenario"], policy, r["episodes"], seed)),
            ("policy=", be.evaluate(r["scenario"], episodes=r["episodes"], seed=seed, policy=policy)),
        ]:
            bad = [
                f"{k}: bodyguard eval {want!r}, python {got.get(k)!r}"
                for k, want in r.items()
                if not close(got.get(k), want)
            ]
            verdict(f"{r['scenario']} {r['controller']} ({how}) avg_rt {got['avg_rt']!r}", bad)

    # A parallel env's dict and the same rows as an array give the same actions.
    e = be.parallel_env("street", seed=3, config=policy.sim, onehot=policy.onehot)
    obs, _ = e.reset()
    as_dict = policy.act(obs, seed=11)
    as_rows = policy.act(np.stack([obs[a] for a in be.AGENTS]), seed=11)
    again = policy.act(obs, seed=11)
    bad = []
    if sorted(as_dict) != sorted(be.AGENTS):
        bad.append(f"agents {sorted(as_dict)}")
    if not all(np.array_equal(as_dict[a], as_rows[i]) for i, a in enumerate(be.AGENTS)):
        bad.append("dict and array actions differ")
    if not all(np.array_equal(as_dict[a], again[a]) for a in be.AGENTS):
        bad.append("the same seed gave other actions")
    if as_rows.shape != (4, be.ACT_DIM):
        bad.append(f"shape {as_rows.shape}")
    verdict("act on a parallel env's observations", bad)

    bad = []
    try:
        policy.act(np.zeros((2, 4, policy.obs_dim + 1), np.float32))
        bad.append("a wrong observation width was accepted")
    except ValueError as err:
        if f"[K, 4, {policy.obs_dim}]" not in str(err):
            bad.append(f"message: {err}")
    with tempfile.TemporaryDirectory() as empty:
        try:
            be.Policy.load(empty)
            bad.append("a directory without a checkpoint loaded")
        except be.CheckpointError as err:
            if "no checkpoint" not in str(err):
                bad.append(f"message: {err}")
    verdict("errors name the problem", bad)
    print(f"{passed} passed, {failed} failed")
    return 1 if failed or not rows else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
