//! Serial mode: actors and learner in one process (Sample Factory's idea), for tests,
//! debugging, and boxes where the process split is not worth it. One `VecEnv` per scenario
//! trained on, stepped in turn; every env step goes to the learner as the rows an actor
//! would publish; updates run whenever they are due (the replay ratio, or a full rollout).

use crate::checkpoint::{self, CheckpointError, CheckpointMeta, Checkpointed, FORMAT_VERSION};
use crate::learn::Learner;
use crate::maddpg::DiagSum;
use bodyguard_actor::env::Ending;
use bodyguard_actor::scenario::{parse_scenarios, N_SCENARIOS, REGISTRY};
use bodyguard_actor::{VecEnv, VecEnvConfig};
use bodyguard_shared::{
    Critic, LearnConfig, NetLayout, PpoConfig, Row, RowLayout, SimConfig, TrainConfig, ACT_DIM,
    N_GUARDS, OBS_DIM,
};
use std::path::Path;

/// Which algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Algo {
    /// Scenario-specific MADDPG: observations without the one-hot.
    Maddpg,
    /// MAUPG: observations carry the scenario one-hot.
    Maupg,
    /// Universal MAPPO: a shared actor on observation + one-hot + guard index, and a
    /// centralised value function.
    Mappo,
    /// Universal IPPO: MAPPO with a value function on the guard's own observation.
    Ippo,
}

