//! `bodyguard sweep`: a grid (or list) of configuration overrides x seeds under one budget, one
//! ordinary `bodyguard train` run directory per point and seed, every finished run evaluated
//! on the sweep's own held-out episodes beside QLB, ending in a table ranked by RT / QLB with
//! 95% CIs over seeds and `sweep.json`.
//!
//! Layout of `DIR`:
//! - `sweep.json`: the plan (points, seeds, budget, episodes, evaluation seed), then, as the
//!   sweep goes, every run's state and evaluation, and the ranking.
//! - `configs/<point>.toml`: the training configuration of each point (the base file with the
//!   point's keys set), as `bodyguard train --config` reads it.
//! - `runs/<point>__seed<S>/`: the runs; `logs/<point>__seed<S>.log` their output.
//! - `eval/<point>__seed<S>.json`, `eval/qlb__<point>.json`: evaluation rows.
//!
//! Each run is a child `bodyguard train` in its own process group. A rerun of the same command
//! skips a run only when its `summary.json` says it trained its whole budget
//! (`budget_spent`), continues one with a checkpoint (`train --resume`), and starts again one
//! cut short before its first checkpoint (kept aside). SIGINT or SIGTERM to the sweep is passed
//! to every running child, which checkpoints and stops; the sweep then stops too.

use anyhow::{bail, Context, Result};
use bodyguard_actor::control::ControllerKind;
use bodyguard_actor::eval::{self, EvalRow, Evaluee};
use bodyguard_actor::policy::PolicyController;
use bodyguard_actor::stats::mean_ci95;
use bodyguard_run::files::{read_json, write_atomic};
use bodyguard_run::progress::{Progress, Unit};
use bodyguard_shared::{Budget, TrainConfig, SCENARIO_NAMES};
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicI32, Ordering};
use std::time::{Duration, Instant};

/// The default episode seed of a sweep's evaluation: apart from every training seed, from
/// `train`'s own final table (seed + 1) and from `experiment paper`'s (1,000,000 + seed).
pub const SWEEP_EVAL_SEED: u64 = 3_000_000;

/// One point of the grid: configuration keys (dotted, `learn.bc_coef`) and their values.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Point {
    /// Directory-safe name, unique in the sweep (`learn.bc_coef=5`, or the file's `name`).
    pub name: String,
    /// The keys set, in order, with their TOML values.
    pub set: Vec<(String, toml::Value)>,
}

/// What a sweep directory was started with; a rerun must agree with it (more seeds extend it).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Plan {
    /// The points, in grid order.
    pub points: Vec<Point>,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Every run's budget (`10m`, `500k`).
    pub budget: String,
    /// Evaluation episodes per scenario trained on.
    pub episodes: u64,
    /// Episode seed of the evaluation (the same episodes for every run and for QLB).
    pub eval_seed: u64,
    /// The base configuration file's TOML (empty: the defaults).
    pub base: String,
}

/// A sweep as a TOML file (`--file`); flags override its keys.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// `10m`, `500k`.
    pub budget: Option<String>,
    /// `1-3`, `1,4,7`, or a list.
    pub seeds: Option<toml::Value>,
    /// Evaluation episodes per scenario.
    pub episodes: Option<u64>,
    /// Evaluation episode seed.
    pub eval_seed: Option<u64>,
    /// Runs at a time.
    pub parallel: Option<usize>,
    /// Base configuration file, relative to the sweep file.
    pub config: Option<PathBuf>,
    /// The grid: each key with its values; the points are their product.
    #[serde(default)]
    pub grid: toml::Table,
    /// Points given one by one (beside the grid's).
    #[serde(default)]
    pub points: Vec<FilePoint>,
}

/// One point of `[[points]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilePoint {
    /// Its name (default: from its keys).
    pub name: Option<String>,
    /// Dotted keys and their values.
    pub set: toml::Table,
}

/// `bodyguard sweep`'s inputs, resolved.
pub struct SweepArgs {
    /// Output directory.
    pub out: PathBuf,
    /// The plan.
    pub plan: Plan,
    /// Runs at a time.
    pub parallel: usize,
    /// The `bodyguard` binary the runs are (this one).
    pub exe: PathBuf,
    /// Print the ranking as JSON.
    pub json: bool,
}

