//! One learner whatever the algorithm: MADDPG / MAUPG (replay buffer, updates at the replay
//! ratio) or MAPPO / IPPO (a rollout, one update round when it is full). The learner process
//! and the serial trainer both hand it transition rows as actors write them and ask it when
//! an update is due, so the two modes share every step between a row and an update.

use crate::checkpoint::{self, CheckpointError, CheckpointMeta, Checkpointed};
use crate::maddpg::{Maddpg, UpdateStats};
use crate::nets::StackedMlp;
use crate::ppo::{act_categorical, Mappo};
use crate::replay::{Replay, Transition};
use bodyguard_shared::{LearnConfig, NetLayout, Row, RowLayout, TrainSpec, ACT_DIM, N_GUARDS};
use rand_pcg::Pcg64;
use std::path::Path;

/// The learner's state.
pub enum Learner {
    /// MADDPG / MAUPG.
    OffPolicy {
        /// Networks, targets, optimisers.
        m: Box<Maddpg>,
        /// Replay buffer (not checkpointed: it refills).
        replay: Box<Replay>,
        /// Transitions sampled by update attempts so far.
        sampled: u64,
    },
    /// MAPPO / IPPO.
    OnPolicy(Box<Mappo>),
}

/// What became of a batch of rows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Pushed {
    /// Rows trained on.
    pub accepted: u64,
    /// Rows dropped because the acting policy was too old (on-policy only).
    pub stale: u64,
}

impl Learner {
    /// Fresh networks for `spec`; `replay_seed` seeds replay sampling.
    pub fn new(spec: &TrainSpec, replay_seed: u64) -> Self {
        let layout = spec.layout();
        if spec.algo.on_policy() {
            Learner::OnPolicy(Box::new(Mappo::new(layout, spec.ppo.clone(), spec.seed)))
        } else {
            let m = Maddpg::new(layout, spec.learn.clone(), spec.seed);
            let replay = Replay::new(
                spec.learn.replay_capacity,
                N_GUARDS,
                layout.obs_dim,
                ACT_DIM,
                replay_seed,
            );
            let replay =
                if spec.learn.decomposed_critics { replay.with_individual() } else { replay };
            let replay = if spec.rows().teacher { replay.with_teacher() } else { replay };
            Learner::OffPolicy { m: Box::new(m), replay: Box::new(replay), sampled: 0 }
        }
    }

    /// The networks and counters a checkpoint holds.
    pub fn nets(&self) -> &dyn Checkpointed {
        match self {
            Learner::OffPolicy { m, .. } => m.as_ref(),
            Learner::OnPolicy(p) => p.as_ref(),
        }
    }

    /// The layout.
    pub fn layout(&self) -> NetLayout {
        self.nets().layout()
    }

    /// The actor (what is broadcast to actors).
    pub fn actor(&self) -> &StackedMlp {
        match self {
            Learner::OffPolicy { m, .. } => &m.actor,
            Learner::OnPolicy(p) => &p.actor,
        }
    }

    /// The policy version: updates applied (MADDPG) or update rounds (MAPPO).
    pub fn version(&self) -> u64 {
        self.nets().counters().0
    }

    /// Updates skipped for non-finite losses.
    pub fn skipped(&self) -> u64 {
        self.nets().counters().1
    }

    /// Transitions in the replay buffer, or team steps in the rollout.
    pub fn held(&self) -> usize {
        match self {
            Learner::OffPolicy { replay, .. } => replay.len(),
            Learner::OnPolicy(p) => p.rollout.len(),
        }
    }

    /// Exploring actions for `obs` (`[n][agents][obs_dim]`) as actors choose them:
    /// Gumbel-softmax samples with the noise scaled by `noise` (MADDPG; 1: the plain sample),
    /// or categorical draws with their log-probabilities into `logp` (`[n][agents]`; MAPPO,
    /// which takes no noise scale).
    pub fn act(
        &self,
        obs: &[f32],
        noise: f64,
        rng: &mut Pcg64,
        actions: &mut [f32],
        logp: &mut [f32],
    ) {
        match self {
            Learner::OffPolicy { m, .. } => m.act(obs, Some(noise), actions),
            Learner::OnPolicy(p) => {
                act_categorical(&p.actor, &p.layout, obs, true, rng, actions, logp)
            }
        }
    }

