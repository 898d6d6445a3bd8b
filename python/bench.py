"""Env steps/s of bodyguard_env.VecEnv driven from Python beside the Rust VecEnv, one run.

    python python/bench.py [--envs 32] [--steps 500] [--rounds 3] [--scenario all] [--json]

Both sides run `bodyguard bench sim`'s loop: a VecEnv of K envs reset with seed 1,
`steps / 10` warm-up steps, then `steps` timed steps, each choosing actions and stepping:
- rust: the loop in Rust inside the extension (`_core.rust_loop_seconds`, the GIL released),
  the same compiled simulator the Python side calls;
- python: `a = qlb_actions(v); v.step(a)` from Python, numpy arrays in and out.
Controller `qlb` is QLB choosing the actions (as `bodyguard bench sim`); `fixed` steps one
fixed numpy action array (what a policy's output costs to hand over, without the policy).
The rounds alternate the two sides; each figure is the median round (rounds vary by +-10%
on a shared 2-core machine), and the JSON also gives the best round's.
Unit: one env step = one environment advanced one 0.1 s step (a VecEnv step is K).
`--cli PATH` also runs that `bodyguard` binary's `bench sim` at the same K and steps and
shows its figure (a separate process and build).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time

import numpy as np

import bodyguard_env as be


def fixed_actions(k: int) -> np.ndarray:
    # The actions of _core's fixed loop: +x at half force, message 0.
    a = np.zeros((k, 4, be.ACT_DIM), np.float32)
    a[..., 0] = 0.5
    a[..., 1] = 0.5
    a[..., be.MOVE_DIM] = 1.0
    return a


def python_loop_seconds(scenario: str, k: int, steps: int, controller: str) -> float:
    v = be.VecEnv(scenario, k, seed=1)
    v.reset()
    qlb = controller == "qlb"
    fixed = fixed_actions(k)
    for _ in range(steps // 10):
        v.step(be.qlb_actions(v) if qlb else fixed)
    t = time.perf_counter()
    if qlb:
        for _ in range(steps):
            v.step(be.qlb_actions(v))
    else:
        for _ in range(steps):
            v.step(fixed)
    return time.perf_counter() - t


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def cli_rates(cli: str, k: int, steps: int, scenarios: list[str]) -> dict[str, float]:
    out = subprocess.run(
        [cli, "bench", "sim", "--envs", str(k), "--steps", str(steps), "--scenario",
         ",".join(scenarios), "--json"],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    return {r["scenario"]: r["env_steps_per_s"] for r in json.loads(out)["sim"]["scenarios"]}


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", type=int, default=32, help="environments per VecEnv (K)")
    p.add_argument("--steps", type=int, default=500, help="VecEnv steps timed per round")
    p.add_argument("--rounds", type=int, default=5, help="alternating rounds per side")
    p.add_argument("--scenario", default="all", help="a name, a comma list, or all")
    p.add_argument("--controller", default="qlb,fixed", help="qlb, fixed, or both")
    p.add_argument("--cli", help="a bodyguard binary whose `bench sim` to run beside")
    p.add_argument("--quick", action="store_true", help="tiny sizes: checks that it runs")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    a = p.parse_args(argv[1:])
    if a.quick:
        a.envs, a.steps, a.rounds = 4, 20, 1
    scenarios = be.scenarios() if a.scenario == "all" else a.scenario.split(",")
    controllers = a.controller.split(",")
    k, steps = a.envs, a.steps
    rows = []
    for s in scenarios:
        for c in controllers:
            rust, py = [], []
            for r in range(a.rounds):
                # Alternate which side goes first, so drift in the machine's load is shared.
                order = ["rust", "python"] if r % 2 == 0 else ["python", "rust"]
                for side in order:
                    if side == "rust":
                        rust.append(be._core.rust_loop_seconds(s, k, steps, 1, c))
                    else:
                        py.append(python_loop_seconds(s, k, steps, c))
            rr, pr = k * steps / statistics.median(rust), k * steps / statistics.median(py)
            best = min(rust) / min(py)
            rows.append({"scenario": s, "controller": c, "num_envs": k, "steps": steps,
                         "rust_env_steps_per_s": rr, "python_env_steps_per_s": pr,
                         "python_over_rust": pr / rr, "python_over_rust_best": best})  # fmt: skip
    cli = cli_rates(a.cli, k, steps, scenarios) if a.cli else {}
    result = {"machine": {"cpu": cpu_model(), "python": platform.python_version()},
              "rounds": a.rounds, "rows": rows, "cli_bench_sim": cli}  # fmt: skip
    if a.json:
        print(json.dumps(result, indent=2))
        return 0
    print(
        f"VecEnv from Python vs the Rust VecEnv, K = {k} envs, {steps} steps, median of "
        f"{a.rounds} rounds, one thread; {cpu_model()}, Python {platform.python_version()}"
    )
    head = f"{'scenario':<16} {'controller':<10} {'rust env steps/s':>16} {'python env steps/s':>18} {'python/rust':>11}"
    if cli:
        head += f" {'bodyguard bench sim':>19}"
    print(head)
    print("-" * len(head))
    for r in rows:
        line = (
            f"{r['scenario']:<16} {r['controller']:<10} {r['rust_env_steps_per_s']:>16.0f} "
            f"{r['python_env_steps_per_s']:>18.0f} {r['python_over_rust']:>11.3f}"
        )
        if cli:
            c = cli.get(r["scenario"]) if r["controller"] == "qlb" else None
            line += f" {c:>19.0f}" if c is not None else f" {'-':>19}"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
