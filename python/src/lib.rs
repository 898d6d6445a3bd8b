//! `bodyguard_env._core`: the simulator's environments and scripted controllers for Python.
//!
//! Two environment types sit over the actor crate's code, nothing re-implemented:
//! - [`PyVecEnv`] is the actor's [`VecEnv`] itself (K envs, auto-reset, the episode schedule
//!   `episode_seed(seed, e)`), stepped with the GIL released (`Python::detach`, PyO3 0.26's
//!   new name for `allow_threads`), with numpy arrays shaped `[K, 4, ...]` in and out. The
//!   Python package re-exports it as `bodyguard_env.VecEnv`.
//! - [`PyEnv`] is one [`Env`] that stops at the end of its episode, stepped exactly as
//!   `VecEnv::step` steps each env; the PettingZoo `ParallelEnv` in `bodyguard_env` wraps it.
//!
//! [`PyPolicy`] is a trained team: a run's latest checkpoint in the actors' own
//! [`PolicyController`] (plain-Rust forward, no libtorch), acting on observation arrays.
//!
//! Errors keep the Rust messages: an unknown scenario raises `UnknownScenario` with
//! `UnknownScenario`'s text, a bad configuration `ConfigError` with `ConfigError`'s, a missing
//! or corrupt checkpoint `CheckpointError` with `CheckpointError`'s (all subclasses of
//! `ValueError`).
//!
//! A `#[pyclass]` must be `Sync`; the simulator's scenarios are only `Send`, so each class
//! keeps its state in a `Mutex` and reaches it through `get_mut` (PyO3's borrow flag already
//! gives `&mut self` exclusive access, so nothing ever waits on the lock).

use bodyguard_actor::control::{action_from_force, Controller, QlbController, RandomController};
use bodyguard_actor::env::{Ending, Env, EpisodeStats, VecEnv, VecEnvConfig};
use bodyguard_actor::policy::{ActingMode, PolicyController};
use bodyguard_actor::scenario::{self, N_SCENARIOS, REGISTRY};
use bodyguard_actor::scene::GUARD_MAX_FORCE;
use bodyguard_actor::{qlb, render};
use bodyguard_shared::{SimConfig, ACT_DIM, COMM_DIM, MOVE_DIM, N_GUARDS, OBS_DIM};
use numpy::ndarray::Dim;
use numpy::{Element, PyArray, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyInt, PyList, PyString, PyTuple};
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

create_exception!(
    bodyguard_env,
    UnknownScenario,
    PyValueError,
    "A scenario name that is not registered (the message lists the valid ones)."
);
create_exception!(
    bodyguard_env,
    ConfigError,
    PyValueError,
    "A simulator configuration that cannot be used: an unreadable file, an unknown key, a \
     value of the wrong type or out of range."
);

create_exception!(
    bodyguard_env,
    CheckpointError,
    PyValueError,
    "A run directory without a readable checkpoint: none there, a corrupt file, another format \
     version."
);

/// Discrete actions: movement x message, index `COMM_DIM * move + message`.
const N_DISCRETE: usize = MOVE_DIM * COMM_DIM;

fn unknown_scenario(e: scenario::UnknownScenario) -> PyErr {
    UnknownScenario::new_err(e.to_string())
}

fn config_error(e: bodyguard_shared::ConfigError) -> PyErr {
    ConfigError::new_err(e.to_string())
}

/// A Python value of a config dict as TOML.
fn toml_value(v: &Bound<'_, PyAny>, key: &str) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        return Ok(toml::Value::Table(toml_table(d, key)?));
    }
    // numpy scalars: integers through __index__, then anything with __float__.
    if let Ok(i) = v.extract::<i64>() {
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(f) = v.extract::<f64>() {
        return Ok(toml::Value::Float(f));
    }
    Err(ConfigError::new_err(format!(
        "invalid config value `{key}`: a {} is not a config value (bool, int, float, str, or a \
         dict for a section)",
        v.get_type().name()?
    )))
}

fn toml_table(d: &Bound<'_, PyDict>, prefix: &str) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let k: String = k
            .extract()
            .map_err(|_| ConfigError::new_err("config keys must be strings".to_string()))?;
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        // None means "the default": leave the key out.
        if !v.is_none() {
            t.insert(k, toml_value(&v, &key)?);
        }
    }
    Ok(t)
}

