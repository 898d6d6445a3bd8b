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

use anyhow::{bail, Context, Result};
use bodyguard_actor::control::{scripted, ControllerKind};
use bodyguard_actor::eval;
use bodyguard_actor::policy::PolicyController;
use bodyguard_actor::scenario::REGISTRY;
use bodyguard_run::files::{read_json, write_atomic};
use bodyguard_run::progress::{Progress, Unit};
use bodyguard_run::train::{Fit, Run};
use bodyguard_shared::{Algo, Budget, ConfigLayer, Scenarios, TeacherAlgo, TrainConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The final, held-out evaluation of seed `S` plays episodes `0..episodes` of episode seed
/// `HELDOUT_SEED_BASE + S`. Nothing has been chosen on these episodes: every seed used before
/// they were fixed (2026-12-25) lies below 10,000,000 (training seeds; `train`'s own table at
/// the run's seed plus one; the teacher's pick, 7,000,000 + S; sweeps, 3,000,000; this
/// command's earlier episodes, 1,000,000 + S; `train`'s time-to-QLB evaluations, 8,000,000 +
/// S; the screening tables, 9000-9103), and nothing that selects (a teacher's pick, a sweep, a screen) may use seeds from 5,000,000,000 up.
pub const HELDOUT_SEED_BASE: u64 = 5_000_000_000;

/// The episode seed base of experiments planned before the held-out protocol (their
/// `experiment.json` has no `eval_seed_base`): 1,000,000 + S.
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
    /// Seeds below this also train the rows that cost a whole budget beside the paper's
    /// (MAUPG without a teacher, MAUPG as SPEC states it, universal MAPPO).
    #[serde(default)]
    pub extra_seeds: u64,
    /// Seed `S` is evaluated on episode seed `eval_seed_base + S` ([`HELDOUT_SEED_BASE`]).
    #[serde(default = "old_eval_seed_base")]
    pub eval_seed_base: u64,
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
    /// The fair default: as many env steps of its scenario as the same seed's MAUPG
    /// run received of it (MAUPG's `summary.json`, `learner.env_steps_by_scenario`), so both
    /// methods see the same data of every scenario; MAUPG and MAPPO get `budget_per_run`.
    Matched,
    /// Every run gets `budget_per_run` (a MADDPG run then sees four times MAUPG's data of
    /// its scenario under an env-step budget).
    Equal,
}

fn old_eval_seed_base() -> u64 {
    EVAL_SEED_BASE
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
    /// The run's teacher stage ([`bodyguard_run::train::teacher`]), if it had one: its training wall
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
    /// Each episode's average residual threat (for the bootstrap over episodes; cells from
    /// before it was kept have none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub episode_rt: Vec<f32>,
}

/// What a training run of the plan is: a row of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Row {
    /// MAUPG with the experiment's configuration (the defaults: a universal MAPPO teacher,
    /// then the MAUPG student cloning it where it beats QLB).
    Maupg,
    /// MADDPG on one scenario alone, by the same recipe: where the MAUPG run has a teacher
    /// stage, this run trains its own MAPPO teacher on its scenario alone.
    Specialist(usize),
    /// The same seed's MAUPG student again with its critic's term switched off
    /// (`learn.q_coef = 0`): pure cloning of the same teacher, on the same budget. What the
    /// MADDPG updates add is MAUPG's distance to this row.
    Cloning,
    /// MAUPG without a teacher stage (`--teacher none`: it clones QLB).
    NoTeacher,
    /// MAUPG as SPEC states it (configs/reference.toml: no cloning, no teacher, the SPEC
    /// reward and hyper-parameters).
    Reference,
    /// Universal MAPPO on the same budget (beside the paper's methods).
    Mappo,
}

impl Row {
    /// The evaluation label of the row's policy (and the report's name of the row).
    pub fn controller(self) -> String {
        match self {
            Row::Maupg => "maupg".into(),
            Row::Specialist(s) => format!("maddpg-{}", REGISTRY[s].name),
            Row::Cloning => "maupg-cloning".into(),
            Row::NoTeacher => "maupg-noteacher".into(),
            Row::Reference => "maupg-reference".into(),
            Row::Mappo => "mappo".into(),
        }
    }

