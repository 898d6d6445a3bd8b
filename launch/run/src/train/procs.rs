//! The command lines of a run's processes, shared by the launcher (this host's learner and
//! actors) and an actor host (`bodyguard actors`): where the sibling executables are, which
//! scenarios each actor steps, an actor's arguments.

use anyhow::{bail, Context, Result};
use bodyguard_actor::scenario::REGISTRY;
use std::path::{Path, PathBuf};

/// A sibling executable of the running one (`learner`, `actor`).
pub(crate) fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the bodyguard executable")?;
    let p = exe.with_file_name(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if !p.exists() {
        bail!(
            "{} not found beside {} (build with `cargo build --bins`)",
            p.display(),
            exe.display()
        );
    }
    Ok(p)
}

/// Scenarios of actor `i` of `n`: round-robin, so every scenario has an actor and, with fewer
/// actors than scenarios, an actor steps several.
pub fn assign(scenarios: &[usize], i: usize, n: usize) -> Vec<usize> {
    if scenarios.len() <= n {
        vec![scenarios[i % scenarios.len()]]
    } else {
        scenarios.iter().copied().skip(i).step_by(n).collect()
    }
}

/// Scenario names, comma-separated, as an actor's `--scenarios` takes them.
pub(crate) fn names(ids: &[usize]) -> String {
    ids.iter().map(|&i| REGISTRY[i].name).collect::<Vec<_>>().join(",")
}

/// The command line of actor `id` (generation `generation`) of run `run_id`.
pub(crate) fn actor_args(
    config: &Path,
    run_id: &str,
    id: usize,
    scenarios: &[usize],
    generation: u32,
) -> Vec<String> {
    vec![
        "--run-id".into(),
        run_id.into(),
        "--config".into(),
        config.display().to_string(),
        "--actor-id".into(),
        id.to_string(),
        "--scenarios".into(),
        names(scenarios),
        "--generation".into(),
        generation.to_string(),
    ]
}