/// The simulator configuration from Python: `None` (the defaults), a dict of `SimConfig`
/// fields (sections as nested dicts), or the path of a TOML file as `--config` takes it.
/// Both go through `SimConfig`'s own parser, so unknown keys and bad values fail with its
/// messages.
fn sim_config(config: Option<&Bound<'_, PyAny>>) -> PyResult<SimConfig> {
    let Some(c) = config.filter(|c| !c.is_none()) else {
        return Ok(SimConfig::default());
    };
    if let Ok(d) = c.cast::<PyDict>() {
        let text = toml::to_string(&toml_table(d, "")?)
            .map_err(|e| ConfigError::new_err(format!("invalid config dict: {e}")))?;
        return SimConfig::from_toml_str(&text, "<dict>").map_err(config_error);
    }
    let path: PathBuf = c.extract().map_err(|_| {
        PyTypeError::new_err("config must be None, a dict of SimConfig fields, or a TOML file path")
    })?;
    SimConfig::load(&path).map_err(config_error)
}

/// A new C-contiguous array of `dims` holding `data`.
fn array<'py, T: Element + Copy, const N: usize>(
    py: Python<'py>,
    data: &[T],
    dims: [usize; N],
) -> Bound<'py, PyArray<T, Dim<[usize; N]>>>
where
    [usize; N]: numpy::ndarray::IntoDimension<Dim = Dim<[usize; N]>>,
    Dim<[usize; N]>: numpy::ndarray::Dimension,
{
    debug_assert_eq!(data.len(), dims.iter().product::<usize>());
    // SAFETY: a fresh array of exactly `data.len()` elements, filled before anyone sees it.
    unsafe {
        let a = PyArray::<T, _>::new(py, dims, false);
        a.as_slice_mut().expect("a fresh array is contiguous").copy_from_slice(data);
        a
    }
}

/// Actions of `rows` bodyguards into `out` (`rows * 9` floats): a float array `[..., 9]`
/// whose leading dimensions are `lead`, or an integer array shaped `lead` of discrete
/// indices `4 * move + message`.
fn read_actions(
    py: Python<'_>,
    a: &Bound<'_, PyAny>,
    lead: &[usize],
    out: &mut Vec<f32>,
) -> PyResult<()> {
    let rows: usize = lead.iter().product();
    out.resize(rows * ACT_DIM, 0.0);
    let mut want = lead.to_vec();
    want.push(ACT_DIM);
    let bad_shape = |got: &[usize]| {
        PyValueError::new_err(format!(
            "actions must be floats shaped {want:?} or discrete indices in 0..{N_DISCRETE} \
             shaped {lead:?}; got shape {got:?}"
        ))
    };
    // Fast path: already a float32 array.
    if let Ok(arr) = a.cast::<PyArrayDyn<f32>>() {
        let r = arr.readonly();
        if r.shape() != want.as_slice() {
            return Err(bad_shape(r.shape()));
        }
        match r.as_slice() {
            Ok(s) => out.copy_from_slice(s),
            Err(_) => out.copy_from_slice(&r.as_array().iter().copied().collect::<Vec<_>>()),
        }
        return Ok(());
    }
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (a,))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if kind == "i" || kind == "u" {
        let arr = np.call_method1("ascontiguousarray", (arr, "int64"))?;
        let arr = arr.cast::<PyArrayDyn<i64>>()?.readonly();
        if arr.shape() != lead {
            return Err(bad_shape(arr.shape()));
        }
        let idx = arr.as_slice().expect("contiguous");
        for (k, row) in idx.iter().zip(out.chunks_exact_mut(ACT_DIM)) {
            let k = usize::try_from(*k).ok().filter(|&k| k < N_DISCRETE).ok_or_else(|| {
                PyValueError::new_err(format!("discrete action {k} not in 0..{N_DISCRETE}"))
            })?;
            row.fill(0.0);
            row[k / COMM_DIM] = 1.0;
            row[MOVE_DIM + k % COMM_DIM] = 1.0;
        }
        return Ok(());
    }
    let arr = np.call_method1("ascontiguousarray", (arr, "float32"))?;
    let arr = arr.cast::<PyArrayDyn<f32>>()?.readonly();
    if arr.shape() != want.as_slice() {
        return Err(bad_shape(arr.shape()));
    }
    out.copy_from_slice(arr.as_slice().expect("contiguous"));
    Ok(())
}

/// One finished episode as a dict (`env`: which env of a VecEnv played it).
fn episode_dict<'py>(
    py: Python<'py>,
    s: &EpisodeStats,
    env: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("env", env)?;
    d.set_item("episode", s.episode)?;
    d.set_item("scenario", REGISTRY[s.scenario].name)?;
    d.set_item("len", s.len)?;
    d.set_item("avg_rt", s.avg_rt)?;
    d.set_item("avg_tt", s.avg_tt)?;
    d.set_item("goal_reached", s.goal_reached)?;
    d.set_item("return", s.team_return)?;
    d.set_item("ring_frac", s.ring_frac())?;
    d.set_item("cover_frac", s.cover_frac())?;
    d.set_item("mean_guard_dist", s.mean_guard_dist())?;
    // The sums behind the fractions, so that pooling over episodes gives `bodyguard eval`'s
    // figures exactly.
    d.set_item("ring_steps", s.ring_steps)?;
    d.set_item("guard_steps", s.guard_steps)?;
    d.set_item("sum_guard_dist", s.sum_guard_dist)?;
    d.set_item("sum_cover", s.sum_cover)?;
    d.set_item("threat_steps", s.threat_steps)?;
    Ok(d)
}

