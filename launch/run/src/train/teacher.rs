//! The teacher stage of a MADDPG or MAUPG run (`[teacher]`, [`TrainConfig::teacher_plan`]):
//! a universal MAPPO team trains into `RUN/teacher/` (an ordinary run directory), is compared
//! with QLB on each scenario (`RUN/teacher/pick.json`), and the run itself, the student,
//! then clones its frozen actor (`[learn.bc_policy]`) where it protects better than QLB.
//!
//! Every step leaves a file, so `train --resume RUN` continues wherever the run stopped: a
//! teacher with a checkpoint but no `pick.json` continues training (its own config.toml); a
//! `pick.json` means the teacher is done and the student starts (or, with its own
//! checkpoint, continues).

use super::{fit_one, Run};
use anyhow::{Context, Result};
use bodyguard_actor::control::ControllerKind;
use bodyguard_actor::eval::{evaluate, Evaluee};
use bodyguard_actor::policy::PolicyController;
use bodyguard_actor::scenario::REGISTRY;
use bodyguard_shared::config::TEACHER_PICK_SEED_BASE;
use bodyguard_shared::{ConfigLayer, TeacherPlan, TrainConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The teacher's run directory inside the student's.
pub const TEACHER_DIR: &str = "teacher";

/// `RUN/teacher/pick.json`: the teacher beside QLB on the same episodes, per scenario, and
/// the scenarios whose rows clone it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Pick {
    /// Episodes per scenario and controller (0: no comparison, `pick = false`).
    pub episodes: u64,
    /// Their episode seed ([`TEACHER_PICK_SEED_BASE`] + the run's seed).
    pub episode_seed: u64,
    /// Whether the scenarios were picked by the comparison (`[teacher] pick`) or all taken.
    pub picked: bool,
    /// Per scenario of the run (none without a comparison).
    pub rows: Vec<PickRow>,
    /// The scenarios that clone the teacher (the others clone QLB).
    pub cloned: Vec<String>,
    /// Why none is cloned although some did better, if so.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// One scenario of [`Pick`].
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PickRow {
    /// Scenario name.
    pub scenario: String,
    /// The teacher's mean RT (its 95% CI half-width).
    pub teacher_rt: f64,
    pub teacher_ci95: f64,
    /// QLB's, on the same episodes.
    pub qlb_rt: f64,
    pub qlb_ci95: f64,
}

/// The scenarios a student clones the teacher on: with `pick`, those where the teacher's
/// mean RT is below QLB's; without, all of `rows`. A student whose actor sees no scenario one-hot
/// (`onehot = false`, MADDPG) cannot tell its scenarios' rows apart, so it clones the teacher
/// on all of them or none (`Some(note)` says why none).
pub fn choose(rows: &[PickRow], pick: bool, onehot: bool) -> (Vec<String>, Option<String>) {
    let better: Vec<String> = rows
        .iter()
        .filter(|r| !pick || r.teacher_rt < r.qlb_rt)
        .map(|r| r.scenario.clone())
        .collect();
    if !onehot && !better.is_empty() && better.len() < rows.len() {
        let note = format!(
            "the teacher is better than QLB on {} of this run's {} scenarios only, and the \
             student (no scenario one-hot) clones on all of them or none",
            better.join(", "),
            rows.len()
        );
        return (Vec::new(), Some(note));
    }
    (better, None)
}

/// Run the teacher stage of `run` (train or continue the teacher, compare it with QLB, or
/// read that comparison back) and return the student's configuration; `None` if the teacher
/// was interrupted (its checkpoint is kept).
pub fn stage(
    run: &Run,
    plan: TeacherPlan,
    serial: bool,
    quiet: bool,
) -> Result<Option<TrainConfig>> {
    let dir = run.dir.join(TEACHER_DIR);
    let pick_path = dir.join("pick.json");
    let pick: Pick = if pick_path.exists() {
        crate::files::read_json(&pick_path)?
    } else {
        let resume = dir.join("checkpoints").join("latest.json").exists();
        // The teacher's own config.toml ([`super::fit`] writes it first); the budget is the
        // plan's.
        let mut cfg = TrainConfig::load(&dir.join("config.toml"))?;
        cfg.budget = plan.teacher;
        if !quiet {
            eprintln!(
                "teacher: universal MAPPO, {} ({}) in {}",
                plan.teacher,
                if resume { "continuing from its checkpoint" } else { "training" },
                dir.display()
            );
        }
        let fit = fit_one(
            &Run { cfg, layer: ConfigLayer::default(), dir: dir.clone(), resume, hosts: None },
            serial,
            quiet,
        )
        .context("the teacher stage ([teacher])")?;
        if fit.interrupted {
            return Ok(None);
        }
        let pick = compare(&dir, &run.cfg)?;
        crate::files::write_atomic(&pick_path, serde_json::to_string_pretty(&pick)?.as_bytes())?;
        pick
    };
    if !quiet {
        for r in &pick.rows {
            eprintln!(
                "teacher on {:<16} RT {:.4} ± {:.4}, QLB {:.4} ± {:.4} ({} episodes): clones {}",
                r.scenario,
                r.teacher_rt,
                r.teacher_ci95,
                r.qlb_rt,
                r.qlb_ci95,
                pick.episodes,
                if pick.cloned.contains(&r.scenario) { "the teacher" } else { "QLB" }
            );
        }
        if let Some(n) = &pick.note {
            eprintln!("teacher: {n}");
        }
    }
    let checkpoint = dir.canonicalize().with_context(|| format!("{}", dir.display()))?;
    Ok(Some(run.cfg.with_teacher(checkpoint, &pick.cloned, plan)))
}

/// The finished teacher in `dir` beside QLB on `student`'s scenarios, on the pick episodes.
fn compare(dir: &Path, student: &TrainConfig) -> Result<Pick> {
    let t = student.teacher().context("an on-policy run has no teacher to compare")?;
    let scenarios = student.scenarios.ids().to_vec();
    let mut policy = PolicyController::load(dir)
        .with_context(|| format!("loading the teacher in {}", dir.display()))?;
    let sim = policy.meta.sim.clone();
    let episodes = t.pick_episodes;
    let seed = TEACHER_PICK_SEED_BASE + student.seed;
    let mut rows = Vec::new();
    for &id in scenarios.iter().filter(|_| episodes > 0) {
        let a = evaluate(id, Evaluee::Policy(&mut policy), "teacher", episodes, seed, &sim);
        let b = evaluate(id, Evaluee::Scripted(ControllerKind::Qlb), "qlb", episodes, seed, &sim);
        rows.push(PickRow {
            scenario: REGISTRY[id].name.to_string(),
            teacher_rt: a.avg_rt,
            teacher_ci95: a.avg_rt_ci95,
            qlb_rt: b.avg_rt,
            qlb_ci95: b.avg_rt_ci95,
        });
    }
    let (cloned, note) = if t.pick {
        choose(&rows, true, student.algo.onehot() || scenarios.len() == 1)
    } else {
        (scenarios.iter().map(|&id| REGISTRY[id].name.to_string()).collect(), None)
    };
    Ok(Pick { episodes, episode_seed: seed, picked: t.pick, rows, cloned, note })
}

/// The teacher directory of a run whose teacher stage has finished (its `pick.json`), if it
/// had one.
pub fn finished_teacher(run_dir: &Path) -> Option<(PathBuf, Pick)> {
    let dir = run_dir.join(TEACHER_DIR);
    let pick = crate::files::read_json(&dir.join("pick.json")).ok()?;
    Some((dir, pick))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(name: &str, teacher: f64, qlb: f64) -> PickRow {
        PickRow {
            scenario: name.into(),
            teacher_rt: teacher,
            teacher_ci95: 0.0,
            qlb_rt: qlb,
            qlb_ci95: 0.0,
        }
    }

    #[test]
    fn the_student_clones_the_teacher_where_it_beats_qlb() {
        let rows = [row("street", 0.002, 0.02), row("pie-in-the-face", 0.03, 0.016)];
        assert_eq!(choose(&rows, true, true), (vec!["street".to_string()], None));
        // Without the comparison: everywhere.
        assert_eq!(choose(&rows, false, true).0, ["street", "pie-in-the-face"]);
        // Without a one-hot: all or none, and the note says why none.
        let (none, note) = choose(&rows, true, false);
        assert!(none.is_empty() && note.unwrap().contains("street"));
        let better = [row("street", 0.002, 0.02), row("pie-in-the-face", 0.01, 0.016)];
        assert_eq!(choose(&better, true, false).0.len(), 2);
        // Level is not better.
        assert!(choose(&[row("street", 0.02, 0.02)], true, true).0.is_empty());
    }
}
