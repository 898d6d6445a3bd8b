//! `bodyguard report DIR`: the experiment report (`report.md` and its figures) from the files
//! `bodyguard experiment paper` saved, without training or evaluating anything.

use crate::compare::{
    iqm, mean, median, poi_ci, probability_of_improvement, profile, stratified_ci, Scores,
};
use crate::experiment::{runs, Cell, Plan, RunDone, EVAL_SEED_BASE};
use anyhow::{bail, Context, Result};
use bodyguard_actor::scenario::REGISTRY;
use bodyguard_actor::stats::mean_ci95;
use bodyguard_run::figures::{self, Curve, Panel};
use bodyguard_run::files::read_json;
use bodyguard_shared::config::TEACHER_PICK_SEED_BASE;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Methods of the comparison, in table order: the report's rows.
const METHODS: [&str; 9] = [
    "maupg",
    "maupg-noteacher",
    "maupg-reference",
    "maupg-cloning",
    "maddpg (own)",
    "mappo",
    "qlb",
    "random",
    "none",
];

/// What each row is, for the report's legend.
const LEGEND: [(&str, &str); 9] = [
    ("MAUPG", "the defaults: a universal MAPPO teacher, then the MAUPG student"),
    ("MAUPG-NOTEACHER", "MAUPG without a teacher stage (it clones QLB), `--teacher none`"),
    ("MAUPG-REFERENCE", "MAUPG as SPEC states it (configs/reference.toml)"),
    (
        "MAUPG-CLONING",
        "the MAUPG student again with the critic's term off (`learn.q_coef = 0`): cloning alone",
    ),
    ("MADDPG (OWN)", "the specialist of the column's scenario, by the same recipe on it alone"),
    ("MAPPO", "universal MAPPO on the same budget"),
    ("QLB", "quadrant load balancing"),
    ("RANDOM", "random bodyguards"),
    ("NONE", "no bodyguards"),
];

/// "MAUPG no worse than MADDPG" holds on a scenario when the upper 95% bound of the mean
/// paired difference MAUPG - MADDPG (own) is below this share of MADDPG's mean RT (a
/// non-inferiority margin); it is "worse" when the lower bound is above 0, and inconclusive
/// otherwise.
pub const NONINFERIORITY_MARGIN: f64 = 0.10;

/// Bootstrap replications of the per-cell intervals over episodes.
const EPISODE_REPS: usize = 2000;

/// Mean over seeds with a 95% CI; with one seed, that seed's CI over episodes.
#[derive(Debug, Clone, Copy)]
pub struct Stat {
    /// Mean of the per-seed averages.
    pub mean: f64,
    /// Half-width of the 95% CI.
    pub ci: f64,
    /// Seeds behind it.
    pub n: usize,
}

impl Stat {
    fn of(cells: &[&Cell]) -> Option<Stat> {
        match cells.len() {
            0 => None,
            1 => Some(Stat { mean: cells[0].avg_rt, ci: cells[0].avg_rt_ci95, n: 1 }),
            n => {
                let xs: Vec<f64> = cells.iter().map(|c| c.avg_rt).collect();
                let (mean, ci) = mean_ci95(&xs);
                Some(Stat { mean, ci, n })
            }
        }
    }

    /// Entirely below `o`: the CIs do not overlap.
    pub fn clearly_below(&self, o: &Stat) -> bool {
        self.mean + self.ci < o.mean - o.ci
    }

    fn show(&self) -> String {
        format!("{:.4} ± {:.4}", self.mean, self.ci)
    }
}

/// The 95% interval of the mean over seeds of each seed's mean RT, from a stratified
/// bootstrap over episodes (each seed's episodes resampled on their own): the spread that
/// the finite number of evaluation episodes leaves. None where a cell kept no episodes or
/// the seeds played different numbers of them.
pub fn episode_interval(cells: &[&Cell], reps: usize, seed: u64) -> Option<(f64, f64)> {
    let n = cells.first()?.episode_rt.len();
    if n == 0 || cells.iter().any(|c| c.episode_rt.len() != n) {
        return None;
    }
    // `[episode][seed]`: the seeds are the strata.
    let s: Scores =
        (0..n).map(|e| cells.iter().map(|c| f64::from(c.episode_rt[e])).collect()).collect();
    Some(stratified_ci(&s, |x| vec![mean(x)], reps, seed)[0])
}

/// The paired difference of two rows' RTs on one scenario (same seeds, same episodes).
#[derive(Debug, Clone, Copy)]
pub struct Diff {
    /// Mean difference, `a - b`.
    pub mean: f64,
    /// Its 95% interval.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
    /// Seeds paired; with one, the interval is over its episodes' paired differences.
    pub n: usize,
}

/// `a - b` over the seeds both have: Student t over the per-seed differences; with one
/// seed, over its episodes' paired differences (both rows played the same episodes).
pub fn paired_diff(a: &[Cell], b: &[Cell]) -> Option<Diff> {
    let pairs: Vec<(&Cell, &Cell)> =
        a.iter().filter_map(|x| b.iter().find(|y| y.seed == x.seed).map(|y| (x, y))).collect();
    let d: Vec<f64> = match pairs.as_slice() {
        [] => return None,
        [(x, y)] if !x.episode_rt.is_empty() && x.episode_rt.len() == y.episode_rt.len() => {
            x.episode_rt.iter().zip(&y.episode_rt).map(|(p, q)| f64::from(p - q)).collect()
        }
        [(x, y)] => {
            let half = (x.avg_rt_ci95.powi(2) + y.avg_rt_ci95.powi(2)).sqrt();
            let m = x.avg_rt - y.avg_rt;
            return Some(Diff { mean: m, lo: m - half, hi: m + half, n: 1 });
        }
        many => many.iter().map(|(x, y)| x.avg_rt - y.avg_rt).collect(),
    };
    let (m, half) = mean_ci95(&d);
    Some(Diff { mean: m, lo: m - half, hi: m + half, n: pairs.len() })
}