impl Algo {
    /// Every algorithm, as on the command line.
    pub const NAMES: [&'static str; 4] = ["maupg", "maddpg", "mappo", "ippo"];

    /// Name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Maddpg => "maddpg",
            Algo::Maupg => "maupg",
            Algo::Mappo => "mappo",
            Algo::Ippo => "ippo",
        }
    }

    /// Parse a name of [`Algo::NAMES`].
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "maddpg" => Ok(Algo::Maddpg),
            "maupg" => Ok(Algo::Maupg),
            "mappo" => Ok(Algo::Mappo),
            "ippo" => Ok(Algo::Ippo),
            _ => Err(format!("unknown algorithm `{s}`; valid: {}", Self::NAMES.join(", "))),
        }
    }

    /// Does the policy see the scenario one-hot?
    pub fn onehot(self) -> bool {
        self != Algo::Maddpg
    }

    /// On-policy (MAPPO, IPPO): rows carry log-probabilities, the learner keeps a rollout.
    pub fn on_policy(self) -> bool {
        matches!(self, Algo::Mappo | Algo::Ippo)
    }

    /// What the second network estimates.
    pub fn critic(self) -> Critic {
        match self {
            Algo::Maddpg | Algo::Maupg => Critic::Q,
            Algo::Mappo => Critic::CentralV,
            Algo::Ippo => Critic::LocalV,
        }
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
    /// MAPPO / IPPO hyper-parameters.
    pub ppo: PpoConfig,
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
            ppo: cfg.ppo.clone(),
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
            // MAPPO's actor and value function are always shared by the guards.
            shared: self.learn.shared_networks || self.algo.on_policy(),
            critic: self.algo.critic(),
        }
    }

    /// The transition rows its actors write.
    pub fn rows(&self) -> RowLayout {
        RowLayout::new(&self.layout(), self.algo.on_policy())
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
pub fn meta_for(
    spec: &TrainSpec,
    m: &dyn Checkpointed,
    env_steps: u64,
    wall_s: f64,
) -> CheckpointMeta {
    let l = spec.layout();
    let (updates, skipped_updates, adam_steps) = m.counters();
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
        updates,
        skipped_updates,
        env_steps,
        adam_steps,
        seed: spec.seed,
        wall_s,
        learn: spec.learn.clone(),
        ppo: spec.ppo.clone(),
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
    /// The learner: networks, optimiser state, replay or rollout.
    pub learner: Learner,
    envs: Vec<VecEnv>,
    prev_obs: Vec<f32>,
    actions: Vec<f32>,
    logp: Vec<f32>,
    rows: Vec<f32>,
    rng: rand_pcg::Pcg64,
    /// Env steps taken (one per env per step).
    pub env_steps: u64,
    /// Recent episode diagnostics per scenario id.
    pub recent: [Recent; N_SCENARIOS],
    /// The updates' diagnostics since the last metrics row.
    pub diag: DiagSum,
}

impl Trainer {
    /// Fresh networks and an empty replay (or rollout).
    pub fn new(spec: TrainSpec) -> Self {
        let layout = spec.layout();
        let learner = Learner::new(&spec, spec.seed);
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
        let k = spec.envs_per_actor;
        Self {
            prev_obs: vec![0.0; k * N_GUARDS * layout.obs_dim],
            actions: vec![0.0; k * N_GUARDS * ACT_DIM],
            logp: vec![0.0; k * N_GUARDS],
            rows: vec![0.0; k * spec.rows().len()],
            rng: crate::ppo::acting_rng(spec.seed),
            spec,
            learner,
            envs,
            env_steps: 0,
            recent: [Recent::default(); N_SCENARIOS],
            diag: DiagSum::default(),
        }
    }

    /// Step every scenario's envs once (exploring), hand the rows to the learner as an actor
    /// would, then run the updates that are due. Returns the number of updates run.
    pub fn step(&mut self) -> u64 {
        let rl = self.spec.rows();
        for v in &mut self.envs {
            self.prev_obs.copy_from_slice(v.obs());
            self.learner.act(&self.prev_obs, &mut self.rng, &mut self.actions, &mut self.logp);
            let scenario = v.envs()[0].scenario_id();
            let out = v.step(&self.actions);
            write_rows(&rl, &mut self.rows, &self.prev_obs, &self.actions, &self.logp, &out);
            let version = self.learner.version();
            let stream = crate::ppo::stream_key(0, 0, scenario as u32);
            self.learner.push_batch(&rl, stream, true, version, scenario as u8, &self.rows);
            for e in out.finished {
                self.recent[e.scenario].push(e.into());
            }
            self.env_steps += out.dones.len() as u64;
        }
        let mut n = 0;
        while self.learner.due(self.env_steps) {
            if let Some(u) = self.learner.step() {
                self.diag.add(&u);
                n += 1;
            }
        }
        n
    }

    /// The checkpoint metadata for the current state.
    pub fn meta(&self, wall_s: f64) -> CheckpointMeta {
        meta_for(&self.spec, self.learner.nets(), self.env_steps, wall_s)
    }

    /// Write the run's latest checkpoint.
    pub fn save(&self, run_dir: &Path, wall_s: f64) -> Result<(), CheckpointError> {
        checkpoint::save(run_dir, self.learner.nets(), &self.meta(wall_s))
    }
}

/// Write one `VecEnv` step as K transition rows into `buf` (`[K][rl.len()]`): the
/// observations the actions were chosen on, the actions, rewards, the next observation (the
/// final one where an episode ended), the ending flags, and on-policy the log-probabilities.
pub fn write_rows(
    rl: &RowLayout,
    buf: &mut [f32],
    prev: &[f32],
    actions: &[f32],
    logp: &[f32],
    out: &bodyguard_actor::env::StepOut<'_>,
) {
    let (o, ar, a) = (rl.agents * rl.obs_dim, rl.agents * rl.act_dim, rl.agents);
    for (e, r) in buf.chunks_exact_mut(rl.len()).enumerate() {
        let next = if out.dones[e] { out.final_obs } else { out.obs };
        let row = Row {
            obs: &prev[e * o..(e + 1) * o],
            act: &actions[e * ar..(e + 1) * ar],
            rew: &out.rewards[e * a..(e + 1) * a],
            next_obs: &next[e * o..(e + 1) * o],
            terminal: out.endings[e] == Ending::GoalReached,
            logp: if rl.on_policy { &logp[e * a..(e + 1) * a] } else { &[] },
            done: out.dones[e],
        };
        rl.write(r, &row);
    }
}
