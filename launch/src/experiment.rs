//! `bodyguard experiment paper`: the paper's two experiments (SPEC section 7) over several
//! seeds. Every training run and every evaluation cell is a file under the output directory,
//! written once and atomically, so a rerun of the same command skips what is finished and
//! continues an interrupted training run from its checkpoint.
//!
//! Layout of `DIR`:
//! - `experiment.json`: the plan (seeds, budget, episodes, actors, the training config).
//! - `runs/{maddpg-<scenario>|maupg-all|mappo-all}-seed<S>/`: ordinary `bodyguard train` run directories;
//!   `done.json` marks a finished one.
//! - `eval/seed<S>/<controller>__<scenario>.json`: one evaluation cell (100 episodes by
//!   default, episode seeds `EVAL_SEED_BASE + S`, the same for every controller).
//! - `report.md`, `confusion.png`, `comparison.png`, `learning_curves.png`: made by
//!   [`crate::report::write`] from the files above (`bodyguard report DIR` redoes only that).

use crate::progress::{Progress, Unit};
use crate::train::{Fit, Run};
use anyhow::{bail, Context, Result};
use bodyguard_actor::control::ControllerKind;
use bodyguard_actor::eval::{self, Evaluee};
use bodyguard_actor::policy::PolicyController;
use bodyguard_actor::scenario::REGISTRY;
use bodyguard_shared::{Algo, BcPolicy, Budget, TeacherAlgo, TrainConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Evaluation episodes of seed `S` use episode seeds derived from `EVAL_SEED_BASE + S`, never
/// a training seed.
pub const EVAL_SEED_BASE: u64 = 1_000_000;

/// What an experiment directory was started with; a rerun must agree with it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Plan {
    /// Seeds 0..seeds.
    pub seeds: u64,
    /// Budget of every training run (time or env steps); under the matched rule, of the
    /// MAUPG and MAPPO runs only.
    pub budget_per_run: String,
    /// How the scenario-specific MADDPG runs are budgeted (plans from before the rule was
    /// an option: `equal`).
    #[serde(default = "BudgetRule::equal")]
    pub budget_rule: BudgetRule,
    /// Episodes per evaluation cell.
    pub episodes: u64,
    /// The training configuration (TOML of `TrainConfig`), before algo/scenarios/seed/budget.
    pub config: String,
    /// Path of the config file it came from, if any (for the report).
    pub config_file: Option<String>,
    /// The config file's comment lines: why its values differ from SPEC.
    #[serde(default)]
    pub config_notes: Vec<String>,
}

/// How each scenario-specific MADDPG run of `experiment paper` is budgeted.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum BudgetRule {
    /// The fair default (issue 12): as many env steps of its scenario as the same seed's MAUPG
    /// run received of it (MAUPG's `summary.json`, `learner.env_steps_by_scenario`), so both
    /// methods see the same data of every scenario; MAUPG and MAPPO get `budget_per_run`.
    Matched,
    /// Every run gets `budget_per_run` (a MADDPG run then sees four times MAUPG's data of
    /// its scenario under an env-step budget).
    Equal,
}

impl BudgetRule {
    fn equal() -> Self {
        BudgetRule::Equal
    }

    /// `matched` or `equal`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "matched" => Ok(BudgetRule::Matched),
            "equal" => Ok(BudgetRule::Equal),
            _ => Err(format!("unknown budget rule `{s}`; valid: matched, equal")),
        }
    }

    /// The rule's name, as `--budget-rule` takes it.
    pub fn name(self) -> &'static str {
        match self {
            BudgetRule::Matched => "matched",
            BudgetRule::Equal => "equal",
        }
    }
}

/// One finished training run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunDone {
    /// Training wall time, seconds (summed over interrupted attempts).
    pub wall_s: f64,
    /// Env steps the learner received.
    pub env_steps: u64,
    /// Updates done.
    pub updates: u64,
    /// The run's teacher stage ([`crate::train::teacher`]), if it had one: its training wall
    /// time (also in `wall_s`) and env steps (not in `env_steps`, the student's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teacher: Option<TeacherDone>,
}