/// The verdict of the non-inferiority test of `d` (MAUPG - MADDPG) against MADDPG's mean RT
/// `reference` ([`NONINFERIORITY_MARGIN`]).
pub fn noninferiority(d: &Diff, reference: f64) -> &'static str {
    if d.hi < NONINFERIORITY_MARGIN * reference {
        "no worse"
    } else if d.lo > 0.0 {
        "worse"
    } else {
        "inconclusive"
    }
}

/// Everything saved under an experiment directory.
pub struct Results {
    /// The plan.
    pub plan: Plan,
    /// Evaluation cells by (controller, scenario), seeds in order.
    pub cells: BTreeMap<(String, String), Vec<Cell>>,
    /// Finished runs by directory name.
    pub runs: BTreeMap<String, RunDone>,
    /// Commands that built it.
    pub commands: Vec<String>,
}

/// Read the saved results of `dir`.
pub fn load(dir: &Path) -> Result<Results> {
    let plan: Plan = read_json(&dir.join("experiment.json"))
        .with_context(|| format!("{} is not an experiment directory", dir.display()))?;
    let mut cells: BTreeMap<(String, String), Vec<Cell>> = BTreeMap::new();
    let mut runs_done = BTreeMap::new();
    for seed in 0..plan.seeds {
        let edir = dir.join("eval").join(format!("seed{seed}"));
        if let Ok(rd) = std::fs::read_dir(&edir) {
            let mut paths: Vec<_> = rd.filter_map(|e| e.ok()).map(|e| e.path()).collect();
            paths.sort();
            for p in paths.into_iter().filter(|p| p.extension().is_some_and(|e| e == "json")) {
                let c: Cell = read_json(&p)?;
                cells.entry((c.controller.clone(), c.scenario.clone())).or_default().push(c);
            }
        }
    }
    for r in runs(plan.seeds, plan.extra_seeds) {
        let p = dir.join("runs").join(r.name()).join("done.json");
        if p.exists() {
            runs_done.insert(r.name(), read_json::<RunDone>(&p)?);
        }
    }
    let commands = read_json(&dir.join("commands.json")).unwrap_or_default();
    Ok(Results { plan, cells, runs: runs_done, commands })
}

impl Results {
    /// The statistic of `controller` on `scenario` over the seeds evaluated.
    pub fn stat(&self, controller: &str, scenario: &str) -> Option<Stat> {
        let v = self.cells.get(&(controller.to_string(), scenario.to_string()))?;
        Stat::of(&v.iter().collect::<Vec<_>>())
    }

    fn method(&self, method: &str, scenario: &str) -> Option<Stat> {
        self.stat(&controller_of(method, scenario), scenario)
    }

    /// The cells of `method` on `scenario`, seeds in order (empty where none).
    fn cells_of(&self, method: &str, scenario: &str) -> &[Cell] {
        let key = (controller_of(method, scenario), scenario.to_string());
        self.cells.get(&key).map_or(&[], Vec::as_slice)
    }
}

/// The evaluation label of a report method on `scenario` (the specialist of that scenario
/// for `maddpg (own)`).
fn controller_of(method: &str, scenario: &str) -> String {
    match method {
        "maddpg (own)" => format!("maddpg-{scenario}"),
        m => m.to_string(),
    }
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// Keys whose value in `cfg` differs from SPEC's MAUPG (configs/reference.toml, the
/// `maupg-reference` row), ignoring what the experiment sets per run.
fn changed_defaults(cfg: &str) -> Vec<(String, String, String)> {
    let per_run = ["algo", "scenarios", "seed", "budget", "eval_episodes", "actors"];
    let ours: toml::Table = toml::from_str(cfg).unwrap_or_default();
    let reference = crate::experiment::reference_config().map(|c| c.to_toml());
    let spec: toml::Table =
        reference.ok().and_then(|t| toml::from_str(&t).ok()).unwrap_or_default();
    let mut out = Vec::new();
    fn walk(
        prefix: &str,
        a: &toml::Table,
        b: &toml::Table,
        skip: &[&str],
        out: &mut Vec<(String, String, String)>,
    ) {
        for (k, v) in a {
            if prefix.is_empty() && skip.contains(&k.as_str()) {
                continue;
            }
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match (v, b.get(k)) {
                (toml::Value::Table(ta), Some(toml::Value::Table(tb))) => {
                    walk(&key, ta, tb, &[], out)
                }
                (va, Some(vb)) if va != vb => out.push((key, vb.to_string(), va.to_string())),
                (va, None) => out.push((key, "(none)".into(), va.to_string())),
                _ => {}
            }
        }
    }
    walk("", &ours, &spec, &per_run, &mut out);
    out
}

/// Write `report.md` and the figures into `dir`.
pub fn write(dir: &Path) -> Result<()> {
    let r = load(dir)?;
    if r.cells.is_empty() {
        bail!(
            "{} has no evaluation results yet; run `bodyguard experiment paper` first",
            dir.display()
        );
    }
    let rep = Report::new(dir, &r);
    rep.figures()?;
    let frames = team_frames(dir)?;
    let mut md = String::new();
    rep.preamble(&mut md)?;
    rep.headline(&mut md)?;
    rep.configuration(&mut md)?;
    let claim2 = rep.experiment2(&mut md)?;
    rep.aggregates(&mut md)?;
    rep.per_seed(&mut md)?;
    let claim1 = rep.experiment1(&mut md)?;
    rep.claims(&mut md, &claim1, &claim2)?;
    rep.closing(&mut md, frames)?;
    std::fs::write(dir.join("report.md"), md)?;
    eprintln!("wrote {}", dir.join("report.md").display());
    Ok(())
}

/// The report of one experiment directory: its results, the scenario names, and the
/// confusion matrix (MADDPG trained on the row's scenario, evaluated on the column's).
struct Report<'a> {
    dir: &'a Path,
    r: &'a Results,
    names: Vec<String>,
    matrix: Vec<Vec<Stat>>,
}

