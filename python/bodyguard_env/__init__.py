"""Robot bodyguards protecting a VIP in a crowd, from Python.

The Rust simulator of the ``bodyguard`` workspace (rapier2d crowd scenes, the threat model,
the four scenarios, QLB), behind two APIs:

- ``parallel_env(scenario, seed, config, onehot, render_mode)``: a PettingZoo ``ParallelEnv``
  of one scene, agents ``guard_0`` .. ``guard_3`` (``env(...)``: the same as an AEC env).
- ``VecEnv(scenario, num_envs, seed, ...)``: K scenes stepped together in Rust with the GIL
  released, numpy arrays shaped ``[num_envs, 4, ...]``, auto-reset with final observations.

Seeding is the Rust CLI's: episode ``e`` of seed ``S`` is the scene ``bodyguard eval --seed
S`` plays as its episode ``e``. ``qlb_actions`` and ``RandomController`` are the baselines of
``bodyguard eval --controller qlb|random``.

A trained team: ``Policy.load(run_dir)`` reads a run's latest checkpoint and runs its actor
with the actors' own plain-Rust forward (no libtorch); ``policy.act(obs)`` gives the team's
actions and ``evaluate(scenario, policy)`` the row of ``bodyguard eval --controller policy
--checkpoint run_dir``. ``GymVecEnv`` is the VecEnv as a ``gymnasium.vector.VectorEnv`` (the
team as one agent, its reward the mean of the guards').

Errors carry the Rust messages: ``UnknownScenario``, ``ConfigError`` and ``CheckpointError``
(all ``ValueError``).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import _core
from ._core import (
    ACT_DIM,
    COMM_DIM,
    MOVE_DIM,
    N_DISCRETE,
    N_GUARDS,
    N_SCENARIOS,
    OBS_DIM,
    CheckpointError,
    ConfigError,
    Env,
    UnknownScenario,
    VecEnv,
    episode_seed,
    scenarios,
)

__all__ = [
    "ACT_DIM",
    "AGENTS",
    "COMM_DIM",
    "MOVE_DIM",
    "N_DISCRETE",
    "N_GUARDS",
    "N_SCENARIOS",
    "OBS_DIM",
    "BodyguardParallelEnv",
    "CheckpointError",
    "ConfigError",
    "Env",
    "GymVecEnv",
    "Policy",
    "RandomController",
    "UnknownScenario",
    "VecEnv",
    "env",
    "episode_seed",
    "evaluate",
    "parallel_env",
    "qlb_actions",
    "scenarios",
]

#: The agents of every scene, in the order of the arrays' bodyguard axis.
AGENTS = tuple(f"guard_{i}" for i in range(N_GUARDS))

_RUNNING, _GOAL, _TIME_LIMIT = 0, 1, 2


def _action_row(action: Any) -> np.ndarray:
    """One bodyguard's action as the simulator's 9 floats: 9 floats as given, or a
    discrete index ``4 * move + message`` as its two one-hots."""
    a = np.asarray(action)
    if a.ndim == 0 and np.issubdtype(a.dtype, np.integer):
        k = int(a)
        if not 0 <= k < N_DISCRETE:
            raise ValueError(f"discrete action {k} not in 0..{N_DISCRETE}")
        row = np.zeros(ACT_DIM, np.float32)
        row[k // COMM_DIM] = 1.0
        row[MOVE_DIM + k % COMM_DIM] = 1.0
        return row
    if a.size != ACT_DIM:
        raise ValueError(
            f"an action is {ACT_DIM} floats (movement 5, message 4) or a discrete index in "
            f"0..{N_DISCRETE}; got shape {a.shape}"
        )
    return a.astype(np.float32, copy=False).reshape(ACT_DIM)


class BodyguardParallelEnv(ParallelEnv):
    """One crowd scene as a PettingZoo ``ParallelEnv``; see ``parallel_env``."""

    metadata = {
        "name": "bodyguard_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str = "random-landmark",
        seed: int = 0,
        config: dict | str | None = None,
        onehot: bool = False,
        render_mode: str | None = None,
        continuous_actions: bool = True,
        render_label: str | None = None,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        self._env = _core.Env(scenario, config, onehot)
        self.scenario = self._env.scenario
        self.scenario_id = self._env.scenario_id
        self.onehot = onehot
        self.render_mode = render_mode
        self.render_label = self.scenario if render_label is None else render_label
        self.continuous_actions = continuous_actions
        self.max_steps = self._env.max_steps
        self._seed = int(seed)
        self._next_episode = 0
        self._obs = np.zeros((N_GUARDS, self._env.obs_dim), np.float32)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        d = self._env.obs_dim
        self.observation_spaces = {
            a: spaces.Box(-np.inf, np.inf, (d,), np.float32) for a in self.possible_agents
        }
        self.action_spaces = {
            a: (
                spaces.Box(0.0, 1.0, (ACT_DIM,), np.float32)
                if continuous_actions
                else spaces.Discrete(N_DISCRETE)
            )
            for a in self.possible_agents
        }
        self.state_space = spaces.Box(-np.inf, np.inf, (N_GUARDS * d,), np.float32)

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    @property
    def episode(self) -> int:
        """The episode being played (its number within the seed's schedule)."""
        return self._env.episode

    def _info(self, rt: float, tt: float) -> dict[str, Any]:
        return {
            "rt": rt,
            "tt": tt,
            # The share of the threat the team removes; undefined without threat.
            "cover": 1.0 - rt / tt if tt > 0 else None,
            "step": self._env.t,
        }

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start the next episode of the seed: ``reset(seed=S)`` plays episode 0 of ``S``,
        each later ``reset()`` the next one (``options={"episode": e}`` jumps to episode
        ``e``; other options are ignored)."""
        if seed is not None:
            self._seed = int(seed)
            self._next_episode = 0
        if options and "episode" in options:
            self._next_episode = int(options["episode"])
        e = self._next_episode
        self._next_episode += 1
        self._obs = self._env.reset(self._seed, e)
        self.agents = list(self.possible_agents)
        info = self._info(*self._env.threat())
        obs = {a: self._obs[i] for i, a in enumerate(self.agents)}
        return obs, {a: dict(info) for a in self.agents}

    def step(self, actions: dict[str, Any]):
        """Step every bodyguard; a live agent without an action applies no force and sends
        a zero message. All four end together: terminated when the VIP reached its goal,
        truncated at the time limit; the last step's infos carry ``episode`` (its
        statistics)."""
        if not self.agents:
            return {}, {}, {}, {}, {}
        a = np.zeros((N_GUARDS, ACT_DIM), np.float32)
        for i, agent in enumerate(self.possible_agents):
            act = actions.get(agent)
            if act is not None:
                a[i] = _action_row(act)
        self._obs, rew, ending, rt, tt = self._env.step(a)
        term, trunc = ending == _GOAL, ending == _TIME_LIMIT
        info = self._info(rt, tt)
        if term or trunc:
            info["episode"] = self._env.stats()
        agents = self.agents
        obs = {ag: self._obs[i] for i, ag in enumerate(agents)}
        rewards = {ag: float(rew[i]) for i, ag in enumerate(agents)}
        terminations = dict.fromkeys(agents, term)
        truncations = dict.fromkeys(agents, trunc)
        infos = {ag: dict(info) for ag in agents}
        if term or trunc:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self):
        """The frame ``bodyguard render`` would draw now: RGB ``uint8 [388, 360, 3]``."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render mode: pass render_mode='rgb_array'"
            )
            return None
        return self._env.render(self.render_label)

    def state(self) -> np.ndarray:
        """The four observations, concatenated (what a centralised critic sees)."""
        return self._obs.reshape(-1).copy()

    def close(self):
        pass


