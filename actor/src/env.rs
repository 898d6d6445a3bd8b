//! Environments: one scene with its scenario and RNG ([`Env`]), and K of them stepped together
//! behind one flat-buffer API ([`VecEnv`]).
//!
//! Buffers are laid out `[env][bodyguard][feature]`, row-major, and allocated once: a step
//! allocates nothing. An environment that finishes an episode is reset on the spot; its
//! terminal observation is kept in [`VecEnv::final_obs`] so a learner can bootstrap through
//! truncation.

use crate::geom::{in_arena, unit, V2};
use crate::scenario::{self, Scenario, SimRng, UnknownScenario, WALK_FORCE};
use crate::scene::{Scene, GUARD_MAX_FORCE, VIP};
use crate::threat::{self, Threat};
use bodyguard_shared::{
    RingShaping, Row, RowLayout, SimConfig, ACT_DIM, COMM_DIM, MOVE_DIM, N_GUARDS, OBS_DIM,
    OBS_NEAREST,
};
use rand::SeedableRng;
use std::time::{Duration, Instant};

/// Penalty of a bodyguard outside the ring 0.2 <= d(i, VIP) <= 0.4.
pub const RING_PENALTY: f32 = 0.5;
/// Inner and outer radius of SPEC's ring, which bodyguards are rewarded to stay in (the
/// training reward's inner edge is `[sim] ring_inner`; `ring_frac` measures this ring).
pub const RING: (f32, f32) = (bodyguard_shared::config::SPEC_RING_INNER, 0.4);

pub use bodyguard_shared::episode_seed;

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Ending {
    /// Still running.
    #[default]
    Running,
    /// The VIP reached its goal: a true terminal state.
    GoalReached,
    /// `max_steps` ran out: truncation, not termination.
    TimeLimit,
}

/// Summary of one finished episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeStats {
    /// Scenario id.
    pub scenario: usize,
    /// Episode number within its VecEnv's seed schedule.
    pub episode: u64,
    /// Index of the env within its VecEnv that ran it.
    pub env: usize,
    /// Steps taken.
    pub len: u32,
    /// mean_t RT_t: the paper's figure.
    pub avg_rt: f32,
    /// mean_t TT_t.
    pub avg_tt: f32,
    /// Did the VIP reach its goal?
    pub goal_reached: bool,
    /// Sum over steps of the team's mean reward.
    pub team_return: f32,
    /// Guard-steps with the guard in the ring 0.2 <= d(guard, VIP) <= 0.4.
    pub ring_steps: u32,
    /// Guard-steps (steps x bodyguards).
    pub guard_steps: u32,
    /// Sum over guard-steps of d(guard, VIP).
    pub sum_guard_dist: f32,
    /// Sum of 1 - RT_t / TT_t over the steps with TT_t > 0.
    pub sum_cover: f32,
    /// Steps with TT_t > 0.
    pub threat_steps: u32,
}

impl EpisodeStats {
    /// Share of guard-steps in the ring.
    pub fn ring_frac(&self) -> f32 {
        self.ring_steps as f32 / self.guard_steps.max(1) as f32
    }

    /// Mean of 1 - RT/TT over the steps with TT > 0 (0 when there was none).
    pub fn cover_frac(&self) -> f32 {
        self.sum_cover / self.threat_steps.max(1) as f32
    }

    /// Mean guard-VIP distance over guard-steps.
    pub fn mean_guard_dist(&self) -> f32 {
        self.sum_guard_dist / self.guard_steps.max(1) as f32
    }
}

/// The individual ring term's penalty at guard-VIP distance `d`, for a ring from `inner`
/// (SPEC: `RING.0`; `[sim] ring_inner`) to `RING.1`.
pub fn ring_penalty(d: f32, shaping: RingShaping, inner: f32) -> f32 {
    match shaping {
        RingShaping::Flat if (inner..=RING.1).contains(&d) => 0.0,
        RingShaping::Flat => RING_PENALTY,
        RingShaping::Dense => {
            let outside = (inner - d).max(d - RING.1).max(0.0);
            RING_PENALTY * (outside / 0.2).min(1.0)
        }
    }
}

/// One environment.
pub struct Env {
    /// The scene's state.
    pub scene: Scene,
    scenario: Box<dyn Scenario>,
    scenario_id: usize,
    cfg: SimConfig,
    /// The scenario's reward weights (alpha, beta) and difference-reward weight after the
    /// config's overrides, resolved once: `cfg` does not change after construction.
    weights: (f32, f32),
    credit: f32,
    rng: SimRng,
    episode: u64,
    sum_rt: f64,
    sum_tt: f64,
    team_return: f64,
    ring_steps: u32,
    sum_guard_dist: f64,
    sum_cover: f64,
    threat_steps: u32,
    out_of_arena: Vec<usize>,
    last_threat: Threat,
    /// Each guard's individual reward at the last evaluation (`-beta pen_g`, the ring term).
    individual: [f32; 32],
}

