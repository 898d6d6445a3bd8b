//! `bodyguard experiment ladder`: the learnability ladder. Each rung is a short
//! serial MADDPG run on one scenario with a pass mark a working learner must reach, so an
//! optimisation failure can be told from task difficulty:
//!
//! - (a) ring only: the team term off (`alpha = 0`), no cloning towards QLB, SPEC's ring;
//!   pass: ring_frac >= 0.9.
//! - (b) the authors' protocol: a fixed set of layouts (`sim.layouts`), evaluated on those
//!   layouts; pass: RT below random's with 95% CIs apart and cover at least 0.1 above
//!   random's.
//! - (c) the full task on random layouts; the same pass mark as (b).
//!
//! Every rung is its own `bodyguard train --serial` process (deterministic per machine for a
//! given seed and budget, so `--jobs 2` runs two at once on two cores without changing any
//! result); the rows go to `DIR/<rung>/eval.json`, the verdicts to `DIR/ladder.json`.

use anyhow::{bail, Context, Result};
use bodyguard_shared::{Algo, Budget, TrainConfig};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

/// What the ladder runs.
pub struct LadderArgs {
    /// The learner's configuration (file or train's defaults); each rung overrides the
    /// algorithm (maddpg), scenario, budget, seed and its own `[sim]` keys.
    pub cfg: TrainConfig,
    /// Scenario name.
    pub scenario: String,
    /// Env steps (or time) per rung.
    pub budget: Budget,
    /// Run seed of every rung (its evaluation uses seed + 1, as `train` does).
    pub seed: u64,
    /// Evaluation episodes per controller.
    pub episodes: u64,
    /// Fixed layouts of rung (b).
    pub layouts: u32,
    /// Which rungs, e.g. "a,b,c".
    pub rungs: String,
    /// Rungs trained at once.
    pub jobs: usize,
    /// Output directory.
    pub out: PathBuf,
}

/// One rung: its name, what it tests, its config and its pass mark.
struct Rung {
    name: &'static str,
    what: &'static str,
    mark: &'static str,
    cfg: TrainConfig,
}

fn rungs(a: &LadderArgs) -> Result<Vec<Rung>> {
    let mut base = a.cfg.clone();
    base.algo = Algo::Maddpg;
    base.scenarios = a.scenario.parse()?;
    base.budget = a.budget;
    base.seed = a.seed;
    base.eval_episodes = a.episodes;
    // Ring only: the team term off, nothing but the ring term to learn (no cloning towards
    // QLB, whose targets lie on the ring's edge) and SPEC's ring, the one ring_frac measures.
    let mut ring = base.clone();
    ring.sim.alpha = Some(0.0);
    ring.learn.bc_coef = 0.0;
    ring.sim.ring_inner = bodyguard_shared::config::SPEC_RING_INNER;
    let mut fixed = base.clone();
    fixed.sim.layouts = a.layouts;
    let all = [
        Rung { name: "a", what: "ring only (alpha = 0)", mark: "ring_frac >= 0.9", cfg: ring },
        Rung {
            name: "b",
            what: "fixed layouts (the authors' protocol)",
            mark: "RT CI below random's, cover >= random's + 0.1",
            cfg: fixed,
        },
        Rung {
            name: "c",
            what: "full task, random layouts",
            mark: "RT CI below random's, cover >= random's + 0.1",
            cfg: base,
        },
    ];
    let wanted: Vec<&str> = a.rungs.split(',').map(str::trim).collect();
    for w in &wanted {
        if !all.iter().any(|r| r.name == *w) {
            bail!("unknown rung `{w}`: expected a comma-separated subset of a,b,c");
        }
    }
    Ok(all.into_iter().filter(|r| wanted.contains(&r.name)).collect())
}

