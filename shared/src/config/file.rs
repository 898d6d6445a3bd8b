//! The top level of a configuration file as written: [`TrainFile`], the flat form of
//! [`TrainConfig`] (every section side by side), which serde reads and writes.

use super::*;

/// A training run's configuration file (`bodyguard train --config FILE`), key by key; command-line
/// flags override it. The run directory gets the resolved copy. Read as a [`TrainConfig`]
/// through [`ConfigLayer::resolve`]: `[ppo]` is an on-policy run's own and an off-policy run's
/// teacher's; `[teacher]` belongs to MADDPG and MAUPG (a MAPPO or IPPO run's resolved copy has
/// none).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainFile {
    /// `maupg` (one policy, scenario one-hot), `maddpg` (scenario-specific), `mappo`
    /// (universal MAPPO: shared actor, centralised value) or `ippo` (its local-value twin).
    pub algo: Algo,
    /// `all` or a comma-separated list of scenario names.
    pub scenarios: Scenarios,
    /// Actor processes (scenarios are assigned round-robin).
    pub actors: usize,
    /// Environments each actor steps together (K). In serial mode: per scenario.
    pub envs_per_actor: usize,
    /// Learner updates between weight broadcasts.
    pub publish_every: u64,
    /// Who chooses the actors' actions: `policy` (the learned one, exploring), or a scripted
    /// controller, `qlb` or `random` (to test the pipeline or seed the replay).
    pub behaviour: Behaviour,
    /// Wall time (`90s`, `10m`, `1h`) or env steps (`500k`, `5M`, `200000`).
    pub budget: Budget,
    /// Run seed.
    pub seed: u64,
    /// Seconds between checkpoints (one is always written at the end).
    pub checkpoint_every_s: f64,
    /// Episodes per scenario and controller in the final evaluation table.
    pub eval_episodes: u64,
    /// Time to QLB: every this many seconds of training the run's newest checkpoint is
    /// evaluated beside QLB on `time_to_qlb_episodes` episodes per scenario (episode seed
    /// [`TIME_TO_QLB_SEED_BASE`] + seed), into `RUN/eval.csv`; the first wall time and env
    /// steps at which it is below QLB on every scenario go into summary.json and the final
    /// table (0: off). Distributed runs of the learned policy only.
    pub time_to_qlb_every_s: f64,
    /// Episodes per scenario of each time-to-QLB evaluation.
    pub time_to_qlb_episodes: u64,
    /// Learning hyper-parameters (MADDPG / MAUPG; `hidden` for every algorithm).
    pub learn: LearnConfig,
    /// MAPPO / IPPO hyper-parameters (of a MADDPG or MAUPG run: its teacher's).
    pub ppo: PpoConfig,
    /// Simulator parameters.
    pub sim: SimConfig,
    /// The teacher stage of a MADDPG or MAUPG run (`[teacher]`; none in a MAPPO or IPPO run's
    /// resolved copy).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub teacher: Option<TeacherConfig>,
}

impl Default for TrainFile {
    fn default() -> Self {
        TrainConfig::default().into()
    }
}

impl From<TrainConfig> for TrainFile {
    fn from(c: TrainConfig) -> Self {
        let (ppo, teacher) = match c.family {
            Family::OffPolicy { teacher, teacher_ppo } => (teacher_ppo, Some(teacher)),
            Family::OnPolicy { ppo } => (ppo, None),
        };
        TrainFile {
            algo: c.algo,
            scenarios: c.scenarios,
            actors: c.actors,
            envs_per_actor: c.envs_per_actor,
            publish_every: c.publish_every,
            behaviour: c.behaviour,
            budget: c.budget,
            seed: c.seed,
            checkpoint_every_s: c.checkpoint_every_s,
            eval_episodes: c.eval_episodes,
            time_to_qlb_every_s: c.time_to_qlb_every_s,
            time_to_qlb_episodes: c.time_to_qlb_episodes,
            learn: c.learn,
            ppo,
            sim: c.sim,
            teacher,
        }
    }
}

/// The file's sections as its algorithm's family has them: a MAPPO or IPPO run has no teacher
/// stage, so its `[teacher]` (which a file shared with off-policy runs may hold) is not part
/// of it ([`ConfigLayer::resolve`] refuses one that asks for a teacher).
impl From<TrainFile> for TrainConfig {
    fn from(f: TrainFile) -> Self {
        let family = if f.algo.on_policy() {
            Family::OnPolicy { ppo: f.ppo }
        } else {
            Family::OffPolicy { teacher: f.teacher.unwrap_or_default(), teacher_ppo: f.ppo }
        };
        TrainConfig {
            algo: f.algo,
            scenarios: f.scenarios,
            actors: f.actors,
            envs_per_actor: f.envs_per_actor,
            publish_every: f.publish_every,
            behaviour: f.behaviour,
            budget: f.budget,
            seed: f.seed,
            checkpoint_every_s: f.checkpoint_every_s,
            eval_episodes: f.eval_episodes,
            time_to_qlb_every_s: f.time_to_qlb_every_s,
            time_to_qlb_episodes: f.time_to_qlb_episodes,
            learn: f.learn,
            sim: f.sim,
            family,
        }
    }
}