    /// The algorithm it trains.
    pub fn algo(self) -> Algo {
        match self {
            Row::Specialist(_) => Algo::Maddpg,
            Row::Mappo => Algo::Mappo,
            _ => Algo::Maupg,
        }
    }

    /// Rows trained on the first `extra_seeds` seeds only (each costs a whole budget).
    pub fn extra(self) -> bool {
        matches!(self, Row::NoTeacher | Row::Reference | Row::Mappo)
    }
}

/// One training run of the plan.
#[derive(Debug, Clone, Copy)]
pub struct RunSpec {
    /// Which row.
    pub row: Row,
    /// Seed.
    pub seed: u64,
}

impl RunSpec {
    /// Directory name under `runs/`.
    pub fn name(&self) -> String {
        match self.row {
            Row::Maupg | Row::Mappo => format!("{}-all-seed{}", self.row.algo(), self.seed),
            _ => format!("{}-seed{}", self.row.controller(), self.seed),
        }
    }

    /// The evaluation label of its policy.
    pub fn controller(&self) -> String {
        self.row.controller()
    }

    /// Trained on every scenario.
    pub fn universal(&self) -> bool {
        !matches!(self.row, Row::Specialist(_))
    }
}

/// SPEC's MAUPG (configs/reference.toml), the `maupg-reference` row's configuration.
pub const REFERENCE_TOML: &str = include_str!("../../../configs/reference.toml");

/// The reference configuration ([`REFERENCE_TOML`]).
pub fn reference_config() -> Result<TrainConfig> {
    Ok(TrainConfig::from_toml_str(REFERENCE_TOML, "configs/reference.toml")?)
}

/// Every training run, seed-major: MAUPG first (its teacher and its env steps per scenario
/// set the specialists' budgets, and the cloning row is its student again), the four
/// scenario-specific MADDPG runs, the cloning row, then, on seeds below `extra_seeds`, MAUPG
/// without a teacher, MAUPG as SPEC states it and universal MAPPO.
pub fn runs(seeds: u64, extra_seeds: u64) -> Vec<RunSpec> {
    let mut v = Vec::new();
    for seed in 0..seeds {
        v.push(RunSpec { row: Row::Maupg, seed });
        for s in 0..REGISTRY.len() {
            v.push(RunSpec { row: Row::Specialist(s), seed });
        }
        v.push(RunSpec { row: Row::Cloning, seed });
        if seed < extra_seeds {
            for row in [Row::NoTeacher, Row::Reference, Row::Mappo] {
                v.push(RunSpec { row, seed });
            }
        }
    }
    v
}