/// 1 - RT/TT: the share of the threat the team removes; NaN where there is none (TT = 0).
fn cover(rt: f32, tt: f32) -> f32 {
    if tt > 0.0 {
        1.0 - rt / tt
    } else {
        f32::NAN
    }
}

fn lock<T>(m: &mut Mutex<T>) -> PyResult<&mut T> {
    m.get_mut().map_err(|_| PyRuntimeError::new_err("an earlier call panicked mid-step"))
}

fn locked<T>(m: &Mutex<T>) -> PyResult<MutexGuard<'_, T>> {
    m.try_lock().map_err(|_| PyRuntimeError::new_err("the environment is in use by another call"))
}

/// What a step copied out of the VecEnv while the GIL was released.
struct Batch {
    venv: VecEnv,
    cfg: VecEnvConfig,
    seed: u64,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    rt: Vec<f32>,
    tt: Vec<f32>,
    active: Vec<bool>,
    finished: Vec<(usize, EpisodeStats)>,
}

impl Batch {
    fn step(&mut self) {
        let out = self.venv.step(&self.actions);
        self.rewards.copy_from_slice(out.rewards);
        self.rt.copy_from_slice(out.rt);
        self.tt.copy_from_slice(out.tt);
        self.finished.clear();
        let mut f = out.finished.iter();
        for k in 0..out.dones.len() {
            let done = out.dones[k];
            self.terminated[k] = done && out.endings[k] == Ending::GoalReached;
            self.truncated[k] = done && out.endings[k] == Ending::TimeLimit;
            if done {
                // `finished` lists the ended episodes in env order.
                self.finished.push((k, *f.next().expect("one stats row per done env")));
            }
        }
        for k in 0..self.active.len() {
            self.active[k] = self.venv.is_active(k);
        }
    }
}

/// K environments of one scenario, stepped together: `bodyguard_env.VecEnv`.
///
/// `VecEnv(scenario, num_envs, seed=0, config=None, onehot=False, with_guards=True)`.
/// Episode `e` of `seed` is the same scene as episode `e` of `bodyguard eval --seed seed`:
/// envs `0..K` start episodes `0..K`, each later episode goes to whichever env finishes first.
/// An env whose episode ends is reset in the same step: `obs` holds the new episode's first
/// observation and `info["final_obs"]` the ended one's last.
#[pyclass(module = "bodyguard_env._core", name = "VecEnv")]
pub struct PyVecEnv {
    inner: Mutex<Batch>,
    k: usize,
    g: usize,
    d: usize,
    scenario: usize,
}

/// The VecEnv's observations (or terminal observations) as `[K, G, obs_dim]`.
fn obs_array<'py>(py: Python<'py>, b: &Batch, final_obs: bool) -> Bound<'py, PyAny> {
    let v = &b.venv;
    let src = if final_obs { v.final_obs() } else { v.obs() };
    array(py, src, [v.num_envs(), v.n_guards(), v.obs_dim()]).into_any()
}

#[pymethods]
impl PyVecEnv {
    #[new]
    #[pyo3(signature = (scenario, num_envs, seed = 0, config = None, onehot = false, with_guards = true))]
    fn new(
        scenario: &str,
        num_envs: usize,
        seed: u64,
        config: Option<&Bound<'_, PyAny>>,
        onehot: bool,
        with_guards: bool,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let sim = sim_config(config)?;
        let id = scenario::scenario_id(scenario).map_err(unknown_scenario)?;
        let cfg = VecEnvConfig { scenario: id, num_envs, with_guards, onehot, sim };
        let mut venv = VecEnv::new(&cfg);
        venv.reset(seed, None);
        let (k, g, d) = (num_envs, venv.n_guards(), venv.obs_dim());
        let b = Batch {
            venv,
            cfg,
            seed,
            actions: vec![0.0; k * g * ACT_DIM],
            rewards: vec![0.0; k * g],
            terminated: vec![false; k],
            truncated: vec![false; k],
            rt: vec![0.0; k],
            tt: vec![0.0; k],
            active: vec![true; k],
            finished: Vec::with_capacity(k),
        };
        Ok(Self { inner: Mutex::new(b), k, g, d, scenario: id })
    }

