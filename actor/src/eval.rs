//! Evaluation: play N episodes of a scenario under a controller and summarise them as the
//! paper does (average residual threat), with a 95% confidence interval over episodes, or,
//! with fixed layouts, over the layouts (an episode replays its layout exactly, so the
//! repeats of one layout are not independent samples).

use crate::control::{scripted, Controller, ControllerKind};
use crate::env::{EpisodeStats, VecEnv, VecEnvConfig};
use crate::policy::PolicyController;
use crate::scenario::REGISTRY;
use crate::stats::{mean, mean_ci95};
use bodyguard_shared::{SimConfig, ACT_DIM};

/// Environments stepped together during evaluation (results do not depend on it: episode
/// `e` is always seeded by `episode_seed(seed, e)`).
pub const EVAL_ENVS: usize = 16;

/// One row of an evaluation table.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EvalRow {
    /// Scenario name.
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// Episodes played.
    pub episodes: u64,
    /// The independent samples the means and CIs are over: `episodes`, or with fixed
    /// layouts the layouts played (each layout's episodes averaged first).
    pub ci_units: u64,
    /// Mean over episodes (fixed layouts: over layouts) of mean_t RT_t.
    pub avg_rt: f64,
    /// Half-width of its 95% confidence interval.
    pub avg_rt_ci95: f64,
    /// Mean over episodes of mean_t TT_t.
    pub avg_tt: f64,
    /// Fraction of episodes in which the VIP reached its goal.
    pub goal_reached: f64,
    /// Mean episode length in steps.
    pub mean_len: f64,
    /// Share of guard-steps in the ring 0.2 <= d(guard, VIP) <= 0.4 (SPEC 8).
    pub ring_frac: f64,
    /// Cover: mean of 1 - RT_t / TT_t over all steps with TT_t > 0 (SPEC 8): the share of
    /// threat the team removes. 0 without bodyguards.
    pub cover_frac: f64,
    /// Mean d(guard, VIP) over guard-steps.
    pub mean_guard_dist: f64,
    /// Mean over episodes of the team's return (sum over steps of the mean guard reward).
    pub mean_return: f64,
    /// Half-width of its 95% confidence interval.
    pub mean_return_ci95: f64,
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

/// Who plays an evaluation.
pub enum Evaluee<'a> {
    /// A checkpoint's policy, on observations with the scenario one-hot if it was trained so.
    Policy(&'a mut PolicyController),
    /// A scripted controller.
    Scripted(ControllerKind),
}

/// The seed of a controller's own randomness (`random`'s actions, a policy's draws) on
/// `scenario` in an evaluation seeded `seed`: distinct per scenario, reproducible, whatever
/// else the command evaluates. The scenes (episode seeds) do not depend on it: they are the
/// same for every controller.
pub fn controller_seed(seed: u64, scenario: usize) -> u64 {
    seed ^ (0xA5A5_0000 + scenario as u64)
}

/// The one evaluation of every command (`eval`, `train`'s final table, `experiment`):
/// episodes `0..episodes` of seed `seed` on `scenario`, played by `who` in simulator `sim`,
/// summarised as a row labelled `label`.
pub fn evaluate(
    scenario: usize,
    who: Evaluee<'_>,
    label: &str,
    episodes: u64,
    seed: u64,
    sim: &SimConfig,
) -> EvalRow {
    let eps = match who {
        Evaluee::Policy(p) => {
            p.reseed(controller_seed(seed, scenario));
            let onehot = p.onehot();
            run_episodes(scenario, p, true, onehot, episodes, seed, sim)
        }
        Evaluee::Scripted(kind) => {
            let mut c = scripted(kind, sim, controller_seed(seed, scenario));
            run_episodes(scenario, c.as_mut(), kind.has_guards(), false, episodes, seed, sim)
        }
    };
    summarise(scenario, label, &eps, sim.layouts)
}

/// Per independent unit, the mean of `f`: per episode, or with `layouts` > 0 per layout
/// (episode e plays layout e mod `layouts`; layouts no episode played are left out).
fn unit_means(eps: &[EpisodeStats], layouts: u32, f: impl Fn(&EpisodeStats) -> f64) -> Vec<f64> {
    if layouts == 0 {
        return eps.iter().map(f).collect();
    }
    let mut sum = vec![(0.0, 0u32); layouts as usize];
    for e in eps {
        let s = &mut sum[(e.episode % layouts as u64) as usize];
        *s = (s.0 + f(e), s.1 + 1);
    }
    sum.iter().filter(|s| s.1 > 0).map(|&(x, n)| x / n as f64).collect()
}