impl Env {
    /// An environment of scenario `scenario_id` with `n_guards` bodyguards (0 or 4).
    pub fn new(scenario_id: usize, n_guards: usize, cfg: &SimConfig) -> Self {
        let scenario = scenario::make(scenario_id, cfg);
        let scene = Scene::new(n_guards, scenario.layout());
        let n = scene.len();
        let weights = cfg.reward_weights(scenario.name(), scenario.reward_weights());
        let credit = cfg.credit_of(scenario.name());
        Self {
            scene,
            scenario,
            scenario_id,
            cfg: cfg.clone(),
            weights,
            credit,
            rng: SimRng::seed_from_u64(0),
            episode: 0,
            sum_rt: 0.0,
            sum_tt: 0.0,
            team_return: 0.0,
            ring_steps: 0,
            sum_guard_dist: 0.0,
            sum_cover: 0.0,
            threat_steps: 0,
            out_of_arena: Vec::with_capacity(n),
            last_threat: Threat::default(),
            individual: [0.0; 32],
        }
    }

    /// The scenario's id.
    pub fn scenario_id(&self) -> usize {
        self.scenario_id
    }

    /// The scenario's reward weights.
    pub fn reward_weights(&self) -> (f32, f32) {
        self.weights
    }

    /// The episode number being played.
    pub fn episode(&self) -> u64 {
        self.episode
    }

    /// RT and TT at the current state.
    pub fn threat(&self) -> Threat {
        self.last_threat
    }

    /// Each guard's individual reward at the last [`Env::evaluate`]: the ring term `-beta
    /// pen_g` of its reward (the rest is the team term), for decomposed critics.
    pub fn individual_rewards(&self) -> &[f32] {
        &self.individual[..self.scene.n_guards]
    }

    /// Start episode `episode`, seeded with `seed`.
    pub fn reset(&mut self, seed: u64, episode: u64) {
        self.rng = SimRng::seed_from_u64(seed);
        self.episode = episode;
        self.scene.clear();
        self.scenario.reset(&mut self.scene, &mut self.rng);
        self.scene.rebuild_physics();
        self.sum_rt = 0.0;
        self.sum_tt = 0.0;
        self.team_return = 0.0;
        self.ring_steps = 0;
        self.sum_guard_dist = 0.0;
        self.sum_cover = 0.0;
        self.threat_steps = 0;
        self.last_threat = self.compute_threat();
    }

    /// Stage 1: the VIP's, the bystanders' and the bodyguards' forces for this step.
    /// `actions` holds this env's `n_guards * ACT_DIM` floats.
    pub fn behave(&mut self, actions: &[f32]) {
        let s = &mut self.scene;
        let vip = s.vip();
        let stop2 = self.cfg.vip_stop_radius * self.cfg.vip_stop_radius;
        let blocked = s.bystander_pos().iter().any(|b| b.distance_squared(vip) < stop2);
        s.force[VIP] = if blocked { V2::ZERO } else { WALK_FORCE * unit(s.vip_goal - vip) };
        self.scenario.behave(s, &mut self.rng);
        for g in 0..s.n_guards {
            let a = &actions[g * ACT_DIM..(g + 1) * ACT_DIM];
            let f = GUARD_MAX_FORCE * V2::new(a[1] - a[2], a[3] - a[4]);
            let i = s.guard(g);
            s.force[i] = f.clamp(V2::splat(-GUARD_MAX_FORCE), V2::splat(GUARD_MAX_FORCE));
            s.comm[g].copy_from_slice(&a[MOVE_DIM..]);
        }
    }

    /// Stage 2: physics, and respawn of whoever left the arena.
    pub fn physics(&mut self) {
        self.scene.physics_step(&mut self.out_of_arena);
        for k in 0..self.out_of_arena.len() {
            let i = self.out_of_arena[k];
            if i == VIP {
                // The VIP is pushed, never teleported: its walk is the episode.
                let p = self.scene.pos[VIP].clamp(V2::splat(-1.0), V2::splat(1.0));
                let v = self.scene.vel[VIP];
                self.scene.teleport(VIP, p, v);
            } else {
                self.scenario.respawn(&mut self.scene, i, &mut self.rng);
                self.scene.respawns += 1;
            }
        }
    }