    /// Start the episode schedule over: episode `e` of `seed` (default: the seed given
    /// last) is `episode_seed(seed, e)`. With `max_episodes`, only episodes
    /// `0..max_episodes` are played and envs left without one go inactive (`info["active"]`).
    /// Returns the observations `[K, 4, obs_dim]`.
    #[pyo3(signature = (seed = None, max_episodes = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        max_episodes: Option<u64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let b = lock(&mut self.inner)?;
        if let Some(s) = seed {
            b.seed = s;
        }
        let s = b.seed;
        py.detach(|| {
            b.venv.reset(s, max_episodes);
        });
        for k in 0..b.active.len() {
            b.active[k] = b.venv.is_active(k);
        }
        Ok(obs_array(py, b, false))
    }

    /// Advance every env one step. `actions`: floats `[K, 4, 9]` (movement then message, as
    /// the simulator reads them: force = 5 (a[1] - a[2], a[3] - a[4])) or discrete indices
    /// `[K, 4]` in 0..20 (`4 * move + message`, one-hot each). Returns `(obs, rewards,
    /// terminated, truncated, info)`: `[K, 4, obs_dim]`, `[K, 4]`, `[K]` (the VIP reached its
    /// goal), `[K]` (time limit), and a dict of `rt`, `tt`, `cover` (`[K]`; cover is NaN where
    /// TT = 0), `final_obs` (`[K, 4, obs_dim]`, valid where an episode ended), `active` (`[K]`)
    /// and `episodes` (a dict per episode that ended at this step).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let (k, g) = (self.k, self.g);
        let b = lock(&mut self.inner)?;
        read_actions(py, actions, &[k, g], &mut b.actions)?;
        py.detach(|| b.step());
        let info = PyDict::new(py);
        info.set_item("rt", array(py, &b.rt, [k]))?;
        info.set_item("tt", array(py, &b.tt, [k]))?;
        let c: Vec<f32> = b.rt.iter().zip(&b.tt).map(|(&r, &t)| cover(r, t)).collect();
        info.set_item("cover", array(py, &c, [k]))?;
        info.set_item("final_obs", obs_array(py, b, true))?;
        info.set_item("active", array(py, &b.active, [k]))?;
        let eps = PyList::empty(py);
        for (env, s) in &b.finished {
            eps.append(episode_dict(py, s, *env)?)?;
        }
        info.set_item("episodes", eps)?;
        PyTuple::new(
            py,
            [
                obs_array(py, b, false),
                array(py, &b.rewards, [k, g]).into_any(),
                array(py, &b.terminated, [k]).into_any(),
                array(py, &b.truncated, [k]).into_any(),
                info.into_any(),
            ],
        )
    }

    /// The current observations `[K, 4, obs_dim]`.
    #[getter]
    fn obs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let b = locked(&self.inner)?;
        Ok(obs_array(py, &b, false))
    }

    /// Which envs still play (all, unless `reset` was given `max_episodes`).
    #[getter]
    fn active<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let b = locked(&self.inner)?;
        Ok(array(py, &b.active, [self.k]).into_any())
    }

    /// Number of environments K.
    #[getter]
    fn num_envs(&self) -> usize {
        self.k
    }

    /// Bodyguards per environment (4; 0 with `with_guards=False`).
    #[getter]
    fn num_agents(&self) -> usize {
        self.g
    }

    /// Floats per observation: 37, or 41 with the scenario one-hot.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.d
    }

    /// Floats per action: 9 (movement 5, message 4).
    #[getter]
    fn act_dim(&self) -> usize {
        ACT_DIM
    }

    /// The scenario's name.
    #[getter]
    fn scenario(&self) -> &'static str {
        REGISTRY[self.scenario].name
    }

    /// The scenario's id: its index in the one-hot and in `scenarios()`.
    #[getter]
    fn scenario_id(&self) -> usize {
        self.scenario
    }

    /// The seed of the episode schedule.
    #[getter]
    fn seed(&self) -> PyResult<u64> {
        Ok(locked(&self.inner)?.seed)
    }

    /// The simulator's `layouts`: 0, a fresh layout per episode; N, episode e replays layout
    /// e mod N of a fixed set (the authors' protocol).
    #[getter]
    fn layouts(&self) -> PyResult<u32> {
        Ok(locked(&self.inner)?.cfg.sim.layouts)
    }

    fn __repr__(&self) -> String {
        format!(
            "VecEnv(scenario={:?}, num_envs={}, obs_dim={}, num_agents={})",
            REGISTRY[self.scenario].name, self.k, self.d, self.g
        )
    }
}

/// One environment's state between Python calls.
struct One {
    env: Env,
    sim: SimConfig,
    obs_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    ending: Ending,
}

impl One {
    fn observe(&mut self) {
        let d = self.obs_dim;
        for g in 0..self.env.scene.n_guards {
            self.env.observe(g, &mut self.obs[g * d..(g + 1) * d]);
        }
    }