/// The teacher stage of a finished run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TeacherDone {
    /// Training wall time, seconds.
    pub wall_s: f64,
    /// Env steps its learner received.
    pub env_steps: u64,
}

/// One evaluation cell: a controller on a scenario for one seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Cell {
    /// `maupg`, `mappo`, `maddpg-<trained scenario>`, `qlb`, `random` or `none`.
    pub controller: String,
    /// Scenario evaluated on.
    pub scenario: String,
    /// Seed of the training run (and of the evaluation episodes).
    pub seed: u64,
    /// Episode seed base.
    pub eval_seed: u64,
    /// Episodes.
    pub episodes: u64,
    /// Mean over episodes (with fixed layouts, over layouts) of the average residual threat.
    pub avg_rt: f64,
    /// Half-width of its 95% CI over the same samples (the evaluation row's `ci_units`).
    pub avg_rt_ci95: f64,
    /// Average threat to the VIP without bodyguards' cover (TT).
    pub avg_tt: f64,
    /// Fraction of episodes reaching the goal.
    pub goal_reached: f64,
    /// Evaluation wall time, seconds.
    pub wall_s: f64,
}

/// One training run of the plan.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// MADDPG, MAUPG or universal MAPPO.
    pub algo: Algo,
    /// Scenario id trained on (MADDPG) or None (MAUPG, MAPPO: all four).
    pub scenario: Option<usize>,
    /// Seed.
    pub seed: u64,
}

impl RunSpec {
    /// Directory name under `runs/`.
    pub fn name(&self) -> String {
        match self.scenario {
            Some(s) => format!("maddpg-{}-seed{}", REGISTRY[s].name, self.seed),
            None => format!("{}-all-seed{}", self.algo, self.seed),
        }
    }

    /// The evaluation label of its policy.
    pub fn controller(&self) -> String {
        match self.scenario {
            Some(s) => format!("maddpg-{}", REGISTRY[s].name),
            None => self.algo.name().into(),
        }
    }
}

/// Every training run, seed-major: MAUPG (first: under the matched budget rule its env steps
/// per scenario set the MADDPG runs' budgets), MADDPG per scenario, then universal MAPPO
/// (beside the paper's methods: the same config and seeds).
pub fn runs(seeds: u64) -> Vec<RunSpec> {
    let mut v = Vec::new();
    for seed in 0..seeds {
        v.push(RunSpec { algo: Algo::Maupg, scenario: None, seed });
        for s in 0..REGISTRY.len() {
            v.push(RunSpec { algo: Algo::Maddpg, scenario: Some(s), seed });
        }
        v.push(RunSpec { algo: Algo::Mappo, scenario: None, seed });
    }
    v
}

/// The env steps of scenario `scenario` that the finished MAUPG run `maupg` (a run
/// directory) received: the matched budget of that scenario's MADDPG run.
pub fn matched_env_steps(maupg: &Path, scenario: usize) -> Result<u64> {
    let path = maupg.join("summary.json");
    let summary: serde_json::Value = read_json(&path)?;
    let name = REGISTRY[scenario].name;
    match summary["learner"]["env_steps_by_scenario"][name].as_u64() {
        Some(n) if n > 0 => Ok(n),
        _ => bail!(
            "{} has no env steps of {name} (learner.env_steps_by_scenario): the matched budget \
             rule needs a finished MAUPG run that trained on every scenario",
            path.display()
        ),
    }
}

/// A scenario-specific MADDPG run of `scenario` takes the same seed's MAUPG teacher (in
/// `maupg`, a finished run directory) rather than training its own: it clones it where the
/// MAUPG run did (that scenario's one-hot), at the same weight, and under the `equal` budget
/// rule gets the MAUPG student's budget (the teacher's share is the teacher's). Without a
/// MAUPG teacher it trains none either.
pub fn specialist_teacher(
    cfg: &mut TrainConfig,
    maupg: &Path,
    scenario: usize,
    rule: BudgetRule,
) -> Result<()> {
    cfg.teacher.algo = TeacherAlgo::None;
    let Some((dir, pick)) = crate::train::teacher::finished_teacher(maupg) else {
        return Ok(());
    };
    if rule == BudgetRule::Equal {
        cfg.budget = TrainConfig::load(&maupg.join("config.toml"))?.budget;
    }
    let name = REGISTRY[scenario].name;
    if pick.cloned.iter().any(|c| c == name) {
        cfg.learn.bc_coef = cfg.teacher.bc_coef;
        let checkpoint = dir.canonicalize().with_context(|| format!("{}", dir.display()))?;
        cfg.learn.bc_policy = Some(BcPolicy { checkpoint, scenarios: vec![name.into()] });
    }
    Ok(())
}

