//! Serial mode: actors and learner in one process (Sample Factory's idea), for tests,
//! debugging, and boxes where the process split is not worth it. It needs the simulator and
//! the learner at once, so it lives here in the composition root. One `VecEnv` per scenario
//! trained on, stepped in turn; every env step goes to the learner as the rows an actor
//! would publish; updates run whenever they are due (the replay ratio, or a full rollout).

use bodyguard_actor::control::{Controller, QlbController};
use bodyguard_actor::env::write_rows;
use bodyguard_actor::nstep::NStep;
use bodyguard_actor::scenario::N_SCENARIOS;
use bodyguard_actor::{VecEnv, VecEnvConfig};
use bodyguard_learner::checkpoint::{self, meta_for, CheckpointError, CheckpointMeta};
use bodyguard_learner::learn::Learner;
use bodyguard_learner::maddpg::DiagSum;
use bodyguard_learner::ppo::{acting_rng, stream_key};
use bodyguard_shared::action::Pcg64;
use bodyguard_shared::{TrainSpec, ACT_DIM, N_GUARDS};
use std::path::Path;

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
    /// Per VecEnv, its n-step windows (`[learn] n_step` > 1, off-policy).
    nsteps: Vec<Option<NStep>>,
    rng: Pcg64,
    /// Env steps taken (one per env per step).
    pub env_steps: u64,
    /// Recent episode diagnostics per scenario id.
    pub recent: [Recent; N_SCENARIOS],
    /// The updates' diagnostics since the last metrics row.
    pub diag: DiagSum,
    /// QLB for the demonstrating envs (`[learn] demo_fraction` > 0).
    demo: Option<QlbController>,
    /// QLB as the teacher whose action every row carries (`[learn] bc_coef` > 0), and its
    /// actions in the states acted on.
    teacher: Option<QlbController>,
    teach: Vec<f32>,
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
        let rl = spec.rows();
        let nsteps: Vec<_> =
            (0..spec.scenarios.len()).map(|_| NStep::for_run(rl, &spec.learn, k)).collect();
        let capacity = NStep::step_capacity(nsteps.first().and_then(Option::as_ref), k);
        let demo = (spec.learn.demo_fraction > 0.0).then(|| QlbController::new(&spec.sim));
        let teacher = rl.teacher.then(|| QlbController::new(&spec.sim));
        let teach = vec![0.0; if rl.teacher { k * N_GUARDS * ACT_DIM } else { 0 }];
        Self {
            prev_obs: vec![0.0; k * N_GUARDS * layout.obs_dim],
            actions: vec![0.0; k * N_GUARDS * ACT_DIM],
            logp: vec![0.0; k * N_GUARDS],
            rows: vec![0.0; capacity * rl.len()],
            nsteps,
            rng: acting_rng(spec.seed),
            spec,
            learner,
            envs,
            env_steps: 0,
            recent: [Recent::default(); N_SCENARIOS],
            diag: DiagSum::default(),
            demo,
            teacher,
            teach,
        }
    }

    /// Step every scenario's envs once (exploring), hand the rows to the learner as an actor
    /// would, then run the updates that are due. Returns the number of updates run.
    pub fn step(&mut self) -> u64 {
        let rl = self.spec.rows();
        let noise = self.spec.learn.explore_noise(self.env_steps);
        let demos = self.spec.learn.demo_envs(self.env_steps, self.spec.envs_per_actor);
        for (v, nstep) in self.envs.iter_mut().zip(&mut self.nsteps) {
            self.prev_obs.copy_from_slice(v.obs());
            let (obs, rng) = (&self.prev_obs, &mut self.rng);
            self.learner.act(obs, noise, rng, &mut self.actions, &mut self.logp);
            if let Some(q) = self.demo.as_ref() {
                q.act_first(v, demos, &mut self.actions);
            }
            if let Some(t) = self.teacher.as_mut() {
                t.act(v, &mut self.teach);
            }
            let scenario = v.envs()[0].scenario_id();
            let out = v.step(&self.actions);
            let rows = match nstep {
                Some(ns) => {
                    let rows = &mut self.rows[..ns.rows_for(&out) * rl.len()];
                    ns.push(&self.prev_obs, &self.actions, &out, rows);
                    rows
                }
                None => {
                    let rows = &mut self.rows[..out.dones.len() * rl.len()];
                    let (prev, teach) = (&self.prev_obs, &self.teach);
                    write_rows(&rl, rows, prev, &self.actions, &self.logp, teach, &out);
                    rows
                }
            };
            let version = self.learner.version();
            let stream = stream_key(0, 0, scenario as u32);
            if !rows.is_empty() {
                self.learner.push_batch(&rl, stream, true, version, scenario as u8, rows);
            }
            // The demonstrators' episodes are QLB's, not the policy's: left out of its curves.
            for e in out.finished.iter().filter(|e| e.env >= demos) {
                self.recent[e.scenario].push(e.into());
            }
            self.env_steps += out.dones.len() as u64;
        }
        let mut n = 0;
        while self.learner.due(self.env_steps) {
            if let Some(u) = self.learner.step(self.env_steps) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use bodyguard_actor::control::Controller;
    use bodyguard_shared::{Algo, LearnConfig, PpoConfig, SimConfig};

    fn trainer(demo_fraction: f64) -> Trainer {
        Trainer::new(TrainSpec {
            algo: Algo::Maddpg,
            scenarios: vec![3],
            envs_per_actor: 4,
            seed: 5,
            learn: LearnConfig {
                learning_starts: usize::MAX,
                demo_fraction,
                ..LearnConfig::default()
            },
            ppo: PpoConfig::default(),
            sim: SimConfig { max_steps: 20, ..SimConfig::default() },
        })
    }

    #[test]
    fn demonstrating_envs_act_by_qlb_and_stay_out_of_the_policys_curves() {
        let mut t = trainer(0.5);
        let mut qlb = QlbController::new(&t.spec.sim);
        let mut want = vec![0.0; t.actions.len()];
        let per_env = N_GUARDS * ACT_DIM;
        let mut episodes = 0;
        for _ in 0..30 {
            qlb.act(&t.envs[0], &mut want);
            let env_steps = t.env_steps;
            t.step();
            assert_eq!(t.env_steps, env_steps + 4);
            // Envs 0 and 1 demonstrate: exactly QLB's actions; envs 2 and 3 are the policy's
            // Gumbel-softmax samples (on the simplex, QLB's are not in general).
            assert_eq!(&t.actions[..2 * per_env], &want[..2 * per_env]);
            assert_ne!(&t.actions[2 * per_env..], &want[2 * per_env..]);
            episodes = t.recent[3].episodes;
        }
        // 20-step episodes: 30 steps end one episode in each of the 4 envs, and only the
        // policy's two count.
        assert_eq!(episodes, 2, "the demonstrators' episodes are not the policy's");
        assert!(trainer(0.0).demo.is_none());
    }
}
