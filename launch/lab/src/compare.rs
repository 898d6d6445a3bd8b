//! `bodyguard compare`: trained teams of several methods (each a set of runs, one per seed) on
//! the same held-out episodes, with the statistics of rliable (Agarwal et al., "Deep RL at the
//! Edge of the Statistical Precipice", NeurIPS 2021): per-cell means with 95% CIs over seeds
//! and over episodes; baseline-normalised scores; the interquartile mean, mean and median with
//! stratified bootstrap CIs; performance profiles; probabilities of improvement. Output: two
//! tables, `compare.json`, `marl_eval.json` (the raw layout of InstaDeep's marl-eval) and
//! `profile.png`.
//!
//! A score normalises a run's average residual threat on a scenario between no bodyguards
//! (0) and the baseline (1, QLB by default): `(RT_none - RT) / (RT_none - RT_baseline)`, so
//! higher is better and above 1 beats the baseline, as rliable's functions expect. The
//! statistics here are rliable's, checked against rliable 1.2.0's own figures on the fixture
//! `launch/lab/fixtures/rliable.json` (point estimates exactly; bootstrap intervals up to Monte
//! Carlo error).

use anyhow::{bail, Context, Result};
use bodyguard_actor::control::{scripted, ControllerKind};
use bodyguard_actor::eval::{self, controller_seed, EvalRow};
use bodyguard_actor::policy::PolicyController;
use bodyguard_actor::stats::mean_ci95;
use bodyguard_run::files::write_atomic;
use bodyguard_shared::{SimConfig, SCENARIO_NAMES};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Scores of one method: `[run][task]`.
pub type Scores = Vec<Vec<f64>>;

/// Interquartile mean over every run and task: scipy's `trim_mean(proportiontocut=0.25)` of
/// the flattened scores (`rliable.metrics.aggregate_iqm`).
pub fn iqm(s: &[Vec<f64>]) -> f64 {
    let mut v: Vec<f64> = s.iter().flatten().copied().collect();
    v.sort_by(f64::total_cmp);
    let cut = v.len() / 4;
    let kept = &v[cut..v.len() - cut];
    kept.iter().sum::<f64>() / kept.len() as f64
}

fn task_means(s: &[Vec<f64>]) -> Vec<f64> {
    let tasks = s.first().map_or(0, Vec::len);
    (0..tasks).map(|t| s.iter().map(|r| r[t]).sum::<f64>() / s.len() as f64).collect()
}

/// Mean over tasks of the mean over runs (`aggregate_mean`).
pub fn mean(s: &[Vec<f64>]) -> f64 {
    let m = task_means(s);
    m.iter().sum::<f64>() / m.len() as f64
}

/// Median over tasks of the mean over runs (`aggregate_median`).
pub fn median(s: &[Vec<f64>]) -> f64 {
    let mut m = task_means(s);
    m.sort_by(f64::total_cmp);
    let n = m.len();
    if n % 2 == 1 {
        m[n / 2]
    } else {
        (m[n / 2 - 1] + m[n / 2]) / 2.0
    }
}

/// P(X > Y), averaged over tasks: per task the Mann-Whitney U of X's runs against Y's over
/// the pairs (ties count a half), 0.5 where both are identical
/// (`probability_of_improvement`).
pub fn probability_of_improvement(x: &[Vec<f64>], y: &[Vec<f64>]) -> f64 {
    let tasks = x[0].len();
    let mut total = 0.0;
    for t in 0..tasks {
        let (xs, ys): (Vec<f64>, Vec<f64>) =
            (x.iter().map(|r| r[t]).collect(), y.iter().map(|r| r[t]).collect());
        if xs == ys {
            total += 0.5;
            continue;
        }
        let mut u = 0.0;
        for a in &xs {
            for b in &ys {
                u += if a > b {
                    1.0
                } else if a == b {
                    0.5
                } else {
                    0.0
                };
            }
        }
        total += u / (xs.len() * ys.len()) as f64;
    }
    total / tasks as f64
}