/// `1-3`, `1,4,7` or `2`.
pub fn parse_seeds(s: &str) -> Result<Vec<u64>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad = || anyhow::anyhow!("invalid seeds `{s}`: expected `1-3`, `1,4,7` or `2`");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u64, u64) =
                    (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
                if b < a {
                    return Err(bad());
                }
                out.extend(a..=b);
            }
            None => out.push(part.parse().map_err(|_| bad())?),
        }
    }
    if out.is_empty() {
        bail!("no seeds in `{s}`");
    }
    let mut seen = std::collections::HashSet::new();
    if let Some(d) = out.iter().find(|&&x| !seen.insert(x)) {
        bail!("seed {d} given twice in `{s}`");
    }
    Ok(out)
}

/// A seeds value of the sweep file: a string as `--seeds` takes it, or a list of integers.
pub fn seeds_of(v: &toml::Value) -> Result<Vec<u64>> {
    match v {
        toml::Value::String(s) => parse_seeds(s),
        toml::Value::Integer(i) => parse_seeds(&i.to_string()),
        toml::Value::Array(a) => {
            let s: Vec<String> = a.iter().map(|x| x.to_string()).collect();
            parse_seeds(&s.join(","))
        }
        _ => bail!("seeds must be a string (`1-3`) or a list of integers"),
    }
}

/// One value as TOML: a TOML literal (`5`, `1e-4`, `true`, `"a,b"`), else a bare string.
fn value_of(raw: &str) -> toml::Value {
    let raw = raw.trim();
    toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()))
}

/// Split `a,b,"c,d",[1,2]` at the commas outside quotes and brackets.
fn split_values(s: &str) -> Vec<String> {
    let (mut out, mut cur, mut depth, mut quote) = (Vec::new(), String::new(), 0i32, None);
    for c in s.chars() {
        match (c, quote) {
            ('"' | '\'', None) => quote = Some(c),
            (q, Some(open)) if q == open => quote = None,
            ('[' | '{', None) => depth += 1,
            (']' | '}', None) => depth -= 1,
            (',', None) if depth == 0 => {
                out.push(std::mem::take(&mut cur));
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    out.push(cur);
    out
}

/// `--set KEY=V1,V2,...`: the key and its values.
pub fn parse_set(s: &str) -> Result<(String, Vec<toml::Value>)> {
    let (k, v) = s.split_once('=').with_context(|| {
        format!("--set {s}: expected KEY=VALUE[,VALUE...] (learn.bc_coef=5,10)")
    })?;
    let k = k.trim();
    if k.is_empty() || !k.split('.').all(|p| !p.is_empty()) {
        bail!("--set {s}: `{k}` is not a config key (dotted: learn.bc_coef, sim.max_steps)");
    }
    let values: Vec<toml::Value> = split_values(v).iter().map(|x| value_of(x)).collect();
    Ok((k.to_string(), values))
}

/// A value as it reads in a point's name.
fn show(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        v => v.to_string(),
    }
}

/// A name safe as a file name: letters, digits and `.=+-_,`; anything else becomes `_`.
fn safe_name(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_ascii_alphanumeric() || ".=+-_,".contains(c) { c } else { '_' })
        .collect()
}

fn point_named(name: Option<String>, set: Vec<(String, toml::Value)>) -> Point {
    let auto = || {
        let parts: Vec<String> = set.iter().map(|(k, v)| format!("{k}={}", show(v))).collect();
        if parts.is_empty() {
            "base".to_string()
        } else {
            parts.join(",")
        }
    };
    Point { name: safe_name(&name.unwrap_or_else(auto)), set }
}

/// The grid's points: the product of every key's values, in the keys' order (the last key
/// varies fastest), then the listed points. None at all: one point, the base configuration.
pub fn points(grid: &[(String, Vec<toml::Value>)], listed: Vec<FilePoint>) -> Result<Vec<Point>> {
    let mut pts: Vec<Vec<(String, toml::Value)>> = vec![Vec::new()];
    for (k, values) in grid {
        if values.is_empty() {
            bail!("`{k}` has no values");
        }
        pts = pts
            .into_iter()
            .flat_map(|p| {
                values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push((k.clone(), v.clone()));
                    q
                })
            })
            .collect();
    }
    let mut out: Vec<Point> = if grid.is_empty() && !listed.is_empty() {
        Vec::new()
    } else {
        pts.into_iter().map(|set| point_named(None, set)).collect()
    };
    for p in listed {
        let mut set = Vec::new();
        flatten("", p.set, &mut set);
        out.push(point_named(p.name, set));
    }
    let mut seen = std::collections::HashSet::new();
    if let Some(p) = out.iter().find(|p| !seen.insert(p.name.clone())) {
        bail!("two points of the sweep are both named `{}`", p.name);
    }
    Ok(out)
}