    /// What `VecEnv::step` does to each env: behaviours, physics, threat and rewards,
    /// observations.
    fn step(&mut self) {
        self.env.behave(&self.actions);
        self.env.physics();
        self.ending = self.env.evaluate(&mut self.rewards);
        self.observe();
    }

    /// QLB's actions for the current state, as `QlbController` computes them.
    fn qlb(&self, out: &mut [f32]) {
        let s = &self.env.scene;
        let vip = s.vip();
        let q = qlb::quadrants(vip, s.bystander_pos(), self.sim.threat_range);
        let heading = s.vip_goal - vip;
        for i in 0..s.n_guards {
            let t = qlb::target(i, s.guard_pos(), vip, heading, &q);
            let f = qlb::force(
                s.guard_pos()[i],
                t,
                self.sim.qlb_gain,
                GUARD_MAX_FORCE,
                self.sim.qlb_force,
            );
            action_from_force(f, &mut out[i * ACT_DIM..(i + 1) * ACT_DIM]);
        }
    }
}

/// One environment that plays one episode at a time (the PettingZoo env's engine).
///
/// `Env(scenario, config=None, onehot=False)`; `reset(seed, episode)` starts episode
/// `episode` of `seed`, the scene `bodyguard eval --seed seed` plays as its episode
/// `episode`.
#[pyclass(module = "bodyguard_env._core", name = "Env")]
pub struct PyEnv {
    inner: Mutex<One>,
    d: usize,
    scenario: usize,
}

#[pymethods]
impl PyEnv {
    #[new]
    #[pyo3(signature = (scenario, config = None, onehot = false))]
    fn new(scenario: &str, config: Option<&Bound<'_, PyAny>>, onehot: bool) -> PyResult<Self> {
        let sim = sim_config(config)?;
        let id = scenario::scenario_id(scenario).map_err(unknown_scenario)?;
        let d = OBS_DIM + if onehot { N_SCENARIOS } else { 0 };
        let mut env = Env::new(id, N_GUARDS, &sim);
        env.reset(sim.scene_seed(0, 0), 0);
        let mut one = One {
            env,
            sim,
            obs_dim: d,
            obs: vec![0.0; N_GUARDS * d],
            actions: vec![0.0; N_GUARDS * ACT_DIM],
            rewards: vec![0.0; N_GUARDS],
            ending: Ending::Running,
        };
        one.observe();
        Ok(Self { inner: Mutex::new(one), d, scenario: id })
    }

    /// Start episode `episode` of `seed`; returns the observations `[4, obs_dim]`.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
        episode: u64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let o = lock(&mut self.inner)?;
        let s = o.sim.scene_seed(seed, episode);
        o.env.reset(s, episode);
        o.ending = Ending::Running;
        o.observe();
        Ok(array(py, &o.obs, [N_GUARDS, self.d]).into_any())
    }

    /// One step with `actions` (floats `[4, 9]` or discrete indices `[4]`). Returns
    /// `(obs [4, obs_dim], rewards [4], ending, rt, tt)`, ending 0 (running), 1 (the VIP
    /// reached its goal: termination) or 2 (time limit: truncation).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let o = lock(&mut self.inner)?;
        read_actions(py, actions, &[N_GUARDS], &mut o.actions)?;
        py.detach(|| o.step());
        let t = o.env.threat();
        let ending = match o.ending {
            Ending::Running => 0u8,
            Ending::GoalReached => 1,
            Ending::TimeLimit => 2,
        };
        (
            array(py, &o.obs, [N_GUARDS, self.d]),
            array(py, &o.rewards, [N_GUARDS]),
            ending,
            t.residual,
            t.total,
        )
            .into_pyobject(py)
    }

    /// RT and TT of the current state.
    fn threat(&mut self) -> PyResult<(f32, f32)> {
        let t = lock(&mut self.inner)?.env.threat();
        Ok((t.residual, t.total))
    }

    /// The episode's statistics so far (those of the finished episode after its last step).
    fn stats<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let o = lock(&mut self.inner)?;
        episode_dict(py, &o.env.stats(o.ending, 0), 0)
    }

    /// QLB's actions for the current state, `[4, 9]`.
    fn qlb<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let o = lock(&mut self.inner)?;
        let mut a = [0.0f32; N_GUARDS * ACT_DIM];
        o.qlb(&mut a);
        Ok(array(py, &a, [N_GUARDS, ACT_DIM]).into_any())
    }

    /// The current frame as `bodyguard render` draws it (header `label`, the step and
    /// RT), RGB `uint8 [height, width, 3]`.
    fn render<'py>(&mut self, py: Python<'py>, label: &str) -> PyResult<Bound<'py, PyAny>> {
        let o = lock(&mut self.inner)?;
        let rt = o.env.threat().residual;
        let (h, w, rgb) = render::frame_rgb(&o.env.scene, &o.sim, label, rt);
        Ok(array(py, &rgb, [h, w, 3]).into_any())
    }

    /// Steps taken in this episode.
    #[getter]
    fn t(&mut self) -> PyResult<u32> {
        Ok(lock(&mut self.inner)?.env.scene.t)
    }

    /// The episode being played.
    #[getter]
    fn episode(&mut self) -> PyResult<u64> {
        Ok(lock(&mut self.inner)?.env.episode())
    }

    /// The episode length limit (`max_steps`).
    #[getter]
    fn max_steps(&mut self) -> PyResult<u32> {
        Ok(lock(&mut self.inner)?.sim.max_steps)
    }

    /// Floats per observation: 37, or 41 with the scenario one-hot.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.d
    }

    /// The scenario's name.
    #[getter]
    fn scenario(&self) -> &'static str {
        REGISTRY[self.scenario].name
    }

    /// The scenario's id.
    #[getter]
    fn scenario_id(&self) -> usize {
        self.scenario
    }
}