/// Write `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

/// Read a JSON file.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid", path.display()))
}

fn unix_time() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// Arguments of `experiment paper`.
pub struct PaperArgs {
    /// Seeds.
    pub seeds: u64,
    /// Budget per training run.
    pub budget_per_run: String,
    /// How the MADDPG runs are budgeted.
    pub budget_rule: BudgetRule,
    /// Output directory.
    pub out: PathBuf,
    /// Training configuration (file, with flags applied).
    pub cfg: TrainConfig,
    /// Config file path, for the report.
    pub config_file: Option<PathBuf>,
    /// Episodes per cell.
    pub episodes: u64,
    /// The command line, for the report.
    pub command: String,
}

fn check_plan(dir: &Path, plan: &Plan) -> Result<()> {
    let path = dir.join("experiment.json");
    if !path.exists() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        return write_atomic(&path, serde_json::to_string_pretty(plan)?.as_bytes());
    }
    let old: Plan = read_json(&path)?;
    let mut diffs = Vec::new();
    if old.budget_per_run != plan.budget_per_run {
        diffs
            .push(format!("--budget-per-run {} (now {})", old.budget_per_run, plan.budget_per_run));
    }
    if old.budget_rule != plan.budget_rule {
        diffs.push(format!(
            "--budget-rule {} (now {})",
            old.budget_rule.name(),
            plan.budget_rule.name()
        ));
    }
    if old.episodes != plan.episodes {
        diffs.push(format!("--episodes {} (now {})", old.episodes, plan.episodes));
    }
    if old.config != plan.config {
        diffs.push("another training configuration".into());
    }
    if !diffs.is_empty() {
        bail!(
            "{} holds an experiment started with {}; rerun with the same arguments to continue \
             it, or choose another --out",
            dir.display(),
            diffs.join(", ")
        );
    }
    if old.seeds != plan.seeds {
        // More seeds extend the experiment; fewer only report on the first ones.
        write_atomic(&path, serde_json::to_string_pretty(plan)?.as_bytes())?;
    }
    Ok(())
}

