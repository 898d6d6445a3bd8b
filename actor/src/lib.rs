//! The bodyguard crowd simulator: rapier2d scenes, the threat model, the four scenarios,
//! the scripted controllers (none, random, QLB), the policy forward in plain Rust over the
//! learner's flat weights (and a checkpoint's policy as a controller), and the actor process
//! (`process`, the `actor` binary). It depends on `bodyguard-shared` only: no libtorch.
//!
//! Data flow of one step of a [`env::VecEnv`]: actions `[K][4][9]` in; per env, the scenario's
//! behaviours set forces, rapier2d integrates, the threat model scores the state; observations
//! `[K][4][37 (+4)]`, rewards `[K][4]`, dones and RT/TT `[K]` out. Nothing is allocated per step.

pub mod bench;
pub mod control;
pub mod env;
pub mod eval;
pub mod geom;
pub mod nstep;
pub mod policy;
pub mod process;
pub mod qlb;
pub mod render;
pub mod scenario;
pub mod scene;
pub mod stats;
pub mod threat;

/// What this crate's fallible calls refuse that no other error type already names
/// (checkpoints are [`bodyguard_shared::checkpoint::CheckpointError`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// A scenario's one-hot asked of a policy trained without one.
    #[error(
        "the {algo} policy was trained without the scenario one-hot: it acts the same on every \
         scenario"
    )]
    NoOnehot {
        /// The policy's algorithm.
        algo: String,
    },
    /// A scenario id past the registry.
    #[error("no scenario with id {0}")]
    NoScenario(usize),
}

pub use env::{Ending, Env, EpisodeStats, VecEnv, VecEnvConfig};
pub use scenario::{parse_scenarios, scenario_id, valid_names, Scenario, N_SCENARIOS, REGISTRY};
