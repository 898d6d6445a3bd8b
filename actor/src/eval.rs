//! Evaluation: play N episodes of a scenario under a controller and summarise them as the
//! paper does (average residual threat), with a 95% confidence interval over episodes.

use crate::control::Controller;
use crate::env::{EpisodeStats, VecEnv, VecEnvConfig};
use crate::scenario::REGISTRY;
use crate::stats::{mean, mean_ci95};
use bodyguard_shared::{SimConfig, ACT_DIM};

/// Environments stepped together during evaluation (results do not depend on it: episode
/// `e` is always seeded by `episode_seed(seed, e)`).
pub const EVAL_ENVS: usize = 16;

/// One row of an evaluation table.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalRow {
    /// Scenario name.
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// Episodes played.
    pub episodes: u64,
    /// Mean over episodes of mean_t RT_t.
    pub avg_rt: f64,
    /// Half-width of its 95% confidence interval.
    pub avg_rt_ci95: f64,
    /// Mean over episodes of mean_t TT_t.
    pub avg_tt: f64,
    /// Fraction of episodes in which the VIP reached its goal.
    pub goal_reached: f64,
    /// Mean episode length in steps.
    pub mean_len: f64,
}

/// Play episodes `0..episodes` of scenario `scenario` with `controller`, seeded by `seed`.
/// Returns every episode's statistics, in episode order.
pub fn run_episodes(
    scenario: usize,
    controller: &mut dyn Controller,
    with_guards: bool,
    onehot: bool,
    episodes: u64,
    seed: u64,
    sim: &SimConfig,
) -> Vec<EpisodeStats> {
    let k = (episodes as usize).clamp(1, EVAL_ENVS);
    let cfg = VecEnvConfig { scenario, num_envs: k, with_guards, onehot, sim: sim.clone() };
    let mut envs = VecEnv::new(&cfg);
    envs.reset(seed, Some(episodes));
    let mut actions = vec![0.0; k * envs.n_guards() * ACT_DIM];
    let mut done = Vec::with_capacity(episodes as usize);
    while (done.len() as u64) < episodes {
        controller.act(&envs, &mut actions);
        let out = envs.step(&actions);
        done.extend_from_slice(out.finished);
    }
    done.sort_by_key(|s| s.episode);
    done
}

/// Summarise episodes as one table row.
pub fn summarise(scenario: usize, controller: &str, eps: &[EpisodeStats]) -> EvalRow {
    let rt: Vec<f64> = eps.iter().map(|e| e.avg_rt as f64).collect();
    let tt: Vec<f64> = eps.iter().map(|e| e.avg_tt as f64).collect();
    let goal: Vec<f64> = eps.iter().map(|e| e.goal_reached as u8 as f64).collect();
    let len: Vec<f64> = eps.iter().map(|e| e.len as f64).collect();
    let (avg_rt, avg_rt_ci95) = mean_ci95(&rt);
    EvalRow {
        scenario: REGISTRY[scenario].name.to_string(),
        controller: controller.to_string(),
        episodes: eps.len() as u64,
        avg_rt,
        avg_rt_ci95,
        avg_tt: mean(&tt),
        goal_reached: mean(&goal),
        mean_len: mean(&len),
    }
}