    fn compute_threat(&self) -> Threat {
        let s = &self.scene;
        threat::threat(
            self.cfg.cover,
            self.cfg.threat_range,
            s.vip(),
            s.bystander_pos(),
            s.guard_pos(),
        )
    }

    /// Stage 3: threat, rewards (`n_guards` floats) and the episode's ending.
    pub fn evaluate(&mut self, rewards: &mut [f32]) -> Ending {
        // With difference credit, RT_-i for every guard comes from the same pass as RT, or,
        // with a soft cover test, from the soft pass below (the hard ones would go unused).
        let mut without = [0.0f32; 32];
        let w = self.credit;
        let soft = self.cfg.soft_cover;
        let t = if w > 0.0 && soft == 0.0 {
            let s = &self.scene;
            threat::threat_and_counterfactuals(
                self.cfg.cover,
                self.cfg.threat_range,
                s.vip(),
                s.bystander_pos(),
                s.guard_pos(),
                &mut without,
            )
        } else {
            self.compute_threat()
        };
        self.last_threat = t;
        // The training reward's threat term: the hard one, or its smooth relaxation.
        let shaped_rt = if soft > 0.0 {
            let s = &self.scene;
            threat::soft_threat_and_counterfactuals(
                soft,
                self.cfg.threat_range,
                s.vip(),
                s.bystander_pos(),
                s.guard_pos(),
                &mut without,
            )
        } else {
            t.residual
        };
        let (alpha, beta) = self.reward_weights();
        let s = &self.scene;
        let vip = s.vip();
        let mut team = 0.0;
        for (g, r) in rewards.iter_mut().enumerate().take(s.n_guards) {
            let d = s.pos[s.guard(g)].distance(vip);
            let in_ring = (RING.0..=RING.1).contains(&d);
            self.ring_steps += in_ring as u32;
            self.sum_guard_dist += d as f64;
            let pen = ring_penalty(d, self.cfg.ring_shaping, self.cfg.ring_inner);
            let team_term = shaped_rt - w * without[g];
            self.individual[g] = -beta * pen;
            *r = -alpha * team_term + self.individual[g];
            team += *r;
        }
        self.sum_rt += t.residual as f64;
        self.sum_tt += t.total as f64;
        self.team_return += (team / s.n_guards.max(1) as f32) as f64;
        if t.total > 0.0 {
            self.sum_cover += (1.0 - t.residual / t.total) as f64;
            self.threat_steps += 1;
        }
        if vip.distance(s.vip_goal) < self.cfg.goal_radius {
            Ending::GoalReached
        } else if s.t >= self.cfg.max_steps {
            Ending::TimeLimit
        } else {
            Ending::Running
        }
    }

    /// Write bodyguard `g`'s observation (SPEC section 4) into `out`, appending the scenario
    /// one-hot when `out` is long enough to hold it.
    pub fn observe(&self, g: usize, out: &mut [f32]) {
        let s = &self.scene;
        let vip = s.vip();
        let me = s.guard(g);
        let p = s.pos[me];
        let mut k = 0;
        let mut put = |v: f32| {
            out[k] = v;
            k += 1;
        };
        put(s.vel[me].x);
        put(s.vel[me].y);
        put(vip.x - p.x);
        put(vip.y - p.y);
        let nearest = nearest_to(s.bystander_pos(), vip);
        for &(_, b) in &nearest {
            let q = s.bystander_pos()[b];
            put(q.x - p.x);
            put(q.y - p.y);
        }
        for &(d, _) in &nearest {
            put(d);
        }
        for o in (0..s.n_guards).filter(|&o| o != g) {
            let q = s.pos[s.guard(o)];
            put(vip.x - q.x);
            put(vip.y - q.y);
        }
        for o in (0..s.n_guards).filter(|&o| o != g) {
            for c in 0..COMM_DIM {
                put(s.comm[o][c]);
            }
        }
        debug_assert_eq!(k, OBS_DIM);
        scenario::write_onehot(out, self.scenario_id);
    }

    /// Statistics of the episode that just ended, run by env `env` of its [`VecEnv`].
    pub fn stats(&self, ending: Ending, env: usize) -> EpisodeStats {
        let n = self.scene.t.max(1) as f64;
        EpisodeStats {
            scenario: self.scenario_id,
            episode: self.episode,
            env,
            len: self.scene.t,
            avg_rt: (self.sum_rt / n) as f32,
            avg_tt: (self.sum_tt / n) as f32,
            goal_reached: ending == Ending::GoalReached,
            team_return: self.team_return as f32,
            ring_steps: self.ring_steps,
            guard_steps: self.scene.t * self.scene.n_guards as u32,
            sum_guard_dist: self.sum_guard_dist as f32,
            sum_cover: self.sum_cover as f32,
            threat_steps: self.threat_steps,
        }
    }

