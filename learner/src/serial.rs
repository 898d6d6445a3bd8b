//! Serial mode: actors and learner in one process (Sample Factory's idea), for tests,
//! debugging, and boxes where the process split is not worth it. One `VecEnv` per scenario
//! trained on, stepped in turn; every env step goes into the replay buffer; updates run
//! whenever the replay ratio allows.

use crate::checkpoint::{self, CheckpointError, CheckpointMeta, FORMAT_VERSION};
use crate::maddpg::{DiagSum, Maddpg};
use crate::replay::{Replay, Transition};
use bodyguard_actor::env::Ending;
use bodyguard_actor::scenario::{parse_scenarios, N_SCENARIOS, REGISTRY};
use bodyguard_actor::{VecEnv, VecEnvConfig};
use bodyguard_shared::{
    LearnConfig, NetLayout, SimConfig, TrainConfig, ACT_DIM, N_GUARDS, OBS_DIM,
};
use std::path::Path;

/// Which algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Algo {
    /// Scenario-specific MADDPG: observations without the one-hot.
    Maddpg,
    /// MAUPG: observations carry the scenario one-hot.
    Maupg,
}

impl Algo {
    /// Name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Maddpg => "maddpg",
            Algo::Maupg => "maupg",
        }
    }

    /// Parse `maddpg` / `maupg`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "maddpg" => Ok(Algo::Maddpg),
            "maupg" => Ok(Algo::Maupg),
            _ => Err(format!("unknown algorithm `{s}`; valid: maupg, maddpg")),
        }
    }

    /// Does the policy see the scenario one-hot?
    pub fn onehot(self) -> bool {
        self == Algo::Maupg
    }
}

/// What to train.
#[derive(Debug, Clone)]
pub struct TrainSpec {
    /// Algorithm.
    pub algo: Algo,
    /// Scenario ids.
    pub scenarios: Vec<usize>,
    /// Environments per scenario.
    pub envs_per_actor: usize,
    /// Run seed (networks, replay sampling, episode seeds).
    pub seed: u64,
    /// Hyper-parameters.
    pub learn: LearnConfig,
    /// Simulator parameters.
    pub sim: SimConfig,
}

impl TrainSpec {
    /// The spec a run configuration describes.
    pub fn from_config(cfg: &TrainConfig) -> Result<Self, String> {
        Ok(Self {
            algo: Algo::parse(&cfg.algo)?,
            scenarios: parse_scenarios(&cfg.scenarios).map_err(|e| e.to_string())?,
            envs_per_actor: cfg.envs_per_actor,
            seed: cfg.seed,
            learn: cfg.learn.clone(),
            sim: cfg.sim.clone(),
        })
    }

    /// The network layout this spec trains.
    pub fn layout(&self) -> NetLayout {
        let obs_dim = OBS_DIM + if self.algo.onehot() { N_SCENARIOS } else { 0 };
        NetLayout {
            agents: N_GUARDS,
            obs_dim,
            act_dim: ACT_DIM,
            hidden: self.learn.hidden,
            shared: self.learn.shared_networks,
        }
    }
}

/// Smoothed recent diagnostics of one scenario's finished episodes.
#[derive(Debug, Clone, Copy, Default)]
pub struct Recent {
    /// Episodes finished.
    pub episodes: u64,
    /// Exponential moving averages (weight 0.1) of the episodes' diagnostics.
    pub avg_rt: f64,
    /// Share of guard-steps in the ring.
    pub ring_frac: f64,
    /// 1 - RT/TT over steps with threat.
    pub cover_frac: f64,
    /// Mean guard-VIP distance.
    pub mean_guard_dist: f64,
    /// Team return.
    pub team_return: f64,
}

/// One finished episode's diagnostics, as [`Recent`] folds them in.
#[derive(Debug, Clone, Copy, Default)]
pub struct EpisodeDiag {
    /// mean_t RT_t.
    pub avg_rt: f64,
    /// Share of guard-steps in the ring.
    pub ring_frac: f64,
    /// 1 - RT/TT over steps with threat.
    pub cover_frac: f64,
    /// Mean guard-VIP distance.
    pub mean_guard_dist: f64,
    /// Team return.
    pub team_return: f64,
}

impl From<&bodyguard_actor::env::EpisodeStats> for EpisodeDiag {
    fn from(e: &bodyguard_actor::env::EpisodeStats) -> Self {
        Self {
            avg_rt: e.avg_rt as f64,
            ring_frac: e.ring_frac() as f64,
            cover_frac: e.cover_frac() as f64,
            mean_guard_dist: e.mean_guard_dist() as f64,
            team_return: e.team_return as f64,
        }
    }
}

impl From<&bodyguard_shared::ipc::EpisodeMsg> for EpisodeDiag {
    fn from(e: &bodyguard_shared::ipc::EpisodeMsg) -> Self {
        Self {
            avg_rt: e.avg_rt as f64,
            ring_frac: e.ring_frac as f64,
            cover_frac: e.cover_frac as f64,
            mean_guard_dist: e.mean_guard_dist as f64,
            team_return: e.team_return as f64,
        }
    }
}