/// The fraction of all run-task scores above each `tau` (`run_score_deviation`).
pub fn profile(s: &[Vec<f64>], taus: &[f64]) -> Vec<f64> {
    let all: Vec<f64> = s.iter().flatten().copied().collect();
    taus.iter().map(|&t| all.iter().filter(|&&x| x > t).count() as f64 / all.len() as f64).collect()
}

/// numpy's default (linear) percentile of sorted values, `q` in 0..=100.
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let pos = q / 100.0 * (sorted.len() - 1) as f64;
    let (lo, frac) = (pos.floor() as usize, pos - pos.floor());
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (sorted[hi] - sorted[lo]) * frac
}

/// Percentile 95% intervals of `f` over `reps` stratified bootstrap resamples of `s`: each
/// task's runs drawn with replacement, independently per task (rliable's
/// `StratifiedBootstrap`, `method='percentile'`). One interval per output of `f`.
pub fn stratified_ci(
    s: &[Vec<f64>],
    f: impl Fn(&[Vec<f64>]) -> Vec<f64>,
    reps: usize,
    seed: u64,
) -> Vec<(f64, f64)> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let (runs, tasks) = (s.len(), s[0].len());
    let mut draw = vec![vec![0.0; tasks]; runs];
    let mut stats: Vec<Vec<f64>> = Vec::new();
    for _ in 0..reps {
        for row in draw.iter_mut() {
            for (t, x) in row.iter_mut().enumerate() {
                *x = s[rng.random_range(0..runs)][t];
            }
        }
        let out = f(&draw);
        if stats.is_empty() {
            stats = vec![Vec::with_capacity(reps); out.len()];
        }
        for (k, v) in out.into_iter().enumerate() {
            stats[k].push(v);
        }
    }
    stats
        .into_iter()
        .map(|mut v| {
            v.sort_by(f64::total_cmp);
            (percentile(&v, 2.5), percentile(&v, 97.5))
        })
        .collect()
}

/// The 95% interval of P(X > Y): X's and Y's runs resampled independently, per task
/// (rliable's `StratifiedIndependentBootstrap`).
pub fn poi_ci(x: &[Vec<f64>], y: &[Vec<f64>], reps: usize, seed: u64) -> (f64, f64) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let tasks = x[0].len();
    let mut dx = x.to_vec();
    let mut dy = y.to_vec();
    let mut v = Vec::with_capacity(reps);
    for _ in 0..reps {
        for (d, s) in [(&mut dx, x), (&mut dy, y)] {
            for row in d.iter_mut() {
                for (t, cell) in row.iter_mut().enumerate().take(tasks) {
                    *cell = s[rng.random_range(0..s.len())][t];
                }
            }
        }
        v.push(probability_of_improvement(&dx, &dy));
    }
    v.sort_by(f64::total_cmp);
    (percentile(&v, 2.5), percentile(&v, 97.5))
}

/// One method: a name and its runs (one per seed).
#[derive(Debug, Clone)]
pub struct Method {
    /// Its name in the tables.
    pub name: String,
    /// Its run directories.
    pub runs: Vec<PathBuf>,
}

/// `NAME=RUN[,RUN...]`, or a bare `RUN` (its folder's name, one run).
pub fn parse_method(s: &str) -> Result<Method> {
    let (name, runs) = match s.split_once('=') {
        Some((n, r)) => (n.trim().to_string(), r),
        None => {
            let p = Path::new(s.trim_end_matches('/'));
            let n = p.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
            (n, s)
        }
    };
    let runs: Vec<PathBuf> = runs.split(',').filter(|r| !r.is_empty()).map(PathBuf::from).collect();
    if name.is_empty() || runs.is_empty() {
        bail!("`{s}`: expected NAME=RUN_DIR[,RUN_DIR...] or a run directory");
    }
    Ok(Method { name, runs })
}