/// A point's `set` as dotted keys: `{ learn = { bc_coef = 5 } }` and `{ "learn.bc_coef" = 5 }`
/// both set `learn.bc_coef` (a section is never replaced whole).
fn flatten(prefix: &str, t: toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() { k } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(inner) => flatten(&key, inner, out),
            v => out.push((key, v)),
        }
    }
}

/// Set the dotted `key` of `table` to `value`, creating sections on the way.
fn set_key(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<()> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, path) = parts.split_last().expect("a key has a part");
    let mut t = table;
    for p in path {
        let e = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = e.as_table_mut().with_context(|| format!("`{key}`: `{p}` is not a section"))?;
    }
    t.insert(last.to_string(), value);
    Ok(())
}

/// A point's training configuration: the base TOML with the point's keys set. Checked as
/// `bodyguard train --config` will read it, so a bad key fails here, before any run.
pub fn point_config(base: &str, p: &Point) -> Result<String> {
    let mut t: toml::Table = toml::from_str(base).context("the base configuration")?;
    for (k, v) in &p.set {
        set_key(&mut t, k, v.clone())?;
    }
    let text = toml::to_string(&t)?;
    let tmp = tempfile::NamedTempFile::new()?;
    std::fs::write(tmp.path(), &text)?;
    let cfg = TrainConfig::load(tmp.path()).with_context(|| format!("point `{}`", p.name))?;
    cfg.validate().with_context(|| format!("point `{}`", p.name))?;
    Ok(text)
}

fn check_plan(dir: &Path, plan: &Plan) -> Result<()> {
    let path = dir.join("sweep.json");
    if !path.exists() {
        return Ok(());
    }
    let old: Plan = serde_json::from_value(read_json::<serde_json::Value>(&path)?["plan"].clone())
        .with_context(|| format!("{} has no valid plan", path.display()))?;
    let mut diffs = Vec::new();
    if old.points != plan.points {
        diffs.push("other points".to_string());
    }
    if old.budget != plan.budget {
        diffs.push(format!("--budget {} (now {})", old.budget, plan.budget));
    }
    if old.episodes != plan.episodes {
        diffs.push(format!("--episodes {} (now {})", old.episodes, plan.episodes));
    }
    if old.eval_seed != plan.eval_seed {
        diffs.push(format!("--eval-seed {} (now {})", old.eval_seed, plan.eval_seed));
    }
    if old.base != plan.base {
        diffs.push("another base configuration".into());
    }
    if !diffs.is_empty() {
        bail!(
            "{} holds a sweep started with {}; rerun with the same arguments to continue it, \
             or choose another --out",
            dir.display(),
            diffs.join(", ")
        );
    }
    Ok(())
}

/// One run of the sweep.
#[derive(Debug, Clone)]
struct RunId {
    point: usize,
    seed: u64,
    name: String,
}

/// Where a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
enum State {
    /// Its summary says its whole budget is trained.
    Done,
    /// Stopped by a signal (its checkpoint kept): the next run of the command continues it.
    Interrupted,
    /// Its `bodyguard train` failed (see its log).
    Failed,
    /// Not started.
    Pending,
}

/// Did the run in `dir` train its whole `budget`? Its final summary says so.
fn spent(dir: &Path, budget: &str) -> bool {
    read_json::<serde_json::Value>(&dir.join("summary.json")).is_ok_and(|s| {
        s["budget_spent"].as_bool() == Some(true)
            && s["budget"].as_str().and_then(|b| Budget::parse(b).ok())
                == Budget::parse(budget).ok()
    })
}

/// The signal the sweep got (0: none), set by its handler.
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::SeqCst);
}

fn catch_signals() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
        unsafe { libc::signal(sig, on_signal as *const () as libc::sighandler_t) };
    }
}