/// The env steps of scenario `scenario` that the finished run `dir` (a run directory, or a
/// teacher stage's) received: a matched budget of that scenario's specialist.
pub fn matched_env_steps(dir: &Path, scenario: usize) -> Result<u64> {
    let path = dir.join("summary.json");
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

/// The training configuration of run `spec`, from the experiment's `base` (with `algo`,
/// `scenarios` and `seed` still to set) and the same seed's finished MAUPG run `maupg` (for
/// the rows that depend on it).
pub fn run_config(
    base: &TrainConfig,
    layer: &ConfigLayer,
    spec: &RunSpec,
    budget_per_run: &str,
    rule: BudgetRule,
    maupg: &Path,
) -> Result<TrainConfig> {
    let budget = Budget::parse(budget_per_run)?;
    let mut cfg = match spec.row {
        Row::Reference => {
            let mut c = reference_config()?;
            c.actors = base.actors;
            c
        }
        // The MAUPG student exactly as it trained (its budget, its cloning teachers), with
        // the critic's term off.
        Row::Cloning => {
            let path = maupg.join("config.toml");
            let mut c = TrainConfig::load(&path).with_context(|| {
                format!("the cloning row repeats the MAUPG student of {}", maupg.display())
            })?;
            // An exported MAUPG run names its teacher relative to the experiment.
            if let Some(root) = maupg.parent().and_then(Path::parent) {
                if let Some(b) = c.learn.bc_policy.as_mut().filter(|b| b.checkpoint.is_relative()) {
                    b.checkpoint = root.join(&b.checkpoint);
                }
            }
            c.learn.q_coef = 0.0;
            if let Some(t) = c.teacher_mut() {
                t.algo = TeacherAlgo::None;
                t.budget = None;
            }
            if c.learn.bc_coef <= 0.0 {
                bail!(
                    "the MAUPG run in {} clones nothing (learn.bc_coef = 0): a cloning-only \
                     student has nothing to learn from",
                    maupg.display()
                );
            }
            return Ok(c);
        }
        // The base as a run of the row's algorithm: where its layer said nothing, that
        // algorithm's defaults.
        _ => layer.switch(base, spec.row.algo()),
    };
    cfg.seed = spec.seed;
    cfg.budget = budget;
    match spec.row {
        Row::Specialist(s) => {
            cfg.scenarios = Scenarios::one(s);
            specialist_budgets(&mut cfg, maupg, s, rule)?;
        }
        _ => cfg.scenarios = Scenarios::all(),
    }
    // Without a teacher stage, whatever the experiment's config asks (MAPPO has none: a
    // `[teacher]` there is the off-policy rows').
    if let (Row::NoTeacher, Some(t)) = (spec.row, cfg.teacher_mut()) {
        t.algo = TeacherAlgo::None;
    }
    Ok(cfg)
}

/// A specialist learns its scenario alone by the MAUPG run's recipe. Under the `equal` rule it
/// has the whole budget and the same teacher rule (its teacher, if any, trains on its scenario
/// alone: [`TrainConfig::teacher_config`] takes the run's scenarios). Under `matched`, each
/// stage gets as many env steps of the scenario as the MAUPG run's same stage received of
/// it: its MAPPO teacher those of the MAUPG teacher, its student those of the MAUPG student;
/// where the MAUPG run had no teacher stage, neither does the specialist.
pub fn specialist_budgets(
    cfg: &mut TrainConfig,
    maupg: &Path,
    scenario: usize,
    rule: BudgetRule,
) -> Result<()> {
    if rule == BudgetRule::Equal {
        return Ok(());
    }
    cfg.budget = Budget::EnvSteps(matched_env_steps(maupg, scenario)?);
    let teacher_steps = match bodyguard_run::train::teacher::finished_teacher(maupg) {
        Some((dir, _)) => Some(matched_env_steps(&dir, scenario)?),
        None => None,
    };
    let t = cfg.teacher_mut().context("a scenario-specific MADDPG run has a [teacher]")?;
    match teacher_steps {
        Some(n) => {
            t.algo = TeacherAlgo::Mappo;
            t.budget = Some(Budget::EnvSteps(n));
        }
        None => t.algo = TeacherAlgo::None,
    }
    Ok(())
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
    /// The layer `cfg` was resolved from (`--config`): each row's algorithm, and its teacher's,
    /// take their defaults where it says nothing.
    pub layer: ConfigLayer,
    /// Config file path, for the report.
    pub config_file: Option<PathBuf>,
    /// Episodes per cell.
    pub episodes: u64,
    /// Seeds that also train the extra rows ([`Plan::extra_seeds`]).
    pub extra_seeds: u64,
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
    if old.eval_seed_base != plan.eval_seed_base {
        diffs.push(format!(
            "episode seeds {} + seed, from before the held-out protocol (now {})",
            old.eval_seed_base, plan.eval_seed_base
        ));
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
    if old.seeds != plan.seeds || old.extra_seeds != plan.extra_seeds {
        // More seeds extend the experiment; fewer only report on the first ones.
        write_atomic(&path, serde_json::to_string_pretty(plan)?.as_bytes())?;
    }
    Ok(())
}

/// Run (or continue) the experiment: train what is not trained, evaluate what is not
/// evaluated (the report is [`crate::report::write`]'s).
pub fn paper(a: PaperArgs) -> Result<()> {
    if a.seeds == 0 || a.episodes == 0 {
        bail!("--seeds and --episodes must be at least 1");
    }
    if a.extra_seeds > a.seeds {
        bail!("--extra-seeds {} is more than --seeds {}", a.extra_seeds, a.seeds);
    }
    Budget::parse(&a.budget_per_run)?;
    a.cfg.validate()?;
    let plan = Plan {
        seeds: a.seeds,
        budget_per_run: a.budget_per_run.clone(),
        budget_rule: a.budget_rule,
        episodes: a.episodes,
        extra_seeds: a.extra_seeds,
        eval_seed_base: HELDOUT_SEED_BASE,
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

    // What an earlier sitting finished and did not evaluate.
    evaluate(&a.out, &plan)?;
    let all = runs(a.seeds, a.extra_seeds);
    let progress = Progress::new(all.len() as u64, Unit::Items, false);
    for (n, spec) in all.iter().enumerate() {
        let dir = a.out.join("runs").join(spec.name());
        if dir.join("done.json").exists() {
            continue;
        }
        let maupg = RunSpec { row: Row::Maupg, seed: spec.seed };
        let maupg_dir = a.out.join("runs").join(maupg.name());
        let cfg = run_config(&a.cfg, &a.layer, spec, &a.budget_per_run, a.budget_rule, &maupg_dir)
            .with_context(|| format!("planning {}", spec.name()))?;
        // A run's own checkpoint, or its teacher stage's ([`bodyguard_run::train::teacher`]).
        let resume = bodyguard_run::train::resumable(&dir);
        if dir.exists() && !resume {
            // An attempt cut short before its first checkpoint: keep it aside, start again.
            let aside = bodyguard_run::train::set_aside(&dir)?;
            eprintln!("kept the unfinished attempt as {}", aside.display());
        }
        progress.update(
            n as u64,
            &format!(
                "[{}/{}] {} seed {}: {} on {} (budget {})",
                n + 1,
                all.len(),
                spec.controller(),
                spec.seed,
                if resume { "continuing from its checkpoint" } else { "training" },
                cfg.scenarios,
                cfg.budget
            ),
        );
        let fit: Fit = bodyguard_run::train::fit(
            &Run { cfg, layer: a.layer.clone(), dir: dir.clone(), resume, hosts: None },
            false,
            true,
        )?;
        if fit.interrupted {
            bail!(
                "interrupted during {}; its checkpoint is kept: rerun the same command to continue",
                spec.name()
            );
        }
        let summary: serde_json::Value = read_json(&dir.join("summary.json"))?;
        let teacher = bodyguard_run::train::teacher::finished_teacher(&dir)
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
        // Its cells now, so that what is finished is whole (an experiment committed run by
        // run carries its evaluations).
        evaluate(&a.out, &plan)?;
    }

    progress.finish();
    drop(progress);
    evaluate(&a.out, &plan)
}

/// Every evaluation cell not yet on disk: seed `S`'s finished policies (`done.json`) and the
/// scripted controllers (the latter in the experiment's `[sim]`) on episodes `0..episodes` of
/// episode seed `plan.eval_seed_base + S`.
fn evaluate(out: &Path, plan: &Plan) -> Result<()> {
    let n_sc = REGISTRY.len();
    let sim = TrainConfig::from_toml_str(&plan.config, "experiment.json")
        .map(|c| c.sim)
        .with_context(|| format!("{}: the plan's configuration", out.display()))?;
    for seed in 0..plan.seeds {
        let dir = out.join("eval").join(format!("seed{seed}"));
        std::fs::create_dir_all(&dir)?;
        let eval_seed = plan.eval_seed_base + seed;
        let mut todo: Vec<(String, Option<PathBuf>)> = runs(plan.seeds, plan.extra_seeds)
            .into_iter()
            .filter(|r| r.seed == seed)
            .map(|r| (r.controller(), out.join("runs").join(r.name())))
            .filter(|(_, d)| d.join("done.json").exists())
            .map(|(c, d)| (c, Some(d)))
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
                    None => sim.clone(),
                };
                let (eps, row) = match policy.as_mut() {
                    Some(p) => {
                        p.reseed(eval::controller_seed(eval_seed, s));
                        let onehot = p.onehot();
                        let eps =
                            eval::run_episodes(s, p, true, onehot, plan.episodes, eval_seed, &sim);
                        let row = eval::summarise(s, &label, &eps, sim.layouts);
                        (eps, row)
                    }
                    None => {
                        let kind: ControllerKind = label.parse()?;
                        let mut c = scripted(kind, &sim, eval::controller_seed(eval_seed, s));
                        let g = kind.has_guards();
                        let eps = eval::run_episodes(
                            s,
                            c.as_mut(),
                            g,
                            false,
                            plan.episodes,
                            eval_seed,
                            &sim,
                        );
                        let row = eval::summarise(s, &label, &eps, sim.layouts);
                        (eps, row)
                    }
                };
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
                    episode_rt: eps.iter().map(|e| e.avg_rt).collect(),
                };
                let path = dir.join(format!("{label}__{}.json", row.scenario));
                write_atomic(&path, serde_json::to_string(&cell)?.as_bytes())?;
            }
        }
    }
    Ok(())
}

