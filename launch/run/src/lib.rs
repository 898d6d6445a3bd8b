//! One training run, on one box or with actors on other hosts: `train` (the launcher that
//! spawns and supervises the `actor` and `learner` processes, serial mode, the teacher stage,
//! time to QLB), its metrics and TensorBoard events, the run directory's files, its figures
//! and the evaluation table. The `lab` crate builds experiments out of runs; nothing here
//! knows of them.

pub mod figures;
pub mod files;
pub mod progress;
pub mod table;
pub mod tfevents;
pub mod train;