/// `bodyguard compare`'s inputs.
pub struct CompareArgs {
    /// The methods.
    pub methods: Vec<Method>,
    /// Scenario ids: the tasks.
    pub scenarios: Vec<usize>,
    /// The reference at score 1 (`qlb` or `random`); no bodyguards is 0.
    pub baseline: ControllerKind,
    /// Episodes per run and scenario.
    pub episodes: u64,
    /// Their episode seed.
    pub eval_seed: u64,
    /// Bootstrap replications.
    pub reps: usize,
    /// Where compare.json, marl_eval.json and profile.png go.
    pub out: Option<PathBuf>,
}

/// One cell: a method on a scenario, over its runs.
#[derive(Debug, Clone, Serialize)]
pub struct CellStats {
    /// Method.
    pub method: String,
    /// Scenario.
    pub scenario: String,
    /// Runs (seeds).
    pub runs: usize,
    /// Mean over runs of the average RT, its 95% CI half-width over runs.
    pub avg_rt: f64,
    /// Half-width over runs (seeds).
    pub ci95_seeds: f64,
    /// Mean over runs of each run's half-width over its episodes.
    pub ci95_episodes: f64,
    /// The baseline's and no bodyguards' RT on the same episodes.
    pub baseline_rt: f64,
    /// No bodyguards' RT.
    pub none_rt: f64,
    /// Mean over runs of the normalised score.
    pub score: f64,
}

/// One method's aggregates over runs and tasks.
#[derive(Debug, Clone, Serialize)]
pub struct Aggregate {
    /// Method.
    pub method: String,
    /// IQM and its stratified bootstrap 95% interval.
    pub iqm: (f64, f64, f64),
    /// Mean and interval.
    pub mean: (f64, f64, f64),
    /// Median and interval.
    pub median: (f64, f64, f64),
    /// Share of run-task scores above 1 (the baseline beaten).
    pub above_baseline: f64,
}

/// Everything `compare` computes.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Scenario names, the tasks' order.
    pub tasks: Vec<String>,
    /// The reference at 1.
    pub baseline: String,
    /// Episodes per run and scenario, and their seed.
    pub episodes: u64,
    /// Episode seed.
    pub eval_seed: u64,
    /// Bootstrap replications.
    pub reps: usize,
    /// Per method, `[run][task]` normalised scores.
    pub scores: BTreeMap<String, Scores>,
    /// Per method, `[run][task]` average RT.
    pub rt: BTreeMap<String, Scores>,
    /// The cells.
    pub cells: Vec<CellStats>,
    /// The aggregates, in the methods' order.
    pub aggregates: Vec<Aggregate>,
    /// `P(row > column)` with its interval, per ordered pair of methods.
    pub probability_of_improvement: Vec<(String, String, f64, f64, f64)>,
    /// The profile's thresholds and, per method, the share of scores above each, with CIs.
    pub taus: Vec<f64>,
    /// Per method: the profile, and its lower and upper 95% bounds.
    pub profiles: BTreeMap<String, Profile>,
}

/// A performance profile at the comparison's thresholds.
#[derive(Debug, Clone, Serialize)]
pub struct Profile {
    /// Share of run-task scores above each threshold.
    pub above: Vec<f64>,
    /// Its stratified bootstrap 95% interval, low and high bounds.
    pub low: Vec<f64>,
    /// High bounds.
    pub high: Vec<f64>,
}

/// A run's score from its RT, the baseline's and no bodyguards' on the same episodes: 0 for no
/// bodyguards, 1 for the baseline. An error where the baseline removes no threat at all (the
/// scale is then undefined).
pub fn score(rt: f64, baseline: f64, none: f64) -> Result<f64> {
    let gap = none - baseline;
    // NaN RTs fail this too.
    if gap.is_nan() || gap <= 1e-12 * none.abs().max(1e-300) {
        bail!(
            "the baseline's RT ({baseline:.6}) is not below no bodyguards' ({none:.6}) on these \
             episodes: evaluate more episodes, or pick --baseline qlb"
        );
    }
    Ok((none - rt) / (none - baseline))
}