/// Run (or continue) the experiment and write its report.
pub fn paper(a: PaperArgs) -> Result<()> {
    if a.seeds == 0 || a.episodes == 0 {
        bail!("--seeds and --episodes must be at least 1");
    }
    Budget::parse(&a.budget_per_run)?;
    a.cfg.validate()?;
    let plan = Plan {
        seeds: a.seeds,
        budget_per_run: a.budget_per_run.clone(),
        budget_rule: a.budget_rule,
        episodes: a.episodes,
        config: a.cfg.to_toml(),
        config_file: a.config_file.as_ref().map(|p| p.display().to_string()),
        config_notes: a
            .config_file
            .as_ref()
            .and_then(|p| std::fs::read_to_string(p).ok())
            .map(|t| {
                t.lines()
                    .filter_map(|l| l.trim().strip_prefix('#').map(|c| c.trim().to_string()))
                    .collect()
            })
            .unwrap_or_default(),
    };
    check_plan(&a.out, &plan)?;
    let mut commands: Vec<String> = read_json(&a.out.join("commands.json")).unwrap_or_default();
    commands.push(a.command.clone());
    write_atomic(
        &a.out.join("commands.json"),
        serde_json::to_string_pretty(&commands)?.as_bytes(),
    )?;

    let all = runs(a.seeds);
    let progress = Progress::new(all.len() as u64, Unit::Items, false);
    for (n, spec) in all.iter().enumerate() {
        let dir = a.out.join("runs").join(spec.name());
        if dir.join("done.json").exists() {
            continue;
        }
        let mut cfg = a.cfg.clone();
        cfg.algo = spec.algo;
        cfg.apply_algo_defaults();
        cfg.scenarios = match spec.scenario {
            Some(s) => REGISTRY[s].name.into(),
            None => "all".into(),
        };
        cfg.seed = spec.seed;
        let maupg = RunSpec { algo: Algo::Maupg, scenario: None, seed: spec.seed };
        let maupg_dir = a.out.join("runs").join(maupg.name());
        cfg.budget = match (a.budget_rule, spec.scenario) {
            (BudgetRule::Matched, Some(s)) => Budget::EnvSteps(matched_env_steps(&maupg_dir, s)?),
            _ => Budget::parse(&a.budget_per_run)?,
        };
        if let Some(s) = spec.scenario {
            specialist_teacher(&mut cfg, &maupg_dir, s, a.budget_rule)?;
        }
        // A run's own checkpoint, or its teacher stage's ([`crate::train::teacher`]).
        let resume = dir.join("checkpoints/latest.json").exists()
            || dir
                .join(crate::train::teacher::TEACHER_DIR)
                .join("checkpoints/latest.json")
                .exists();
        if dir.exists() && !resume {
            // An attempt cut short before its first checkpoint: keep it aside, start again.
            let aside = dir.with_extension(format!("interrupted-{}", unix_time()));
            std::fs::rename(&dir, &aside)
                .with_context(|| format!("moving {} aside", dir.display()))?;
            eprintln!("kept the unfinished attempt as {}", aside.display());
        }
        progress.update(
            n as u64,
            &format!(
                "[{}/{}] {} seed {}: {} on {} (budget {})",
                n + 1,
                all.len(),
                spec.algo,
                spec.seed,
                if resume { "continuing from its checkpoint" } else { "training" },
                cfg.scenarios,
                cfg.budget
            ),
        );
        let fit: Fit =
            crate::train::fit(&Run { cfg, dir: dir.clone(), resume, hosts: None }, false, true)?;
        if fit.interrupted {
            bail!(
                "interrupted during {}; its checkpoint is kept: rerun the same command to continue",
                spec.name()
            );
        }
        let summary: serde_json::Value = read_json(&dir.join("summary.json"))?;
        let teacher = crate::train::teacher::finished_teacher(&dir)
            .and_then(|(t, _)| read_json::<serde_json::Value>(&t.join("summary.json")).ok())
            .map(|t| TeacherDone {
                wall_s: t["training_wall_s"].as_f64().unwrap_or(0.0),
                env_steps: t["learner"]["env_steps_received"].as_u64().unwrap_or(0),
            });
        let done = RunDone {
            wall_s: summary["training_wall_s"].as_f64().unwrap_or(fit.wall_s)
                + teacher.as_ref().map_or(0.0, |t| t.wall_s),
            env_steps: summary["learner"]["env_steps_received"].as_u64().unwrap_or(0),
            updates: summary["learner"]["updates"].as_u64().unwrap_or(0),
            teacher,
        };
        progress.println(&format!(
            "      {} done in {:.0}s: {} env steps, {} updates",
            spec.name(),
            done.wall_s,
            done.env_steps,
            done.updates
        ));
        write_atomic(&dir.join("done.json"), serde_json::to_string_pretty(&done)?.as_bytes())?;
    }

    progress.finish();
    drop(progress);
    evaluate(&a.out, a.seeds, a.episodes)?;
    crate::report::write(&a.out)
}