/// QLB's actions: `[K, 4, 9]` for a `VecEnv` (the controller `bodyguard eval --controller
/// qlb` runs), `[4, 9]` for an `Env`.
#[pyfunction]
fn qlb_actions<'py>(py: Python<'py>, env: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    if let Ok(v) = env.cast::<PyVecEnv>() {
        let mut v = v.borrow_mut();
        let (k, g) = (v.k, v.g);
        let b = lock(&mut v.inner)?;
        let mut c = QlbController::new(&b.cfg.sim);
        // Moved in as `&mut`: a `VecEnv` is `Send` but not `Sync`.
        let venv = &mut b.venv;
        let a = py.detach(move || {
            let mut a = vec![0.0f32; k * g * ACT_DIM];
            c.act(venv, &mut a);
            a
        });
        return Ok(array(py, &a, [k, g, ACT_DIM]).into_any());
    }
    if let Ok(e) = env.cast::<PyEnv>() {
        return e.borrow_mut().qlb(py);
    }
    Err(PyTypeError::new_err("qlb_actions takes a VecEnv or an Env"))
}

/// The random controller of `bodyguard eval --controller random`: a uniformly random one-hot
/// movement and message per bodyguard and step, from a seeded stream.
/// (`bodyguard eval` seeds scenario `id`'s with `seed ^ (0xA5A5_0000 + id)`.)
#[pyclass(module = "bodyguard_env._core", name = "RandomController")]
pub struct PyRandom {
    inner: Mutex<(RandomController, VecEnv)>,
}

#[pymethods]
impl PyRandom {
    #[new]
    #[pyo3(signature = (seed = 0))]
    fn new(seed: u64) -> Self {
        // The controller ignores the envs; an empty VecEnv stands in for an `Env`.
        let none = VecEnvConfig {
            scenario: 0,
            num_envs: 0,
            with_guards: true,
            onehot: false,
            sim: SimConfig::default(),
        };
        Self { inner: Mutex::new((RandomController::new(seed), VecEnv::new(&none))) }
    }

    /// Actions for every bodyguard of `env`: `[K, 4, 9]` for a `VecEnv`, `[4, 9]` for an
    /// `Env`.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        env: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (c, empty) = lock(&mut self.inner)?;
        if let Ok(v) = env.cast::<PyVecEnv>() {
            let v = v.borrow();
            let mut a = vec![0.0f32; v.k * v.g * ACT_DIM];
            c.act(&*empty, &mut a);
            return Ok(array(py, &a, [v.k, v.g, ACT_DIM]).into_any());
        }
        if env.cast::<PyEnv>().is_ok() {
            let mut a = [0.0f32; N_GUARDS * ACT_DIM];
            c.act(&*empty, &mut a);
            return Ok(array(py, &a, [N_GUARDS, ACT_DIM]).into_any());
        }
        Err(PyTypeError::new_err("RandomController.act takes a VecEnv or an Env"))
    }
}

