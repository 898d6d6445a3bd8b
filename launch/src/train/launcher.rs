//! The launcher: spawns the learner and N actors, watches them (restarting a crashed actor),
//! shows progress, stops everything at the budget or on Ctrl-C, and writes the run's
//! metrics and summary.

use super::serial::Recent;
use anyhow::{bail, Context, Result};
use bodyguard_actor::scenario::{scenario_id, REGISTRY};
use bodyguard_shared::ipc::{self as wire, Control, ControlMsg, StatusMsg};
use bodyguard_shared::Budget;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::counters::Counters;
use super::Run;

/// The run id (service namespace) of a run directory: its name, made safe, plus a suffix
/// unique to this launch.
fn new_run_id(dir: &Path) -> String {
    let name: String = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into())
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '-' })
        .take(64)
        .collect();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("{name}-{}-{nanos:08x}", std::process::id())
}

/// A sibling executable of the running one (`learner`, `actor`).
pub(crate) fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the bodyguard executable")?;
    let p = exe.with_file_name(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if !p.exists() {
        bail!(
            "{} not found beside {} (build with `cargo build --bins`)",
            p.display(),
            exe.display()
        );
    }
    Ok(p)
}

fn log_file(run: &Run, name: &str) -> Result<(Stdio, Stdio)> {
    let path = run.dir.join("logs").join(format!("{name}.log"));
    let f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    Ok((Stdio::from(f.try_clone()?), Stdio::from(f)))
}

/// Debian 12's OpenBLAS 0.3.21 does not recognise some newer CPUs and falls back to its
/// slowest kernel; on AVX-512 machines `SkylakeX` is correct and about 3x faster. An explicit
/// setting in the environment is always kept.
pub fn openblas_coretype() -> Option<&'static str> {
    if std::env::var_os("OPENBLAS_CORETYPE").is_some() {
        return None;
    }
    let cpu = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    cpu.lines()
        .find(|l| l.starts_with("flags"))
        .filter(|l| l.split_whitespace().any(|f| f == "avx512f"))
        .map(|_| "SkylakeX")
}

pub(crate) fn spawn(run: &Run, exe: &Path, name: &str, args: &[String]) -> Result<Child> {
    let (out, err) = log_file(run, name)?;
    let mut cmd = Command::new(exe);
    if let Some(core) = openblas_coretype() {
        cmd.env("OPENBLAS_CORETYPE", core);
    }
    cmd.args(args)
        .env("OPENBLAS_NUM_THREADS", "1")
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .with_context(|| format!("spawning {}", exe.display()))
}

fn learner_args(run: &Run, run_id: &str, epoch: u64, resume: bool) -> Vec<String> {
    let mut v = vec![
        "--run-id".into(),
        run_id.into(),
        "--run-dir".into(),
        run.dir.display().to_string(),
        "--epoch".into(),
        epoch.to_string(),
    ];
    if resume {
        v.push("--resume".into());
    }
    v
}