def parallel_env(
    scenario: str = "random-landmark",
    seed: int = 0,
    config: dict | str | None = None,
    onehot: bool = False,
    render_mode: str | None = None,
    continuous_actions: bool = True,
    render_label: str | None = None,
) -> BodyguardParallelEnv:
    """One scene of ``scenario`` (``scenarios()`` lists them) as a PettingZoo ParallelEnv.

    - ``seed``: the episode schedule's seed; the n-th ``reset()`` plays episode n, the scene
      of ``bodyguard eval --seed seed``'s episode n.
    - ``config``: simulator parameters as ``--config`` takes them: a dict of ``SimConfig``
      fields (sections such as ``street`` as nested dicts) or a TOML file's path.
    - ``onehot``: append the scenario one-hot to observations (41 floats instead of 37).
    - ``continuous_actions``: ``Box(0, 1, (9,))``, movement (no-op, +x, -x, +y, -y) then
      message, read as the simulator reads them (force = 5 (a[1] - a[2], a[3] - a[4]), after
      whatever softmax the policy applies); ``False``: ``Discrete(20)``, index
      ``4 * move + message``. Either way ``step`` also takes 9-float actions
      (``qlb_actions``).
    - ``render_mode="rgb_array"``: ``render()`` returns ``bodyguard render``'s frame, with
      ``render_label`` (default: the scenario's name) in its header.
    """
    return BodyguardParallelEnv(
        scenario=scenario,
        seed=seed,
        config=config,
        onehot=onehot,
        render_mode=render_mode,
        continuous_actions=continuous_actions,
        render_label=render_label,
    )