impl Recent {
    /// Per-scenario column groups of `metrics.csv`, in the order of [`Recent::values`]:
    /// `rt_<scenario>`, `ring_<scenario>`, ...
    pub const PREFIXES: [&'static str; 5] = ["rt", "ring", "cover", "dist", "return"];

    /// Fold in one finished episode.
    pub fn push(&mut self, e: EpisodeDiag) {
        let w = if self.episodes == 0 { 1.0 } else { 0.1 };
        let mix = |old: &mut f64, new: f64| *old += w * (new - *old);
        mix(&mut self.avg_rt, e.avg_rt);
        mix(&mut self.ring_frac, e.ring_frac);
        mix(&mut self.cover_frac, e.cover_frac);
        mix(&mut self.mean_guard_dist, e.mean_guard_dist);
        mix(&mut self.team_return, e.team_return);
        self.episodes += 1;
    }

    /// The averages in [`Recent::PREFIXES`] order.
    pub fn values(&self) -> [f64; 5] {
        [self.avg_rt, self.ring_frac, self.cover_frac, self.mean_guard_dist, self.team_return]
    }
}

/// Checkpoint metadata for networks `m` trained under `spec`.
pub fn meta_for(spec: &TrainSpec, m: &Maddpg, env_steps: u64, wall_s: f64) -> CheckpointMeta {
    let l = spec.layout();
    CheckpointMeta {
        format_version: FORMAT_VERSION,
        algo: spec.algo.name().to_string(),
        scenarios: spec.scenarios.iter().map(|&i| REGISTRY[i].name.to_string()).collect(),
        agents: l.agents,
        obs_dim: l.obs_dim,
        act_dim: l.act_dim,
        hidden: l.hidden,
        shared: l.shared,
        layout_hash: format!("{:016x}", l.hash()),
        onehot: spec.algo.onehot(),
        updates: m.updates,
        skipped_updates: m.skipped,
        env_steps,
        adam_steps: [m.actor_opt.t, m.critic_opt.t],
        seed: spec.seed,
        wall_s,
        learn: spec.learn.clone(),
        sim: spec.sim.clone(),
        tensors: String::new(),
        batches_received: 0,
        env_steps_by_scenario: Vec::new(),
        epoch: 0,
    }
}

/// The serial trainer.
pub struct Trainer {
    /// What it trains.
    pub spec: TrainSpec,
    /// The networks.
    pub algo: Maddpg,
    /// Replay buffer.
    pub replay: Replay,
    envs: Vec<VecEnv>,
    prev_obs: Vec<f32>,
    actions: Vec<f32>,
    /// Env steps taken (one per env per step).
    pub env_steps: u64,
    /// Transitions sampled by updates.
    pub sampled: u64,
    /// Recent episode diagnostics per scenario id.
    pub recent: [Recent; N_SCENARIOS],
    /// The updates' diagnostics since the last metrics row.
    pub diag: DiagSum,
}

impl Trainer {
    /// Fresh networks and empty replay.
    pub fn new(spec: TrainSpec) -> Self {
        let layout = spec.layout();
        let algo = Maddpg::new(layout, spec.learn.clone(), spec.seed);
        let replay =
            Replay::new(spec.learn.replay_capacity, N_GUARDS, layout.obs_dim, ACT_DIM, spec.seed);
        let envs = spec
            .scenarios
            .iter()
            .enumerate()
            .map(|(i, &id)| {
                let mut v = VecEnv::new(&VecEnvConfig {
                    scenario: id,
                    num_envs: spec.envs_per_actor,
                    with_guards: true,
                    onehot: spec.algo.onehot(),
                    sim: spec.sim.clone(),
                });
                v.reset(spec.seed.wrapping_mul(1000).wrapping_add(i as u64), None);
                v
            })
            .collect();
        let row = spec.envs_per_actor * N_GUARDS;
        Self {
            prev_obs: vec![0.0; row * layout.obs_dim],
            actions: vec![0.0; row * ACT_DIM],
            spec,
            algo,
            replay,
            envs,
            env_steps: 0,
            sampled: 0,
            recent: [Recent::default(); N_SCENARIOS],
            diag: DiagSum::default(),
        }
    }

    /// Step every scenario's envs once (exploring), store the transitions, then run the updates
    /// the replay ratio allows. Returns the number of updates run.
    pub fn step(&mut self) -> u64 {
        let d = self.spec.layout().obs_dim;
        let (a_row, o_row) = (N_GUARDS * ACT_DIM, N_GUARDS * d);
        for v in &mut self.envs {
            self.prev_obs.copy_from_slice(v.obs());
            self.algo.act(&self.prev_obs, true, &mut self.actions);
            let scenario = v.envs()[0].scenario_id() as u8;
            let out = v.step(&self.actions);
            for k in 0..out.dones.len() {
                let next = if out.dones[k] { out.final_obs } else { out.obs };
                self.replay.push(&Transition {
                    obs: &self.prev_obs[k * o_row..(k + 1) * o_row],
                    act: &self.actions[k * a_row..(k + 1) * a_row],
                    rew: &out.rewards[k * N_GUARDS..(k + 1) * N_GUARDS],
                    next_obs: &next[k * o_row..(k + 1) * o_row],
                    terminal: out.endings[k] == Ending::GoalReached,
                    scenario,
                });
            }
            for e in out.finished {
                self.recent[e.scenario].push(e.into());
            }
            self.env_steps += out.dones.len() as u64;
        }
        self.run_due_updates()
    }

    /// Updates until the sampled transitions catch up with `replay_ratio * env_steps`.
    fn run_due_updates(&mut self) -> u64 {
        let cfg = &self.spec.learn;
        let mut n = 0;
        while cfg.update_due(self.sampled, self.env_steps, self.replay.len()) {
            let b = self.replay.sample(cfg.batch_size);
            let u = self.algo.update(&b);
            self.diag.add(&u);
            self.sampled += cfg.batch_size as u64;
            n += 1;
        }
        n
    }

    /// The checkpoint metadata for the current state.
    pub fn meta(&self, wall_s: f64) -> CheckpointMeta {
        meta_for(&self.spec, &self.algo, self.env_steps, wall_s)
    }

    /// Write the run's latest checkpoint.
    pub fn save(&self, run_dir: &Path, wall_s: f64) -> Result<(), CheckpointError> {
        checkpoint::save(run_dir, &self.algo, &self.meta(wall_s))
    }
}