/// Experiment 1's claim: off-diagonal cells worse than their column's diagonal, and the
/// columns whose own specialist is lowest with CIs apart from every other.
struct Claim1 {
    off: usize,
    worse: usize,
    clearly: usize,
    columns: usize,
    own_best: Vec<String>,
}

/// Experiment 2's claim, counted over scenarios.
struct Claim2 {
    beats_qlb: usize,
    not_worse_than_maddpg: usize,
    mappo_beats_qlb: usize,
    lines: Vec<String>,
}

fn yes_no(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

impl<'a> Report<'a> {
    fn new(dir: &'a Path, r: &'a Results) -> Self {
        let names: Vec<String> = REGISTRY.iter().map(|e| e.name.to_string()).collect();
        let nan = Stat { mean: f64::NAN, ci: f64::NAN, n: 0 };
        let matrix: Vec<Vec<Stat>> = (names.iter())
            .map(|tr| {
                names.iter().map(|ev| r.stat(&format!("maddpg-{tr}"), ev).unwrap_or(nan)).collect()
            })
            .collect();
        Self { dir, r, names, matrix }
    }

    /// confusion.png, comparison.png and learning_curves.png.
    fn figures(&self) -> Result<()> {
        let (dir, r, names) = (self.dir, self.r, &self.names);
        let rows: Vec<String> = names.iter().map(|s| format!("MADDPG {s}")).collect();
        figures::heatmap(
            &dir.join("confusion.png"),
            "MADDPG trained on the row's scenario, evaluated on the column's: average residual threat",
            &rows,
            names,
            &self.matrix.iter().map(|row| row.iter().map(|s| s.mean).collect()).collect::<Vec<_>>(),
        )?;
        let bars: Vec<Vec<(f64, f64)>> = METHODS
            .iter()
            .map(|m| {
                names
                    .iter()
                    .map(|s| {
                        r.method(m, s).map(|st| (st.mean, st.ci)).unwrap_or((f64::NAN, f64::NAN))
                    })
                    .collect()
            })
            .collect();
        let method_labels: Vec<String> = METHODS.iter().map(|m| m.to_uppercase()).collect();
        figures::grouped_bars(
            &dir.join("comparison.png"),
            "Average residual threat per scenario (lower is better; whiskers: 95% CI)",
            "avg RT",
            names,
            &method_labels,
            &bars,
        )?;
        let ps: Vec<Panel> = names.iter().map(|name| self.curve_panel(name)).collect();
        figures::panels(
            &dir.join("learning_curves.png"),
            "Recent residual threat during training (all seeds; dashed: evaluated baselines)",
            "env steps of the run",
            &ps,
            2,
        )
    }

    /// One scenario's learning curves (every seed's MAUPG, own-scenario MADDPG and MAPPO
    /// runs) with QLB's and random's evaluated levels.
    fn curve_panel(&self, name: &str) -> Panel {
        let mut curves = Vec::new();
        for seed in 0..self.r.plan.seeds {
            for (colour, run, label) in [
                (0usize, format!("maupg-all-seed{seed}"), "MAUPG"),
                (1, format!("maddpg-{name}-seed{seed}"), "MADDPG (own scenario)"),
                (4, format!("mappo-all-seed{seed}"), "MAPPO"),
            ] {
                let m = self.dir.join("runs").join(&run).join("metrics.csv");
                let Ok((x, series)) = figures::read_metrics(&m) else { continue };
                let Some((_, y)) = series.into_iter().find(|(n, _)| n == name) else { continue };
                // Before a scenario's first episode its recent RT reads 0: skip those.
                let (x, y): (Vec<f64>, Vec<f64>) =
                    x.iter().zip(&y).filter(|(_, &v)| v > 0.0).map(|(a, b)| (*a, *b)).unzip();
                curves.push(Curve { label: label.into(), colour, x, y });
            }
        }
        let levels = [(2usize, "qlb"), (3, "random")]
            .into_iter()
            .filter_map(|(colour, m)| {
                self.r.stat(m, name).map(|s| (m.to_uppercase(), colour, s.mean))
            })
            .collect();
        Panel { title: name.to_string(), y_label: "recent avg RT".into(), curves, levels }
    }

    /// Title, command, machine, seeds, the episodes and what chose what, error bars.
    fn preamble(&self, md: &mut String) -> Result<()> {
        let r = self.r;
        let train_wall: f64 = r.runs.values().map(|d| d.wall_s).sum();
        let eval_wall: f64 = r.cells.values().flatten().map(|c| c.wall_s).sum();
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0);
        let planned = runs(r.plan.seeds, r.plan.extra_seeds);
        let seeds_done = (0..r.plan.seeds)
            .filter(|s| {
                planned.iter().filter(|x| x.seed == *s).all(|x| r.runs.contains_key(&x.name()))
            })
            .count();
        writeln!(md, "# The paper's experiments on this implementation\n")?;
        writeln!(
            md,
            "Generated by `bodyguard experiment report` from the results of `bodyguard experiment \
             paper` in this directory. Lower average residual threat (RT) is better.\n"
        )?;
        writeln!(
            md,
            "- Command(s): {}",
            r.commands.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", then ")
        )?;
        writeln!(
            md,
            "- Machine: {cores} cores ({}). Wall time: {:.1} min training ({} of {} runs), {:.1} min evaluation.",
            cpu_model(),
            train_wall / 60.0,
            r.runs.len(),
            planned.len(),
            eval_wall / 60.0
        )?;
        writeln!(
            md,
            "- Seeds: {} planned, {seeds_done} complete; the rows MAUPG-NOTEACHER, \
             MAUPG-REFERENCE and MAPPO on the first {} (each costs a whole budget); budget per \
             training run `{}`{}.",
            r.plan.seeds,
            r.plan.extra_seeds,
            r.plan.budget_per_run,
            match r.plan.budget_rule {
                crate::experiment::BudgetRule::Matched => {
                    " (the universal runs; budget rule `matched`: each stage of a scenario's \
                     MADDPG run, its own MAPPO teacher and its student, gets as many env steps of \
                     its scenario as the same stage of the same seed's MAUPG run received of it; \
                     MAUPG-CLONING repeats the MAUPG student's budget)"
                }
                crate::experiment::BudgetRule::Equal => " (every run; budget rule `equal`)",
            },
        )?;
        let base = r.plan.eval_seed_base;
        if base == EVAL_SEED_BASE {
            writeln!(
                md,
                "- Episodes: {} per cell, episode seed `{base} + seed`, the same for every \
                 controller. This experiment was planned before the held-out protocol: these \
                 episodes are not held out in its sense.",
                r.plan.episodes
            )?;
        } else {
            writeln!(
                md,
                "- Held-out episodes: {} per scenario per seed, episodes `0..{}` of episode seed \
                 `{base} + seed`, the same for every controller. Nothing was ever chosen on them: \
                 every seed used to choose anything (training seeds, `train`'s own tables, the \
                 teachers' picks, sweeps, the screening tables of the lab notebook) lies below \
                 10,000,000.",
                r.plan.episodes, r.plan.episodes
            )?;
        }
        writeln!(
            md,
            "- What chose what: inside this experiment only the teachers' picks choose (which \
             scenarios a student clones its teacher on, where the teacher beats QLB), each on its \
             own episodes, seed `{TEACHER_PICK_SEED_BASE} + seed`. The defaults themselves were \
             chosen earlier, on the screening episodes the lab notebook names \
             (docs/experiments)."
        )?;
        writeln!(
            md,
            "- Error bars: `±` is the 95% CI of the mean over seeds (Student t); where only one \
             seed is in, the CI over that seed's episodes. `[lo, hi]` over episodes: a \
             stratified bootstrap ({EPISODE_REPS} replications, each seed's episodes resampled \
             on their own).\n"
        )?;
        writeln!(md, "Rows:\n")?;
        for (m, what) in LEGEND {
            writeln!(md, "- **{m}**: {what}.")?;
        }
        writeln!(md)?;
        Ok(())
    }

    /// The four-row headline: MAUPG beside QLB and the scenario's specialist.
    fn headline(&self, md: &mut String) -> Result<()> {
        writeln!(
            md,
            "## Headline
"
        )?;
        writeln!(
            md,
            "| scenario | MAUPG | QLB | MAUPG / QLB | MADDPG (own) |
|---|---|---|---|---|"
        )?;
        for name in &self.names {
            let m = |x: &str| self.r.method(x, name);
            let show = |x: Option<Stat>| x.map_or("-".into(), |x| x.show());
            let ratio = match (m("maupg"), m("qlb")) {
                (Some(u), Some(q)) => format!("{:.2}", u.mean / q.mean),
                _ => "-".into(),
            };
            writeln!(
                md,
                "| {name} | {} | {} | {ratio} | {} |",
                show(m("maupg")),
                show(m("qlb")),
                show(m("maddpg (own)"))
            )?;
        }
        writeln!(md)?;
        Ok(())
    }

    /// The training configuration's changes from SPEC, and the config file's notes on why.
    fn configuration(&self, md: &mut String) -> Result<()> {
        let plan = &self.r.plan;
        let changed = changed_defaults(&plan.config);
        writeln!(
            md,
            "## Training configuration: changes from SPEC\n\nThe configuration of every row but \
             MAUPG-REFERENCE, against SPEC's MAUPG (configs/reference.toml).\n"
        )?;
        if changed.is_empty() {
            writeln!(md, "None: SPEC's reference.\n")?;
        } else {
            writeln!(md, "| key | SPEC | here |\n|---|---|---|")?;
            for (k, a, b) in &changed {
                writeln!(md, "| `{k}` | {a} | {b} |")?;
            }
            writeln!(md)?;
        }
        if !plan.config_notes.is_empty() {
            writeln!(md, "Why (from {}):\n", plan.config_file.as_deref().unwrap_or("the config"))?;
            for l in &plan.config_notes {
                writeln!(md, "> {l}")?;
            }
            writeln!(md)?;
        }
        Ok(())
    }

    /// Experiment 2's tables: every row per scenario (over seeds, then over episodes), and the
    /// claim's tests per scenario.
    fn experiment2(&self, md: &mut String) -> Result<Claim2> {
        writeln!(md, "## Experiment 2: MAUPG against scenario-specific MADDPG, QLB and the rows that explain it\n")?;
        writeln!(md, "![comparison](comparison.png)\n")?;
        writeln!(md, "Average RT, mean ± 95% CI over seeds (seeds in brackets):\n")?;
        writeln!(md, "| row | {} |", self.names.join(" | "))?;
        writeln!(md, "|---|{}", "---|".repeat(self.names.len()))?;
        for m in METHODS {
            let cells: Vec<String> = (self.names.iter())
                .map(|sc| match self.r.method(m, sc) {
                    Some(x) => format!("{} ({})", x.show(), x.n),
                    None => "-".into(),
                })
                .collect();
            if cells.iter().all(|c| c == "-") {
                continue;
            }
            writeln!(md, "| {} | {} |", m.to_uppercase(), cells.join(" | "))?;
        }
        writeln!(md, "\nThe same means with their 95% interval over episodes:\n")?;
        writeln!(md, "| row | {} |", self.names.join(" | "))?;
        writeln!(md, "|---|{}", "---|".repeat(self.names.len()))?;
        for (k, m) in METHODS.iter().enumerate() {
            let cells: Vec<String> = (self.names.iter().enumerate())
                .map(|(t, sc)| {
                    let c: Vec<&Cell> = self.r.cells_of(m, sc).iter().collect();
                    match (Stat::of(&c), episode_interval(&c, EPISODE_REPS, (k * 16 + t) as u64)) {
                        (Some(x), Some((lo, hi))) => format!("{:.4} [{lo:.4}, {hi:.4}]", x.mean),
                        (Some(x), None) => format!("{:.4}", x.mean),
                        _ => "-".into(),
                    }
                })
                .collect();
            if cells.iter().all(|c| c == "-") {
                continue;
            }
            writeln!(md, "| {} | {} |", m.to_uppercase(), cells.join(" | "))?;
        }
        writeln!(
            md,
            "\nThe claim's tests per scenario. *MAUPG < QLB*: the two CIs over seeds apart. \
             *MAUPG - MADDPG (own)*: the mean paired difference over seeds (the same seed's \
             runs on the same episodes) with its 95% CI (Student t; with one seed, over the \
             paired episodes); the rule: **no worse** when the upper bound is below {:.0}% of \
             MADDPG's mean RT (a non-inferiority margin), **worse** when the lower bound is \
             above 0, **inconclusive** otherwise. *MAUPG - CLONING*: what the MADDPG updates \
             add to cloning the same teacher (negative: they lower the threat).\n",
            100.0 * NONINFERIORITY_MARGIN
        )?;
        writeln!(
            md,
            "| scenario | MAUPG < QLB | MAUPG - MADDPG (own) [95% CI] | verdict | MAUPG - CLONING [95% CI] | MAPPO < QLB |"
        )?;
        writeln!(md, "|---|---|---|---|---|---|")?;
        let mut c = Claim2 {
            beats_qlb: 0,
            not_worse_than_maddpg: 0,
            mappo_beats_qlb: 0,
            lines: Vec::new(),
        };
        let show = |d: &Diff| format!("{:+.4} [{:+.4}, {:+.4}] ({})", d.mean, d.lo, d.hi, d.n);
        for name in &self.names {
            let (u, q) = (self.r.method("maupg", name), self.r.method("qlb", name));
            let vs_qlb = match (u, q) {
                (Some(u), Some(q)) => {
                    c.beats_qlb += u.clearly_below(&q) as usize;
                    yes_no(u.clearly_below(&q))
                }
                _ => "-",
            };
            let maupg = self.r.cells_of("maupg", name);
            let own = self.r.cells_of("maddpg (own)", name);
            let (diff, verdict) =
                match (paired_diff(maupg, own), self.r.method("maddpg (own)", name)) {
                    (Some(d), Some(o)) => {
                        let v = noninferiority(&d, o.mean);
                        c.not_worse_than_maddpg += (v == "no worse") as usize;
                        (show(&d), v)
                    }
                    _ => ("-".into(), "-"),
                };
            let cloning = paired_diff(maupg, self.r.cells_of("maupg-cloning", name))
                .map_or("-".into(), |d| show(&d));
            let mappo = match (self.r.method("mappo", name), q) {
                (Some(p), Some(q)) => {
                    c.mappo_beats_qlb += p.clearly_below(&q) as usize;
                    yes_no(p.clearly_below(&q))
                }
                _ => "-",
            };
            if let (Some(u), Some(q), Some(d)) = (u, q, self.r.method("maddpg (own)", name)) {
                c.lines.push(format!(
                    "{name}: MAUPG {:.4} vs QLB {:.4} ({:+.0}%), vs MADDPG (own) {:.4} ({:+.0}%): {verdict}",
                    u.mean,
                    q.mean,
                    100.0 * (u.mean / q.mean - 1.0),
                    d.mean,
                    100.0 * (u.mean / d.mean - 1.0)
                ));
            }
            writeln!(md, "| {name} | {vs_qlb} | {diff} | {verdict} | {cloning} | {mappo} |")?;
        }
        writeln!(md)?;
        Ok(c)
    }

    /// Per seed and scenario, `method`'s score between no bodyguards (0) and QLB (1) on the
    /// same episodes (`bodyguard compare`'s normalisation): `[seed][scenario]`, the seeds that
    /// have every cell.
    fn scores(&self, method: &str) -> Scores {
        let cell = |c: &str, sc: &str, seed: u64| {
            self.r
                .cells
                .get(&(c.to_string(), sc.to_string()))?
                .iter()
                .find(|x| x.seed == seed)
                .map(|x| x.avg_rt)
        };
        (0..self.r.plan.seeds)
            .filter_map(|seed| {
                self.names
                    .iter()
                    .map(|sc| {
                        let (rt, q, none) = (
                            cell(&controller_of(method, sc), sc, seed)?,
                            cell("qlb", sc, seed)?,
                            cell("none", sc, seed)?,
                        );
                        Some((none - rt) / (none - q))
                    })
                    .collect::<Option<Vec<f64>>>()
            })
            .collect()
    }

    /// rliable's aggregates over seeds and scenarios (`crate::compare`'s code): IQM, mean and
    /// median of the QLB-normalised scores with stratified bootstrap 95% CIs, and the
    /// probability that MAUPG improves on each other row and on QLB.
    fn aggregates(&self, md: &mut String) -> Result<()> {
        let scores: Vec<(&str, Scores)> = METHODS[..6]
            .iter()
            .map(|m| (*m, self.scores(m)))
            .filter(|(_, s)| !s.is_empty())
            .collect();
        if scores.is_empty() {
            return Ok(());
        }
        writeln!(md, "### Aggregates over seeds and scenarios (rliable's statistics)\n")?;
        writeln!(
            md,
            "Score = (RT_none - RT) / (RT_none - RT_QLB) per seed and scenario on the same episodes \
             (no bodyguards 0, QLB 1, higher is better); stratified bootstrap 95% CIs, 50,000 \
             replications (`bodyguard compare` computes the same).\n"
        )?;
        writeln!(md, "| row | seeds | IQM [95% CI] | mean [95% CI] | median [95% CI] | share of seed-scenarios above QLB |")?;
        writeln!(md, "|---|---|---|---|---|---|")?;
        let iv = |p: f64, c: (f64, f64)| format!("{p:.3} [{:.3}, {:.3}]", c.0, c.1);
        for (k, (m, s)) in scores.iter().enumerate() {
            let ci = stratified_ci(s, |x| vec![iqm(x), mean(x), median(x)], 50_000, 100 + k as u64);
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {:.2} |",
                m.to_uppercase(),
                s.len(),
                iv(iqm(s), ci[0]),
                iv(mean(s), ci[1]),
                iv(median(s), ci[2]),
                profile(s, &[1.0])[0]
            )?;
        }
        if let Some((_, u)) = scores.iter().find(|(m, _)| *m == "maupg") {
            writeln!(md)?;
            let qlb = ("qlb", self.scores("qlb"));
            let others = scores.iter().filter(|(m, _)| *m != "maupg").chain([&qlb]);
            for (k, (m, s)) in others.enumerate().filter(|(_, (_, s))| !s.is_empty()) {
                let (lo, hi) = poi_ci(u, s, 2000, 200 + k as u64);
                writeln!(
                    md,
                    "- P(MAUPG > {}) = {:.3} [{lo:.3}, {hi:.3}]",
                    m.to_uppercase(),
                    probability_of_improvement(u, s)
                )?;
            }
        }
        writeln!(md)?;
        Ok(())
    }

    /// With several seeds (whose t interval is wide), each seed's own numbers (CI over its
    /// episodes): how far apart the seeds are.
    fn per_seed(&self, md: &mut String) -> Result<()> {
        let plan = &self.r.plan;
        if plan.seeds <= 1 {
            return Ok(());
        }
        writeln!(md, "Per seed (95% CI over that seed's {} episodes):\n", plan.episodes)?;
        let seeds: Vec<u64> = (0..plan.seeds).collect();
        writeln!(
            md,
            "| scenario | row | {} |",
            seeds.iter().map(|s| format!("seed {s}")).collect::<Vec<_>>().join(" | ")
        )?;
        writeln!(md, "|---|---|{}", "---|".repeat(seeds.len()))?;
        for name in &self.names {
            for m in METHODS {
                let cells = self.r.cells_of(m, name);
                if cells.is_empty() {
                    continue;
                }
                let row: Vec<String> = seeds
                    .iter()
                    .map(|&sd| {
                        cells
                            .iter()
                            .find(|x| x.seed == sd)
                            .map(|x| format!("{:.4} ± {:.4}", x.avg_rt, x.avg_rt_ci95))
                            .unwrap_or("-".into())
                    })
                    .collect();
                writeln!(md, "| {name} | {m} | {} |", row.join(" | "))?;
            }
        }
        writeln!(md)?;
        Ok(())
    }

    /// Experiment 1: the confusion matrix, with every other controller as a reference row.
    fn experiment1(&self, md: &mut String) -> Result<Claim1> {
        let names = &self.names;
        writeln!(md, "## Experiment 1: confusion matrix of scenario-specific MADDPG\n")?;
        writeln!(md, "![confusion](confusion.png)\n")?;
        writeln!(
            md,
            "Rows: trained on (each specialist alone on its scenario, its own teacher included); \
             columns: evaluated on. Mean ± 95% CI over seeds.\n"
        )?;
        writeln!(md, "| trained on \\ evaluated on | {} |", names.join(" | "))?;
        writeln!(md, "|---|{}", "---|".repeat(names.len()))?;
        for (i, tr) in names.iter().enumerate() {
            let cells: Vec<String> = self.matrix[i]
                .iter()
                .enumerate()
                .map(|(j, s)| match (s.n, i == j) {
                    (0, _) => "-".into(),
                    (_, true) => format!("**{}**", s.show()),
                    _ => s.show(),
                })
                .collect();
            writeln!(md, "| {tr} | {} |", cells.join(" | "))?;
        }
        for m in ["maupg", "mappo", "qlb", "random", "none"] {
            let cells: Vec<String> = (names.iter())
                .map(|s| self.r.stat(m, s).map(|x| x.show()).unwrap_or("-".into()))
                .collect();
            writeln!(md, "| *{m} (reference)* | {} |", cells.join(" | "))?;
        }
        writeln!(md)?;
        let mut c = Claim1 { off: 0, worse: 0, clearly: 0, columns: 0, own_best: Vec::new() };
        for j in 0..names.len() {
            let diag = &self.matrix[j][j];
            let others: Vec<&Stat> = (0..names.len())
                .filter(|&i| i != j && self.matrix[i][j].n > 0)
                .map(|i| &self.matrix[i][j])
                .collect();
            if diag.n == 0 || others.is_empty() {
                continue;
            }
            for cell in &others {
                c.off += 1;
                c.worse += (cell.mean > diag.mean) as usize;
                c.clearly += diag.clearly_below(cell) as usize;
            }
            if others.iter().all(|o| diag.clearly_below(o)) {
                c.columns += 1;
                c.own_best.push(names[j].clone());
            }
        }
        Ok(c)
    }

    /// The paper's claims, checked against the tables.
    fn claims(&self, md: &mut String, c1: &Claim1, c2: &Claim2) -> Result<()> {
        let n = self.names.len();
        writeln!(md, "## The paper's claims, checked\n")?;
        writeln!(
            md,
            "1. *Specialists do not transfer*: in {} of {n} columns the scenario's own \
             specialist is the lowest, CIs apart from every other specialist ({}); {} of {} \
             off-diagonal cells are worse than their column's diagonal, {} of them with CIs \
             apart. {}",
            c1.columns,
            if c1.own_best.is_empty() { "none".into() } else { c1.own_best.join(", ") },
            c1.worse,
            c1.off,
            c1.clearly,
            if c1.off > 0 && c1.columns == n {
                "The claim holds."
            } else {
                "The claim holds only in part."
            }
        )?;
        writeln!(
            md,
            "2. *MAUPG at least as good as scenario-specific MADDPG and better than QLB, on every \
             scenario*: MAUPG is no worse than MADDPG (own) by the difference test on {} of {n} \
             scenarios and below QLB with CIs apart on {} of {n}. {}",
            c2.not_worse_than_maddpg,
            c2.beats_qlb,
            if c2.beats_qlb == n && c2.not_worse_than_maddpg == n {
                "The claim holds."
            } else {
                "The claim does not hold in full."
            }
        )?;
        for l in &c2.lines {
            writeln!(md, "   - {l}")?;
        }
        writeln!(
            md,
            "3. *Beyond the paper*: universal MAPPO (one shared actor on observation, scenario \
             one-hot and guard index; centralised value), trained with the same budget, is below \
             QLB with CIs apart on {} of {n} scenarios.",
            c2.mappo_beats_qlb
        )?;
        Ok(())
    }

    /// Learning curves, the frames of the learned team (when rendered), the training runs.
    fn closing(&self, md: &mut String, frames: bool) -> Result<()> {
        writeln!(md, "\n## Learning curves\n\n![learning curves](learning_curves.png)\n")?;
        if frames {
            writeln!(
                md,
                "## The learned team beside QLB\n\nEpisode 0 of seed {FRAME_SEED} per scenario at \
                 steps {FRAME_STEPS:?}: QLB (left two), the seed-0 MAUPG policy (right two, \
                 deterministic). Bodyguards blue, the VIP yellow, bystanders green to red by their \
                 chance of attack, a white ring on each covered one.\n\n![frames](frames.png)\n"
            )?;
        }
        writeln!(
            md,
            "## Training runs\n\nWall time includes a run's teacher stage; env steps and \
             updates are the run's own.\n\n| run | wall s | env steps | updates | teacher (env \
             steps) |\n|---|---|---|---|---|"
        )?;
        for (name, d) in &self.r.runs {
            let t = d.teacher.as_ref().map_or("-".into(), |t| format!("mappo ({})", t.env_steps));
            writeln!(md, "| {name} | {:.0} | {} | {} | {t} |", d.wall_s, d.env_steps, d.updates)?;
        }
        Ok(())
    }
}

