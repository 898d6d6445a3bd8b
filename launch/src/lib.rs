//! The bodyguard processes: the user-facing CLI (`bodyguard`), and the two roles it spawns,
//! `actor` (simulation + batched policy inference, publishing transitions) and `learner`
//! (replay, MADDPG/MAUPG updates, weight broadcasts, checkpoints).

pub mod bench;
pub mod bridge;
pub mod certs;
pub mod cli;
pub mod experiment;
pub mod figures;
pub mod ladder;
pub mod plot;
pub mod report;
pub mod roles;
pub mod table;
pub mod tfevents;
pub mod train;
