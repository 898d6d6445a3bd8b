"""The Python package's own checks, without pytest: `python python/tests/check.py`.

Run by `cargo test` (tests/tests/python.rs) with the virtual environment's Python, after
`deploy/setup.sh` built the package into it. Each `check_*` function is one test; the
script runs them all, prints one line each and `N passed, N failed`, and exits non-zero on
any failure. The checks that compare against the `bodyguard` binary live in python.rs.
"""

from __future__ import annotations

import sys
import time
import traceback
import warnings

import numpy as np
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test

import bodyguard_env as be

SCENARIOS = be.scenarios()


def check_registry_and_spaces():
    assert SCENARIOS == ["random-landmark", "shopping-mall", "street", "pie-in-the-face"]
    for onehot, d in [(False, 37), (True, 41)]:
        e = be.parallel_env("street", onehot=onehot)
        assert e.possible_agents == ["guard_0", "guard_1", "guard_2", "guard_3"]
        for a in e.possible_agents:
            assert e.observation_space(a).shape == (d,)
            assert e.observation_space(a).dtype == np.float32
            assert e.action_space(a).shape == (9,)
        obs, infos = e.reset(seed=1)
        assert set(obs) == set(e.possible_agents) == set(infos)
        assert all(o.shape == (d,) and o.dtype == np.float32 for o in obs.values())
        if onehot:
            assert list(obs["guard_0"][37:]) == [0, 0, 1, 0], "street is scenario 2"
        assert e.state().shape == (4 * d,)
    e = be.parallel_env("street", continuous_actions=False)
    assert e.action_space("guard_0").n == 20


