//! The processes a training run consists of.

pub mod actor;
pub mod learner;

use anyhow::{Context, Result};
use bodyguard_learner::serial::{Algo, TrainSpec};
use bodyguard_shared::{NetLayout, TrainConfig};
use std::path::Path;

/// The run configuration every process reads from the run directory.
pub fn load_run_config(path: &Path) -> Result<(TrainConfig, Algo, NetLayout)> {
    let cfg = TrainConfig::load(path)?;
    cfg.validate()?;
    let algo = Algo::parse(&cfg.algo).map_err(anyhow::Error::msg)?;
    let spec = TrainSpec {
        algo,
        scenarios: vec![],
        envs_per_actor: cfg.envs_per_actor,
        seed: cfg.seed,
        learn: cfg.learn.clone(),
        sim: cfg.sim.clone(),
    };
    Ok((cfg.clone(), algo, spec.layout()))
}

/// An iceoryx2 error string as an anyhow error, with context.
pub fn ipc<T>(r: std::result::Result<T, String>, what: &str) -> Result<T> {
    r.map_err(anyhow::Error::msg).with_context(|| what.to_string())
}