    /// Is every entity inside the arena?
    pub fn all_in_arena(&self) -> bool {
        self.scene.pos.iter().all(|&p| in_arena(p))
    }
}

/// The `OBS_NEAREST` bystanders nearest `vip`: (distance, bystander index), nearest first.
/// Ties break by index, so the order is deterministic.
fn nearest_to(bystanders: &[V2], vip: V2) -> [(f32, usize); OBS_NEAREST] {
    let mut best = [(f32::INFINITY, usize::MAX); OBS_NEAREST];
    for (b, q) in bystanders.iter().enumerate() {
        let d = q.distance(vip);
        if d < best[OBS_NEAREST - 1].0 {
            let mut k = OBS_NEAREST - 1;
            while k > 0 && best[k - 1].0 > d {
                best[k] = best[k - 1];
                k -= 1;
            }
            best[k] = (d, b);
        }
    }
    best
}

/// What a [`VecEnv`] holds.
#[derive(Debug, Clone)]
pub struct VecEnvConfig {
    /// Scenario id (see [`scenario::REGISTRY`]).
    pub scenario: usize,
    /// Number of environments K.
    pub num_envs: usize,
    /// Put the bodyguards in the scene (false for the `none` baseline).
    pub with_guards: bool,
    /// Append the scenario one-hot to observations (MAUPG).
    pub onehot: bool,
    /// Simulator parameters.
    pub sim: SimConfig,
}

impl VecEnvConfig {
    /// K environments of the named scenario, with bodyguards, no one-hot, default parameters.
    pub fn new(scenario: &str, num_envs: usize) -> Result<Self, UnknownScenario> {
        Ok(Self {
            scenario: scenario::scenario_id(scenario)?,
            num_envs,
            with_guards: true,
            onehot: false,
            sim: SimConfig::default(),
        })
    }
}

/// Cumulative time per stage of [`VecEnv::step`].
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    /// Scripted behaviours and action decoding.
    pub behaviours: Duration,
    /// rapier2d step and respawns.
    pub physics: Duration,
    /// Threat, rewards, endings, resets and observations.
    pub observe: Duration,
}

/// K environments of one scenario, stepped together.
pub struct VecEnv {
    envs: Vec<Env>,
    obs_dim: usize,
    n_guards: usize,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f32>,
    individual: Vec<f32>,
    dones: Vec<bool>,
    endings: Vec<Ending>,
    rt: Vec<f32>,
    tt: Vec<f32>,
    active: Vec<bool>,
    finished: Vec<EpisodeStats>,
    base_seed: u64,
    next_episode: u64,
    max_episodes: u64,
    times: StageTimes,
}

/// What one [`VecEnv::step`] produced; every slice is indexed by env (and bodyguard).
pub struct StepOut<'a> {
    /// Observations `[K][G][obs_dim]` after the step (of the new episode where one ended).
    pub obs: &'a [f32],
    /// Rewards `[K][G]`.
    pub rewards: &'a [f32],
    /// The individual part of each reward `[K][G]` (the ring term; the rest is the team
    /// term).
    pub individual: &'a [f32],
    /// Episode ended at this step `[K]` (goal or time limit).
    pub dones: &'a [bool],
    /// Terminal observations `[K][G][obs_dim]`, valid where `dones` is set.
    pub final_obs: &'a [f32],
    /// How it ended `[K]`: tells termination from truncation.
    pub endings: &'a [Ending],
    /// Residual threat RT_t `[K]`.
    pub rt: &'a [f32],
    /// Total threat TT_t `[K]`.
    pub tt: &'a [f32],
    /// Episodes that ended at this step.
    pub finished: &'a [EpisodeStats],
}