/// Summarise episodes as one table row. `layouts`: the run's `sim.layouts` (0: every
/// episode a fresh layout; N > 0: episode e replayed layout e mod N, and the means and CIs
/// are over the layouts, each layout's episodes averaged first).
pub fn summarise(scenario: usize, controller: &str, eps: &[EpisodeStats], layouts: u32) -> EvalRow {
    let rt = unit_means(eps, layouts, |e| e.avg_rt as f64);
    let tt = unit_means(eps, layouts, |e| e.avg_tt as f64);
    let goal = unit_means(eps, layouts, |e| e.goal_reached as u8 as f64);
    let len = unit_means(eps, layouts, |e| e.len as f64);
    let (avg_rt, avg_rt_ci95) = mean_ci95(&rt);
    let ret = unit_means(eps, layouts, |e| e.team_return as f64);
    let (mean_return, mean_return_ci95) = mean_ci95(&ret);
    let sum = |f: fn(&EpisodeStats) -> f64| eps.iter().map(f).sum::<f64>();
    let guard_steps = sum(|e| e.guard_steps as f64).max(1.0);
    EvalRow {
        scenario: REGISTRY[scenario].name.to_string(),
        controller: controller.to_string(),
        episodes: eps.len() as u64,
        ci_units: rt.len() as u64,
        avg_rt,
        avg_rt_ci95,
        avg_tt: mean(&tt),
        goal_reached: mean(&goal),
        mean_len: mean(&len),
        ring_frac: sum(|e| e.ring_steps as f64) / guard_steps,
        cover_frac: sum(|e| e.sum_cover as f64) / sum(|e| e.threat_steps as f64).max(1.0),
        mean_guard_dist: sum(|e| e.sum_guard_dist as f64) / guard_steps,
        mean_return,
        mean_return_ci95,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_evaluation_is_reproducible_from_its_seed() {
        let sim = SimConfig { max_steps: 40, ..SimConfig::default() };
        let row = |kind, seed| evaluate(2, Evaluee::Scripted(kind), "x", 3, seed, &sim);
        let random = row(ControllerKind::Random, 5);
        assert_eq!(random, row(ControllerKind::Random, 5), "same seed, same row");
        assert_ne!(random, row(ControllerKind::Random, 6));
        // Without bodyguards nothing is covered: RT is TT.
        let none = row(ControllerKind::None, 5);
        assert_eq!((none.avg_rt, none.cover_frac, none.episodes), (none.avg_tt, 0.0, 3));
        assert_ne!(controller_seed(5, 1), controller_seed(5, 2));
    }

    #[test]
    fn with_fixed_layouts_the_ci_is_over_layouts_not_their_replays() {
        let sim = SimConfig { max_steps: 40, layouts: 3, ..SimConfig::default() };
        let qlb =
            |episodes| evaluate(2, Evaluee::Scripted(ControllerKind::Qlb), "q", episodes, 5, &sim);
        // QLB is deterministic and an episode replays its layout exactly: nine episodes are
        // three layouts three times, and summarise as the three layouts once each.
        let (once, thrice) = (qlb(3), qlb(9));
        assert_eq!((once.ci_units, thrice.ci_units, thrice.episodes), (3, 3, 9));
        assert!((once.avg_rt - thrice.avg_rt).abs() < 1e-12);
        assert!((once.avg_rt_ci95 - thrice.avg_rt_ci95).abs() < 1e-12, "{once:?} {thrice:?}");
        assert!(thrice.avg_rt_ci95 > 0.0, "the layouts differ");
        // Counted as nine independent episodes the interval would be narrower.
        let eps = run_episodes(
            2,
            scripted(ControllerKind::Qlb, &sim, 0).as_mut(),
            true,
            false,
            9,
            5,
            &sim,
        );
        let naive = summarise(2, "q", &eps, 0);
        assert_eq!(naive.ci_units, 9);
        assert!(naive.avg_rt_ci95 < thrice.avg_rt_ci95);
    }
}