/// Rows of a run's `metrics.csv` an export keeps at most (evenly spaced, the last always):
/// enough for the report's learning curves.
pub const EXPORT_METRICS_ROWS: usize = 400;

/// What `export` wrote.
#[derive(Debug, Default)]
pub struct Exported {
    /// Runs (and teacher stages) whose team was written.
    pub teams: usize,
    /// Files written.
    pub files: usize,
    /// Bytes written.
    pub bytes: u64,
}

/// Copy what the report and the teams need out of the experiment in `dir` into `to` (a new
/// directory), small enough to commit: the plan, the commands, every evaluation cell, the
/// report and its figures, and per training run (and its teacher stage) `done.json`,
/// `summary.json`, `config.toml` (paths inside the experiment made relative to it),
/// `pick.json`, `metrics.csv` thinned to [`EXPORT_METRICS_ROWS`] rows and the latest
/// checkpoint's actor alone ([`bodyguard_shared::checkpoint::write_actor_only`]). `bodyguard
/// experiment report TO` then makes the same report, and `bodyguard eval --checkpoint
/// TO/runs/RUN` plays the team. Only finished runs (`done.json`) are copied, and they need no
/// resuming: `experiment paper --out TO` continues the experiment from the copy, training
/// what is not finished (so an experiment longer than one sitting can be committed run by run
/// and carried on from a fresh clone).
pub fn export(dir: &Path, to: &Path) -> Result<Exported> {
    let plan: Plan = read_json(&dir.join("experiment.json"))
        .with_context(|| format!("{} is not an experiment directory", dir.display()))?;
    if to.exists() {
        bail!("{} exists: export into a new directory", to.display());
    }
    let src = dir.canonicalize().with_context(|| format!("{}", dir.display()))?;
    let mut done = Exported::default();
    let put = |done: &mut Exported, path: &Path, bytes: &[u8]| -> Result<()> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        write_atomic(path, bytes)?;
        done.files += 1;
        done.bytes += bytes.len() as u64;
        Ok(())
    };
    let copy = |name: &str| -> Option<Vec<u8>> { std::fs::read(dir.join(name)).ok() };
    for name in ["experiment.json", "commands.json", "report.md"] {
        if let Some(b) = copy(name) {
            put(&mut done, &to.join(name), &b)?;
        }
    }
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let p = entry?.path();
        if p.extension().is_some_and(|e| e == "png") {
            put(&mut done, &to.join(p.file_name().expect("a file")), &std::fs::read(&p)?)?;
        }
    }
    for seed in 0..plan.seeds {
        let rel = Path::new("eval").join(format!("seed{seed}"));
        let Ok(rd) = std::fs::read_dir(dir.join(&rel)) else { continue };
        for entry in rd {
            let p = entry?.path();
            if p.extension().is_some_and(|e| e == "json") {
                put(
                    &mut done,
                    &to.join(&rel).join(p.file_name().expect("a file")),
                    &std::fs::read(&p)?,
                )?;
            }
        }
    }
    for spec in runs(plan.seeds, plan.extra_seeds) {
        let run = Path::new("runs").join(spec.name());
        // An unfinished run is no result, and an actor alone cannot be resumed: `experiment
        // paper` on the copy trains it afresh.
        if !dir.join(&run).join("done.json").exists() {
            continue;
        }
        let stages = [run.clone(), run.join(bodyguard_run::train::teacher::TEACHER_DIR)];
        for stage in stages.iter().filter(|s| dir.join(s).join("config.toml").exists()) {
            for name in ["done.json", "summary.json", "pick.json"] {
                if let Ok(b) = std::fs::read(dir.join(stage).join(name)) {
                    put(&mut done, &to.join(stage).join(name), &b)?;
                }
            }
            let cfg = TrainConfig::load(&dir.join(stage).join("config.toml"))?;
            put(
                &mut done,
                &to.join(stage).join("config.toml"),
                relative_paths(cfg, &src).to_toml().as_bytes(),
            )?;
            if let Ok(text) = std::fs::read_to_string(dir.join(stage).join("metrics.csv")) {
                put(
                    &mut done,
                    &to.join(stage).join("metrics.csv"),
                    thin_csv(&text, EXPORT_METRICS_ROWS).as_bytes(),
                )?;
            }
            if dir.join(stage).join("checkpoints/latest.json").exists() {
                let bytes = bodyguard_shared::checkpoint::write_actor_only(
                    &dir.join(stage),
                    &to.join(stage),
                )
                .with_context(|| format!("exporting the team of {}", stage.display()))?;
                done.teams += 1;
                done.files += 2;
                done.bytes += bytes;
            }
        }
    }
    Ok(done)
}

