//! Simulator and training configuration. Every field has the SPEC default except the
//! training reward's two shaping levers (`credit`, `soft_cover`, chosen by the lever screens and runs);
//! `configs/reference.toml` is SPEC's reference in full. A TOML file may
//! override any field, and an unknown key is an error (a typo must not silently fall back
//! to a default).

use crate::scenario::Scenarios;
use crate::spec::Algo;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file asked for.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for this schema (includes unknown keys).
    #[error("invalid config file {path}: {message}")]
    Parse {
        /// The file asked for.
        path: String,
        /// What the parser said, with the offending key and line.
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("invalid config value `{key}`: {message}")]
    Invalid {
        /// The dotted key.
        key: &'static str,
        /// What is wrong with it.
        message: String,
    },
}

mod file;
mod layer;
mod learn;
mod ppo;
mod sim;
mod teacher;
mod train;

pub use file::*;
pub use layer::*;
pub use learn::*;
pub use ppo::*;
pub use sim::*;
pub use teacher::*;
pub use train::*;