impl VecEnv {
    /// Build K environments. Call [`VecEnv::reset`] before stepping.
    pub fn new(cfg: &VecEnvConfig) -> Self {
        let k = cfg.num_envs;
        let g = if cfg.with_guards { N_GUARDS } else { 0 };
        let obs_dim = OBS_DIM + if cfg.onehot { scenario::N_SCENARIOS } else { 0 };
        Self {
            envs: (0..k).map(|_| Env::new(cfg.scenario, g, &cfg.sim)).collect(),
            obs_dim,
            n_guards: g,
            obs: vec![0.0; k * g * obs_dim],
            final_obs: vec![0.0; k * g * obs_dim],
            rewards: vec![0.0; k * g],
            individual: vec![0.0; k * g],
            dones: vec![false; k],
            endings: vec![Ending::Running; k],
            rt: vec![0.0; k],
            tt: vec![0.0; k],
            active: vec![true; k],
            finished: Vec::with_capacity(k),
            base_seed: 0,
            next_episode: 0,
            max_episodes: u64::MAX,
            times: StageTimes::default(),
        }
    }

    /// Number of environments K.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Bodyguards per environment (0 or 4).
    pub fn n_guards(&self) -> usize {
        self.n_guards
    }

    /// Floats per observation (37, or 41 with the one-hot).
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The environments, for controllers that read the scene (QLB) and for rendering.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// Current observations `[K][G][obs_dim]`.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// Terminal observations of envs whose `done` was set at the last step.
    pub fn final_obs(&self) -> &[f32] {
        &self.final_obs
    }

    /// Take the environments out (benchmarks drive scenes directly).
    pub fn into_envs(self) -> Vec<Env> {
        self.envs
    }

    /// Per-stage time spent in `step` since construction.
    pub fn stage_times(&self) -> StageTimes {
        self.times
    }

    /// Is env `k` still playing (false once `max_episodes` were handed out)?
    pub fn is_active(&self, k: usize) -> bool {
        self.active[k]
    }

    /// Start over: episode `k` goes to env `k`, and each later episode to whichever env
    /// finishes first, each seeded by [`episode_seed`]`(seed, episode)` (or, with fixed
    /// layouts, by the layout set's seed: [`SimConfig::scene_seed`]). At most
    /// `max_episodes` are played (`None`: no limit); envs left without one go inactive.
    pub fn reset(&mut self, seed: u64, max_episodes: Option<u64>) -> &[f32] {
        self.base_seed = seed;
        self.next_episode = 0;
        self.max_episodes = max_episodes.unwrap_or(u64::MAX);
        for k in 0..self.envs.len() {
            self.active[k] = self.start_next(k);
            self.write_obs(k);
        }
        &self.obs
    }

    fn start_next(&mut self, k: usize) -> bool {
        if self.next_episode >= self.max_episodes {
            return false;
        }
        let e = self.next_episode;
        self.next_episode += 1;
        let seed = self.envs[k].cfg.scene_seed(self.base_seed, e);
        self.envs[k].reset(seed, e);
        true
    }

    fn write_obs(&mut self, k: usize) {
        let (g, d) = (self.n_guards, self.obs_dim);
        for i in 0..g {
            let o = (k * g + i) * d;
            self.envs[k].observe(i, &mut self.obs[o..o + d]);
        }
    }

    /// Advance every active env one step with `actions` `[K][G][ACT_DIM]` (ignored for envs
    /// without bodyguards). Inactive envs are left as they are and report `done = false`.
    pub fn step(&mut self, actions: &[f32]) -> StepOut<'_> {
        let (g, d) = (self.n_guards, self.obs_dim);
        assert_eq!(actions.len(), self.envs.len() * g * ACT_DIM, "actions must be [K][G][9]");
        self.finished.clear();

        let t0 = Instant::now();
        for (k, env) in self.envs.iter_mut().enumerate() {
            if self.active[k] {
                env.behave(&actions[k * g * ACT_DIM..(k + 1) * g * ACT_DIM]);
            }
        }
        let t1 = Instant::now();
        for (k, env) in self.envs.iter_mut().enumerate() {
            if self.active[k] {
                env.physics();
            }
        }
        let t2 = Instant::now();
        for k in 0..self.envs.len() {
            self.dones[k] = false;
            if !self.active[k] {
                continue;
            }
            let env = &mut self.envs[k];
            let ending = env.evaluate(&mut self.rewards[k * g..(k + 1) * g]);
            self.individual[k * g..(k + 1) * g].copy_from_slice(env.individual_rewards());
            let t = env.threat();
            self.rt[k] = t.residual;
            self.tt[k] = t.total;
            self.endings[k] = ending;
            if ending != Ending::Running {
                self.dones[k] = true;
                for i in 0..g {
                    let o = (k * g + i) * d;
                    self.envs[k].observe(i, &mut self.final_obs[o..o + d]);
                }
                self.finished.push(self.envs[k].stats(ending, k));
                self.active[k] = self.start_next(k);
            }
            self.write_obs(k);
        }
        let t3 = Instant::now();
        self.times.behaviours += t1 - t0;
        self.times.physics += t2 - t1;
        self.times.observe += t3 - t2;