/// Start run `r`: fresh, or continuing its checkpoint.
fn spawn(a: &SweepArgs, r: &RunId, progress: &Progress) -> Result<Child> {
    let dir = a.out.join("runs").join(&r.name);
    let resume = bodyguard_run::train::resumable(&dir);
    if dir.exists() && !resume {
        let aside = bodyguard_run::train::set_aside(&dir)?;
        progress.println(&format!("sweep: kept the unfinished attempt as {}", aside.display()));
    }
    let log_path = a.out.join("logs").join(format!("{}.log", r.name));
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("cannot open {}", log_path.display()))?;
    let mut c = Command::new(&a.exe);
    c.arg("train");
    if resume {
        c.arg("--resume").arg(&dir);
    } else {
        let cfg = a.out.join("configs").join(format!("{}.toml", a.plan.points[r.point].name));
        c.arg("--config").arg(cfg).args(["--seed", &r.seed.to_string()]).arg("--run-dir").arg(&dir);
    }
    c.args(["--budget", &a.plan.budget, "--no-eval"]);
    c.stdin(Stdio::null()).stdout(log.try_clone()?).stderr(log);
    // Its own process group: a terminal's Ctrl-C reaches the sweep, which passes it on once.
    std::os::unix::process::CommandExt::process_group(&mut c, 0);
    let child = c.spawn().with_context(|| format!("cannot start {}", a.exe.display()))?;
    progress.println(&format!(
        "sweep: {} {} (budget {}, log {})",
        if resume { "continuing" } else { "training" },
        r.name,
        a.plan.budget,
        log_path.display()
    ));
    Ok(child)
}

/// The evaluation rows of run `r` (trained scenarios), on disk or made now.
fn run_rows(a: &SweepArgs, r: &RunId) -> Result<Vec<EvalRow>> {
    let path = a.out.join("eval").join(format!("{}.json", r.name));
    if let Ok(rows) = read_json::<Vec<Row>>(&path) {
        return Ok(rows.into_iter().map(Row::into_eval).collect());
    }
    let dir = a.out.join("runs").join(&r.name);
    let mut p = PolicyController::load(&dir)
        .with_context(|| format!("loading the policy of {}", dir.display()))?;
    let sim = p.meta.sim.clone();
    let scenarios = scenario_ids(&p.meta.scenarios)?;
    let label = p.label();
    let rows: Vec<EvalRow> = scenarios
        .iter()
        .map(|&s| {
            eval::evaluate(
                s,
                Evaluee::Policy(&mut p),
                &label,
                a.plan.episodes,
                a.plan.eval_seed,
                &sim,
            )
        })
        .collect();
    let out: Vec<Row> = rows.iter().map(Row::of).collect();
    write_atomic(&path, serde_json::to_string_pretty(&out)?.as_bytes())?;
    Ok(rows)
}

/// QLB's rows on the same episodes, in point `p`'s simulator (a point may change it).
fn qlb_rows(
    a: &SweepArgs,
    p: usize,
    sim: &bodyguard_shared::SimConfig,
    scenarios: &[usize],
) -> Result<Vec<EvalRow>> {
    let path = a.out.join("eval").join(format!("qlb__{}.json", a.plan.points[p].name));
    let mut have: Vec<Row> = read_json(&path).unwrap_or_default();
    let mut changed = false;
    for &s in scenarios {
        if !have.iter().any(|r| r.scenario == SCENARIO_NAMES[s]) {
            let kind = Evaluee::Scripted(ControllerKind::Qlb);
            have.push(Row::of(&eval::evaluate(
                s,
                kind,
                "qlb",
                a.plan.episodes,
                a.plan.eval_seed,
                sim,
            )));
            changed = true;
        }
    }
    if changed {
        write_atomic(&path, serde_json::to_string_pretty(&have)?.as_bytes())?;
    }
    Ok(have.into_iter().map(Row::into_eval).collect())
}

fn scenario_ids(names: &[String]) -> Result<Vec<usize>> {
    names
        .iter()
        .map(|n| bodyguard_shared::scenario::scenario_id(n).map_err(anyhow::Error::from))
        .collect()
}

/// An evaluation row as the sweep stores it.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Row {
    scenario: String,
    controller: String,
    episodes: u64,
    ci_units: u64,
    avg_rt: f64,
    avg_rt_ci95: f64,
    avg_tt: f64,
    goal_reached: f64,
    mean_return: f64,
}