/// A scripted controller's row on `scenario` (the same episodes, `sim`).
fn baseline_row(
    kind: ControllerKind,
    scenario: usize,
    a: &CompareArgs,
    sim: &SimConfig,
) -> EvalRow {
    let mut c = scripted(kind, sim, controller_seed(a.eval_seed, scenario));
    let g = kind.has_guards();
    let eps = eval::run_episodes(scenario, c.as_mut(), g, false, a.episodes, a.eval_seed, sim);
    eval::summarise(scenario, &kind.to_string(), &eps, sim.layouts)
}

/// Evaluate, normalise and compare.
pub fn compare(a: &CompareArgs) -> Result<Comparison> {
    if a.methods.is_empty() || a.scenarios.is_empty() || a.episodes == 0 || a.reps == 0 {
        bail!("compare needs at least one method, scenario, episode and bootstrap replication");
    }
    let mut seen = std::collections::HashSet::new();
    if let Some(m) = a.methods.iter().find(|m| !seen.insert(m.name.clone())) {
        bail!("two methods are both named `{}`", m.name);
    }
    // Baselines per simulator (runs trained in other simulators are compared in their own).
    let mut baselines: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    let mut scores = BTreeMap::new();
    let mut rts = BTreeMap::new();
    let mut cells = Vec::new();
    let mut raw: BTreeMap<String, BTreeMap<String, serde_json::Value>> = BTreeMap::new();
    let tasks: Vec<String> = a.scenarios.iter().map(|&s| SCENARIO_NAMES[s].to_string()).collect();
    for m in &a.methods {
        let (mut s_runs, mut rt_runs, mut ep_ci) = (Vec::new(), Vec::new(), Vec::new());
        // The baselines of the method's first run's simulator (the same for every run, mostly).
        let mut first_key: Option<String> = None;
        for (k, dir) in m.runs.iter().enumerate() {
            let mut p = PolicyController::load(dir)
                .with_context(|| format!("method {}: loading {}", m.name, dir.display()))?;
            let sim = p.meta.sim.clone();
            let key = toml::to_string(&sim)?;
            first_key.get_or_insert_with(|| key.clone());
            if !baselines.contains_key(&key) {
                let b = a
                    .scenarios
                    .iter()
                    .map(|&s| {
                        let base = baseline_row(a.baseline, s, a, &sim).avg_rt;
                        let none = baseline_row(ControllerKind::None, s, a, &sim).avg_rt;
                        (base, none)
                    })
                    .collect();
                baselines.insert(key.clone(), b);
            }
            let b = &baselines[&key];
            let label = p.label();
            let (mut srow, mut rrow, mut crow) = (Vec::new(), Vec::new(), Vec::new());
            for (t, &s) in a.scenarios.iter().enumerate() {
                p.reseed(controller_seed(a.eval_seed, s));
                let onehot = p.onehot();
                let eps =
                    eval::run_episodes(s, &mut p, true, onehot, a.episodes, a.eval_seed, &sim);
                let row = eval::summarise(s, &label, &eps, sim.layouts);
                let (base, none) = b[t];
                srow.push(score(row.avg_rt, base, none).with_context(|| {
                    format!("{}: scores need the baseline to cut the threat", tasks[t])
                })?);
                rrow.push(row.avg_rt);
                crow.push(row.avg_rt_ci95);
                let run = raw
                    .entry(tasks[t].clone())
                    .or_default()
                    .entry(m.name.clone())
                    .or_insert_with(|| json!({}));
                let ep_rt: Vec<f64> = eps.iter().map(|e| e.avg_rt as f64).collect();
                let ep_ret: Vec<f64> = eps.iter().map(|e| e.team_return as f64).collect();
                let metrics = json!({
                    "avg_rt": ep_rt,
                    "return": ep_ret,
                    "normalised_score": [*srow.last().unwrap()],
                });
                let mut step = metrics.clone();
                step["step_count"] = json!(p.meta.env_steps);
                run[format!("run_{k}")] = json!({ "step_0": step, "absolute_metrics": metrics });
            }
            s_runs.push(srow);
            rt_runs.push(rrow);
            ep_ci.push(crow);
        }
        for (t, name) in tasks.iter().enumerate() {
            let col: Vec<f64> = rt_runs.iter().map(|r: &Vec<f64>| r[t]).collect();
            let (rt, ci) = mean_ci95(&col);
            let (base, none) = baselines[first_key.as_ref().expect("a method has runs")][t];
            cells.push(CellStats {
                method: m.name.clone(),
                scenario: name.clone(),
                runs: m.runs.len(),
                avg_rt: rt,
                ci95_seeds: ci,
                ci95_episodes: ep_ci.iter().map(|r: &Vec<f64>| r[t]).sum::<f64>()
                    / ep_ci.len() as f64,
                baseline_rt: base,
                none_rt: none,
                score: s_runs.iter().map(|r: &Vec<f64>| r[t]).sum::<f64>() / s_runs.len() as f64,
            });
        }
        scores.insert(m.name.clone(), s_runs);
        rts.insert(m.name.clone(), rt_runs);
    }
    let taus: Vec<f64> = (0..=30).map(|k| k as f64 * 0.1).collect();
    let mut aggregates = Vec::new();
    let mut profiles = BTreeMap::new();
    for (i, m) in a.methods.iter().enumerate() {
        let s = &scores[&m.name];
        let ci = stratified_ci(s, |x| vec![iqm(x), mean(x), median(x)], a.reps, 1000 + i as u64);
        aggregates.push(Aggregate {
            method: m.name.clone(),
            iqm: (iqm(s), ci[0].0, ci[0].1),
            mean: (mean(s), ci[1].0, ci[1].1),
            median: (median(s), ci[2].0, ci[2].1),
            above_baseline: profile(s, &[1.0])[0],
        });
        let reps = a.reps.min(2000);
        let pci = stratified_ci(s, |x| profile(x, &taus), reps, 2000 + i as u64);
        let (low, high) = pci.iter().copied().unzip();
        profiles.insert(m.name.clone(), Profile { above: profile(s, &taus), low, high });
    }
    let mut poi = Vec::new();
    for (i, x) in a.methods.iter().enumerate() {
        for (j, y) in a.methods.iter().enumerate() {
            if i != j {
                let (sx, sy) = (&scores[&x.name], &scores[&y.name]);
                let (lo, hi) = poi_ci(sx, sy, a.reps.min(2000), 3000 + (i * 64 + j) as u64);
                poi.push((
                    x.name.clone(),
                    y.name.clone(),
                    probability_of_improvement(sx, sy),
                    lo,
                    hi,
                ));
            }
        }
    }
    let c = Comparison {
        tasks,
        baseline: a.baseline.to_string(),
        episodes: a.episodes,
        eval_seed: a.eval_seed,
        reps: a.reps,
        scores,
        rt: rts,
        cells,
        aggregates,
        probability_of_improvement: poi,
        taus,
        profiles,
    };
    if let Some(out) = &a.out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        write_atomic(&out.join("compare.json"), serde_json::to_string_pretty(&c)?.as_bytes())?;
        let marl = json!({ "bodyguard": raw });
        write_atomic(&out.join("marl_eval.json"), serde_json::to_string_pretty(&marl)?.as_bytes())?;
        write_atomic(&out.join("compare.md"), tables(&c).as_bytes())?;
        profile_figure(&c, &out.join("profile.png"))?;
    }
    Ok(c)
}