        StepOut {
            obs: &self.obs,
            rewards: &self.rewards,
            individual: &self.individual,
            dones: &self.dones,
            final_obs: &self.final_obs,
            endings: &self.endings,
            rt: &self.rt,
            tt: &self.tt,
            finished: &self.finished,
        }
    }
}

/// Write one `VecEnv` step as K transition rows into `buf` (`[K][rl.len()]`), as actors
/// publish them and the serial trainer hands them to the learner: the observations the
/// actions were chosen on, the actions, rewards, the next observation (the final one where an
/// episode ended), the ending flags, on-policy the log-probabilities, and with
/// [`RowLayout::teacher`] QLB's actions `teach` (`[K][G][act_dim]`, in the states acted on).
pub fn write_rows(
    rl: &RowLayout,
    buf: &mut [f32],
    prev: &[f32],
    actions: &[f32],
    logp: &[f32],
    teach: &[f32],
    out: &StepOut<'_>,
) {
    let (o, ar, a) = (rl.agents * rl.obs_dim, rl.agents * rl.act_dim, rl.agents);
    for (e, r) in buf.chunks_exact_mut(rl.len()).enumerate() {
        let next = if out.dones[e] { out.final_obs } else { out.obs };
        let row = Row {
            obs: &prev[e * o..(e + 1) * o],
            act: &actions[e * ar..(e + 1) * ar],
            rew: &out.rewards[e * a..(e + 1) * a],
            ind: if rl.individual { &out.individual[e * a..(e + 1) * a] } else { &[] },
            teach: if rl.teacher { &teach[e * ar..(e + 1) * ar] } else { &[] },
            next_obs: &next[e * o..(e + 1) * o],
            terminal: out.endings[e] == Ending::GoalReached,
            logp: if rl.on_policy { &logp[e * a..(e + 1) * a] } else { &[] },
            done: out.dones[e],
        };
        rl.write(r, &row);
    }
}

#[cfg(test)]
mod tests {
    use super::{ring_penalty, RING, RING_PENALTY};
    use bodyguard_shared::RingShaping::{Dense, Flat};

    /// Put the four guards of `env` at distance `d` from the VIP, one per axis direction, and
    /// score that step: the rewards `evaluate` writes.
    fn rewards_with_guards_at(env: &mut super::Env, d: f32) -> [f32; 4] {
        let vip = env.scene.vip();
        for g in 0..4 {
            let i = env.scene.guard(g);
            let a = g as f32 * std::f32::consts::FRAC_PI_2;
            env.scene.pos[i] = vip + crate::geom::V2::new(a.cos(), a.sin()) * d;
        }
        let mut r = [0.0f32; 4];
        let _ = env.evaluate(&mut r);
        r
    }

    #[test]
    fn a_lower_inner_edge_stops_charging_guards_near_the_vip_and_leaves_ring_frac_as_spec() {
        assert_eq!(ring_penalty(0.17, Flat, 0.15), 0.0);
        assert_eq!(ring_penalty(0.17, Flat, RING.0), RING_PENALTY);
        assert_eq!(ring_penalty(0.12, Flat, 0.15), RING_PENALTY);
        assert!((ring_penalty(0.05, Dense, 0.15) - 0.25).abs() < 1e-6);
        let id = crate::scenario_id("pie-in-the-face").unwrap();
        for (inner, charged) in [(0.2, true), (0.15, false)] {
            let sim = bodyguard_shared::SimConfig { ring_inner: inner, ..Default::default() };
            let mut env = super::Env::new(id, 4, &sim);
            env.reset(3, 0);
            let _ = rewards_with_guards_at(&mut env, 0.17);
            let (_, beta) = env.reward_weights();
            let want = if charged { -beta * RING_PENALTY } else { 0.0 };
            assert!(env.individual_rewards().iter().all(|&x| x == want), "inner {inner}");
            // ring_frac counts SPEC's ring whatever the training reward's edge.
            assert_eq!(env.stats(super::Ending::TimeLimit, 0).ring_frac(), 0.0);
        }
    }