impl Row {
    fn of(r: &EvalRow) -> Self {
        Row {
            scenario: r.scenario.clone(),
            controller: r.controller.clone(),
            episodes: r.episodes,
            ci_units: r.ci_units,
            avg_rt: r.avg_rt,
            avg_rt_ci95: r.avg_rt_ci95,
            avg_tt: r.avg_tt,
            goal_reached: r.goal_reached,
            mean_return: r.mean_return,
        }
    }

    fn into_eval(self) -> EvalRow {
        EvalRow {
            scenario: self.scenario,
            controller: self.controller,
            episodes: self.episodes,
            ci_units: self.ci_units,
            avg_rt: self.avg_rt,
            avg_rt_ci95: self.avg_rt_ci95,
            avg_tt: self.avg_tt,
            goal_reached: self.goal_reached,
            mean_return: self.mean_return,
            ..EvalRow::default()
        }
    }
}

/// One point's line of the ranking.
#[derive(Debug, Clone, Serialize)]
pub struct Ranked {
    /// The point's name.
    pub point: String,
    /// Seeds finished and evaluated.
    pub seeds: usize,
    /// Mean over seeds of the mean over scenarios of RT / QLB's RT (lower is better).
    pub rt_over_qlb: f64,
    /// Its 95% CI half-width over seeds.
    pub rt_over_qlb_ci95: f64,
    /// Per scenario: mean RT over seeds and its 95% CI half-width, and QLB's RT.
    pub scenarios: BTreeMap<String, (f64, f64, f64)>,
}

/// Rank the points by RT / QLB (the mean over scenarios, per seed; then over seeds).
fn rank(per_run: &[(usize, Vec<EvalRow>, Vec<EvalRow>)], plan: &Plan) -> Vec<Ranked> {
    let mut out: Vec<Ranked> = Vec::new();
    for (pi, p) in plan.points.iter().enumerate() {
        let runs: Vec<&(usize, Vec<EvalRow>, Vec<EvalRow>)> =
            per_run.iter().filter(|r| r.0 == pi).collect();
        if runs.is_empty() {
            continue;
        }
        let ratio = |rows: &[EvalRow], qlb: &[EvalRow]| -> f64 {
            let r: Vec<f64> = rows
                .iter()
                .filter_map(|r| {
                    let q = qlb.iter().find(|q| q.scenario == r.scenario)?;
                    Some(r.avg_rt / q.avg_rt.max(1e-12))
                })
                .collect();
            r.iter().sum::<f64>() / r.len().max(1) as f64
        };
        let ratios: Vec<f64> = runs.iter().map(|r| ratio(&r.1, &r.2)).collect();
        let (m, ci) = mean_ci95(&ratios);
        let mut scenarios = BTreeMap::new();
        for row in &runs[0].1 {
            let rts: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.1.iter().find(|x| x.scenario == row.scenario).map(|x| x.avg_rt))
                .collect();
            let q = runs[0]
                .2
                .iter()
                .find(|q| q.scenario == row.scenario)
                .map_or(f64::NAN, |q| q.avg_rt);
            let (rm, rci) = mean_ci95(&rts);
            scenarios.insert(row.scenario.clone(), (rm, rci, q));
        }
        out.push(Ranked {
            point: p.name.clone(),
            seeds: runs.len(),
            rt_over_qlb: m,
            rt_over_qlb_ci95: ci,
            scenarios,
        });
    }
    out.sort_by(|a, b| a.rt_over_qlb.total_cmp(&b.rt_over_qlb));
    out
}

/// The ranking as a table.
pub fn table(ranked: &[Ranked], plan: &Plan) -> String {
    let ci = |c: f64| if c.is_finite() { format!("{c:.4}") } else { "-".into() };
    let mut scen: Vec<String> = ranked.iter().flat_map(|r| r.scenarios.keys().cloned()).collect();
    scen.sort_by_key(|s| SCENARIO_NAMES.iter().position(|n| n == s));
    scen.dedup();
    let mut head: Vec<String> =
        ["rank", "point", "seeds", "RT / QLB (95% CI)"].map(String::from).to_vec();
    head.extend(scen.iter().map(|s| format!("{s} RT (QLB)")));
    let body: Vec<Vec<String>> = ranked
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let mut row = vec![
                (i + 1).to_string(),
                r.point.clone(),
                format!("{}/{}", r.seeds, plan.seeds.len()),
                format!("{:.3} ± {}", r.rt_over_qlb, ci(r.rt_over_qlb_ci95)),
            ];
            row.extend(scen.iter().map(|s| match r.scenarios.get(s) {
                Some((m, c, q)) => format!("{m:.4} ± {} ({q:.4})", ci(*c)),
                None => "-".into(),
            }));
            row
        })
        .collect();
    let head: Vec<&str> = head.iter().map(String::as_str).collect();
    format!(
        "{}\n{} episodes per scenario of episode seed {}; budget {} per run; CIs over seeds\n",
        bodyguard_run::table::render(&head, &body).trim_end(),
        plan.episodes,
        plan.eval_seed,
        plan.budget
    )
}

