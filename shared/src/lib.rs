//! What every bodyguard process agrees on: the contract between the actor and the learner,
//! which depend on this crate and never on each other.
//!
//! The dimensions of an observation and an action, the scenario names, the configuration and
//! what it trains (algorithm, network layout, transition rows), how actions are drawn from a
//! policy's logits, the wire formats, and the checkpoint files: a mismatch between two
//! processes must be impossible to express, so they live here and nowhere else. No tch, no
//! rapier.
//!
//! Comments across the workspace cite "SPEC section N": the project's specification of the
//! domain, stated section by section in the book's docs/book/src/design/domain.md.

pub mod action;
pub mod checkpoint;
pub mod config;
pub mod ipc;
pub mod layout;
pub mod logging;
pub mod scenario;
pub mod spec;

pub use config::{
    BcPolicy, Behaviour, Budget, ConfigError, ConfigLayer, CoverModel, LearnConfig, PieConfig,
    Placement, PpoConfig, Precision, QlbForce, RewardWeights, RingShaping, SimConfig, StreetConfig,
    TeacherAlgo, TeacherConfig, TeacherPlan, TrainConfig,
};
pub use layout::{Critic, NetLayout, Row, RowLayout};
pub use scenario::{Scenarios, N_SCENARIOS, SCENARIO_NAMES};
pub use spec::{Algo, TrainSpec};

/// A name that is none of the known ones: an algorithm, a teacher, a controller, an acting
/// mode. It says which were valid.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{name}`; valid: {}", valid.join(", "))]
pub struct UnknownName {
    /// What kind of name.
    pub what: &'static str,
    /// What was asked for.
    pub name: String,
    /// The valid names.
    pub valid: &'static [&'static str],
}

impl UnknownName {
    /// `name` is not a valid `what`.
    pub fn new(what: &'static str, name: &str, valid: &'static [&'static str]) -> Self {
        Self { what, name: name.to_string(), valid }
    }
}

/// Number of robot bodyguards (the learning agents) in every scene.
pub const N_GUARDS: usize = 4;
/// Number of bystanders in every scene.
pub const N_BYSTANDERS: usize = 10;
/// Bystanders an observation describes (the ones nearest the VIP).
pub const OBS_NEAREST: usize = 5;
/// Length of one communication vector.
pub const COMM_DIM: usize = 4;
/// Movement part of an action: no-op, +x, -x, +y, -y.
pub const MOVE_DIM: usize = 5;
/// One bodyguard's action: movement (5) then communication (4).
pub const ACT_DIM: usize = MOVE_DIM + COMM_DIM;
/// One bodyguard's observation without the scenario one-hot (SPEC section 4):
/// own velocity (2), VIP - p_i (2), the 5 nearest bystanders relative to p_i (10), their
/// distances to the VIP (5), VIP - p_k of the 3 others (6), the others' comm (12).
pub const OBS_DIM: usize =
    2 + 2 + 2 * OBS_NEAREST + OBS_NEAREST + 2 * (N_GUARDS - 1) + COMM_DIM * (N_GUARDS - 1);

const _: () = assert!(OBS_DIM == 37);
const _: () = assert!(ACT_DIM == 9);

/// Seed of episode `episode` of a run seeded `base` (SplitMix64 of the pair), so an episode's
/// content depends on nothing but these two numbers.
pub fn episode_seed(base: u64, episode: u64) -> u64 {
    let mut z =
        base ^ episode.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0x632B_E59B_D9B4_E019);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
