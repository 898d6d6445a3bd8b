"""Check that Python gives `bodyguard eval`'s figures exactly.

    bodyguard eval --controller qlb,random,none --scenario all --episodes N --seed S --json \
        [--config SIM.toml] > rows.json
    python python/tests/match_eval.py rows.json S [SIM.toml]

For every row, `bodyguard_env.evaluate` on the same scenario, controller, episodes and seed
must give the same value for every key (the confidence intervals within 1e-12, relative;
every other figure bit for bit). QLB's average RT must also come out the same from the
PettingZoo env played episode by episode, and from a VecEnv of another size. Prints one
line per row and `N passed, N failed`; exits non-zero on any mismatch.
"""

from __future__ import annotations

import json
import sys

import bodyguard_env as be


def main(argv: list[str]) -> int:
    rows = json.load(open(argv[1]))
    seed = int(argv[2])
    config = argv[3] if len(argv) > 3 else None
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
        p = be.evaluate(
            r["scenario"], r["controller"], episodes=r["episodes"], seed=seed, config=config
        )
        bad = []
        for k, want in r.items():
            got = p.get(k)
            if k.endswith("_ci95"):
                same = abs(got - want) <= 1e-12 * max(abs(want), 1e-300)
            else:
                same = got == want
            if not same:
                bad.append(f"{k}: bodyguard eval {want!r}, python {got!r}")
        verdict(f"{r['scenario']} {r['controller']} avg_rt {p['avg_rt']!r}", bad)
        if r["controller"] != "qlb":
            continue
        n = r["episodes"]
        other = be.evaluate(r["scenario"], "qlb", episodes=n, seed=seed, num_envs=5, config=config)
        e = be.parallel_env(r["scenario"], seed=seed, config=config)
        rts = []
        for _ in range(n):
            e.reset()
            while e.agents:
                infos = e.step(be.qlb_actions(e))[4]
            rts.append(infos["guard_0"]["episode"]["avg_rt"])
        # With fixed layouts the mean is over layouts, each layout's episodes averaged first.
        layouts = be.VecEnv(r["scenario"], 1, config=config).layouts
        eps = [{"episode": i, "avg_rt": x} for i, x in enumerate(rts)]
        units = be._unit_means(eps, layouts)("avg_rt")
        par = sum(units) / len(units)
        bad = [
            f"{what}: {got!r} != {r['avg_rt']!r}"
            for what, got in [("VecEnv of 5", other["avg_rt"]), ("parallel_env", par)]
            if got != r["avg_rt"]
        ]
        verdict(f"{r['scenario']} qlb through a VecEnv of 5 and the parallel env", bad)
    print(f"{passed} passed, {failed} failed")
    return 1 if failed or not rows else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
