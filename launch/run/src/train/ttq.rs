//! Time to QLB: while a distributed run trains, the launcher evaluates the run's newest
//! checkpoint every `time_to_qlb_every_s` seconds beside QLB on the same episodes
//! (`time_to_qlb_episodes` per scenario of the run, episode seed
//! [`TIME_TO_QLB_SEED_BASE`] + the run's seed), one row per evaluation in `RUN/eval.csv`:
//!
//! `wall_s, env_steps, updates` of the checkpoint evaluated, then per scenario `rt_<s>` and
//! `qlb_<s>` (mean average residual threat), then `below_qlb` (1 where the team's mean is
//! below QLB's on every scenario).
//!
//! The first such row is the run's time to QLB (`summary.json`'s `time_to_qlb`, the final
//! table). A separate file, not columns of metrics.csv, so runs begun before it resume as they
//! were.

use anyhow::Result;
use bodyguard_actor::control::ControllerKind;
use bodyguard_actor::eval::{evaluate, Evaluee};
use bodyguard_actor::policy::PolicyController;
use bodyguard_actor::scenario::REGISTRY;
use bodyguard_shared::config::TIME_TO_QLB_SEED_BASE;
use bodyguard_shared::{SimConfig, TrainConfig};
use serde::Serialize;
use serde_json::{json, Value};
use std::io::Write;
use std::path::Path;

/// Where the team first was below QLB on every scenario: its checkpoint's training wall time
/// and env steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Reached {
    /// Training wall time of the checkpoint, seconds.
    pub wall_s: f64,
    /// Env steps the learner had received.
    pub env_steps: u64,
}

/// The periodic evaluation of one run.
pub struct TimeToQlb {
    every_s: f64,
    episodes: u64,
    seed: u64,
    scenarios: Vec<usize>,
    /// QLB's mean RT per scenario of the run on the evaluation's episodes (once, lazily).
    qlb: Option<Vec<f64>>,
    /// Training wall time of the next evaluation.
    next_at: f64,
    /// Updates of the last checkpoint evaluated (a checkpoint is evaluated once).
    last_updates: Option<u64>,
    csv: std::fs::File,
    /// The first evaluation below QLB on every scenario.
    pub first: Option<Reached>,
    /// Evaluations done.
    pub evaluations: u64,
}

/// `eval.csv`'s header for `scenarios`.
pub fn header(scenarios: &[usize]) -> String {
    let mut h = vec!["wall_s".to_string(), "env_steps".into(), "updates".into()];
    for p in ["rt", "qlb"] {
        h.extend(scenarios.iter().map(|&s| format!("{p}_{}", REGISTRY[s].name)));
    }
    h.push("below_qlb".into());
    h.join(",")
}

/// The first row of an `eval.csv` text whose `below_qlb` is 1.
fn first_below(text: &str) -> Option<Reached> {
    text.lines().skip(1).find_map(|l| {
        let f: Vec<&str> = l.split(',').collect();
        (f.last() == Some(&"1"))
            .then(|| {
                Some(Reached {
                    wall_s: f.first()?.parse().ok()?,
                    env_steps: f.get(1)?.parse().ok()?,
                })
            })
            .flatten()
    })
}

impl TimeToQlb {
    /// The run's evaluator, or None where it is off (`time_to_qlb_every_s = 0`) or the run's
    /// actors act scripted. A resumed run appends to its `eval.csv` (same scenarios) and keeps
    /// the time it had reached.
    pub fn open(
        run_dir: &Path,
        cfg: &TrainConfig,
        scenarios: &[usize],
        resume: bool,
        wall: f64,
    ) -> Result<Option<Self>> {
        if cfg.time_to_qlb_every_s <= 0.0 || cfg.behaviour != bodyguard_shared::Behaviour::Policy {
            return Ok(None);
        }
        let path = run_dir.join("eval.csv");
        let old = if resume { std::fs::read_to_string(&path).ok() } else { None };
        let append =
            old.as_ref().is_some_and(|t| t.lines().next() == Some(header(scenarios).as_str()));
        let csv = crate::files::open_csv(&path, &header(scenarios), append)?;
        Ok(Some(Self {
            every_s: cfg.time_to_qlb_every_s,
            episodes: cfg.time_to_qlb_episodes,
            seed: TIME_TO_QLB_SEED_BASE + cfg.seed,
            scenarios: scenarios.to_vec(),
            qlb: None,
            next_at: wall + cfg.time_to_qlb_every_s,
            last_updates: None,
            csv,
            first: old.filter(|_| append).and_then(|t| first_below(&t)),
            evaluations: 0,
        }))
    }

