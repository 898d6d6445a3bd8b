//! The processes a training run consists of.

pub mod actor;
pub mod learner;

use anyhow::{Context, Result};
use bodyguard_learner::serial::TrainSpec;
use bodyguard_shared::TrainConfig;
use std::path::Path;

/// The run configuration every process reads from the run directory, and what it trains.
pub fn load_run_config(path: &Path) -> Result<(TrainConfig, TrainSpec)> {
    let cfg = TrainConfig::load(path)?;
    cfg.validate()?;
    let spec = TrainSpec::from_config(&cfg).map_err(anyhow::Error::msg)?;
    Ok((cfg, spec))
}

/// An iceoryx2 error string as an anyhow error, with context.
pub fn ipc<T>(r: std::result::Result<T, String>, what: &str) -> Result<T> {
    r.map_err(anyhow::Error::msg).with_context(|| what.to_string())
}
