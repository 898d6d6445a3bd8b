//! The research workflow over runs: the paper's two experiments and their report, sweeps,
//! comparisons of runs with rliable statistics, the ladder of ablations and the probe of a
//! trained team. Every run it makes is a `bodyguard_run::train` run.

pub mod compare;
pub mod experiment;
pub mod ladder;
pub mod probe;
pub mod report;
pub mod sweep;