/// Did the rung pass, judged on its evaluation rows (the policy's first, then qlb, random)?
fn verdict(rung: &str, rows: &Value) -> Result<(bool, String)> {
    let arr = rows.as_array().context("evaluation rows")?;
    let policy = arr.first().context("no policy row")?;
    let random =
        arr.iter().find(|r| r["controller"] == "random").context("no random row in eval")?;
    let f = |r: &Value, k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    Ok(match rung {
        "a" => {
            let ring = f(policy, "ring_frac");
            (ring >= 0.9, format!("ring_frac {ring:.2} (random {:.2})", f(random, "ring_frac")))
        }
        _ => {
            let (rt, ci) = (f(policy, "avg_rt"), f(policy, "avg_rt_ci95"));
            let (rrt, rci) = (f(random, "avg_rt"), f(random, "avg_rt_ci95"));
            let (cover, rcover) = (f(policy, "cover_frac"), f(random, "cover_frac"));
            (
                rt + ci < rrt - rci && cover >= rcover + 0.1,
                format!(
                    "RT {rt:.4} ± {ci:.4} vs random {rrt:.4} ± {rci:.4}; cover {cover:.2} vs \
                     {rcover:.2}"
                ),
            )
        }
    })
}

fn spawn(exe: &Path, dir: &Path) -> Result<Child> {
    let eval = std::fs::File::create(dir.join("eval.json"))?;
    let log = std::fs::File::create(dir.join("train.log"))?;
    let mut cmd = Command::new(exe);
    // A ladder that is killed takes its rungs' runs with it.
    bodyguard_run::train::supervisor::tie_to_parent(&mut cmd)
        .args(["train", "--serial", "--quiet", "--json", "--config"])
        .arg(dir.join("config.toml"))
        .arg("--run-dir")
        .arg(dir.join("run"))
        .env("OPENBLAS_NUM_THREADS", "1")
        .stdout(Stdio::from(eval))
        .stderr(Stdio::from(log))
        .spawn()
        .context("spawning a rung's training")
}