/// `cfg` with the paths that point into the experiment `root` (a cloning teacher, a warm
/// start) made relative to it, so an exported config names no machine's directories.
fn relative_paths(mut cfg: TrainConfig, root: &Path) -> TrainConfig {
    let rel = |p: &Path| p.strip_prefix(root).map(Path::to_path_buf).unwrap_or_else(|_| p.into());
    if let Some(b) = cfg.learn.bc_policy.as_mut() {
        b.checkpoint = rel(&b.checkpoint);
    }
    if let Some(p) = cfg.learn.init_from.as_mut() {
        *p = rel(p);
    }
    cfg
}

/// The header and at most `rows` of the data rows of a CSV text, evenly spaced, the last kept.
fn thin_csv(text: &str, rows: usize) -> String {
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    let data: Vec<&str> = lines.collect();
    let step = data.len().div_ceil(rows.max(1)).max(1);
    let mut out = String::from(header);
    out.push('\n');
    for (i, l) in data.iter().enumerate() {
        if i % step == 0 || i + 1 == data.len() {
            out.push_str(l);
            out.push('\n');
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use bodyguard_run::train::teacher::{Pick, TEACHER_DIR};
    use bodyguard_shared::Placement;

    fn summary(dir: &Path, per: [u64; 4]) {
        std::fs::create_dir_all(dir).unwrap();
        let by: serde_json::Map<String, serde_json::Value> =
            REGISTRY.iter().zip(per).map(|(e, n)| (e.name.to_string(), n.into())).collect();
        let v = serde_json::json!({ "learner": { "env_steps_by_scenario": by } });
        std::fs::write(dir.join("summary.json"), v.to_string()).unwrap();
    }

    /// A finished MAUPG run with a teacher stage that cloned the teacher on Street only.
    fn maupg_with_teacher(d: &Path) -> PathBuf {
        let maupg = d.join("maupg-all-seed0");
        summary(&maupg, [100, 200, 300, 400]);
        summary(&maupg.join(TEACHER_DIR), [1000, 2000, 3000, 4000]);
        let teacher = maupg.join(TEACHER_DIR).canonicalize().unwrap();
        let plan = bodyguard_shared::TeacherPlan {
            teacher: Budget::Seconds(2700.0),
            student: Budget::Seconds(900.0),
        };
        let student = TrainConfig { algo: Algo::Maupg, ..TrainConfig::default() }.with_teacher(
            teacher,
            &["street".to_string()],
            plan,
        );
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
        maupg
    }

    #[test]
    fn specialists_learn_their_scenario_alone_and_no_universal_policy_enters_them() {
        let d = tempfile::tempdir().unwrap();
        let d = d.path();
        let maupg = maupg_with_teacher(d);
        let base = TrainConfig::default();
        for (s, entry) in REGISTRY.iter().enumerate() {
            let spec = RunSpec { row: Row::Specialist(s), seed: 0 };
            let c = run_config(
                &base,
                &ConfigLayer::default(),
                &spec,
                "60m",
                BudgetRule::Matched,
                &maupg,
            )
            .unwrap();
            let name = entry.name;
            assert_eq!((c.algo, c.scenarios.to_string().as_str()), (Algo::Maddpg, name));
            // Nothing of a universal policy: no cloned actor, no warm start.
            assert!(c.learn.bc_policy.is_none() && c.learn.init_from.is_none(), "{name}");
            assert!(c.learn.bc_teacher.is_empty());
            // Its own MAPPO teacher on its scenario alone, each stage matched to MAUPG's.
            let plan = c.teacher_plan(Placement::Distributed).unwrap().expect("a teacher stage");
            let steps = (s as u64 + 1) * 100;
            assert_eq!(plan.teacher, Budget::EnvSteps(steps * 10), "{name}");
            assert_eq!(plan.student, Budget::EnvSteps(steps), "{name}");
            let t = c.teacher_config(&ConfigLayer::default(), plan.teacher);
            assert_eq!((t.algo, t.scenarios.to_string().as_str()), (Algo::Mappo, name));
            assert!(t.learn.bc_policy.is_none() && t.learn.init_from.is_none());
            // Under the equal rule: the whole budget, the same teacher rule, its scenario.
            let e =
                run_config(&base, &ConfigLayer::default(), &spec, "60m", BudgetRule::Equal, &maupg)
                    .unwrap();
            let plan = e.teacher_plan(Placement::Distributed).unwrap().expect("a teacher stage");
            assert_eq!(plan.teacher, Budget::Seconds(2700.0));
            assert_eq!(
                e.teacher_config(&ConfigLayer::default(), plan.teacher).scenarios.to_string(),
                name
            );
            assert!(e.learn.bc_policy.is_none());
        }
        // A MAUPG run without a teacher stage: specialists without one, matched in total.
        let bare = d.join("bare");
        summary(&bare, [10, 20, 30, 40]);
        let spec = RunSpec { row: Row::Specialist(3), seed: 0 };
        let c = run_config(&base, &ConfigLayer::default(), &spec, "1M", BudgetRule::Matched, &bare)
            .unwrap();
        assert_eq!(c.teacher_plan(Placement::Distributed).unwrap(), None);
        assert_eq!(c.budget, Budget::EnvSteps(40));
    }

    #[test]
    fn the_cloning_row_is_the_maupg_student_without_the_critic_s_term() {
        let d = tempfile::tempdir().unwrap();
        let d = d.path();
        let maupg = maupg_with_teacher(d);
        let student = TrainConfig::load(&maupg.join("config.toml")).unwrap();
        let spec = RunSpec { row: Row::Cloning, seed: 0 };
        let c = run_config(
            &TrainConfig::default(),
            &ConfigLayer::default(),
            &spec,
            "60m",
            BudgetRule::Matched,
            &maupg,
        )
        .unwrap();
        assert_eq!(c.learn.q_coef, 0.0);
        assert_eq!(c.teacher_plan(Placement::Distributed).unwrap(), None, "no second teacher");
        // Everything else is the student's: budget, teacher, weights per scenario.
        let again = TrainConfig {
            learn: bodyguard_shared::LearnConfig { q_coef: 1.0, ..c.learn.clone() },
            family: student.family.clone(),
            ..c.clone()
        };
        assert_eq!(again.to_toml(), student.to_toml());
        assert_eq!(c.budget, Budget::Seconds(900.0));
        assert_eq!(c.learn.bc_policy.as_ref().unwrap().scenarios, ["street"]);
        c.validate().unwrap();
    }

    #[test]
    fn the_plan_s_rows_and_seeds() {
        let all = runs(3, 1);
        let names: Vec<String> = all.iter().map(|r| r.name()).collect();
        assert_eq!(all.len(), 3 * 6 + 3);
        for want in [
            "maupg-all-seed0",
            "maddpg-street-seed2",
            "maupg-cloning-seed1",
            "maupg-noteacher-seed0",
            "maupg-reference-seed0",
            "mappo-all-seed0",
        ] {
            assert!(names.contains(&want.to_string()), "{want}: {names:?}");
        }
        assert!(!names.iter().any(|n| n == "mappo-all-seed1" || n == "maupg-noteacher-seed2"));
        // MAUPG comes before every run that reads it.
        assert_eq!(names.iter().position(|n| n == "maupg-all-seed1"), Some(9));
        let r = run_config(
            &TrainConfig::default(),
            &ConfigLayer::default(),
            &RunSpec { row: Row::Reference, seed: 0 },
            "1M",
            BudgetRule::Matched,
            Path::new("/nonexistent"),
        )
        .unwrap();
        assert_eq!(
            (r.algo, r.learn.bc_coef, r.scenarios.to_string().as_str()),
            (Algo::Maupg, 0.0, "all")
        );
        assert_eq!(r.teacher_plan(Placement::Distributed).unwrap(), None);
        let n = run_config(
            &TrainConfig::default(),
            &ConfigLayer::default(),
            &RunSpec { row: Row::NoTeacher, seed: 0 },
            "60m",
            BudgetRule::Matched,
            Path::new("/nonexistent"),
        )
        .unwrap();
        assert_eq!(n.teacher_plan(Placement::Distributed).unwrap(), None);
        assert_eq!(n.learn.bc_coef, bodyguard_shared::config::DEFAULT_BC_COEF);
        let m = run_config(
            &TrainConfig::default(),
            &ConfigLayer::default(),
            &RunSpec { row: Row::Maupg, seed: 0 },
            "60m",
            BudgetRule::Matched,
            Path::new("/nonexistent"),
        )
        .unwrap();
        assert!(m.teacher_plan(Placement::Distributed).unwrap().is_some(), "the defaults teach");
        // A config that always trains a teacher still plans a MAPPO row (without one).
        let mut always = TrainConfig::default();
        always.teacher_mut().unwrap().algo = TeacherAlgo::Mappo;
        let p = run_config(
            &always,
            &ConfigLayer::default(),
            &RunSpec { row: Row::Mappo, seed: 0 },
            "60m",
            BudgetRule::Matched,
            Path::new("/nonexistent"),
        )
        .unwrap();
        assert_eq!((p.algo, p.teacher_plan(Placement::Distributed).unwrap()), (Algo::Mappo, None));
        assert!(p.teacher().is_none(), "MAPPO has no [teacher]");
    }

    #[test]
    fn an_export_keeps_few_metrics_rows_and_no_machine_s_paths() {
        let csv: String = std::iter::once("t,x\n".to_string())
            .chain((0..1000).map(|i| format!("{i},{}\n", i * 2)))
            .collect();
        let thin = thin_csv(&csv, 400);
        let lines: Vec<&str> = thin.lines().collect();
        assert_eq!(lines[0], "t,x");
        let kept = lines.len() - 1;
        assert!((300..=401).contains(&kept), "{kept}");
        assert_eq!((lines[1], *lines.last().unwrap()), ("0,0", "999,1998"));
        assert_eq!(thin_csv("t,x\n1,2\n", 400), "t,x\n1,2\n");
        let mut cfg = TrainConfig::default();
        cfg.learn.bc_policy = Some(bodyguard_shared::BcPolicy {
            checkpoint: "/data/exp/runs/maupg-all-seed0/teacher".into(),
            scenarios: vec!["street".into()],
        });
        cfg.learn.init_from = Some("/elsewhere/run".into());
        let c = relative_paths(cfg, Path::new("/data/exp"));
        let p = c.learn.bc_policy.unwrap().checkpoint;
        assert_eq!(p, Path::new("runs/maupg-all-seed0/teacher"));
        assert_eq!(c.learn.init_from.unwrap(), Path::new("/elsewhere/run"), "outside: as it was");
    }

    #[test]
    fn held_out_episodes_lie_apart_from_every_seed_that_chose_anything() {
        use bodyguard_shared::config::TEACHER_PICK_SEED_BASE;
        let ttq = bodyguard_shared::config::TIME_TO_QLB_SEED_BASE;
        for used in
            [EVAL_SEED_BASE, crate::sweep::SWEEP_EVAL_SEED, TEACHER_PICK_SEED_BASE, ttq, 9103]
        {
            assert!(used + 1_000_000 < HELDOUT_SEED_BASE, "{used}");
        }
    }
}