/// A TOML value (a resolved configuration's) as a Python value: tables as dicts.
fn py_of_toml<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::String(s) => PyString::new(py, s).into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(f) => f.into_pyobject(py)?.into_any(),
        toml::Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        toml::Value::Datetime(d) => PyString::new(py, &d.to_string()).into_any(),
        toml::Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(py_of_toml(py, x)?)?;
            }
            l.into_any()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, py_of_toml(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A trained team: a run directory's latest checkpoint, its actor run by the actors' own
/// plain-Rust forward (`PolicyController`: safetensors, no libtorch). `bodyguard_env.Policy`
/// wraps it.
#[pyclass(module = "bodyguard_env._core", name = "Policy")]
pub struct PyPolicy {
    inner: Mutex<(PolicyController, Vec<f32>)>,
    /// Observation and action widths, agents per team.
    d: usize,
    a: usize,
    agents: usize,
}

#[pymethods]
impl PyPolicy {
    /// Load the latest checkpoint of `run_dir`. `acting`: `"sample"` (the draws it was trained
    /// to act with; the default of `bodyguard eval`) or `"mean"` (the noise-free softmax).
    /// `as_scenario`: act everywhere with that scenario's one-hot (`eval --as-scenario`).
    /// Raises `CheckpointError` for a missing or corrupt checkpoint.
    #[staticmethod]
    #[pyo3(signature = (run_dir, acting = "sample", as_scenario = None))]
    fn load(run_dir: PathBuf, acting: &str, as_scenario: Option<&str>) -> PyResult<Self> {
        let acting = ActingMode::parse(acting).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let mut p = PolicyController::load(&run_dir)
            .map_err(|e| CheckpointError::new_err(e.to_string()))?
            .with_acting(acting);
        if let Some(name) = as_scenario {
            let id = scenario::scenario_id(name).map_err(unknown_scenario)?;
            p = p
                .with_scenario_onehot(id)
                .map_err(|e| PyValueError::new_err(format!("as_scenario={name}: {e}")))?;
        }
        let (d, a, agents) = (p.obs_dim(), p.meta.act_dim, p.meta.agents);
        Ok(Self { inner: Mutex::new((p, Vec::new())), d, a, agents })
    }

    /// Actions for `obs`: floats `[K, 4, obs_dim]` give `[K, 4, 9]`, `[4, obs_dim]` give `[4,
    /// 9]` (movement then message, as `VecEnv.step` and `Env.step` take them). With `seed`, the
    /// draws restart from it first (`reseed`); without, they go on from the last call.
    #[pyo3(signature = (obs, seed = None))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (d, a, agents) = (self.d, self.a, self.agents);
        let np = py.import("numpy")?;
        let arr = np.call_method1("ascontiguousarray", (obs, "float32"))?;
        let arr = arr.cast::<PyArrayDyn<f32>>()?.readonly();
        let shape = arr.shape().to_vec();
        let ok = match shape.as_slice() {
            [_, g, w] | [g, w] => *g == agents && *w == d,
            _ => false,
        };
        if !ok {
            return Err(PyValueError::new_err(format!(
                "observations must be floats shaped [K, {agents}, {d}] or [{agents}, {d}] (the \
                 policy's width{}); got shape {shape:?}",
                if d == OBS_DIM { "" } else { ", the scenario one-hot included" }
            )));
        }
        let (p, out) = lock(&mut self.inner)?;
        let x = arr.as_slice().expect("contiguous");
        out.resize(x.len() / d * a, 0.0);
        if let Some(s) = seed {
            p.reseed(s);
        }
        py.detach(|| p.act_on(x, out));
        Ok(match shape.as_slice() {
            [k, g, _] => array(py, out, [*k, *g, a]).into_any(),
            _ => array(py, out, [agents, a]).into_any(),
        })
    }

    /// Restart the draws from `seed` (`bodyguard eval` restarts them per scenario from
    /// `seed ^ (0xA5A5_0000 + scenario_id)`).
    fn reseed(&mut self, seed: u64) -> PyResult<()> {
        lock(&mut self.inner)?.0.reseed(seed);
        Ok(())
    }

    /// Its row label in `bodyguard eval`: `policy (ALGO)`, `policy (ALGO, mean)`, ...
    #[getter]
    fn label(&self) -> PyResult<String> {
        Ok(locked(&self.inner)?.0.label())
    }

    /// `maddpg`, `maupg`, `mappo` or `ippo`.
    #[getter]
    fn algo(&self) -> PyResult<String> {
        Ok(locked(&self.inner)?.0.meta.algo.clone())
    }

    /// The scenarios it was trained on.
    #[getter]
    fn scenarios(&self) -> PyResult<Vec<String>> {
        Ok(locked(&self.inner)?.0.meta.scenarios.clone())
    }

    /// Does it read the scenario one-hot (a VecEnv or Env for it needs `onehot=True`)?
    #[getter]
    fn onehot(&self) -> PyResult<bool> {
        Ok(locked(&self.inner)?.0.onehot())
    }

    /// `"sample"` or `"mean"`.
    #[getter]
    fn acting(&self) -> PyResult<&'static str> {
        Ok(match locked(&self.inner)?.0.acting() {
            ActingMode::Sample => "sample",
            ActingMode::Mean => "mean",
        })
    }

    /// Observation width it reads.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.d
    }

    /// The run's seed.
    #[getter]
    fn seed(&self) -> PyResult<u64> {
        Ok(locked(&self.inner)?.0.meta.seed)
    }

    /// Env steps it was trained for.
    #[getter]
    fn env_steps(&self) -> PyResult<u64> {
        Ok(locked(&self.inner)?.0.meta.env_steps)
    }

    /// The simulator it was trained in, as a config dict (`VecEnv(..., config=policy.sim)`).
    #[getter]
    fn sim<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let sim = locked(&self.inner)?.0.meta.sim.clone();
        let v = toml::Value::try_from(&sim)
            .map_err(|e| PyRuntimeError::new_err(format!("simulator config as TOML: {e}")))?;
        py_of_toml(py, &v)
    }

    fn __repr__(&self) -> PyResult<String> {
        let g = locked(&self.inner)?;
        let p = &g.0;
        Ok(format!(
            "Policy(algo={:?}, scenarios={:?}, env_steps={}, acting={:?})",
            p.meta.algo,
            p.meta.scenarios,
            p.meta.env_steps,
            if p.acting() == ActingMode::Mean { "mean" } else { "sample" }
        ))
    }
}