/// Run the ladder; `DIR/ladder.json` keeps the verdicts (and [`table`] shows them). A rung whose run
/// directory already has its evaluation is not trained again (rerun a rung by deleting its
/// directory).
pub fn ladder(a: &LadderArgs) -> Result<Value> {
    if a.episodes == 0 || a.jobs == 0 {
        bail!("--episodes and --jobs must be at least 1");
    }
    bodyguard_actor::scenario_id(&a.scenario)?;
    let rungs = rungs(a)?;
    for r in &rungs {
        r.cfg.validate().with_context(|| format!("rung {}", r.name))?;
    }
    let exe = std::env::current_exe()?;
    let start = Instant::now();
    let mut pending: Vec<&Rung> = Vec::new();
    for r in &rungs {
        let dir = a.out.join(r.name);
        if dir.join("done").exists() {
            continue;
        }
        if dir.exists() {
            std::fs::remove_dir_all(&dir)
                .with_context(|| format!("clearing the unfinished rung {}", dir.display()))?;
        }
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join("config.toml"), r.cfg.to_toml())?;
        pending.push(r);
    }
    let mut running: Vec<(&Rung, Child, Instant)> = Vec::new();
    let mut walls: Vec<(&str, f64)> = Vec::new();
    while !pending.is_empty() || !running.is_empty() {
        while running.len() < a.jobs && !pending.is_empty() {
            let r = pending.remove(0);
            eprintln!(
                "ladder: rung ({}) {}: training {} on {}",
                r.name, r.what, a.budget, a.scenario
            );
            running.push((r, spawn(&exe, &a.out.join(r.name))?, Instant::now()));
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
        let mut i = 0;
        while i < running.len() {
            if let Some(st) = running[i].1.try_wait()? {
                let (r, _, t0) = running.remove(i);
                let dir = a.out.join(r.name);
                if !st.success() {
                    bail!(
                        "rung ({}) failed ({st}); see {}",
                        r.name,
                        dir.join("train.log").display()
                    );
                }
                std::fs::write(dir.join("done"), format!("{:.1}\n", t0.elapsed().as_secs_f64()))?;
                walls.push((r.name, t0.elapsed().as_secs_f64()));
            } else {
                i += 1;
            }
        }
    }
    let mut out = Vec::new();
    for r in &rungs {
        let dir = a.out.join(r.name);
        let text = std::fs::read_to_string(dir.join("eval.json"))?;
        let rows: Value = serde_json::from_str(&text)
            .with_context(|| format!("reading {}", dir.join("eval.json").display()))?;
        let (passed, measured) = verdict(r.name, &rows)?;
        let wall = std::fs::read_to_string(dir.join("done"))
            .ok()
            .and_then(|t| t.trim().parse::<f64>().ok());
        out.push(json!({
            "rung": r.name,
            "what": r.what,
            "pass_mark": r.mark,
            "passed": passed,
            "measured": measured,
            "wall_s": wall,
            "rows": rows,
        }));
    }
    let report = json!({
        "scenario": a.scenario,
        "budget": a.budget,
        "seed": a.seed,
        "episodes": a.episodes,
        "layouts": a.layouts,
        "wall_s": start.elapsed().as_secs_f64(),
        "rungs": out,
    });
    bodyguard_run::files::write_atomic(
        &a.out.join("ladder.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    Ok(report)
}

/// The verdicts of a ladder report as a text table.
pub fn table(report: &Value) -> String {
    let mut t =
        format!("{:<5} {:<38} {:<46} {:<6} measured\n", "rung", "what", "pass mark", "result");
    for r in report["rungs"].as_array().into_iter().flatten() {
        t += &format!(
            "({})   {:<38} {:<46} {:<6} {}\n",
            r["rung"].as_str().unwrap_or("?"),
            r["what"].as_str().unwrap_or(""),
            r["pass_mark"].as_str().unwrap_or(""),
            if r["passed"].as_bool() == Some(true) { "PASS" } else { "FAIL" },
            r["measured"].as_str().unwrap_or("")
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(c: &str, rt: f64, ci: f64, ring: f64, cover: f64) -> Value {
        json!({"controller": c, "avg_rt": rt, "avg_rt_ci95": ci, "ring_frac": ring,
               "cover_frac": cover})
    }

    #[test]
    fn pass_marks() {
        let rows = |p: Value| {
            json!([p, row("qlb", 0.01, 0.0, 0.5, 0.8), row("random", 0.1, 0.01, 0.1, 0.02)])
        };
        assert!(verdict("a", &rows(row("maddpg", 0.05, 0.01, 0.95, 0.1))).unwrap().0);
        assert!(!verdict("a", &rows(row("maddpg", 0.05, 0.01, 0.85, 0.1))).unwrap().0);
        // (b)/(c): CIs apart and cover 0.1 above random's.
        assert!(verdict("c", &rows(row("maddpg", 0.05, 0.01, 0.5, 0.2))).unwrap().0);
        assert!(!verdict("c", &rows(row("maddpg", 0.085, 0.01, 0.5, 0.2))).unwrap().0);
        assert!(!verdict("b", &rows(row("maddpg", 0.05, 0.01, 0.5, 0.1))).unwrap().0);
    }

    #[test]
    fn unknown_rungs_are_named() {
        let a = LadderArgs {
            cfg: TrainConfig::default(),
            scenario: "street".into(),
            budget: Budget::EnvSteps(1000),
            seed: 0,
            episodes: 1,
            layouts: 9,
            rungs: "a,d".into(),
            jobs: 1,
            out: PathBuf::from("/nonexistent"),
        };
        let err = rungs(&a).err().unwrap().to_string();
        assert!(err.contains("`d`"), "{err}");
        let a = LadderArgs { rungs: "c,a".into(), ..a };
        let names: Vec<&str> = rungs(&a).unwrap().iter().map(|r| r.name).collect();
        assert_eq!(names, vec!["a", "c"]);
    }
}