    /// Take one batch of `rl` rows (`rows`, K of them) of `stream` (an actor generation's
    /// scenario), acted by policy `version`, from scenario `scenario`; `contiguous`: it is
    /// the next step of the stream's previous batch (no batch of it lost in between).
    pub fn push_batch(
        &mut self,
        rl: &RowLayout,
        stream: u64,
        contiguous: bool,
        version: u64,
        scenario: u8,
        rows: &[f32],
    ) -> Pushed {
        let n = (rows.len() / rl.len()) as u64;
        match self {
            Learner::OffPolicy { replay, .. } => {
                for r in rows.chunks_exact(rl.len()) {
                    let r = rl.split(r);
                    replay.push(&Transition {
                        obs: r.obs,
                        act: r.act,
                        rew: r.rew,
                        ind: r.ind,
                        teach: r.teach,
                        next_obs: r.next_obs,
                        terminal: r.terminal,
                        scenario,
                    });
                }
                Pushed { accepted: n, stale: 0 }
            }
            Learner::OnPolicy(p) => {
                if p.stale(version) {
                    return Pushed { accepted: 0, stale: n };
                }
                let split: Vec<Row<'_>> =
                    rows.chunks_exact(rl.len()).map(|r| rl.split(r)).collect();
                p.rollout.push_batch(stream, contiguous, &split);
                Pushed { accepted: n, stale: 0 }
            }
        }
    }

    /// Is an update due after `received` env steps (rows accepted)?
    pub fn due(&self, received: u64) -> bool {
        match self {
            Learner::OffPolicy { m, replay, sampled } => {
                m.cfg.update_due(*sampled, received, replay.len())
            }
            Learner::OnPolicy(p) => p.due(),
        }
    }

    /// One step of work: an update on a sampled minibatch (MADDPG), or one minibatch step
    /// of a MAPPO round. Returns the update's statistics when an update (a whole round for
    /// MAPPO) ended with it, `None` when the round goes on. `env_steps`, the run's env steps
    /// so far, is the clock of the behaviour-cloning weight's schedule (`[learn] bc_coef`).
    pub fn step(&mut self, env_steps: u64) -> Option<UpdateStats> {
        match self {
            Learner::OffPolicy { m, replay, sampled } => {
                m.bc_weight = m.cfg.bc_weight(env_steps);
                let b = replay.sample(m.cfg.batch_size);
                *sampled += m.cfg.batch_size as u64;
                Some(m.update(&b))
            }
            Learner::OnPolicy(p) => p.step(),
        }
    }

    /// Continue from the run's latest checkpoint (networks, optimiser state, counters).
    pub fn resume(&mut self, run_dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
        match self {
            Learner::OffPolicy { m, sampled, .. } => {
                let meta = checkpoint::resume(run_dir, m.as_mut())?;
                // Every update attempt (applied or skipped) sampled one batch.
                *sampled = (m.updates + m.skipped) * m.cfg.batch_size as u64;
                Ok(meta)
            }
            Learner::OnPolicy(p) => checkpoint::resume(run_dir, p.as_mut()),
        }
    }

    /// Warm start (`[learn] init_from`): the networks and targets of the run in `src`, with
    /// fresh optimiser state and counters. Returns the source's metadata.
    pub fn init_from(&mut self, src: &Path) -> Result<CheckpointMeta, CheckpointError> {
        match self {
            Learner::OffPolicy { m, .. } => checkpoint::init_from(src, m.as_mut()),
            Learner::OnPolicy(p) => checkpoint::init_from(src, p.as_mut()),
        }
    }

    /// Load `[learn.bc_policy]`'s teacher, when the config has one: the frozen actor of
    /// `learn.bc_policy.checkpoint`, for a run of `scenarios` scenarios. Returns its metadata
    /// (None without a teacher).
    pub fn load_bc_policy(
        &mut self,
        learn: &LearnConfig,
        scenarios: usize,
    ) -> Result<Option<CheckpointMeta>, CheckpointError> {
        let (Some(p), Learner::OffPolicy { m, .. }) = (&learn.bc_policy, self) else {
            return Ok(None);
        };
        let (actor, meta) = checkpoint::load_teacher(&p.checkpoint, m.layout, scenarios)?;
        m.set_bc_policy(actor, meta.layout());
        Ok(Some(meta))
    }

    /// Should actors stop at what has arrived (no headroom)? MADDPG: while updates are due,
    /// so the replay ratio holds. MAPPO: once the next rollout is full: rows acted while a
    /// round runs go to the next rollout (one version behind, within the lag), but no more
    /// than one rollout of them.
    pub fn throttle(&self, received: u64) -> bool {
        match self {
            Learner::OffPolicy { .. } => self.due(received),
            Learner::OnPolicy(p) => p.rollout.len() >= p.cfg.rollout,
        }
    }

    /// Env steps an actor may run ahead of what has arrived, beyond a few of its own
    /// batches: two updates' worth at the replay ratio (MADDPG), or its share of a rollout
    /// (MAPPO: so the rows it sends stay within the policy lag).
    pub fn headroom(&self, actors: usize) -> u64 {
        match self {
            Learner::OffPolicy { m, .. } => {
                (2.0 * m.cfg.batch_size as f64 / m.cfg.replay_ratio) as u64
            }
            Learner::OnPolicy(p) => p.cfg.rollout.div_ceil(actors.max(1)) as u64,
        }
    }
}