/// Every evaluation cell not yet on disk.
fn evaluate(out: &Path, seeds: u64, episodes: u64) -> Result<()> {
    let n_sc = REGISTRY.len();
    for seed in 0..seeds {
        let dir = out.join("eval").join(format!("seed{seed}"));
        std::fs::create_dir_all(&dir)?;
        let eval_seed = EVAL_SEED_BASE + seed;
        let mut todo: Vec<(String, Option<PathBuf>)> = runs(seeds)
            .into_iter()
            .filter(|r| r.seed == seed)
            .map(|r| (r.controller(), Some(out.join("runs").join(r.name()))))
            .collect();
        for k in [ControllerKind::Qlb, ControllerKind::Random, ControllerKind::None] {
            todo.push((k.to_string(), None));
        }
        for (label, run_dir) in todo {
            let missing: Vec<usize> = (0..n_sc)
                .filter(|&s| !dir.join(format!("{label}__{}.json", REGISTRY[s].name)).exists())
                .collect();
            if missing.is_empty() {
                continue;
            }
            eprintln!("evaluating {label} seed {seed} on {} scenario(s)", missing.len());
            let mut policy = match &run_dir {
                Some(d) => Some(
                    PolicyController::load(d)
                        .with_context(|| format!("loading the policy of {}", d.display()))?,
                ),
                None => None,
            };
            for s in missing {
                let t = Instant::now();
                let sim = match &policy {
                    Some(p) => p.meta.sim.clone(),
                    None => bodyguard_shared::SimConfig::default(),
                };
                let who = match policy.as_mut() {
                    Some(p) => Evaluee::Policy(p),
                    None => Evaluee::Scripted(label.parse().map_err(anyhow::Error::msg)?),
                };
                let row = eval::evaluate(s, who, &label, episodes, eval_seed, &sim);
                let cell = Cell {
                    controller: label.clone(),
                    scenario: row.scenario.clone(),
                    seed,
                    eval_seed,
                    episodes: row.episodes,
                    avg_rt: row.avg_rt,
                    avg_rt_ci95: row.avg_rt_ci95,
                    avg_tt: row.avg_tt,
                    goal_reached: row.goal_reached,
                    wall_s: t.elapsed().as_secs_f64(),
                };
                let path = dir.join(format!("{label}__{}.json", row.scenario));
                write_atomic(&path, serde_json::to_string_pretty(&cell)?.as_bytes())?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_dir::TestDir;
    use crate::train::teacher::{Pick, TEACHER_DIR};

    #[test]
    fn a_specialist_clones_its_seed_s_maupg_teacher_where_maupg_did() {
        let d = TestDir::new("specialist-teacher");
        let maupg = d.join("maupg-all-seed0");
        let mut cfg = TrainConfig { budget: Budget::EnvSteps(600_000), ..TrainConfig::default() };
        // No MAUPG teacher: none for the specialist either, whatever its budget.
        specialist_teacher(&mut cfg, &maupg, 2, BudgetRule::Matched).unwrap();
        assert_eq!((cfg.teacher.algo, cfg.learn.bc_policy.is_none()), (TeacherAlgo::None, true));
        std::fs::create_dir_all(maupg.join(TEACHER_DIR)).unwrap();
        let student = TrainConfig { budget: Budget::Seconds(900.0), ..TrainConfig::default() };
        std::fs::write(maupg.join("config.toml"), student.to_toml()).unwrap();
        let pick = Pick {
            episodes: 50,
            episode_seed: 7_000_000,
            picked: true,
            rows: Vec::new(),
            cloned: vec!["street".into()],
            note: None,
        };
        let path = maupg.join(TEACHER_DIR).join("pick.json");
        std::fs::write(path, serde_json::to_string(&pick).unwrap()).unwrap();
        // Street (id 2) was cloned: the specialist clones the same teacher, at its weight.
        let mut street = TrainConfig::default();
        specialist_teacher(&mut street, &maupg, 2, BudgetRule::Matched).unwrap();
        let p = street.learn.bc_policy.as_ref().unwrap();
        assert_eq!(p.checkpoint, maupg.join(TEACHER_DIR).canonicalize().unwrap());
        assert_eq!((p.scenarios.clone(), street.learn.bc_coef), (vec!["street".into()], 20.0));
        // Pie-in-the-Face (3) was not: QLB, at the run's weight.
        let mut pf = TrainConfig::default();
        specialist_teacher(&mut pf, &maupg, 3, BudgetRule::Matched).unwrap();
        assert_eq!((pf.learn.bc_policy.is_none(), pf.learn.bc_coef), (true, 10.0));
        // Under the equal rule: the MAUPG student's budget, not the pipeline's.
        let mut eq = TrainConfig { budget: Budget::Seconds(3600.0), ..TrainConfig::default() };
        specialist_teacher(&mut eq, &maupg, 3, BudgetRule::Equal).unwrap();
        assert_eq!(eq.budget, Budget::Seconds(900.0));
    }
}