/// `RUN_DIR/processes.json`: the pids of the run's processes now (for users and tests).
fn write_pids(run: &Run, learner: &Child, actors: &[ActorProc]) -> Result<()> {
    let v = json!({
        "launcher": std::process::id(),
        "learner": learner.id(),
        "actors": actors.iter().map(|a| a.child.id()).collect::<Vec<_>>(),
    });
    let tmp = run.dir.join("processes.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&v)?)?;
    std::fs::rename(&tmp, run.dir.join("processes.json"))?;
    Ok(())
}

/// The learner host's Zenoh bridge: listens on the hosts file's endpoint with its
/// certificate files (or `--insecure`), and lets only the listed actor hosts publish.
fn spawn_bridge(run: &Run, run_id: &str, h: &super::Hosts) -> Result<Child> {
    let exe = std::env::current_exe().context("locating the bodyguard executable")?;
    let mut args: Vec<String> = vec![
        "bridge".into(),
        "--run".into(),
        run_id.into(),
        "--role".into(),
        "learner-host".into(),
        "--listen".into(),
        h.listen.clone(),
        "--actors".into(),
        h.total_actors().to_string(),
        "--config".into(),
        run.dir.join("config.toml").display().to_string(),
        "--stats".into(),
        run.dir.join("bridge.json").display().to_string(),
    ];
    args.extend(crate::train::remote::tls_args(h.tls.as_ref(), h.insecure));
    for (name, first, n) in h.remote_ids() {
        args.push("--remote".into());
        args.push(format!("{name}:{first}:{n}"));
    }
    spawn(run, &exe, "bridge", &args)
}

/// The message of a log line (without the time and level `tracing` writes before it).
fn log_message(line: &str) -> String {
    match line.split_once(" ERROR ") {
        Some((_, msg)) => msg.trim_start().to_string(),
        None => line.to_string(),
    }
}

pub(crate) fn describe(st: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match st.signal() {
        Some(sig) => format!("killed by signal {sig}"),
        None => st.to_string(),
    }
}

struct ActorProc {
    child: Child,
    scenarios: Vec<usize>,
    generation: u32,
    restarts: u32,
}

/// Scenarios of actor `i` of `n`: round-robin, so every scenario has an actor and, with fewer
/// actors than scenarios, an actor steps several.
pub fn assign(scenarios: &[usize], i: usize, n: usize) -> Vec<usize> {
    if scenarios.len() <= n {
        vec![scenarios[i % scenarios.len()]]
    } else {
        scenarios.iter().copied().skip(i).step_by(n).collect()
    }
}

fn names(ids: &[usize]) -> String {
    ids.iter().map(|&i| REGISTRY[i].name).collect::<Vec<_>>().join(",")
}

fn from_mask(mask: u32) -> Vec<usize> {
    (0..REGISTRY.len()).filter(|&i| mask & (1 << i) != 0).collect()
}

pub(crate) fn spawn_actor(
    run: &Run,
    exe: &Path,
    run_id: &str,
    id: usize,
    scenarios: &[usize],
    generation: u32,
) -> Result<Child> {
    let args = vec![
        "--run-id".into(),
        run_id.into(),
        "--config".into(),
        run.dir.join("config.toml").display().to_string(),
        "--actor-id".into(),
        id.to_string(),
        "--scenarios".into(),
        names(scenarios),
        "--generation".into(),
        generation.to_string(),
    ];
    spawn(run, exe, &format!("actor-{id}"), &args)
}

pub(crate) fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on a pid we spawned and have not reaped.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

/// Wait up to `t` for `child` to exit; SIGKILL it after that.
pub(crate) fn reap(child: &mut Child, t: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < t {
        if let Ok(Some(_)) = child.try_wait() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    false
}

/// Learner crashes survived per run before the launcher gives up.
const MAX_LEARNER_RESTARTS: u32 = 5;

/// Whether to restart a learner that exited (`signal`: the signal that killed it, if one did)
/// after `restarts` restarts so far. An exit it chose (an error it reported: a bad
/// checkpoint, diverged training) ends the run; a crash (a signal) restarts it from its
/// newest checkpoint, at most [`MAX_LEARNER_RESTARTS`] times.
fn restart_learner(signal: Option<i32>, restarts: u32) -> bool {
    signal.is_some() && restarts < MAX_LEARNER_RESTARTS
}

/// Run the learner and actors until the budget is spent or Ctrl-C. Returns whether it was
/// interrupted.
pub fn launch(run: &Run, scenarios: &[usize], quiet: bool) -> Result<bool> {
    let cfg = &run.cfg;
    let budget = cfg.budget;
    wire::quiet_logs();
    let cleaned = wire::clean_dead_nodes();
    if cleaned > 0 && !quiet {
        tracing::info!("cleaned up after {cleaned} dead iceoryx2 node(s) of earlier runs");
    }
    let run_id = match &run.hosts {
        Some(h) => h.run_id.clone(),
        None => new_run_id(&run.dir),
    };
    std::fs::write(run.dir.join("run_id"), &run_id)?;
    // With --hosts, this host runs actors 0..local_actors; the others run on their hosts.
    let local_actors = run.hosts.as_ref().map(|h| h.local_actors).unwrap_or(cfg.actors);
    // Resuming: the learner continues from the checkpoint, and so do the wall clock of a time
    // budget and the learner's incarnation count.
    let (wall_before, mut epoch) = if run.resume {
        let meta = bodyguard_learner::checkpoint::load_meta(&run.dir)?;
        (meta.wall_s, meta.epoch + 1)
    } else {
        (0.0, 0)
    };
    let sizing = wire::Sizing { actors: cfg.actors };
    let node = wire::run_node(&run_id, "launcher").map_err(anyhow::Error::msg)?;
    let ep = wire::episodes(&node, &run_id, sizing).map_err(anyhow::Error::msg)?;
    let episodes = ep.subscriber_builder().create().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let stp = wire::status(&node, &run_id, sizing).map_err(anyhow::Error::msg)?;
    let status = stp.subscriber_builder().create().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let ctl = wire::control(&node, &run_id, sizing).map_err(anyhow::Error::msg)?;
    let control = ctl.publisher_builder().create().map_err(|e| anyhow::anyhow!("{e:?}"))?;

    let learner_exe = sibling("learner")?;
    let actor_exe = sibling("actor")?;
    let mut learner =
        spawn(run, &learner_exe, "learner", &learner_args(run, &run_id, epoch, run.resume))?;
    let mut learner_restarts = 0u32;
    let mut dead_cleaned = 0usize;
    // The stats of bridges that died (and were restarted), oldest first: one entry per
    // restart, null where the dead bridge had written none.
    let mut bridge_earlier: Vec<serde_json::Value> = Vec::new();
    let mut bridge = match &run.hosts {
        Some(h) => {
            let b = spawn_bridge(run, &run_id, h)?;
            for (name, first, n) in h.remote_ids() {
                let port = h.listen.rsplit(':').next().unwrap_or("7447");
                let (proto, files) = if h.insecure {
                    ("tcp", format!("--insecure --name {name}"))
                } else {
                    ("tls", format!("--ca ca.pem --cert {name}.pem --key {name}.key"))
                };
                tracing::info!(
                    "waiting for host {name}: run `bodyguard actors --run {run_id} --connect \
                     {proto}/<this host>:{port} {files} --first-id {first} --count {n}` there"
                );
            }
            Some(b)
        }
        None => None,
    };
    let mut actors: Vec<ActorProc> = Vec::new();
    for i in 0..local_actors {
        let sc = assign(scenarios, i, cfg.actors);
        actors.push(ActorProc {
            child: spawn_actor(run, &actor_exe, &run_id, i, &sc, 0)?,
            scenarios: sc,
            generation: 0,
            restarts: 0,
        });
    }

    write_pids(run, &learner, &actors)?;

    let mut metrics = super::metrics::Metrics::open(&run.dir, run.resume)?;
    let mut recent = vec![Recent::default(); REGISTRY.len()];
    // Training wall time when the loop last looked (the final metrics row's time).
    let mut end_wall = wall_before;
    let mut counters = Counters::default();
    let start = Instant::now();
    let mut last_report = Instant::now();
    let mut last_steps = 0u64;
    let mut last_updates = 0u64;
    let mut interrupted = false;
    let mut failure: Option<String> = None;
    loop {
        if node.wait(Duration::from_millis(100)).is_err() {
            interrupted = true;
            break;
        }
        while let Ok(Some(e)) = episodes.receive() {
            let e = *e.payload();
            recent[e.scenario as usize % REGISTRY.len()].push((&e).into());
        }
        drain_status(&status, &mut counters, &mut actors);
        if let Ok(Some(st)) = learner.try_wait() {
            use std::os::unix::process::ExitStatusExt;
            let log = run.dir.join("logs/learner.log");
            if !restart_learner(st.signal(), learner_restarts) {
                let said = std::fs::read_to_string(&log)
                    .ok()
                    .and_then(|t| t.lines().rev().find(|l| l.contains("error")).map(log_message))
                    .unwrap_or_default();
                failure = Some(format!(
                    "the learner exited ({}): {said}; see {}",
                    describe(&st),
                    log.display()
                ));
                break;
            }
            dead_cleaned += wire::clean_dead_nodes();
            epoch += 1;
            learner_restarts += 1;
            let resume = bodyguard_learner::checkpoint::load_meta(&run.dir).is_ok();
            tracing::warn!(
                "the learner {}; restarting it {}",
                describe(&st),
                if resume { "from its newest checkpoint" } else { "afresh (no checkpoint yet)" }
            );
            learner =
                spawn(run, &learner_exe, "learner", &learner_args(run, &run_id, epoch, resume))?;
            write_pids(run, &learner, &actors)?;
        }
        if let (Some(b), Some(h)) = (bridge.as_mut(), &run.hosts) {
            if let Ok(Some(st)) = b.try_wait() {
                tracing::warn!("the bridge {}; restarting it", describe(&st));
                dead_cleaned += wire::clean_dead_nodes();
                // The new bridge counts from zero: what the dead one counted (refused peers
                // among it) is kept for summary.json.
                // Moved aside, so a successor that dies before its first write is not
                // mistaken for it (its slot then holds null).
                let stats = run.dir.join("bridge.json");
                bridge_earlier.push(read_json(&stats).unwrap_or(serde_json::Value::Null));
                let _ = std::fs::remove_file(&stats);
                *b = spawn_bridge(run, &run_id, h)?;
            }
        }
        let mut respawned = false;
        for (i, a) in actors.iter_mut().enumerate() {
            if let Ok(Some(st)) = a.child.try_wait() {
                // Whatever the dead actor reported is still queued in its publisher's
                // segment: take it before cleaning up after its node removes that.
                drain_status(&status, &mut counters, &mut []);
                dead_cleaned += wire::clean_dead_nodes();
                a.generation += 1;
                a.restarts += 1;
                tracing::warn!(
                    "actor {i} {}; restarting it on {}",
                    describe(&st),
                    names(&a.scenarios)
                );
                a.child = spawn_actor(run, &actor_exe, &run_id, i, &a.scenarios, a.generation)?;
                respawned = true;
            }
        }
        if respawned {
            write_pids(run, &learner, &actors)?;
        }
        let wall = wall_before + start.elapsed().as_secs_f64();
        end_wall = wall;
        let done = match budget {
            Budget::Seconds(s) => wall >= s,
            Budget::EnvSteps(n) => counters.learner.env_steps >= n,
        };
        if last_report.elapsed() >= Duration::from_secs(2) || done {
            let dt = last_report.elapsed().as_secs_f64();
            // A live summary (what the processes reported so far), so a running run can be
            // inspected; the final one below replaces it.
            let live = json!({
                "running": true,
                "learner_restarts": learner_restarts,
                "learner_epoch": epoch,
                "dead_nodes_cleaned": dead_cleaned,
                "resumed": run.resume,
                "training_wall_s": wall,
            });
            write_summary(run, &run_id, &counters, &actors, start.elapsed().as_secs_f64(), live)?;
            metrics_row(&mut metrics, wall, &counters, &recent)?;
            if !quiet {
                let shown: Vec<String> = scenarios
                    .iter()
                    .map(|&i| format!("{} {:.4}", REGISTRY[i].name, recent[i].avg_rt))
                    .collect();
                eprintln!(
                    "[{wall:5.0}s] env steps {:>9} ({:>6.0}/s)  updates {:>6} ({:>5.1}/s)  dropped {}  RT: {}",
                    counters.learner.env_steps,
                    (counters.learner.env_steps.saturating_sub(last_steps)) as f64 / dt,
                    counters.learner.version,
                    (counters.learner.version.saturating_sub(last_updates)) as f64 / dt,
                    counters.actor_totals().1,
                    shown.join(", ")
                );
            }
            last_steps = counters.learner.env_steps;
            last_updates = counters.learner.version;
            last_report = Instant::now();
        }
        if done {
            break;
        }
    }

    // Stop the actors first (so every batch they sent can still be received), then the
    // learner, which writes the final checkpoint.
    let _ = control.send_copy(ControlMsg::new(wire::ALL_ACTORS, Control::Stop));
    let stop = Instant::now();
    for a in actors.iter_mut() {
        // One deadline for all of them (they stop in parallel): 2 s.
        let left = Duration::from_secs(2).saturating_sub(stop.elapsed());
        if !reap(&mut a.child, left.max(Duration::from_millis(50))) {
            tracing::warn!("an actor did not stop in time and was killed");
        }
    }
    std::thread::sleep(Duration::from_millis(100));
    signal(&learner, libc::SIGTERM);
    // The learner runs the updates still owed (at most 2 s) and writes the final checkpoint.
    let learner_clean = reap(&mut learner, Duration::from_secs(4));
    let deadline = Instant::now() + Duration::from_millis(500);
    while Instant::now() < deadline {
        drain_status(&status, &mut counters, &mut []);
        std::thread::sleep(Duration::from_millis(20));
    }
    if let Some(mut b) = bridge.take() {
        // STOP went out through the bridge (control blocks until delivered); then it goes.
        std::thread::sleep(Duration::from_millis(300));
        signal(&b, libc::SIGTERM);
        reap(&mut b, Duration::from_secs(2));
    }
    drop((episodes, status, control));
    drop((ep, stp, ctl));
    drop(node);
    dead_cleaned += wire::clean_dead_nodes();
    let (nodes_left, services_left) = wire::leftovers(&run_id);
    if !nodes_left.is_empty() || !services_left.is_empty() {
        tracing::warn!(
            "iceoryx2 still lists {} node(s) and {} service(s) of this run",
            nodes_left.len(),
            services_left.len()
        );
    }
    let mut bridge_stats = read_json(&run.dir.join("bridge.json"));
    if let Some(serde_json::Value::Object(b)) = bridge_stats.as_mut() {
        b.insert("restarts".into(), json!(bridge_earlier.len()));
        b.insert("earlier_incarnations".into(), json!(bridge_earlier));
    }
    let extra = json!({
        "running": false,
        "bridge": bridge_stats,
        "learner_restarts": learner_restarts,
        "learner_epoch": epoch,
        "dead_nodes_cleaned": dead_cleaned,
        "resumed": run.resume,
        "training_wall_s": wall_before + start.elapsed().as_secs_f64(),
        "stop_s": stop.elapsed().as_secs_f64(),
        "iceoryx2_leftovers": { "nodes": nodes_left, "services": services_left },
    });
    write_summary(run, &run_id, &counters, &actors, start.elapsed().as_secs_f64(), extra)?;
    // The learner's last message (sent after the stop, with its final counters and the
    // diagnostics of its last updates) as the final metrics row: the loop's rows are 2 s
    // apart and its last one may predate the end of a short run.
    metrics_row(&mut metrics, end_wall, &counters, &recent)?;
    if let Some(f) = failure {
        bail!(f);
    }
    if !learner_clean {
        bail!("the learner did not stop in time; its last checkpoint may be older than the run");
    }
    if interrupted {
        tracing::info!(
            "interrupted: stopped all processes, final checkpoint written; continue with \
             `bodyguard train --resume {}`",
            run.dir.display()
        );
    }
    Ok(interrupted)
}

/// Take every queued status message into `counters`, and each actor's current scenarios
/// into `actors` (when given).
fn drain_status(
    status: &iceoryx2::port::subscriber::Subscriber<iceoryx2::service::ipc::Service, StatusMsg, ()>,
    counters: &mut Counters,
    actors: &mut [ActorProc],
) {
    while let Ok(Some(s)) = status.receive() {
        let s = *s.payload();
        counters.absorb(s);
        if s.role != wire::ROLE_ACTOR {
            continue;
        }
        let a = actors.get_mut(s.id as usize);
        // Only the running generation's report says what it runs now.
        if let Some(a) = a.filter(|a| u64::from(a.generation) == s.epoch) {
            let sc = from_mask(s.scenario);
            if !sc.is_empty() {
                a.scenarios = sc;
            }
        }
    }
}

/// One `metrics.csv` row of the learner's latest counters and diagnostics at `wall`.
fn metrics_row(
    metrics: &mut super::metrics::Metrics,
    wall: f64,
    counters: &Counters,
    recent: &[Recent],
) -> Result<()> {
    metrics.row(&super::metrics::Row {
        wall_s: wall,
        env_steps: counters.learner.env_steps,
        updates: counters.learner.version,
        replay_len: counters.learner.replay_len,
        dropped: counters.actor_totals().1,
        diag: &counters.learner.diag,
        recent,
    })
}

fn write_summary(
    run: &Run,
    run_id: &str,
    counters: &Counters,
    procs: &[ActorProc],
    wall: f64,
    extra: serde_json::Value,
) -> Result<()> {
    let l = &counters.learner;
    let a: Vec<serde_json::Value> = counters
        .actor_ids()
        .into_iter()
        .filter_map(|id| counters.current(id).map(|r| (id, r)))
        .map(|(id, r)| {
            let s = &r.last;
            let earlier: Vec<serde_json::Value> = counters
                .generations(id)
                .filter(|(g, _)| *g < s.epoch)
                .map(|(g, r)| {
                    json!({
                        "generation": g,
                        "batches_sent": r.last.batches,
                        "batches_dropped": r.last.dropped,
                        "env_steps": r.last.env_steps,
                        "episodes": r.last.replay_len,
                        "reports": r.reports,
                        "last_report_uptime_s": r.last.uptime_s,
                        "final": r.last.final_msg == 1,
                    })
                })
                .collect();
            json!({
                "id": id,
                "scenarios": from_mask(s.scenario).iter().map(|&i| REGISTRY[i].name).collect::<Vec<_>>(),
                "batches_sent": s.batches,
                "batches_dropped": s.dropped,
                "env_steps": s.env_steps,
                "weights_version": s.version,
                "weights_rejected": s.rejected,
                "episodes": s.replay_len,
                "final": s.final_msg == 1,
                "generation": s.epoch,
                "reports": r.reports,
                "restarts": procs.get(id as usize).map(|p| p.restarts).unwrap_or(0),
                "earlier_generations": counters.earlier(id).map(|e| json!({
                    "generations": earlier,
                    "batches_sent": e.batches,
                    "batches_dropped": e.dropped,
                    "env_steps": e.env_steps,
                    "episodes": e.episodes,
                })),
                "busy_s": s.busy_s,
                "publish_fraction": if s.busy_s > 0.0 { s.publish_s / s.busy_s } else { 0.0 },
                "env_steps_per_busy_s": if s.busy_s > 0.0 { s.env_steps as f64 / s.busy_s } else { 0.0 },
            })
        })
        .collect();
    let per: serde_json::Map<String, serde_json::Value> = REGISTRY
        .iter()
        .enumerate()
        .map(|(i, e)| (e.name.to_string(), json!(l.per_scenario[i])))
        .collect();
    let (sent, dropped) = counters.actor_totals();
    let mut v = json!({
        "run_id": run_id,
        "wall_s": wall,
        "learner": {
            "batches_received": l.batches,
            "batches_lost_in_transit": l.dropped,
            "batches_rejected": l.rejected,
            "env_steps_received": l.env_steps,
            "updates": l.version,
            "updates_skipped": l.skipped,
            "update_busy_s": l.busy_s,
            "replay_len": l.replay_len,
            "env_steps_by_scenario": per,
            "rows_over_budget_or_after_stop": l.over_budget,
            // On-policy: rows whose acting policy was beyond `ppo.max_policy_lag`.
            "rows_stale_dropped": l.stale,
            "epoch": l.epoch,
            "final": l.final_msg == 1,
        },
        "actors": a,
        "batches_sent": sent,
        "batches_dropped": dropped,
        "env_steps_per_s": l.env_steps as f64
            / extra["training_wall_s"].as_f64().unwrap_or(wall).max(1e-9),
    });
    if let (Some(o), serde_json::Value::Object(e)) = (v.as_object_mut(), extra) {
        o.extend(e);
    }
    // Written whole or not at all: a reader never sees half a file.
    let tmp = run.dir.join("summary.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&v)?)?;
    std::fs::rename(&tmp, run.dir.join("summary.json"))?;
    Ok(())
}

/// `bodyguard swap`: tell actor `actor` of the run in `run_dir` to switch scenario.
pub fn swap(run_dir: &Path, actor: u32, scenario: &str) -> Result<()> {
    let id = scenario_id(scenario)?;
    let run_id = std::fs::read_to_string(run_dir.join("run_id")).with_context(|| {
        format!("{} is not a running training run (no run_id file)", run_dir.display())
    })?;
    let cfg = bodyguard_shared::TrainConfig::load(&run_dir.join("config.toml"))?;
    if actor as usize >= cfg.actors {
        bail!("the run has actors 0..{}; there is no actor {actor}", cfg.actors);
    }
    wire::quiet_logs();
    let node = wire::run_node(run_id.trim(), "swap").map_err(anyhow::Error::msg)?;
    let ctl = wire::control(&node, run_id.trim(), wire::Sizing { actors: cfg.actors })
        .map_err(anyhow::Error::msg)?;
    let p = ctl.publisher_builder().create().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let sizing = wire::Sizing { actors: cfg.actors };
    let stp = wire::status(&node, run_id.trim(), sizing).map_err(anyhow::Error::msg)?;
    let status = stp.subscriber_builder().create().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let n = p
        .send_copy(ControlMsg::new(actor, Control::Swap(id as u32)))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    if n == 0 {
        bail!("no actor is listening on run {}: is it still running?", run_id.trim());
    }
    // A sample lives only as long as its publisher: stay until the actor reports the change.
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(10) {
        if node.wait(Duration::from_millis(20)).is_err() {
            bail!("interrupted before actor {actor} confirmed the swap");
        }
        while let Ok(Some(s)) = status.receive() {
            let s = *s.payload();
            if s.role == wire::ROLE_ACTOR && s.id == actor && s.scenario == 1 << id {
                println!("actor {actor} of {} now runs {scenario}", run_id.trim());
                return Ok(());
            }
        }
    }
    bail!("actor {actor} did not confirm the swap within 10 s")
}

/// A JSON file's value, or `None` when it is missing or does not parse.
fn read_json(path: &Path) -> Option<serde_json::Value> {
    std::fs::read_to_string(path).ok().and_then(|t| serde_json::from_str(&t).ok())
}

#[cfg(test)]
mod tests {
    use super::{log_message, restart_learner, MAX_LEARNER_RESTARTS};

    #[test]
    fn a_crashed_learner_is_restarted_a_few_times_an_erring_one_never() {
        assert!(restart_learner(Some(9), 0), "SIGKILL: restart from the checkpoint");
        assert!(restart_learner(Some(11), MAX_LEARNER_RESTARTS - 1));
        assert!(!restart_learner(Some(9), MAX_LEARNER_RESTARTS), "a crash loop ends the run");
        assert!(!restart_learner(None, 0), "an error it reported ends the run");
    }

    #[test]
    fn a_logged_error_is_quoted_without_its_time_and_level() {
        let line = "2026-12-15T04:00:00.123456Z ERROR learner error: the training diverged";
        assert_eq!(log_message(line), "learner error: the training diverged");
        assert_eq!(log_message("learner error: plain"), "learner error: plain");
    }
}