    /// At training wall time `wall`: evaluate the newest checkpoint if an evaluation is due
    /// and there is one not evaluated yet. A failure to read it (none yet, one being
    /// replaced) waits for the next.
    pub fn poll(&mut self, run_dir: &Path, wall: f64) -> Result<()> {
        if wall < self.next_at {
            return Ok(());
        }
        self.next_at = wall + self.every_s;
        let Ok(mut policy) = PolicyController::load(run_dir) else { return Ok(()) };
        if self.last_updates == Some(policy.meta.updates) {
            return Ok(());
        }
        self.last_updates = Some(policy.meta.updates);
        let sim = policy.meta.sim.clone();
        let qlb = match &self.qlb {
            Some(q) => q.clone(),
            None => {
                let q = self.baseline(&sim);
                self.qlb = Some(q.clone());
                q
            }
        };
        let label = policy.meta.algo.clone();
        let rt: Vec<f64> = (self.scenarios.iter())
            .map(|&s| {
                evaluate(s, Evaluee::Policy(&mut policy), &label, self.episodes, self.seed, &sim)
                    .avg_rt
            })
            .collect();
        // Both at 0 (no threat in these episodes) counts as level, not as worse.
        let below = rt.iter().zip(&qlb).all(|(r, q)| r < q || (*r == 0.0 && *q == 0.0));
        let (w, n) = (policy.meta.wall_s, policy.meta.env_steps);
        let mut line = format!("{w:.1},{n},{}", policy.meta.updates);
        for v in rt.iter().chain(&qlb) {
            line.push_str(&format!(",{v:.6}"));
        }
        writeln!(self.csv, "{line},{}", below as u8)?;
        self.evaluations += 1;
        if below && self.first.is_none() {
            self.first = Some(Reached { wall_s: w, env_steps: n });
        }
        Ok(())
    }

    fn baseline(&self, sim: &SimConfig) -> Vec<f64> {
        let qlb = || Evaluee::Scripted(ControllerKind::Qlb);
        (self.scenarios.iter())
            .map(|&s| evaluate(s, qlb(), "qlb", self.episodes, self.seed, sim).avg_rt)
            .collect()
    }

    /// `summary.json`'s `time_to_qlb`.
    pub fn json(&self) -> Value {
        json!({
            "reached": self.first,
            "every_s": self.every_s,
            "episodes_per_scenario": self.episodes,
            "episode_seed": self.seed,
            "evaluations": self.evaluations,
        })
    }
}

/// The final table's line for a run directory whose summary holds a `time_to_qlb` (and the
/// teacher stage's, where the run had one): None where the run measured none.
pub fn line(run_dir: &Path) -> Option<String> {
    let read = |d: &Path| -> Option<Value> {
        serde_json::from_str::<Value>(&std::fs::read_to_string(d.join("summary.json")).ok()?).ok()
    };
    let s = read(run_dir)?;
    let t = s.get("time_to_qlb")?;
    let of = |t: &Value| -> Option<(f64, u64)> {
        let r = t.get("reached")?;
        Some((r.get("wall_s")?.as_f64()?, r.get("env_steps")?.as_u64()?))
    };
    let eps = t["episodes_per_scenario"].as_u64().unwrap_or(0);
    let seed = t["episode_seed"].as_u64().unwrap_or(0);
    let on = format!("{eps} episodes per scenario of episode seed {seed}, every {}s", t["every_s"]);
    let teacher = read(&run_dir.join(super::teacher::TEACHER_DIR));
    let teacher_wall = teacher.as_ref().and_then(|t| t["training_wall_s"].as_f64());
    let teacher_hit = teacher.as_ref().and_then(|t| of(t.get("time_to_qlb")?));
    Some(match (of(t), teacher_wall, teacher_hit) {
        (Some((w, n)), Some(tw), _) => format!(
            "time to QLB: the student was below QLB on every scenario after {:.0}s of the run \
             ({tw:.0}s of teacher, then {w:.0}s; {n} of its env steps), on {on}",
            tw + w
        ),
        (Some((w, n)), None, _) => format!(
            "time to QLB: below QLB on every scenario after {w:.0}s ({n} env steps), on {on}"
        ),
        (None, _, Some((w, n))) => format!(
            "time to QLB: the student never was below QLB on every scenario; its MAPPO teacher \
             was after {w:.0}s ({n} env steps), on {on}"
        ),
        (None, _, None) => {
            format!("time to QLB: not below QLB on every scenario in this run, on {on}")
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_row_below_qlb_everywhere_is_the_time_to_qlb() {
        let h = header(&[0, 3]);
        assert_eq!(h, "wall_s,env_steps,updates,rt_random-landmark,rt_pie-in-the-face,qlb_random-landmark,qlb_pie-in-the-face,below_qlb");
        let text = format!("{h}\n60.0,1000,5,0.1,0.2,0.05,0.1,0\n120.5,2000,9,0.01,0.02,0.05,0.1,1\n180.0,3000,12,0.2,0.2,0.05,0.1,0\n");
        assert_eq!(first_below(&text), Some(Reached { wall_s: 120.5, env_steps: 2000 }));
        assert_eq!(first_below(&h), None);
    }
}