/// Seconds the Rust loop of `bodyguard bench sim` takes for `steps` steps of a VecEnv of
/// `num_envs` envs (QLB choosing the actions, or `controller="fixed"`: one fixed action
/// array), after `steps / 10` warm-up steps; all in Rust, GIL released. The benchmark's
/// reference for the same loop driven from Python.
#[pyfunction]
#[pyo3(signature = (scenario, num_envs, steps, seed = 1, controller = "qlb", config = None))]
fn rust_loop_seconds(
    py: Python<'_>,
    scenario: &str,
    num_envs: usize,
    steps: u64,
    seed: u64,
    controller: &str,
    config: Option<&Bound<'_, PyAny>>,
) -> PyResult<f64> {
    let sim = sim_config(config)?;
    let id = scenario::scenario_id(scenario).map_err(unknown_scenario)?;
    let qlb = match controller {
        "qlb" => true,
        "fixed" => false,
        _ => return Err(PyValueError::new_err("controller must be \"qlb\" or \"fixed\"")),
    };
    let cfg = VecEnvConfig { scenario: id, num_envs, with_guards: true, onehot: false, sim };
    Ok(py.detach(|| {
        let mut venv = VecEnv::new(&cfg);
        venv.reset(seed, None);
        let mut c = QlbController::new(&cfg.sim);
        let mut actions = vec![0.0; num_envs * venv.n_guards() * ACT_DIM];
        fixed_actions(&mut actions);
        let mut run = |n: u64, venv: &mut VecEnv| {
            for _ in 0..n {
                if qlb {
                    c.act(venv, &mut actions);
                }
                venv.step(&actions);
            }
        };
        run(steps / 10, &mut venv);
        let t = Instant::now();
        run(steps, &mut venv);
        t.elapsed().as_secs_f64()
    }))
}

/// The benchmark's fixed actions: every guard pushes +x at half force, message 0.
fn fixed_actions(a: &mut [f32]) {
    for row in a.chunks_exact_mut(ACT_DIM) {
        row.fill(0.0);
        row[0] = 0.5;
        row[1] = 0.5;
        row[MOVE_DIM] = 1.0;
    }
}

/// `bodyguard_shared::episode_seed`: the scene seed of episode `episode` of seed `base`.
/// Student's t 97.5% quantile with `df` degrees of freedom (`bodyguard_actor::stats::t_975`),
/// so Python's intervals are the binary's.
#[pyfunction]
fn t975(df: usize) -> f64 {
    bodyguard_actor::stats::t_975(df)
}

#[pyfunction]
fn episode_seed(base: u64, episode: u64) -> u64 {
    bodyguard_shared::episode_seed(base, episode)
}

/// The registered scenario names, in one-hot order.
#[pyfunction]
fn scenarios() -> Vec<&'static str> {
    scenario::valid_names()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<PyVecEnv>()?;
    m.add_class::<PyEnv>()?;
    m.add_class::<PyRandom>()?;
    m.add_class::<PyPolicy>()?;
    m.add_function(wrap_pyfunction!(qlb_actions, m)?)?;
    m.add_function(wrap_pyfunction!(rust_loop_seconds, m)?)?;
    m.add_function(wrap_pyfunction!(episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(t975, m)?)?;
    m.add_function(wrap_pyfunction!(scenarios, m)?)?;
    m.add("UnknownScenario", py.get_type::<UnknownScenario>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("CheckpointError", py.get_type::<CheckpointError>())?;
    m.add("OBS_DIM", OBS_DIM)?;
    m.add("ACT_DIM", ACT_DIM)?;
    m.add("MOVE_DIM", MOVE_DIM)?;
    m.add("COMM_DIM", COMM_DIM)?;
    m.add("N_GUARDS", N_GUARDS)?;
    m.add("N_SCENARIOS", N_SCENARIOS)?;
    m.add("N_DISCRETE", N_DISCRETE)?;
    Ok(())
}