def env(**kwargs):
    """``parallel_env(**kwargs)`` as a PettingZoo AEC env."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(**kwargs))


def _base(env_: Any) -> Any:
    base = getattr(env_, "unwrapped", env_)
    if isinstance(base, BodyguardParallelEnv):
        return base
    raise TypeError(f"expected a VecEnv, an Env or a bodyguard parallel_env, got {type(env_)}")


def _per_agent(base: BodyguardParallelEnv, rows: np.ndarray) -> dict[str, np.ndarray]:
    return {a: rows[i] for i, a in enumerate(base.possible_agents) if a in base.agents}


def qlb_actions(env_: Any):
    """QLB's actions for the current state: ``[K, 4, 9]`` for a ``VecEnv`` (the controller
    ``bodyguard eval --controller qlb`` runs), ``{agent: 9 floats}`` for a
    ``parallel_env``."""
    if isinstance(env_, (VecEnv, Env)):
        return _core.qlb_actions(env_)
    base = _base(env_)
    return _per_agent(base, _core.qlb_actions(base._env))


class RandomController:
    """Uniformly random one-hot movement and message for every bodyguard, from a seeded
    stream: the ``random`` baseline. ``bodyguard eval --controller random --seed S`` seeds
    scenario ``id`` with ``S ^ (0xA5A5_0000 + id)`` and steps 16 envs (fewer for fewer
    episodes); a ``VecEnv`` of that size reset with ``max_episodes`` replays it exactly."""

    def __init__(self, seed: int = 0):
        self._c = _core.RandomController(seed)

    def act(self, env_: Any):
        """``[K, 4, 9]`` for a ``VecEnv``, ``{agent: 9 floats}`` for a ``parallel_env``."""
        if isinstance(env_, (VecEnv, Env)):
            return self._c.act(env_)
        base = _base(env_)
        return _per_agent(base, self._c.act(base._env))


class Policy:
    """A trained team: the latest checkpoint of a run directory, acting as ``bodyguard eval
    --controller policy --checkpoint RUN_DIR`` has it act.

    ``Policy.load(run_dir, acting="sample", as_scenario=None)``; ``acting="mean"`` is
    ``--acting mean`` (the noise-free softmax), ``as_scenario`` is ``--as-scenario``. The
    environments it plays need its simulator and its observation width::

        policy = bodyguard_env.Policy.load("runs/my-run")
        venv = bodyguard_env.VecEnv("street", 8, config=policy.sim, onehot=policy.onehot)
        obs = venv.reset()
        obs, rewards, terminated, truncated, info = venv.step(policy.act(obs, seed=1))

    ``act`` takes a VecEnv's ``[K, 4, obs_dim]``, one ``Env``'s ``[4, obs_dim]`` or a
    ``parallel_env``'s ``{agent: obs}`` and answers in the same form.
    """

    def __init__(self, core: Any):
        self._p = core

    @classmethod
    def load(cls, run_dir: Any, acting: str = "sample", as_scenario: str | None = None):
        """The latest checkpoint of ``run_dir``; ``CheckpointError`` if it has none or a
        corrupt one."""
        return cls(_core.Policy.load(run_dir, acting, as_scenario))

    def act(self, obs: Any, seed: int | None = None):
        """The team's actions for ``obs`` (``[K, 4, 9]``, ``[4, 9]`` or ``{agent: 9 floats}``).
        With ``seed`` the policy's draws restart from it first; without, they continue."""
        if isinstance(obs, dict):
            missing = [a for a in AGENTS if a not in obs]
            if missing:
                raise ValueError(f"observations of every bodyguard needed; missing {missing}")
            rows = self._p.act(np.stack([obs[a] for a in AGENTS]), seed)
            return {a: rows[i] for i, a in enumerate(AGENTS)}
        return self._p.act(obs, seed)

    def __call__(self, obs: Any, env_: Any = None):
        """``act(obs)``: a policy is also the callable ``evaluate`` takes."""
        return self.act(obs)

    def reseed(self, seed: int) -> None:
        """Restart the draws from ``seed``."""
        self._p.reseed(seed)

    label = property(lambda self: self._p.label, doc="Its row label in ``bodyguard eval``.")
    algo = property(lambda self: self._p.algo, doc="maddpg, maupg, mappo or ippo.")
    scenarios = property(lambda self: self._p.scenarios, doc="The scenarios trained on.")
    onehot = property(lambda self: self._p.onehot, doc="Does it read the scenario one-hot?")
    acting = property(lambda self: self._p.acting, doc='"sample" or "mean".')
    obs_dim = property(lambda self: self._p.obs_dim, doc="The observation width it reads.")
    seed = property(lambda self: self._p.seed, doc="The run's seed.")
    env_steps = property(lambda self: self._p.env_steps, doc="Env steps trained.")
    sim = property(
        lambda self: self._p.sim, doc="The simulator it was trained in, as a config dict."
    )

    def __repr__(self) -> str:
        return repr(self._p)


class GymVecEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` scenes of one scenario as a ``gymnasium.vector.VectorEnv``: the team of
    four bodyguards as one agent.

    ``GymVecEnv(scenario, num_envs, seed=0, config=None, onehot=False)``. An observation is the
    team's ``[4, obs_dim]`` floats, an action its ``[4, 9]`` (``single_observation_space``,
    ``single_action_space``; batched ``[num_envs, ...]``), the reward the mean of the four
    guards' rewards (the team return of ``bodyguard eval`` is its sum over an episode).
    Autoreset is gymnasium's ``AutoresetMode.SAME_STEP`` (``metadata["autoreset_mode"]``): an
    env whose episode ends at a step is reset in that step, the observation returned is the
    new episode's first, and ``infos["final_obs"]`` (an object array, ``None`` where nothing
    ended) and ``infos["final_info"]`` (the ended episodes' statistics as
    ``bodyguard eval`` counts them) hold the ended one's, with the masks ``_final_obs`` and
    ``_final_info``. Every step's ``infos`` also carry ``rt``, ``tt`` and ``cover``.

    Seeding is the episode schedule's: ``reset(seed=S)`` starts episodes ``0, 1, ...`` of
    ``S`` (envs ``0..K`` start episodes ``0..K``, each later episode goes to the env that
    finishes first); ``reset()`` restarts the seed given last. ``options={"max_episodes":
    N}`` plays only episodes ``0..N`` (envs left without one go inactive,
    ``infos["active"]``). The same scenes as ``VecEnv`` and ``bodyguard eval --seed S``.
    """

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}

    def __init__(
        self,
        scenario: str = "random-landmark",
        num_envs: int = 8,
        seed: int = 0,
        config: dict | str | None = None,
        onehot: bool = False,
    ):
        self.vecenv = VecEnv(scenario, num_envs, seed=seed, config=config, onehot=onehot)
        self.num_envs = num_envs
        self.scenario = self.vecenv.scenario
        d = self.vecenv.obs_dim
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (N_GUARDS, d), np.float32)
        self.single_action_space = spaces.Box(0.0, 1.0, (N_GUARDS, ACT_DIM), np.float32)
        batch = gymnasium.vector.utils.batch_space
        self.observation_space = batch(self.single_observation_space, num_envs)
        self.action_space = batch(self.single_action_space, num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise ValueError(
                "seed is one int: it seeds the whole episode schedule (episode e of seed S is "
                "the same scene whichever env plays it)"
            )
        super().reset(seed=seed)
        n = (options or {}).get("max_episodes")
        obs = self.vecenv.reset(seed=None if seed is None else int(seed), max_episodes=n)
        return obs, {"active": self.vecenv.active}

    def step(self, actions: Any):
        obs, rewards, terminated, truncated, info = self.vecenv.step(actions)
        infos: dict[str, Any] = {k: info[k] for k in ("rt", "tt", "cover", "active")}
        for ep in info["episodes"]:
            k = ep["env"]
            infos = self._add_info(
                infos, {"final_obs": info["final_obs"][k], "final_info": ep}, k
            )
        return obs, rewards.mean(axis=1, dtype=np.float64), terminated, truncated, infos


#: Environments ``bodyguard eval`` steps together (``EVAL_ENVS`` in actor/src/eval.rs).
EVAL_ENVS = 16


def _t975(df: int) -> float:
    """Student's t, two-sided 97.5% quantile: actor/src/stats.rs's, computed in Rust."""
    return _core.t975(df)


def _mean_ci95(xs: list[float]) -> tuple[float, float]:
    n = len(xs)
    mean = sum(xs) / n
    if n == 1:
        return mean, float("inf")
    var = sum((x - mean) * (x - mean) for x in xs) / (n - 1)
    return mean, _t975(n - 1) * (var / n) ** 0.5


def _unit_means(done: list[dict], layouts: int):
    """Per independent unit, the mean of a key (actor/src/eval.rs's ``unit_means``): per
    episode, or with fixed layouts per layout (episode e replays layout e mod ``layouts``
    exactly, so its repeats are not independent samples)."""

    def means(key: str) -> list[float]:
        if layouts == 0:
            return [float(d[key]) for d in done]
        sums: dict[int, list[float]] = {}
        for d in done:
            s = sums.setdefault(d["episode"] % layouts, [0.0, 0.0])
            s[0] += float(d[key])
            s[1] += 1.0
        return [x / c for _, (x, c) in sorted(sums.items())]

    return means


def _controller_seed(seed: int, scenario_id: int) -> int:
    """The seed of a controller's own draws on a scenario (actor/src/eval.rs's
    ``controller_seed``)."""
    return seed ^ (0xA5A5_0000 + scenario_id)


def evaluate(
    scenario: str,
    controller: Any = "qlb",
    episodes: int = 100,
    seed: int = 0,
    config: dict | str | None = None,
    onehot: bool = False,
    num_envs: int | None = None,
    policy: Policy | None = None,
) -> dict[str, Any]:
    """Play episodes ``0..episodes`` of ``seed`` and summarise them as one row of
    ``bodyguard eval --json`` (the same keys, the same figures).

    ``controller``: ``"qlb"``, ``"random"``, ``"none"`` (no bodyguards in the scene), a
    trained team (a ``Policy``; or ``policy=``), or a callable ``policy(obs, vecenv) ->
    actions`` taking ``[K, 4, obs_dim]`` observations and returning ``[K, 4, 9]`` floats (or
    ``[K, 4]`` discrete indices). ``"random"`` and a ``Policy`` are seeded as ``bodyguard
    eval`` seeds them, and like it step ``min(episodes, 16)`` envs (``num_envs`` changes that,
    and with it their streams; it changes nothing else). A ``Policy`` plays in the simulator
    it was trained in unless ``config`` says otherwise, with its one-hot if it reads one,
    and its row is ``bodyguard eval --controller policy --checkpoint RUN_DIR``'s."""
    if episodes < 1:
        raise ValueError("episodes must be at least 1")
    if policy is not None:
        if not (isinstance(controller, str) and controller == "qlb") and controller is not policy:
            raise ValueError("give a Policy as controller or as policy=, not both")
        controller = policy
    k = num_envs or max(1, min(episodes, EVAL_ENVS))
    team = controller if isinstance(controller, Policy) else None
    if team is not None:
        name = team.label
        onehot = team.onehot
        config = team.sim if config is None else config
    else:
        name = controller if isinstance(controller, str) else "policy"
        if name not in ("qlb", "random", "none", "policy"):
            raise ValueError(f"unknown controller `{name}`; valid: none, random, qlb")
    v = VecEnv(scenario, k, seed=seed, config=config, onehot=onehot, with_guards=name != "none")
    obs = v.reset(max_episodes=episodes)
    rand = RandomController(_controller_seed(seed, v.scenario_id)) if name == "random" else None
    if team is not None:
        team.reseed(_controller_seed(seed, v.scenario_id))
    none = np.zeros((k, 0, ACT_DIM), np.float32)
    done: list[dict] = []
    while len(done) < episodes:
        if name == "qlb":
            a = _core.qlb_actions(v)
        elif rand is not None:
            a = rand.act(v)
        elif name == "none":
            a = none
        elif team is not None:
            a = team.act(obs)
        else:
            a = controller(obs, v)
        obs, _, _, _, info = v.step(a)
        done += info["episodes"]
    done.sort(key=lambda d: d["episode"])
    units = _unit_means(done, v.layouts)
    avg_rt, avg_rt_ci95 = _mean_ci95(units("avg_rt"))
    mean_return, mean_return_ci95 = _mean_ci95(units("return"))
    tt, goal, length = units("avg_tt"), units("goal_reached"), units("len")
    n = len(done)
    guard_steps = max(float(sum(d["guard_steps"] for d in done)), 1.0)
    return {
        "scenario": v.scenario,
        "controller": name,
        "episodes": n,
        "ci_units": len(tt),
        "avg_rt": avg_rt,
        "avg_rt_ci95": avg_rt_ci95,
        "avg_tt": sum(tt) / len(tt),
        "goal_reached": sum(goal) / len(goal),
        "mean_len": sum(length) / len(length),
        "ring_frac": float(sum(d["ring_steps"] for d in done)) / guard_steps,
        "cover_frac": sum(d["sum_cover"] for d in done)
        / max(float(sum(d["threat_steps"] for d in done)), 1.0),
        "mean_guard_dist": sum(d["sum_guard_dist"] for d in done) / guard_steps,
        "mean_return": mean_return,
        "mean_return_ci95": mean_return_ci95,
    }