/// Run (or continue) the sweep; print its ranking.
pub fn sweep(a: SweepArgs) -> Result<()> {
    let plan = &a.plan;
    Budget::parse(&plan.budget)?;
    if plan.episodes == 0 || a.parallel == 0 {
        bail!("--episodes and --parallel must be at least 1");
    }
    check_plan(&a.out, plan)?;
    // Every point's configuration checked before anything is written or run.
    let texts: Vec<String> =
        plan.points.iter().map(|p| point_config(&plan.base, p)).collect::<Result<_>>()?;
    for d in ["configs", "runs", "logs", "eval"] {
        std::fs::create_dir_all(a.out.join(d))
            .with_context(|| format!("cannot create {}", a.out.join(d).display()))?;
    }
    let doc_path = a.out.join("sweep.json");
    if !doc_path.exists() {
        let doc = json!({ "plan": plan, "runs": [], "ranking": [] });
        write_atomic(&doc_path, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    for (p, text) in plan.points.iter().zip(&texts) {
        write_atomic(&a.out.join("configs").join(format!("{}.toml", p.name)), text.as_bytes())?;
    }
    let runs: Vec<RunId> = plan
        .points
        .iter()
        .enumerate()
        .flat_map(|(pi, p)| {
            plan.seeds.iter().map(move |&seed| RunId {
                point: pi,
                seed,
                name: format!("{}__seed{seed}", p.name),
            })
        })
        .collect();
    let mut state: Vec<State> = runs
        .iter()
        .map(|r| {
            if spent(&a.out.join("runs").join(&r.name), &plan.budget) {
                State::Done
            } else {
                State::Pending
            }
        })
        .collect();
    let skipped = state.iter().filter(|s| **s == State::Done).count();
    if skipped > 0 {
        eprintln!("sweep: {skipped} of {} runs already trained their budget: skipped", runs.len());
    }
    catch_signals();
    let progress = Progress::new(runs.len() as u64, Unit::Items, false);
    let started = Instant::now();
    let mut running: Vec<(usize, Child)> = Vec::new();
    let mut next = 0usize;
    let mut passed_on = false;
    loop {
        let sig = SIGNAL.load(Ordering::SeqCst);
        if sig != 0 && !passed_on {
            eprintln!(
                "sweep: stopping: each running run checkpoints; rerun the same command to continue"
            );
            for (_, c) in &running {
                // SAFETY: kill(2) on our own child's pid.
                unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGINT) };
            }
            passed_on = true;
        }
        while sig == 0 && running.len() < a.parallel && next < runs.len() {
            if state[next] == State::Pending {
                running.push((next, spawn(&a, &runs[next], &progress)?));
                let done = state.iter().filter(|s| **s != State::Pending).count() as u64;
                let names: Vec<&str> =
                    running.iter().map(|(k, _)| runs[*k].name.as_str()).collect();
                progress.update(done, &format!("sweep: running {}", names.join(", ")));
            }
            next += 1;
        }
        let mut i = 0;
        while i < running.len() {
            if let Some(status) = running[i].1.try_wait()? {
                let (k, _) = running.swap_remove(i);
                let dir = a.out.join("runs").join(&runs[k].name);
                state[k] = if spent(&dir, &plan.budget) {
                    State::Done
                } else if SIGNAL.load(Ordering::SeqCst) != 0 {
                    State::Interrupted
                } else {
                    progress.println(&format!(
                        "sweep: {} failed ({status}); see {}",
                        runs[k].name,
                        a.out.join("logs").join(format!("{}.log", runs[k].name)).display()
                    ));
                    State::Failed
                };
                if state[k] == State::Done {
                    eprintln!(
                        "sweep: {} done ({:.0}s into the sweep)",
                        runs[k].name,
                        started.elapsed().as_secs_f64()
                    );
                }
            } else {
                i += 1;
            }
        }
        if running.is_empty() && (next >= runs.len() || sig != 0) {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    progress.finish();

    // Evaluate what is done, rank, write sweep.json.
    let mut per_run = Vec::new();
    let mut runs_json = Vec::new();
    for (k, r) in runs.iter().enumerate() {
        let mut rows_json = serde_json::Value::Null;
        if state[k] == State::Done && SIGNAL.load(Ordering::SeqCst) == 0 {
            let rows = run_rows(&a, r)?;
            let dir = a.out.join("runs").join(&r.name);
            let meta = bodyguard_shared::checkpoint::load_meta(&dir)?;
            let ids = scenario_ids(&meta.scenarios)?;
            let qlb = qlb_rows(&a, r.point, &meta.sim, &ids)?;
            rows_json = json!(rows.iter().map(Row::of).collect::<Vec<_>>());
            per_run.push((r.point, rows, qlb));
        }
        let summary: serde_json::Value =
            read_json(&a.out.join("runs").join(&r.name).join("summary.json")).unwrap_or_default();
        runs_json.push(json!({
            "name": r.name,
            "point": plan.points[r.point].name,
            "seed": r.seed,
            "state": state[k],
            "dir": a.out.join("runs").join(&r.name),
            "training_wall_s": summary["training_wall_s"],
            "env_steps": summary["learner"]["env_steps_received"],
            "rows": rows_json,
        }));
    }
    let ranked = rank(&per_run, plan);
    let doc = json!({ "plan": plan, "runs": runs_json, "ranking": ranked });
    write_atomic(&doc_path, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    let n = |s: State| state.iter().filter(|x| **x == s).count();
    if let sig @ 1.. = SIGNAL.load(Ordering::SeqCst) {
        bail!(
            "interrupted (signal {sig}): {} of {} runs done, {} checkpointed; rerun the same command \
             to continue",
            n(State::Done),
            runs.len(),
            n(State::Interrupted)
        );
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&ranked)?);
    } else {
        print!("{}", table(&ranked, plan));
    }
    if n(State::Failed) > 0 {
        bail!(
            "{} of {} runs failed: see {}",
            n(State::Failed),
            runs.len(),
            a.out.join("logs").display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_and_values_parse_as_a_researcher_writes_them() {
        assert_eq!(parse_seeds("1-3").unwrap(), vec![1, 2, 3]);
        assert_eq!(parse_seeds("1,4,7").unwrap(), vec![1, 4, 7]);
        assert_eq!(parse_seeds("0-1,5").unwrap(), vec![0, 1, 5]);
        assert!(parse_seeds("3-1").is_err() && parse_seeds("x").is_err());
        assert!(parse_seeds("1,1").unwrap_err().to_string().contains("twice"));
        let (k, v) = parse_set("learn.bc_coef=5,10,2.5").unwrap();
        assert_eq!(k, "learn.bc_coef");
        assert_eq!(
            v,
            vec![toml::Value::Integer(5), toml::Value::Integer(10), toml::Value::Float(2.5)]
        );
        let (_, v) = parse_set(r#"scenarios="street,pie-in-the-face",all"#).unwrap();
        assert_eq!(v, vec![toml::Value::String("street,pie-in-the-face".into()), "all".into()]);
        let (_, v) = parse_set("learn.twin_critics=true,false").unwrap();
        assert_eq!(v, vec![toml::Value::Boolean(true), toml::Value::Boolean(false)]);
        assert!(parse_set("learn.bc_coef").is_err() && parse_set(".x=1").is_err());
    }

    #[test]
    fn the_grid_is_the_product_of_its_keys_and_each_point_a_checked_config() {
        let grid = vec![
            parse_set("learn.bc_coef=5,10").unwrap(),
            parse_set("sim.max_steps=100,200,300").unwrap(),
        ];
        let pts = points(&grid, Vec::new()).unwrap();
        assert_eq!(pts.len(), 6);
        assert_eq!(pts[0].name, "learn.bc_coef=5,sim.max_steps=100");
        assert_eq!(pts[5].name, "learn.bc_coef=10,sim.max_steps=300");
        let text = point_config("seed = 3\n[learn]\nhidden = 32\n", &pts[4]).unwrap();
        let t: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(t["learn"]["bc_coef"].as_integer(), Some(10));
        assert_eq!(t["learn"]["hidden"].as_integer(), Some(32), "the base's keys stay");
        assert_eq!(t["sim"]["max_steps"].as_integer(), Some(200));
        // No keys: one point, the base.
        assert_eq!(points(&[], Vec::new()).unwrap()[0].name, "base");
        // A key the config does not have, or a bad value, fails before anything runs.
        let bad = points(&[parse_set("learn.bogus=1").unwrap()], Vec::new()).unwrap();
        let e = format!("{:#}", point_config("", &bad[0]).unwrap_err());
        assert!(e.contains("learn.bogus=1") && e.contains("bogus"), "{e}");
        let bad = points(&[parse_set("sim.max_steps=-5").unwrap()], Vec::new()).unwrap();
        assert!(point_config("", &bad[0]).is_err());
        // A listed point's sections set keys, never replace the base's section.
        let set: toml::Table =
            toml::from_str("learn = { bc_coef = 2 }\n\"sim.max_steps\" = 80").unwrap();
        let p = points(&[], vec![FilePoint { name: Some("x".into()), set }]).unwrap();
        assert_eq!(p.len(), 1, "listed points alone: no base point");
        let t: toml::Table =
            toml::from_str(&point_config("[learn]\nhidden = 32\n", &p[0]).unwrap()).unwrap();
        assert_eq!(
            (t["learn"]["bc_coef"].as_integer(), t["learn"]["hidden"].as_integer()),
            (Some(2), Some(32))
        );
        assert_eq!(t["sim"]["max_steps"].as_integer(), Some(80));
        // Names are unique.
        let listed = vec![
            FilePoint { name: Some("a".into()), set: toml::Table::new() },
            FilePoint { name: Some("a".into()), set: toml::Table::new() },
        ];
        assert!(points(&[], listed).unwrap_err().to_string().contains("both named `a`"));
    }

    #[test]
    fn a_run_is_done_only_when_its_summary_says_its_whole_budget_was_trained() {
        let d = tempfile::tempdir().unwrap();
        let s = |v: serde_json::Value| {
            std::fs::write(d.path().join("summary.json"), v.to_string()).unwrap()
        };
        assert!(!spent(d.path(), "2m"), "no summary");
        s(json!({"running": true, "training_wall_s": 130.0}));
        assert!(!spent(d.path(), "2m"), "a live summary");
        s(json!({"budget": "2m", "budget_spent": false}));
        assert!(!spent(d.path(), "2m"), "interrupted");
        s(json!({"budget": "120s", "budget_spent": true}));
        assert!(spent(d.path(), "2m"), "the same budget, written otherwise");
        assert!(!spent(d.path(), "3m"), "a longer budget asked for now");
    }

    #[test]
    fn points_rank_by_rt_over_qlb_with_cis_over_seeds() {
        let row =
            |s: &str, rt: f64| EvalRow { scenario: s.into(), avg_rt: rt, ..EvalRow::default() };
        let qlb = vec![row("street", 0.1), row("pie-in-the-face", 0.2)];
        let plan = Plan {
            points: vec![
                Point { name: "a".into(), set: vec![] },
                Point { name: "b".into(), set: vec![] },
            ],
            seeds: vec![1, 2],
            budget: "1m".into(),
            episodes: 10,
            eval_seed: SWEEP_EVAL_SEED,
            base: String::new(),
        };
        let per_run = vec![
            (0, vec![row("street", 0.1), row("pie-in-the-face", 0.2)], qlb.clone()),
            (0, vec![row("street", 0.2), row("pie-in-the-face", 0.4)], qlb.clone()),
            (1, vec![row("street", 0.05), row("pie-in-the-face", 0.1)], qlb.clone()),
        ];
        let r = rank(&per_run, &plan);
        assert_eq!(r[0].point, "b");
        assert!((r[0].rt_over_qlb - 0.5).abs() < 1e-12 && r[0].rt_over_qlb_ci95.is_infinite());
        assert!((r[1].rt_over_qlb - 1.5).abs() < 1e-12 && r[1].seeds == 2);
        assert!((r[1].scenarios["street"].0 - 0.15).abs() < 1e-12);
        let t = table(&r, &plan);
        assert!(t.contains("1/2") && t.contains("2/2") && t.contains("0.500 ± -"), "{t}");
    }
}
