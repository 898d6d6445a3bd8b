//! The composition root: the user-facing CLI (`bodyguard`), the launcher that spawns and
//! supervises the `actor` (crate `bodyguard-actor`) and `learner` (crate `bodyguard-learner`)
//! processes, serial mode, evaluation, benchmarks, experiments and reports, the Zenoh bridge.
//! Nothing depends on this crate.

pub mod bench;
pub mod bridge;
pub mod certs;
pub mod cli;
pub mod compare;
pub mod experiment;
pub mod figures;
pub mod files;
pub mod ladder;
pub mod probe;
pub mod progress;
pub mod report;
pub mod sweep;
pub mod table;
#[cfg(test)]
mod test_dir;
pub mod tfevents;
pub mod train;
