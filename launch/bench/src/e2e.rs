//! End to end: `bodyguard train` with the reference configuration (MAUPG, all four scenarios,
//! batch 1024, replay ratio 10.24, K = 8 envs per scenario and actor), the learner and 1, 2, 4,
//! 8 actor processes sharing the box; then the same workload in one process (`--serial`),
//! to isolate what the process split costs; then universal MAPPO at its defaults with the
//! default 2 actors, beside MAUPG's 2-actor row (env steps/s, learner time per env step). Rates are taken from each run's `metrics.csv`
//! after a warm-up (learning starts at 25 600 env steps), peak RSS from /proc, sampled every 50 ms while it runs.

use super::{rss_mb, Opts, Part};
use anyhow::{bail, Context, Result};
use bodyguard_run::figures::{self, Curve, Panel};
use bodyguard_run::table;
use bodyguard_shared::{Algo, Budget, ConfigLayer, TrainConfig};
use serde_json::{json, Value};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Actor counts measured.
pub const ACTORS: [usize; 4] = [1, 2, 4, 8];

fn metrics_window(path: &Path, from_s: f64) -> Result<(f64, f64, f64)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().context("empty metrics")?.split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).context("metrics column");
    let (w, e, u) = (col("wall_s")?, col("env_steps")?, col("updates")?);
    let rows: Vec<(f64, f64, f64)> = lines
        .filter_map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            Some((c.get(w)?.parse().ok()?, c.get(e)?.parse().ok()?, c.get(u)?.parse().ok()?))
        })
        .collect();
    let win: Vec<_> = rows.iter().filter(|r| r.0 >= from_s).collect();
    if win.len() < 2 {
        bail!("{} has too few rows after {from_s} s", path.display());
    }
    let (a, b) = (win[0], win[win.len() - 1]);
    let dt = b.0 - a.0;
    Ok(((b.1 - a.1) / dt, (b.2 - a.2) / dt, (b.1 - a.1)))
}