def _api_quiet(fn, *args, allow: str | None = None, **kwargs):
    """Run one of PettingZoo's tests; any warning it raises about the env (except those
    containing `allow`) is a failure."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    ours = [
        w
        for w in caught
        if "pettingzoo" in str(w.filename) and not (allow and allow in str(w.message))
    ]
    assert not ours, [str(w.message) for w in ours]


def check_pettingzoo_parallel_api_test_every_scenario():
    for s in SCENARIOS:
        for kw in [{}, {"continuous_actions": False}, {"onehot": True}]:
            _api_quiet(parallel_api_test, be.parallel_env(scenario=s, seed=3, **kw), num_cycles=1000)


def check_pettingzoo_seed_tests_every_scenario():
    for s in SCENARIOS:
        for kw in [{}, {"continuous_actions": False}]:
            _api_quiet(parallel_seed_test, lambda: be.parallel_env(scenario=s, **kw))
            _api_quiet(seed_test, lambda: be.env(scenario=s, **kw), num_cycles=200)


def check_pettingzoo_aec_api_test():
    # The AEC test also warns that infinite observation bounds are "probably too" wide:
    # they are what they are (velocities and offsets have no hard bound, as in MPE).
    for s in SCENARIOS:
        _api_quiet(api_test, be.env(scenario=s, seed=1), num_cycles=200, allow="space value is")


def check_terminations_and_truncations_are_apart():
    # A short time limit truncates; QLB walks the VIP to its goal in some full episodes.
    e = be.parallel_env("shopping-mall", seed=0, config={"max_steps": 20})
    e.reset()
    for t in range(20):
        _, rew, term, trunc, infos = e.step(be.qlb_actions(e))
    assert all(trunc.values()) and not any(term.values()), (term, trunc)
    assert e.agents == [] and infos["guard_0"]["episode"]["len"] == 20
    assert e.step({}) == ({}, {}, {}, {}, {}), "no agents, nothing to step"
    e = be.parallel_env("street", seed=3)
    seen = set()
    for _ in range(4):
        e.reset()
        while e.agents:
            _, _, term, trunc, infos = e.step(be.qlb_actions(e))
        assert term["guard_0"] != trunc["guard_0"]
        assert term["guard_0"] == infos["guard_0"]["episode"]["goal_reached"]
        seen.add("term" if term["guard_0"] else "trunc")
    assert "term" in seen, "QLB reaches the goal in Street"
    info = infos["guard_0"]
    for k in ["rt", "tt", "cover", "step"]:
        assert k in info
    assert 0.0 <= info["rt"] <= info["tt"] <= 1.0


def check_rewards_are_the_simulators():
    # SPEC's reward (credit 0, hard cover, the ring from 0.2): r_i = -alpha RT - beta pen_i,
    # pen_i = 0.5 outside 0.2 <= d(i, VIP) <= 0.4; Random Landmark's (alpha, beta) = (2, 2).
    spec = {"credit": 0.0, "soft_cover": 0.0, "ring_inner": 0.2}
    e = be.parallel_env("random-landmark", seed=5, config=spec)
    e.reset()
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(100):
        acts = {a: rng.random(9, dtype=np.float32) for a in e.agents}
        obs, rew, _, _, infos = e.step(acts)
        for a in e.agents:
            d = float(np.linalg.norm(obs[a][2:4]))
            if min(abs(d - 0.2), abs(d - 0.4)) < 1e-4:
                continue
            pen = 0.0 if 0.2 <= d <= 0.4 else 0.5
            assert abs(rew[a] - (-2.0 * infos[a]["rt"] - 2.0 * pen)) < 1e-5, (rew, infos[a], d)
            checked += 1
    assert checked > 300


def check_episode_e_of_seed_s_is_the_same_scene_in_both_apis():
    # Episodes 0..2 of seed 11 under QLB, stepped by a VecEnv of 3 and one by one by the
    # parallel env: the same observations, bit for bit, for 40 steps.
    for s in SCENARIOS:
        v = be.VecEnv(s, 3, seed=11)
        traj = [v.reset()]
        for _ in range(40):
            traj.append(v.step(be.qlb_actions(v))[0])
        e = be.parallel_env(s, seed=11)
        for k in range(3):
            obs, _ = e.reset()
            assert e.episode == k
            for t in range(41):
                if t:
                    obs = e.step(be.qlb_actions(e))[0]
                got = np.stack([obs[a] for a in e.possible_agents])
                assert np.array_equal(got, traj[t][k]), (s, k, t)
        obs, _ = e.reset(options={"episode": 1})
        assert np.array_equal(obs["guard_3"], traj[0][1][3])
        e.reset(seed=11)
        assert e.episode == 0, "reset(seed) restarts the schedule"
    a = be.VecEnv("random-landmark", 1, seed=11).obs
    assert not np.array_equal(a, be.VecEnv("random-landmark", 1, seed=12).obs)
    assert be.episode_seed(11, 0) != be.episode_seed(12, 0)


def check_vecenv_shapes_autoreset_and_final_obs():
    k = 4
    v = be.VecEnv("pie-in-the-face", k, seed=2, config={"max_steps": 30})
    obs = v.reset()
    assert obs.shape == (k, 4, 37) and obs.dtype == np.float32
    rng = np.random.default_rng(0)
    trajectory = [obs]
    for t in range(30):
        a = rng.random((k, 4, 9), dtype=np.float32)
        obs, rew, term, trunc, info = v.step(a)
        assert rew.shape == (k, 4) and term.shape == (k,) and trunc.dtype == np.bool_
        assert info["rt"].shape == info["tt"].shape == info["cover"].shape == (k,)
        assert info["final_obs"].shape == obs.shape
        trajectory.append(obs)
    # Every env hit the 30-step limit at the last step: truncated, not terminated, reset
    # on the spot to episodes 4..7, with the ended episodes' last observations kept apart.
    assert trunc.all() and not term.any()
    assert [d["episode"] for d in info["episodes"]] == [0, 1, 2, 3]
    assert [d["env"] for d in info["episodes"]] == [0, 1, 2, 3]
    fresh = be.VecEnv("pie-in-the-face", 8, seed=2).reset()
    assert np.array_equal(obs, fresh[4:8]), "new episodes start where they should"
    assert not np.array_equal(info["final_obs"], obs)
    # Same actions through the parallel env: its last observation is VecEnv's final_obs.
    e = be.parallel_env("pie-in-the-face", seed=2, config={"max_steps": 30})
    rng = np.random.default_rng(0)
    e.reset()
    acts = [rng.random((k, 4, 9), dtype=np.float32) for _ in range(30)]
    for t in range(30):
        last, _, _, trunc1, _ = e.step({ag: acts[t][0][i] for i, ag in enumerate(e.possible_agents)})
    assert np.array_equal(np.stack([last[a] for a in e.possible_agents]), info["final_obs"][0])
    # Discrete actions [K, 4] are one-hot movement x message.
    v.reset()
    o1 = v.step(np.full((k, 4), 4 * 1 + 2))[0]
    v.reset()
    a = np.zeros((k, 4, 9), np.float32)
    a[..., 1] = 1.0
    a[..., 5 + 2] = 1.0
    o2 = v.step(a)[0]
    assert np.array_equal(o1, o2)
    # float64 and lists are converted; a wrong shape is a ValueError naming the shapes.
    v.step(np.zeros((k, 4, 9)))
    v.step(np.zeros((k, 4, 9)).tolist())
    for bad in [np.zeros((k, 4, 8)), np.zeros((k + 1, 4)), np.full((k, 4), 20)]:
        try:
            v.step(bad)
        except ValueError as err:
            assert "actions" in str(err) or "discrete action" in str(err), err
        else:
            raise AssertionError(f"accepted actions shaped {bad.shape}")


def check_gym_vecenv_is_the_vecenv_under_gymnasiums_same_step_autoreset():
    import gymnasium

    k, steps = 3, 25
    g = be.GymVecEnv("street", k, seed=4, config={"max_steps": 12})
    v = be.VecEnv("street", k, seed=4, config={"max_steps": 12})
    assert isinstance(g, gymnasium.vector.VectorEnv) and g.num_envs == k
    assert g.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    assert g.single_observation_space.shape == (4, 37)
    assert g.observation_space.shape == (k, 4, 37) and g.action_space.shape == (k, 4, 9)
    obs, info = g.reset(seed=4)
    assert np.array_equal(obs, v.reset(seed=4)) and g.observation_space.contains(obs)
    assert info["active"].all()
    rng = np.random.default_rng(1)
    ended = 0
    for t in range(steps):
        a = g.action_space.sample() if t % 2 else rng.random((k, 4, 9), dtype=np.float32)
        o1, r1, te1, tr1, i1 = g.step(a)
        o2, r2, te2, tr2, i2 = v.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(te1, te2) and np.array_equal(tr1, tr2)
        assert r1.shape == (k,) and np.allclose(r1, r2.astype(np.float64).mean(axis=1))
        assert np.array_equal(i1["rt"], i2["rt"])
        done = te1 | tr1
        if not done.any():
            assert "final_obs" not in i1 and "final_info" not in i1
            continue
        # Same step: the new episode's first observation is returned, the ended one's last
        # is in final_obs (an object array, None elsewhere) with its mask.
        assert np.array_equal(i1["_final_obs"], done) and np.array_equal(i1["_final_info"], done)
        for ep in i2["episodes"]:
            e = ep["env"]
            assert np.array_equal(i1["final_obs"][e], i2["final_obs"][e])
            assert i1["final_info"]["episode"][e] == ep["episode"]
            assert i1["final_info"]["avg_rt"][e] == ep["avg_rt"]
            ended += 1
        assert all(i1["final_obs"][e] is None for e in np.flatnonzero(~done))
    assert ended == 2 * k, f"{ended} episodes ended in {steps} steps of 12-step episodes"
    # max_episodes through options; a list of seeds is refused (one schedule seed).
    obs, info = g.reset(seed=4, options={"max_episodes": 2})
    assert info["active"].tolist() == [True, True, False]
    try:
        g.reset(seed=[1, 2, 3])
    except ValueError as err:
        assert "one int" in str(err), err
    else:
        raise AssertionError("a list of seeds was accepted")


def check_max_episodes_and_inactive_envs():
    v = be.VecEnv("street", 4, seed=0, config={"max_steps": 10})
    v.reset(max_episodes=6)
    done = []
    for _ in range(40):
        _, _, term, trunc, info = v.step(be.qlb_actions(v))
        done += [d["episode"] for d in info["episodes"]]
    assert sorted(done) == [0, 1, 2, 3, 4, 5]
    assert list(v.active) == [False] * 4


def check_errors_are_python_exceptions():
    for make in [lambda: be.parallel_env("mall"), lambda: be.VecEnv("mall", 2)]:
        try:
            make()
        except be.UnknownScenario as err:
            assert isinstance(err, ValueError)
            assert "unknown scenario `mall`; valid scenarios: random-landmark" in str(err)
        else:
            raise AssertionError("unknown scenario accepted")
    for cfg in [{"bogus": 1}, {"street": {"vicsek_eta": "x"}}, {"max_steps": -1}]:
        try:
            be.VecEnv("street", 1, config=cfg)
        except be.ConfigError as err:
            assert isinstance(err, ValueError)
        else:
            raise AssertionError(f"config {cfg} accepted")
    try:
        be.VecEnv("street", 1, config={"bogus": 1})
    except be.ConfigError as err:
        assert "unknown field `bogus`, expected one of `max_steps`" in str(err), err
    try:
        be.VecEnv("street", 1, config="/nonexistent/sim.toml")
    except be.ConfigError as err:
        assert "cannot read config file /nonexistent/sim.toml" in str(err), err
    try:
        be.VecEnv("street", 0)
    except ValueError:
        pass
    # A valid dict reaches the simulator: a 7-step limit ends episodes after 7 steps.
    v = be.VecEnv("street", 1, config={"max_steps": 7, "street": {"vicsek_radius": 1.5}})
    for _ in range(7):
        info = v.step(np.zeros((1, 4), np.int64))[4]
    assert info["episodes"][0]["len"] == 7


def check_rgb_array_render():
    e = be.parallel_env("street", seed=0, render_mode="rgb_array")
    e.reset()
    f = e.render()
    assert f.shape == (388, 360, 3) and f.dtype == np.uint8
    e.step(be.qlb_actions(e))
    assert not np.array_equal(f, e.render())
    e = be.parallel_env("street")
    e.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert e.render() is None


def check_random_controller_is_seeded():
    v = be.VecEnv("street", 3)
    a = be.RandomController(7).act(v)
    b = be.RandomController(7).act(v)
    assert a.shape == (3, 4, 9) and np.array_equal(a, b)
    assert (a[..., :5].sum(-1) == 1).all() and (a[..., 5:].sum(-1) == 1).all()
    e = be.parallel_env("street")
    e.reset()
    d = be.RandomController(7).act(e)
    assert set(d) == set(e.agents) and d["guard_0"].shape == (9,)


def check_gil_released_while_stepping():
    # With a 50 ms switch interval the interpreter does not take the GIL from the main
    # thread in the microseconds between reading the count and calling step: the side
    # thread can count during the call only if the call releases the GIL.
    import threading

    v = be.VecEnv("street", 256, seed=1)
    acts = np.zeros((256, 4, 9), np.float32)
    count = [0]
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            count[0] += 1

    old = sys.getswitchinterval()
    sys.setswitchinterval(0.05)
    th = threading.Thread(target=spin)
    th.start()
    try:
        moved = 0
        for _ in range(20):
            before = count[0]
            v.step(acts)
            moved += count[0] > before
    finally:
        stop.set()
        sys.setswitchinterval(old)
        th.join()
    assert moved > 0, "another thread never ran during VecEnv.step: the GIL is held"


def main(argv: list[str]) -> int:
    checks = [(n, f) for n, f in globals().items() if n.startswith("check_") and callable(f)]
    if len(argv) > 1:
        checks = [(n, f) for n, f in checks if any(a in n for a in argv[1:])]
    passed = failed = 0
    for name, f in checks:
        t = time.perf_counter()
        try:
            f()
        except Exception:
            failed += 1
            print(f"FAIL {name}\n{traceback.format_exc()}", flush=True)
        else:
            passed += 1
            print(f"ok   {name} ({time.perf_counter() - t:.1f} s)", flush=True)
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