/// The performance profiles as a figure.
fn profile_figure(c: &Comparison, path: &Path) -> Result<()> {
    use bodyguard_run::figures::{panels, Curve, Panel};
    let mut curves = Vec::new();
    for (k, (name, p)) in c.profiles.iter().enumerate() {
        curves.push(Curve {
            label: name.clone(),
            colour: k,
            x: c.taus.clone(),
            y: p.above.clone(),
        });
        for (b, tag) in [(&p.low, "95% CI low"), (&p.high, "95% CI high")] {
            curves.push(Curve {
                label: format!("{name} {tag}"),
                colour: k,
                x: c.taus.clone(),
                y: b.clone(),
            });
        }
    }
    let panel = Panel {
        title: format!(
            "Performance profiles over {} scenarios (score: none 0, {} 1)",
            c.tasks.len(),
            c.baseline
        ),
        y_label: "fraction of runs x scenarios with score > tau".into(),
        curves,
        levels: Vec::new(),
    };
    panels(path, "bodyguard compare", "normalised score tau", &[panel], 1)
}

/// The cell table and the aggregate table.
pub fn tables(c: &Comparison) -> String {
    let f = |x: f64| if x.is_finite() { format!("{x:.4}") } else { "-".into() };
    let cells: Vec<Vec<String>> = c
        .cells
        .iter()
        .map(|x| {
            vec![
                x.method.clone(),
                x.scenario.clone(),
                x.runs.to_string(),
                format!("{} ± {}", f(x.avg_rt), f(x.ci95_seeds)),
                format!("± {}", f(x.ci95_episodes)),
                f(x.baseline_rt),
                format!("{:.3}", x.avg_rt / x.baseline_rt),
                format!("{:.3}", x.score),
            ]
        })
        .collect();
    let base = c.baseline.as_str();
    let rt_over = format!("RT / {base}");
    let head = [
        "method",
        "scenario",
        "runs",
        "avg RT ± 95% CI (seeds)",
        "CI (episodes)",
        base,
        &rt_over,
        "score",
    ];
    let mut s = bodyguard_run::table::render(&head, &cells);
    let iv = |v: (f64, f64, f64)| format!("{:.3} [{:.3}, {:.3}]", v.0, v.1, v.2);
    let agg: Vec<Vec<String>> = c
        .aggregates
        .iter()
        .map(|x| {
            vec![
                x.method.clone(),
                iv(x.iqm),
                iv(x.mean),
                iv(x.median),
                format!("{:.2}", x.above_baseline),
            ]
        })
        .collect();
    let above = format!("share > {base}");
    s.push('\n');
    s.push_str(&bodyguard_run::table::render(
        &["method", "IQM [95% CI]", "mean [95% CI]", "median [95% CI]", &above],
        &agg,
    ));
    if !c.probability_of_improvement.is_empty() {
        let poi: Vec<Vec<String>> = c
            .probability_of_improvement
            .iter()
            .map(|(x, y, p, lo, hi)| {
                vec![format!("P({x} > {y})"), format!("{p:.3} [{lo:.3}, {hi:.3}]")]
            })
            .collect();
        s.push('\n');
        s.push_str(&bodyguard_run::table::render(
            &["probability of improvement", "[95% CI]"],
            &poi,
        ));
    }
    s.push_str(&format!(
        "\nscore = (RT_none - RT) / (RT_none - RT_{base}): no bodyguards 0, {base} 1, higher is better; \
         {} episodes per run and scenario of episode seed {}; stratified bootstrap CIs ({} replications)\n",
        c.episodes, c.eval_seed, c.reps
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    fn fixture() -> Value {
        serde_json::from_str(include_str!("../fixtures/rliable.json")).expect("fixture")
    }

    fn scores(v: &Value) -> Scores {
        v.as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
            .collect()
    }

    #[test]
    fn point_estimates_are_rliables_own() {
        let f = fixture();
        for (name, s) in f["scores"].as_object().unwrap() {
            let s = scores(s);
            for (agg, ours) in [("iqm", iqm(&s)), ("mean", mean(&s)), ("median", median(&s))] {
                let want = f["point"][agg][name].as_f64().unwrap();
                assert!(
                    (ours - want).abs() <= 1e-12 * want.abs().max(1.0),
                    "{agg} {name}: {ours} vs {want}"
                );
            }
            let taus: Vec<f64> =
                f["taus"].as_array().unwrap().iter().map(|t| t.as_f64().unwrap()).collect();
            let want: Vec<f64> = f["profiles"][name]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(profile(&s, &taus), want, "profile {name}");
        }
        for (pair, want) in f["probability_of_improvement"].as_object().unwrap() {
            let (x, y) = pair.split_once('>').unwrap();
            let ours =
                probability_of_improvement(&scores(&f["scores"][x]), &scores(&f["scores"][y]));
            let want = want.as_f64().unwrap();
            assert!((ours - want).abs() < 1e-12, "P({pair}): {ours} vs {want}");
        }
    }

    #[test]
    fn stratified_bootstrap_intervals_match_rliables_up_to_monte_carlo_error() {
        let f = fixture();
        for (name, s) in f["scores"].as_object().unwrap() {
            let s = scores(s);
            let ours = stratified_ci(&s, |x| vec![iqm(x), mean(x), median(x)], 50_000, 7);
            for (k, agg) in ["iqm", "mean", "median"].iter().enumerate() {
                let get = |v: &Value| {
                    (v[agg][name][0].as_f64().unwrap(), v[agg][name][1].as_f64().unwrap())
                };
                let (want, other) = (get(&f["ci"]), get(&f["ci_other_seed"]));
                // rliable against itself under another random state: the error's scale.
                let mc = (want.0 - other.0).abs().max((want.1 - other.1).abs());
                let tol = (4.0 * mc).max(0.01 * (want.1 - want.0));
                let err = (ours[k].0 - want.0).abs().max((ours[k].1 - want.1).abs());
                assert!(
                    err <= tol,
                    "{agg} {name}: ours {:?}, rliable {want:?} (other seed {other:?})",
                    ours[k]
                );
                assert!(ours[k].0 < want.1 && ours[k].1 > want.0);
            }
        }
    }

    #[test]
    fn scores_of_a_method_and_its_better_copy_order_as_they_should() {
        let x: Scores = vec![vec![1.0, 2.0], vec![1.5, 2.5], vec![0.5, 1.5]];
        let better: Scores = x.iter().map(|r| r.iter().map(|v| v + 10.0).collect()).collect();
        assert_eq!(probability_of_improvement(&better, &x), 1.0);
        assert_eq!(probability_of_improvement(&x, &better), 0.0);
        assert_eq!(probability_of_improvement(&x, &x), 0.5);
        let (lo, hi) = poi_ci(&better, &x, 500, 1);
        assert_eq!((lo, hi), (1.0, 1.0));
        assert_eq!(iqm(&x), 1.5);
        assert!((score(0.02, 0.04, 0.1).unwrap() - 4.0 / 3.0).abs() < 1e-12);
        assert_eq!((score(0.1, 0.04, 0.1).unwrap(), score(0.04, 0.04, 0.1).unwrap()), (0.0, 1.0));
        let e = score(0.02, 0.1, 0.1).unwrap_err().to_string();
        assert!(e.contains("not below no bodyguards'"), "{e}");
        let m = parse_method("maupg=runs/a,runs/b").unwrap();
        assert_eq!((m.name.as_str(), m.runs.len()), ("maupg", 2));
        assert_eq!(parse_method("runs/street-1/").unwrap().name, "street-1");
        assert!(parse_method("x=").is_err());
    }
}