/// One configuration: `actors = None` is the serial mode.
fn measure(dir: &Path, cfg: &TrainConfig, actors: Option<usize>, budget_s: f64) -> Result<Value> {
    let name = format!(
        "{}{}",
        if cfg.algo == Algo::Maupg { String::new() } else { format!("{}-", cfg.algo) },
        actors.map(|n| format!("actors-{n}")).unwrap_or_else(|| "serial".into())
    );
    let run = dir.join(&name);
    let cfg_path = dir.join(format!("{name}.toml"));
    let mut c = cfg.clone();
    c.actors = actors.unwrap_or(1);
    c.budget = Budget::Seconds(budget_s);
    std::fs::write(&cfg_path, c.to_toml())?;
    let exe = std::env::current_exe()?;
    let mut cmd = Command::new(exe);
    cmd.args(["train", "--quiet", "--no-eval", "--config"])
        .arg(&cfg_path)
        .arg("--run-dir")
        .arg(&run);
    if actors.is_none() {
        cmd.arg("--serial");
        // The launcher gives its children the better OpenBLAS kernel; the serial mode runs
        // in this process tree, so it gets the same.
        if let Some(core) = bodyguard_run::train::supervisor::openblas_coretype() {
            cmd.env("OPENBLAS_CORETYPE", core);
        }
        cmd.env("OPENBLAS_NUM_THREADS", "1");
    }
    // A benchmark that is killed takes its run with it.
    bodyguard_run::train::supervisor::tie_to_parent(&mut cmd);
    let mut child = cmd.stdout(Stdio::null()).stderr(Stdio::piped()).spawn()?;
    // Resident memory: the largest seen, sampled every 50 ms from the moment the processes
    // are listed (a single sample at a fixed time misses them on a loaded machine).
    let (mut learner_rss, mut actor_rss): (f64, Vec<f64>) = (0.0, Vec::new());
    while child.try_wait()?.is_none() {
        if actors.is_none() {
            learner_rss = learner_rss.max(rss_mb(child.id()).unwrap_or(0.0));
        } else if let Some(p) = std::fs::read_to_string(run.join("processes.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        {
            let rss = |v: &Value| v.as_u64().and_then(|x| rss_mb(x as u32));
            learner_rss = learner_rss.max(rss(&p["learner"]).unwrap_or(0.0));
            let now: Vec<f64> =
                p["actors"].as_array().into_iter().flatten().filter_map(rss).collect();
            if actor_rss.len() < now.len() {
                actor_rss.resize(now.len(), 0.0);
            }
            for (m, n) in actor_rss.iter_mut().zip(now) {
                *m = m.max(n);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output()?;
    if !out.status.success() {
        bail!("{name}: train failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let (env_s, upd_s, _) = metrics_window(&run.join("metrics.csv"), budget_s * 0.4)?;
    let (dropped, sent, learner_s_per_step, in_updates, split) = if actors.is_some() {
        let s: Value = serde_json::from_str(&std::fs::read_to_string(run.join("summary.json"))?)?;
        let busy = s["learner"]["update_busy_s"].as_f64().unwrap_or(0.0);
        let steps = s["learner"]["env_steps_received"].as_f64().unwrap_or(0.0);
        let wall = s["wall_s"].as_f64().unwrap_or(0.0);
        // The learner's uptime, part by part, as fractions of it.
        let t = &s["learner"]["time_s"];
        let up = t["uptime"].as_f64().unwrap_or(0.0).max(1e-9);
        let split: serde_json::Map<String, Value> = t
            .as_object()
            .into_iter()
            .flatten()
            .filter(|(k, _)| *k != "uptime")
            .map(|(k, v)| (k.clone(), json!(v.as_f64().unwrap_or(0.0) / up)))
            .collect();
        (
            s["batches_dropped"].as_u64().unwrap_or(0),
            s["batches_sent"].as_u64().unwrap_or(0),
            if steps > 0.0 { busy / steps } else { 0.0 },
            if wall > 0.0 { (busy / wall).min(1.0) } else { 0.0 },
            Value::Object(split),
        )
    } else {
        (0, 0, 0.0, 0.0, Value::Null)
    };
    let ratio = if env_s > 0.0 { upd_s * cfg.learn.batch_size as f64 / env_s } else { 0.0 };
    Ok(json!({
        "config": name,
        "algo": cfg.algo,
        // Learner seconds in updates per env step received, over the whole run.
        "learner_s_per_env_step": learner_s_per_step,
        // The fraction of the run's wall time the learner spent in updates; the rest is
        // receiving, granting credit, broadcasting, checkpointing and waiting for rows.
        "learner_update_fraction": in_updates,
        // The learner's uptime by part (updates, receive, credit, broadcast, checkpoint,
        // waiting_for_data, other), as fractions of it.
        "learner_time_fractions": split,
        "actors": actors,
        "env_steps_per_s": env_s,
        "updates_per_s": upd_s,
        "replay_ratio_achieved": ratio,
        "replay_ratio_target": cfg.learn.replay_ratio,
        "dropped_fraction": if sent > 0 { dropped as f64 / sent as f64 } else { 0.0 },
        "learner_rss_mb": learner_rss,
        "actor_rss_mb": actor_rss,
        "max_actor_rss_mb": actor_rss.iter().cloned().fold(0.0, f64::max),
    }))
}

/// The e2e part.
pub fn run(o: Opts) -> Result<Part> {
    // Unpredictable and owner-only, removed when the bench ends.
    let tmp = tempfile::Builder::new().prefix("bodyguard-bench-e2e-").tempdir()?;
    let dir = tmp.path().to_path_buf();
    let mut cfg = TrainConfig {
        eval_episodes: 1,
        checkpoint_every_s: 1e9,
        learn: bodyguard_shared::LearnConfig::reference(),
        ..TrainConfig::default()
    };
    let (budget, sizes): (f64, &[usize]) = if o.quick {
        cfg.learn.batch_size = 64;
        cfg.learn.learning_starts = 256;
        cfg.learn.hidden = 16;
        cfg.ppo_mut().rollout = 256;
        cfg.ppo_mut().epochs = 2;
        (5.0, &ACTORS[..2])
    } else {
        (30.0, &ACTORS)
    };
    let mut rows = Vec::new();
    for &n in sizes {
        rows.push(measure(&dir, &cfg, Some(n), budget)?);
    }
    let serial = measure(&dir, &cfg, None, budget)?;
    // Universal MAPPO at its defaults (the MAPPO paper's MPE values), the default process
    // layout (2 actors), beside MAUPG's row of the same layout above.
    let mappo_cfg = ConfigLayer::default().switch(&cfg, Algo::Mappo);
    let mappo = measure(&dir, &mappo_cfg, Some(TrainConfig::default().actors), budget)?;
    let maupg_same = rows
        .iter()
        .find(|r| r["actors"].as_u64() == Some(TrainConfig::default().actors as u64))
        .cloned()
        .unwrap_or(Value::Null);
    let rate = |r: &Value| r["env_steps_per_s"].as_f64().unwrap_or(0.0);
    let mappo_vs_maupg = rate(&mappo) / rate(&maupg_same).max(1e-9);
    let part = |r: &Value, k: &str| r["learner_time_fractions"][k].as_f64().unwrap_or(0.0);
    let best = rows.iter().filter_map(|r| r["env_steps_per_s"].as_f64()).fold(0.0, f64::max);
    let with_most = rows.last().and_then(|r| r["env_steps_per_s"].as_f64()).unwrap_or(0.0);
    let fmt_row = |r: &Value| {
        vec![
            r["config"].as_str().unwrap_or("").to_string(),
            format!("{:.0}", r["env_steps_per_s"].as_f64().unwrap_or(0.0)),
            format!("{:.1}", r["updates_per_s"].as_f64().unwrap_or(0.0)),
            format!("{:.2}", r["replay_ratio_achieved"].as_f64().unwrap_or(0.0)),
            format!("{:.2}%", 100.0 * r["dropped_fraction"].as_f64().unwrap_or(0.0)),
            format!("{:.0}", r["learner_rss_mb"].as_f64().unwrap_or(0.0)),
            format!("{:.0}", r["max_actor_rss_mb"].as_f64().unwrap_or(0.0)),
        ]
    };
    let mut body: Vec<Vec<String>> = rows.iter().map(fmt_row).collect();
    body.push(fmt_row(&serial));
    let table = format!(
        "e2e: bodyguard train, MAUPG on all 4 scenarios, reference config (batch {}, replay ratio {}), \
         K = {} envs per scenario and actor, {budget:.0} s each, rates after {:.0} s; env step = one \
         env advanced one 0.1 s step, counted when the learner receives it\n{}\
         {} actors deliver {:.0}% of the best configuration\n",
        cfg.learn.batch_size,
        cfg.learn.replay_ratio,
        cfg.envs_per_actor,
        budget * 0.4,
        table::render(
            &["config", "env steps/s", "updates/s", "replay ratio", "dropped", "learner RSS MB", "max actor RSS MB"],
            &body
        ),
        sizes.last().unwrap_or(&0),
        100.0 * with_most / best.max(1e-9),
    ) + &format!(
        "\ne2e by algorithm, {} actors, {budget:.0} s each (MAUPG at the reference config, MAPPO at \
         its defaults: rollout {} team steps, {} epochs x {} minibatch)\n{}\
         MAPPO trains on {mappo_vs_maupg:.2}x MAUPG's env steps per second\n",
        TrainConfig::default().actors,
        cfg.ppo().rollout,
        cfg.ppo().epochs,
        cfg.ppo().minibatches,
        table::render(
            &[
                "algo",
                "env steps/s",
                "learner ms per 1000 env steps",
                "learner in updates %",
                "learner waiting for data %",
                "learner receive / credit / broadcast %",
                "learner RSS MB",
            ],
            &[&maupg_same, &mappo]
                .iter()
                .map(|r| {
                    vec![
                        r["algo"].as_str().unwrap_or("").to_string(),
                        format!("{:.0}", rate(r)),
                        format!("{:.1}", 1e6 * r["learner_s_per_env_step"].as_f64().unwrap_or(0.0)),
                        format!(
                            "{:.1}",
                            100.0 * r["learner_update_fraction"].as_f64().unwrap_or(0.0)
                        ),
                        format!("{:.1}", 100.0 * part(r, "waiting_for_data")),
                        format!(
                            "{:.1} / {:.1} / {:.1}",
                            100.0 * part(r, "receive"),
                            100.0 * part(r, "credit"),
                            100.0 * part(r, "broadcast")
                        ),
                        format!("{:.0}", r["learner_rss_mb"].as_f64().unwrap_or(0.0)),
                    ]
                })
                .collect::<Vec<_>>()
        ),
    );
    Ok(Part {
        key: "e2e",
        json: json!({
            "unit": "env steps/s received by the learner (env step = one env advanced one 0.1 s step), updates/s, RSS in MB",
            "budget_s": budget,
            "window_from_s": budget * 0.4,
            "runs": rows,
            "serial": serial,
            "most_actors_vs_best": with_most / best.max(1e-9),
            "mappo": mappo,
            "mappo_vs_maupg_env_steps": mappo_vs_maupg,
        }),
        table,
    })
}

/// Env steps/s and updates/s against actor processes, the serial mode as a dashed level.
pub fn scaling_png(e2e: &Value, out: &Path) -> Result<()> {
    let runs = e2e["runs"].as_array().cloned().unwrap_or_default();
    let x: Vec<f64> = runs.iter().filter_map(|r| r["actors"].as_f64()).collect();
    let panel = |key: &str, title: &str, y_label: &str| Panel {
        title: title.into(),
        y_label: y_label.into(),
        curves: vec![Curve {
            label: "learner + N actor processes".into(),
            colour: 0,
            x: x.clone(),
            y: runs.iter().filter_map(|r| r[key].as_f64()).collect(),
        }],
        levels: vec![(
            "serial (one process)".into(),
            1,
            e2e["serial"][key].as_f64().unwrap_or(0.0),
        )],
    };
    figures::panels(
        out,
        "End to end on this box: scaling with actor processes",
        "actor processes",
        &[
            panel("env_steps_per_s", "Env steps delivered", "env steps/s"),
            panel("updates_per_s", "Learner updates", "updates/s"),
        ],
        2,
    )
}