/// Episode seed and steps of the report's frames of the learned team.
const FRAME_SEED: u64 = 0;
const FRAME_STEPS: [u32; 2] = [100, 250];

/// `frames.png`: per scenario, QLB and the seed-0 MAUPG policy at [`FRAME_STEPS`]; false (no
/// figure) when that run has no checkpoint.
fn team_frames(dir: &Path) -> Result<bool> {
    use bodyguard_actor::control::{scripted, ControllerKind};
    use bodyguard_actor::render::snapshots;
    let run = dir.join("runs").join("maupg-all-seed0");
    if !run.join("checkpoints/latest.json").exists() {
        return Ok(false);
    }
    let mut policy = bodyguard_actor::policy::PolicyController::load(&run)?;
    let sim = policy.meta.sim.clone();
    let onehot = policy.onehot();
    let mut rows = Vec::new();
    for (id, e) in REGISTRY.iter().enumerate() {
        let mut qlb = scripted(ControllerKind::Qlb, &sim, FRAME_SEED);
        let name = e.name.to_uppercase();
        let mut row = snapshots(
            id,
            qlb.as_mut(),
            true,
            false,
            &format!("{name} QLB"),
            FRAME_SEED,
            &sim,
            &FRAME_STEPS,
        );
        row.extend(snapshots(
            id,
            &mut policy,
            true,
            onehot,
            &format!("{name} MAUPG"),
            FRAME_SEED,
            &sim,
            &FRAME_STEPS,
        ));
        rows.push(row);
    }
    figures::tile_frames(&dir.join("frames.png"), &rows)?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use bodyguard_shared::TrainConfig;

    #[test]
    fn changed_settings_are_against_spec_s_reference() {
        // SPEC's reference itself (whatever its seed and budget): no change.
        let mut r = crate::experiment::reference_config().unwrap();
        r.seed = 7;
        r.budget = bodyguard_shared::Budget::EnvSteps(123);
        assert_eq!(changed_defaults(&r.to_toml()), Vec::new());
        r.learn.lr = 0.001;
        let d = changed_defaults(&r.to_toml());
        assert_eq!(d, [("learn.lr".to_string(), "0.01".to_string(), "0.001".to_string())]);
        // The defaults differ from SPEC where the book says they do (design/deviations.md).
        let keys: Vec<String> =
            changed_defaults(&TrainConfig::default().to_toml()).into_iter().map(|c| c.0).collect();
        for k in ["learn.bc_coef", "sim.credit", "sim.ring_inner", "teacher.algo"] {
            assert!(keys.iter().any(|x| x == k), "{k}: {keys:?}");
        }
    }

    fn cell(seed: u64, rt: f64, eps: &[f32]) -> Cell {
        Cell {
            controller: "x".into(),
            scenario: "street".into(),
            seed,
            eval_seed: 0,
            episodes: eps.len() as u64,
            avg_rt: rt,
            avg_rt_ci95: 0.001,
            avg_tt: 0.0,
            goal_reached: 0.0,
            wall_s: 0.0,
            episode_rt: eps.to_vec(),
        }
    }

    #[test]
    fn the_difference_test_pairs_seeds_and_can_fail_both_ways() {
        // Three seeds, MAUPG 0.010 below MADDPG's 0.030 on each, give or take: no worse.
        let maupg = [cell(0, 0.010, &[]), cell(1, 0.012, &[]), cell(2, 0.011, &[])];
        let maddpg = [cell(0, 0.030, &[]), cell(1, 0.031, &[]), cell(2, 0.029, &[])];
        let d = paired_diff(&maupg, &maddpg).unwrap();
        assert_eq!(d.n, 3);
        assert!((d.mean + 0.019).abs() < 1e-12 && d.hi < 0.0);
        assert_eq!(noninferiority(&d, 0.030), "no worse");
        // Clearly above: worse.
        let d = paired_diff(&maddpg, &maupg).unwrap();
        assert_eq!(noninferiority(&d, 0.011), "worse");
        // Level, but with seeds that disagree: the margin is not met, nor is it worse.
        let wide = [cell(0, 0.020, &[]), cell(1, 0.040, &[]), cell(2, 0.030, &[])];
        let d = paired_diff(&wide, &maddpg).unwrap();
        assert_eq!(noninferiority(&d, 0.030), "inconclusive");
        // Only seeds both rows have are paired.
        assert_eq!(paired_diff(&maupg[..2], &maddpg[1..]).unwrap().n, 1);
        // One seed with its episodes: paired episode by episode.
        let a = [cell(0, 0.2, &[0.1, 0.2, 0.3])];
        let b = [cell(0, 0.3, &[0.2, 0.3, 0.4])];
        let d = paired_diff(&a, &b).unwrap();
        assert!((d.mean + 0.1).abs() < 1e-6 && (d.hi - d.lo) < 1e-5, "{d:?}");
    }

    #[test]
    fn the_interval_over_episodes_resamples_each_seed_s_episodes() {
        let a = cell(0, 0.5, &[0.0, 1.0, 0.0, 1.0]);
        let b = cell(1, 0.5, &[0.5; 4]);
        let (lo, hi) = episode_interval(&[&a, &b], 2000, 1).unwrap();
        // Seed 1 is constant; seed 0's mean ranges over 0..1, halved in the mean of seeds.
        assert!(lo >= 0.25 - 1e-12 && hi <= 0.75 + 1e-12 && lo < 0.45 && hi > 0.55, "{lo} {hi}");
        let c = cell(2, 0.5, &[0.5; 3]);
        assert_eq!(episode_interval(&[&a, &c], 10, 1), None, "different episode counts");
        assert_eq!(episode_interval(&[&cell(0, 0.1, &[])], 10, 1), None);
    }

    #[test]
    fn clearly_below_needs_separate_intervals() {
        let a = Stat { mean: 0.1, ci: 0.02, n: 3 };
        let b = Stat { mean: 0.15, ci: 0.02, n: 3 };
        let c = Stat { mean: 0.13, ci: 0.02, n: 3 };
        assert!(a.clearly_below(&b));
        assert!(!a.clearly_below(&c));
        assert!(!b.clearly_below(&a));
    }
}
