//! The simulator alone: env steps/s per scenario under QLB actions on one core, the split of a
//! step's time between its stages, and a bare rapier2d world with the same bodies.

use super::{Opts, Part};
use anyhow::{bail, Result};
use bodyguard_actor::bench::{bench_sim, SimBench};
use bodyguard_run::table;
use bodyguard_shared::SimConfig;
use serde_json::json;

/// `bench sim` with its defaults (K = 32, 500 VecEnv steps per scenario).
pub fn run(o: Opts) -> Result<Part> {
    let steps = if o.quick { 20 } else { 500 };
    run_with(
        32,
        steps,
        &(0..bodyguard_actor::N_SCENARIOS).collect::<Vec<_>>(),
        &SimConfig::default(),
    )
}

/// `bench sim` with explicit sizes.
pub fn run_with(envs: usize, steps: u64, scenarios: &[usize], sim: &SimConfig) -> Result<Part> {
    if envs == 0 || steps == 0 {
        bail!("--envs and --steps must be at least 1");
    }
    let results: Vec<SimBench> =
        scenarios.iter().map(|&id| bench_sim(id, envs, steps, sim)).collect();
    let rows: Vec<serde_json::Value> = results
        .iter()
        .map(|b| {
            json!({
                "scenario": b.scenario,
                "num_envs": b.num_envs,
                "env_steps": b.env_steps,
                "env_steps_per_s": b.env_steps_per_s,
                "bare_rapier_env_steps_per_s": b.bare_rapier_env_steps_per_s,
                "split": b.split.iter().map(|(k, v)| (k.to_string(), json!(v)))
                    .collect::<serde_json::Map<_, _>>(),
            })
        })
        .collect();
    let body: Vec<Vec<String>> = results
        .iter()
        .map(|b| {
            let mut r = vec![
                b.scenario.to_string(),
                format!("{:.0}", b.env_steps_per_s),
                format!("{:.0}", b.bare_rapier_env_steps_per_s),
                format!("{:.2}", b.env_steps_per_s / b.bare_rapier_env_steps_per_s),
            ];
            r.extend(b.split.iter().map(|(_, v)| format!("{:.1}%", 100.0 * v)));
            r
        })
        .collect();
    let table = format!(
        "sim: one core, K = {envs} envs, QLB actions; env step = one env advanced one 0.1 s step\n{}",
        table::render(
            &[
                "scenario",
                "env steps/s",
                "bare rapier/s",
                "ratio",
                "physics",
                "behaviours",
                "obs+threat+reward",
                "controller",
            ],
            &body
        )
    );
    Ok(Part {
        key: "sim",
        json: json!({
            "unit": "env steps per second; env step = one environment advanced one 0.1 s step, one core",
            "num_envs": envs,
            "scenarios": rows,
        }),
        table,
    })
}
