//! `[teacher]`: the first stage of an off-policy run, and who acts (`behaviour`).

use super::*;

/// Who chooses the actors' actions (`behaviour` in a train config).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Behaviour {
    /// The learned policy, exploring.
    Policy,
    /// Quadrant load balancing (scripted).
    Qlb,
    /// Uniformly random actions (scripted).
    Random,
}

/// Which team the first stage of an off-policy run trains as its cloning teacher (`[teacher]
/// algo`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TeacherAlgo {
    /// A universal MAPPO teacher where the teacher's budget is long enough to beat QLB
    /// (at least [`TEACHER_AUTO_MIN_SECONDS`] of wall time or [`TEACHER_AUTO_MIN_ENV_STEPS`]
    /// env steps), for a MADDPG or MAUPG run that clones (`bc_coef > 0`) with no teacher named
    /// in `[learn.bc_policy]`, on this host alone; none otherwise.
    Auto,
    /// Always a universal MAPPO teacher (an error where one cannot be trained).
    Mappo,
    /// No teacher stage: clone QLB (and `[learn.bc_policy]`, if named).
    None,
}

impl TeacherAlgo {
    /// `auto`, `mappo` or `none` (`train --teacher`).
    pub fn parse(s: &str) -> Result<Self, crate::UnknownName> {
        match s {
            "auto" => Ok(TeacherAlgo::Auto),
            "mappo" => Ok(TeacherAlgo::Mappo),
            "none" => Ok(TeacherAlgo::None),
            _ => Err(crate::UnknownName::new("teacher", s, &["auto", "mappo", "none"])),
        }
    }
}

/// `[teacher]`: the first stage of a MADDPG or MAUPG run. A universal MAPPO team (its own
/// defaults, this run's scenarios, seed, actors and `[sim]`) trains into `RUN/teacher/`; it is
/// then evaluated beside QLB on `pick_episodes` episodes per scenario (episode seeds
/// [`TEACHER_PICK_SEED_BASE`] + seed, never an evaluation's), and the run (the student) clones
/// its frozen actor (`[learn.bc_policy]`, weight `bc_coef`) on the scenarios where it protects
/// better than QLB, QLB elsewhere. 2026-12-24: MAUPG cloning a 40M-env-step MAPPO team
/// on all four scenarios at `bc_coef = 20` is below QLB with CIs apart on all four.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeacherConfig {
    /// `auto` (the default), `mappo` or `none`.
    pub algo: TeacherAlgo,
    /// The teacher's share of the run's budget (0 < share < 1; wall time or env steps, as the
    /// budget is); the student gets the rest. Unused where `budget` is set.
    pub share: f64,
    /// The teacher's own budget; the student then gets the run's whole `budget`. Unset: `share`.
    pub budget: Option<Budget>,
    /// The student's cloning weight on the scenarios that clone the teacher (`learn.bc_coef`
    /// stays the weight of those that clone QLB).
    pub bc_coef: f64,
    /// Clone the teacher only on the scenarios where its mean RT is below QLB's on the pick
    /// episodes; `false`: on every scenario of the run.
    pub pick: bool,
    /// Episodes per scenario and controller of that comparison (with `pick = false` it is only
    /// reported; 0 skips it). 2026-12-25: 50 episodes picked wrongly on Pie-in-the-Face twice
    /// (a 45-minute run's teacher, 0.0148 against QLB's 0.0125 on 50, was 0.0121 against
    /// 0.0152 on 1000 episodes of another seed), so 1000 (about a minute for four scenarios).
    pub pick_episodes: u64,
}

impl Default for TeacherConfig {
    fn default() -> Self {
        Self {
            algo: TeacherAlgo::Auto,
            share: 0.75,
            budget: None,
            bc_coef: 20.0,
            pick: true,
            pick_episodes: 1000,
        }
    }
}

/// `[teacher] algo = "auto"` trains a teacher from this much wall time of the teacher's budget
/// on (its share of a 30-minute run; universal MAPPO stays above QLB on Pie-in-the-Face for its
/// first ~25M env steps, docs/results/mappo-60min, and a short teacher only takes the
/// student's time).
pub const TEACHER_AUTO_MIN_SECONDS: f64 = 1350.0;

/// Likewise for an env-step budget (its share of a 20M-env-step run).
pub const TEACHER_AUTO_MIN_ENV_STEPS: u64 = 15_000_000;

/// Episode seeds of the teacher-versus-QLB comparison: this plus the run's seed (evaluations
/// use the run's seed + 1, `experiment paper` 1,000,000 + seed, the held-out tables 9101-9103).
pub const TEACHER_PICK_SEED_BASE: u64 = 7_000_000;

/// Episode seeds of the time-to-QLB evaluations during training
/// ([`TrainConfig::time_to_qlb_every_s`]): this plus the run's seed. They choose nothing.
pub const TIME_TO_QLB_SEED_BASE: u64 = 8_000_000;

/// Where a run trains, as far as its teacher stage cares ([`TrainConfig::teacher_plan`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// A learner and actor processes on this host.
    Distributed,
    /// `train --serial`: everything in one process.
    Serial,
    /// `train --hosts`: actors on other hosts too.
    MultiHost,
}

/// The two budgets of a run with a teacher stage ([`TrainConfig::teacher_plan`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeacherPlan {
    /// The MAPPO teacher's.
    pub teacher: Budget,
    /// The student's (the run's own training).
    pub student: Budget,
}

impl TeacherConfig {
    /// Reject values no run can use.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let invalid = |key, message| Err(ConfigError::Invalid { key, message });
        if !(self.share > 0.0 && self.share < 1.0) {
            return invalid("teacher.share", format!("must be in (0, 1), got {}", self.share));
        }
        if !(self.bc_coef.is_finite() && self.bc_coef > 0.0) {
            return invalid("teacher.bc_coef", format!("must be > 0, got {}", self.bc_coef));
        }
        if self.pick && self.pick_episodes == 0 {
            return invalid(
                "teacher.pick_episodes",
                "must be at least 1 with pick = true (0: no comparison, with pick = false)".into(),
            );
        }
        Ok(())
    }
}
