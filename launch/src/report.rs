//! `bodyguard report DIR`: the experiment report (`report.md` and its figures) from the files
//! `bodyguard experiment paper` saved, without training or evaluating anything.

use crate::compare::{
    iqm, mean, median, poi_ci, probability_of_improvement, profile, stratified_ci, Scores,
};
use crate::experiment::{read_json, runs, Cell, Plan, RunDone, EVAL_SEED_BASE};
use crate::figures::{self, Curve, Panel};
use anyhow::{bail, Context, Result};
use bodyguard_actor::scenario::REGISTRY;
use bodyguard_actor::stats::mean_ci95;
use bodyguard_shared::TrainConfig;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Methods of the comparison, in table order.
const METHODS: [&str; 6] = ["maupg", "mappo", "maddpg (own)", "qlb", "random", "none"];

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
    for r in runs(plan.seeds) {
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
        match method {
            "maddpg (own)" => self.stat(&format!("maddpg-{scenario}"), scenario),
            m => self.stat(m, scenario),
        }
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

/// Keys whose value in `cfg` differs from the SPEC defaults (`TrainConfig::default()`),
/// ignoring what the experiment sets per run.
fn changed_defaults(cfg: &str) -> Vec<(String, String, String)> {
    let per_run = ["algo", "scenarios", "seed", "budget", "eval_episodes"];
    let ours: toml::Table = toml::from_str(cfg).unwrap_or_default();
    let spec: toml::Table = toml::from_str(&TrainConfig::default().to_toml()).unwrap_or_default();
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

/// Experiment 1's claim: off-diagonal cells worse than their column's diagonal.
struct Claim1 {
    off: usize,
    worse: usize,
    clearly: usize,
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

    /// Title, command, machine, seeds and error bars.
    fn preamble(&self, md: &mut String) -> Result<()> {
        let r = self.r;
        let train_wall: f64 = r.runs.values().map(|d| d.wall_s).sum();
        let eval_wall: f64 = r.cells.values().flatten().map(|c| c.wall_s).sum();
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0);
        let seeds_done = (0..r.plan.seeds)
            .filter(|s| {
                runs(r.plan.seeds)
                    .iter()
                    .filter(|x| x.seed == *s)
                    .all(|x| r.runs.contains_key(&x.name()))
            })
            .count();
        writeln!(md, "# The paper's experiments on this implementation\n")?;
        writeln!(
            md,
            "Generated by `bodyguard report` from the results of `bodyguard experiment paper` in \
             this directory. Lower average residual threat (RT) is better.\n"
        )?;
        writeln!(
            md,
            "- Command(s): {}",
            r.commands.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", then ")
        )?;
        writeln!(
            md,
            "- Machine: {cores} cores ({}). Wall time: {:.1} min training ({} runs), {:.1} min evaluation.",
            cpu_model(),
            train_wall / 60.0,
            r.runs.len(),
            eval_wall / 60.0
        )?;
        writeln!(
            md,
            "- Seeds: {} planned, {seeds_done} complete; budget per training run `{}`{}; {} \
             episodes per evaluation cell; episode seeds `{EVAL_SEED_BASE} + seed`, the same \
             for every controller.",
            r.plan.seeds,
            r.plan.budget_per_run,
            match r.plan.budget_rule {
                crate::experiment::BudgetRule::Matched => {
                    " (MAUPG and MAPPO; budget rule `matched`: each scenario's MADDPG run gets as \
                     many env steps of its scenario as the same seed's MAUPG run received of it)"
                }
                crate::experiment::BudgetRule::Equal => " (every run; budget rule `equal`)",
            },
            r.plan.episodes
        )?;
        writeln!(
            md,
            "- Error bars: 95% CI of the mean over seeds (Student t); where only one seed is in, \
             the CI over that seed's episodes.\n"
        )?;
        Ok(())
    }

    /// The training configuration's changes from SPEC, and the config file's notes on why.
    fn configuration(&self, md: &mut String) -> Result<()> {
        let plan = &self.r.plan;
        let changed = changed_defaults(&plan.config);
        writeln!(md, "## Training configuration: changes from SPEC\n")?;
        if changed.is_empty() {
            writeln!(md, "None: the SPEC/reference defaults.\n")?;
        } else {
            writeln!(md, "| key | SPEC default | here |\n|---|---|---|")?;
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

    /// Experiment 2's table: every method per scenario, and the claim's verdict per row.
    fn experiment2(&self, md: &mut String) -> Result<Claim2> {
        writeln!(
            md,
            "## Experiment 2: MAUPG vs scenario-specific MADDPG vs QLB (and universal MAPPO)\n"
        )?;
        writeln!(md, "![comparison](comparison.png)\n")?;
        writeln!(
            md,
            "| scenario | {} | MAUPG < QLB (CIs apart) | MAUPG <= MADDPG (own) | MAPPO < QLB (CIs apart) |",
            METHODS.iter().map(|m| m.to_uppercase()).collect::<Vec<_>>().join(" | ")
        )?;
        writeln!(md, "|---|{}---|---|---|", "---|".repeat(METHODS.len()))?;
        let mut c = Claim2 {
            beats_qlb: 0,
            not_worse_than_maddpg: 0,
            mappo_beats_qlb: 0,
            lines: Vec::new(),
        };
        for name in &self.names {
            let s: Vec<Option<Stat>> = METHODS.iter().map(|m| self.r.method(m, name)).collect();
            let cells: Vec<String> =
                s.iter().map(|x| x.map(|x| x.show()).unwrap_or("-".into())).collect();
            let mappo_vs_qlb = match (s[1], s[3]) {
                (Some(p), Some(q)) => {
                    c.mappo_beats_qlb += p.clearly_below(&q) as usize;
                    yes_no(p.clearly_below(&q))
                }
                _ => "-",
            };
            let (vs_qlb, vs_own) = match (s[0], s[2], s[3]) {
                (Some(u), Some(d), Some(q)) => {
                    let a = u.clearly_below(&q);
                    let b = !d.clearly_below(&u);
                    c.beats_qlb += a as usize;
                    c.not_worse_than_maddpg += b as usize;
                    c.lines.push(format!(
                        "{name}: MAUPG {:.4} vs QLB {:.4} ({:+.0}%), vs MADDPG (own) {:.4} ({:+.0}%)",
                        u.mean,
                        q.mean,
                        100.0 * (u.mean / q.mean - 1.0),
                        d.mean,
                        100.0 * (u.mean / d.mean - 1.0)
                    ));
                    (yes_no(a), if b { "yes" } else { "no (MADDPG CI-below)" })
                }
                _ => ("-", "-"),
            };
            writeln!(
                md,
                "| {name} | {} | {vs_qlb} | {vs_own} | {mappo_vs_qlb} |",
                cells.join(" | ")
            )?;
        }
        writeln!(
            md,
            "\n\"MAUPG <= MADDPG (own)\" is yes unless MADDPG's CI lies entirely below MAUPG's.\n"
        )?;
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
                        let own = match method {
                            "maddpg (own)" => format!("maddpg-{sc}"),
                            m => m.to_string(),
                        };
                        let (rt, q, none) = (
                            cell(&own, sc, seed)?,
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
    /// probability that MAUPG improves on each other method.
    fn aggregates(&self, md: &mut String) -> Result<()> {
        let methods = ["maupg", "mappo", "maddpg (own)"];
        let scores: Vec<(&str, Scores)> =
            methods.iter().map(|m| (*m, self.scores(m))).filter(|(_, s)| !s.is_empty()).collect();
        if scores.is_empty() {
            return Ok(());
        }
        writeln!(
            md,
            "### Aggregates over seeds and scenarios (rliable's statistics)
"
        )?;
        writeln!(
            md,
            "Score = (RT_none - RT) / (RT_none - RT_QLB) per seed and scenario on the same episodes \
             (no bodyguards 0, QLB 1, higher is better); stratified bootstrap 95% CIs, 50,000 \
             replications (`bodyguard compare` computes the same).\n"
        )?;
        writeln!(md, "| method | seeds | IQM [95% CI] | mean [95% CI] | median [95% CI] | share of seed-scenarios above QLB |")?;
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
            for (k, (m, s)) in scores.iter().enumerate().filter(|(_, (m, _))| *m != "maupg") {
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
            "| scenario | method | {} |",
            seeds.iter().map(|s| format!("seed {s}")).collect::<Vec<_>>().join(" | ")
        )?;
        writeln!(md, "|---|---|{}", "---|".repeat(seeds.len()))?;
        for name in &self.names {
            for m in METHODS {
                let c = match m {
                    "maddpg (own)" => format!("maddpg-{name}"),
                    other => other.to_string(),
                };
                let cells = self.r.cells.get(&(c, name.clone()));
                let row: Vec<String> = seeds
                    .iter()
                    .map(|&sd| {
                        cells
                            .and_then(|v| v.iter().find(|x| x.seed == sd))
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
        writeln!(md, "Rows: trained on; columns: evaluated on.\n")?;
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
        let mut c = Claim1 { off: 0, worse: 0, clearly: 0 };
        for (i, row) in self.matrix.iter().enumerate() {
            for (j, cell) in row.iter().enumerate() {
                let diag = &self.matrix[j][j];
                if i == j || cell.n == 0 || diag.n == 0 {
                    continue;
                }
                c.off += 1;
                c.worse += (cell.mean > diag.mean) as usize;
                c.clearly += diag.clearly_below(cell) as usize;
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
            "1. *Specialists do not transfer* (off-diagonal worse than the diagonal of its column): \
             {} of {} off-diagonal cells are worse than the diagonal, {} of them with CIs apart. {}",
            c1.worse,
            c1.off,
            c1.clearly,
            if c1.off > 0 && c1.worse == c1.off {
                "The claim holds."
            } else {
                "The claim holds only in part."
            }
        )?;
        writeln!(
            md,
            "2. *MAUPG at least as good as scenario-specific MADDPG and better than QLB, on every \
             scenario*: MAUPG is not worse than MADDPG (own) on {} of {n} scenarios and below QLB \
             with CIs apart on {} of {n}. {}",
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
             one-hot and guard index; centralised value), trained with the same budget and seeds, \
             is below QLB with CIs apart on {} of {n} scenarios.",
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

    #[test]
    fn changed_defaults_lists_only_differences() {
        let mut c = TrainConfig::default();
        c.learn.lr = 0.001;
        c.seed = 7; // set per run: not a change of defaults
        let d = changed_defaults(&c.to_toml());
        assert_eq!(d.len(), 1, "{d:?}");
        assert_eq!(d[0].0, "learn.lr");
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