    #[test]
    fn fixed_layouts_replay_the_same_scenes_whatever_the_seed() {
        use crate::{VecEnv, VecEnvConfig};
        let first_obs = |layouts: u32, seed: u64| {
            let sim = bodyguard_shared::SimConfig { layouts, ..Default::default() };
            let mut v = VecEnv::new(&VecEnvConfig {
                scenario: 0,
                num_envs: 3,
                with_guards: true,
                onehot: false,
                sim,
            });
            v.reset(seed, None).to_vec()
        };
        let per_env = first_obs(0, 1).len() / 3;
        // Random layouts: other seeds, other scenes; 3 envs hold 3 different episodes.
        assert_ne!(first_obs(0, 1), first_obs(0, 2));
        // Two fixed layouts: episodes 0 and 2 are layout 0, under any run seed.
        let a = first_obs(2, 1);
        assert_eq!(a, first_obs(2, 99));
        assert_eq!(a[..per_env], a[2 * per_env..]);
        assert_ne!(a[..per_env], a[per_env..2 * per_env]);
    }

    #[test]
    fn individual_rewards_are_the_ring_term_and_off_policy_rows_carry_them() {
        use crate::{VecEnv, VecEnvConfig};
        use bodyguard_shared::{Critic, NetLayout, SimConfig, ACT_DIM, N_GUARDS};
        let run = |alpha: Option<f32>, beta: Option<f32>| {
            let mut v = VecEnv::new(&VecEnvConfig {
                scenario: 3,
                num_envs: 2,
                with_guards: true,
                onehot: false,
                sim: SimConfig { alpha, beta, ..Default::default() },
            });
            v.reset(7, None);
            let layout = NetLayout {
                agents: N_GUARDS,
                obs_dim: v.obs_dim(),
                act_dim: ACT_DIM,
                hidden: 8,
                shared: false,
                critic: Critic::Q,
            };
            let rl = super::RowLayout::new(&layout, false).with_individual(true);
            let actions: Vec<f32> = (0..2 * N_GUARDS * ACT_DIM).map(|i| (i % 5) as f32).collect();
            let mut buf = vec![0.0f32; 2 * rl.len()];
            let (mut rew, mut ind) = (Vec::new(), Vec::new());
            for _ in 0..40 {
                let prev = v.obs().to_vec();
                let out = v.step(&actions);
                super::write_rows(&rl, &mut buf, &prev, &actions, &[], &[], &out);
                for (e, r) in buf.chunks_exact(rl.len()).enumerate() {
                    let r = rl.split(r);
                    assert_eq!(r.ind, &out.individual[e * N_GUARDS..(e + 1) * N_GUARDS]);
                    rew.extend_from_slice(r.rew);
                    ind.extend_from_slice(r.ind);
                }
            }
            (rew, ind)
        };
        // Without the team term the whole reward is the individual one, and it is not zero
        // (the guards start outside the ring); without the ring term the individual one is 0.
        let (rew, ind) = run(Some(0.0), None);
        assert_eq!(rew, ind);
        assert!(ind.iter().any(|&x| x < 0.0));
        let (_, ind) = run(None, Some(0.0));
        assert!(ind.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn per_scenario_weights_set_the_reward_of_their_scenario_only() {
        use bodyguard_shared::{RewardWeights, SimConfig};
        // Pie-in-the-Face (id 3) with weights (0, 3) through `[sim.weights]`, every guard 0.6
        // from the VIP (outside the ring: SPEC's flat penalty 0.5): the whole reward is the
        // ring term, -3 * 0.5; the same weights under another scenario's name leave
        // Pie-in-the-Face's own (4, 1).
        let rewards = |name: &str| {
            let mut sim = SimConfig::default();
            sim.weights.insert(
                name.into(),
                RewardWeights { alpha: Some(0.0), beta: Some(3.0), credit: None },
            );
            let mut env = super::Env::new(3, 4, &sim);
            env.reset(11, 0);
            let r = rewards_with_guards_at(&mut env, 0.6);
            (env.reward_weights(), r, env.individual_rewards().to_vec())
        };
        let (w, whole, ind) = rewards("pie-in-the-face");
        assert_eq!(w, (0.0, 3.0));
        assert_eq!(whole.to_vec(), ind);
        assert!(ind.iter().all(|&x| x == -3.0 * RING_PENALTY), "{ind:?}");
        let (w, _, ind) = rewards("street");
        assert_eq!(w, (4.0, 1.0), "Pie-in-the-Face's own");
        assert!(ind.iter().all(|&x| x == -RING_PENALTY), "{ind:?}");
    }

    #[test]
    fn per_scenario_credit_sets_the_team_term_of_its_scenario_only() {
        use bodyguard_shared::{RewardWeights, SimConfig};
        // Random Landmark (id 0), a bystander 0.15 from the VIP and the guards at 0.6,
        // outside the threat range (they cover nobody, RT_-i = RT > 0): with the default
        // credit 1 each guard's team term `RT - RT_-i` is 0 and its reward the ring term
        // alone; with `credit = 0` for Random Landmark it is `-alpha RT` on top of it.
        let run = |name: &str| {
            let mut sim = SimConfig::default();
            let w = RewardWeights { alpha: None, beta: None, credit: Some(0.0) };
            sim.weights.insert(name.into(), w);
            let mut env = super::Env::new(0, 4, &sim);
            env.reset(5, 0);
            let (vip, b) = (env.scene.vip(), env.scene.bystander(0));
            env.scene.pos[b] = vip + crate::geom::V2::new(0.15, 0.0);
            let r = rewards_with_guards_at(&mut env, 0.6);
            let ind = env.individual_rewards().to_vec();
            (r, ind, env.threat().residual, env.reward_weights().0)
        };
        let (r, ind, rt, alpha) = run("random-landmark");
        assert!(rt > 0.0, "a bystander in range, uncovered");
        for (x, i) in r.iter().zip(&ind) {
            assert!((x - (i - alpha * rt)).abs() < 1e-5, "credit 0: {x} vs {i} - {alpha} * {rt}");
        }
        let (r, ind, _, _) = run("street");
        for (x, i) in r.iter().zip(&ind) {
            assert!((x - i).abs() < 1e-5, "credit 1 (the default here): the ring term alone");
        }
    }

    #[test]
    fn written_rows_split_back_into_the_step_they_record() {
        use crate::{VecEnv, VecEnvConfig};
        use bodyguard_shared::{NetLayout, ACT_DIM, N_GUARDS};
        let mut v = VecEnv::new(&VecEnvConfig {
            scenario: 2,
            num_envs: 2,
            with_guards: true,
            onehot: false,
            sim: bodyguard_shared::SimConfig { max_steps: 3, ..Default::default() },
        });
        v.reset(4, None);
        let d = v.obs_dim();
        let layout = NetLayout {
            agents: N_GUARDS,
            obs_dim: d,
            act_dim: ACT_DIM,
            hidden: 8,
            shared: true,
            critic: bodyguard_shared::Critic::CentralV,
        };
        let rl = super::RowLayout::new(&layout, true);
        let actions: Vec<f32> = (0..2 * N_GUARDS * ACT_DIM).map(|i| (i % 3) as f32).collect();
        let logp: Vec<f32> = (0..2 * N_GUARDS).map(|i| -(i as f32)).collect();
        let mut buf = vec![0.0f32; 2 * rl.len()];
        // Three steps: the last ends both episodes at the time limit.
        for step in 0..3 {
            let prev = v.obs().to_vec();
            let out = v.step(&actions);
            super::write_rows(&rl, &mut buf, &prev, &actions, &logp, &[], &out);
            for e in 0..2 {
                let r = rl.split(&buf[e * rl.len()..(e + 1) * rl.len()]);
                let team = N_GUARDS * d;
                assert_eq!(r.obs, &prev[e * team..(e + 1) * team]);
                assert_eq!(r.act, &actions[e * N_GUARDS * ACT_DIM..(e + 1) * N_GUARDS * ACT_DIM]);
                assert_eq!(r.rew, &out.rewards[e * N_GUARDS..(e + 1) * N_GUARDS]);
                assert_eq!(r.logp, &logp[e * N_GUARDS..(e + 1) * N_GUARDS]);
                let next = if out.dones[e] { out.final_obs } else { out.obs };
                assert_eq!(r.next_obs, &next[e * team..(e + 1) * team]);
                assert_eq!(r.done, step == 2, "step {step}");
                assert!(!r.terminal || r.done);
            }
        }
    }

    #[test]
    fn the_dense_ring_term_keeps_the_ring_and_points_back_to_it() {
        for d in [0.2, 0.3, 0.4] {
            assert_eq!(ring_penalty(d, Flat, RING.0), 0.0);
            assert_eq!(ring_penalty(d, Dense, RING.0), 0.0);
        }
        assert_eq!(ring_penalty(0.1, Flat, RING.0), RING_PENALTY);
        assert!((ring_penalty(0.1, Dense, RING.0) - 0.25).abs() < 1e-6);
        assert!((ring_penalty(0.5, Dense, RING.0) - 0.25).abs() < 1e-6);
        assert!(ring_penalty(0.45, Dense, RING.0) < ring_penalty(0.55, Dense, RING.0));
        assert_eq!(ring_penalty(0.0, Dense, RING.0), RING_PENALTY);
        assert_eq!(ring_penalty(1.5, Dense, RING.0), RING_PENALTY);
    }
}
