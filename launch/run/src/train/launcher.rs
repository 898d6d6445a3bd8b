//! The launcher: spawns the learner and N actors, watches them (restarting a crashed actor),
//! shows progress, stops everything at the budget or on Ctrl-C, and writes the run's
//! metrics and summary.

use super::serial::Recent;
use crate::progress::Unit;
use anyhow::{bail, Context, Result};
use bodyguard_actor::scenario::{scenario_id, REGISTRY};
use bodyguard_shared::ipc::{
    self as wire, ActorStatus, Control, ControlMsg, LearnerStatus, Pub as Publisher, Sub,
};
use bodyguard_shared::Budget;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::counters::Counters;
use super::procs::{actor_args, assign, names, sibling};
use super::supervisor::{describe, Restart, Supervisor};
use super::Run;
use bodyguard_net::bridge::Nonce;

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

/// The learner host's Zenoh bridge: listens on the hosts file's endpoint with its
/// certificate files (or `--insecure`), and lets only the listed actor hosts publish.
fn bridge_args(run: &Run, run_id: &str, h: &super::Hosts, nonce: Nonce) -> Vec<String> {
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
        "--nonce".into(),
        nonce.hex(),
    ];
    args.extend(crate::train::remote::tls_args(h.tls.as_ref(), h.insecure));
    for (name, first, n) in h.remote_ids() {
        args.push("--remote".into());
        args.push(format!("{name}:{first}:{n}"));
    }
    args
}

/// The message of a log line (without the time and level `tracing` writes before it).
fn log_message(line: &str) -> String {
    match line.split_once(" ERROR ") {
        Some((_, msg)) => msg.trim_start().to_string(),
        None => line.to_string(),
    }
}

/// What each of the learner host's workers is.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Role {
    Learner,
    Bridge,
    /// Actor `id`, stepping `scenarios` (which `bodyguard swap` changes while it runs).
    Actor {
        id: usize,
        scenarios: Vec<usize>,
    },
}

fn from_mask(mask: u32) -> Vec<usize> {
    (0..REGISTRY.len()).filter(|&i| mask & (1 << i) != 0).collect()
}

/// Learner crashes survived per run before the launcher gives up.
const MAX_LEARNER_RESTARTS: u32 = 5;

/// The learner's policy: an exit it chose (an error it reported: a bad checkpoint, diverged
/// training) ends the run; a crash (a signal) restarts it from its newest checkpoint, at most
/// [`MAX_LEARNER_RESTARTS`] times. Actors and the bridge are always restarted.
const LEARNER_RESTART: Restart = Restart::OnSignal { max: MAX_LEARNER_RESTARTS };

/// One launch of a run on this host: its supervisor and workers, and what the launcher has
/// counted so far. The launcher's own iceoryx2 ports stay with [`launch`], which drops them
/// in order.
struct Launch<'r> {
    run: &'r Run,
    run_id: String,
    config: PathBuf,
    sup: Supervisor<Role>,
    /// The learner's worker index.
    learner: usize,
    /// The learner's incarnation (continued from the checkpoint on resume).
    epoch: u64,
    counters: Counters,
    recent: Vec<Recent>,
    dead_cleaned: usize,
    /// The stats of bridges that died (and were restarted), oldest first: one entry per
    /// restart, null where the dead bridge had written none.
    bridge_earlier: Vec<serde_json::Value>,
    /// The run's nonce (`RUN/run_nonce`), with `--hosts`.
    nonce: Option<Nonce>,
}

impl<'r> Launch<'r> {
    /// Start the learner, the bridge (with `--hosts`) and this host's actors.
    fn start(run: &'r Run, run_id: String, scenarios: &[usize], epoch: u64) -> Result<Self> {
        let cfg = &run.cfg;
        let learner_exe = sibling("learner")?;
        let actor_exe = sibling("actor")?;
        let config = run.dir.join("config.toml");
        let mut sup = Supervisor::new(run.dir.join("logs"))?;
        let args = learner_args(run, &run_id, epoch, run.resume);
        let learner = sup.start(Role::Learner, "learner", &learner_exe, &args, LEARNER_RESTART)?;
        let nonce =
            run.hosts.as_ref().map(|_| bodyguard_net::bridge::run_nonce(&run.dir)).transpose()?;
        if let (Some(h), Some(nonce)) = (&run.hosts, nonce) {
            let exe = std::env::current_exe().context("locating the bodyguard executable")?;
            let args = bridge_args(run, &run_id, h, nonce);
            sup.start(Role::Bridge, "bridge", &exe, &args, Restart::Always)?;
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
        }
        // With --hosts, this host runs actors 0..local_actors; the others run on their hosts.
        let local_actors = run.hosts.as_ref().map(|h| h.local_actors).unwrap_or(cfg.actors);
        for id in 0..local_actors {
            let sc = assign(scenarios, id, cfg.actors);
            let args = actor_args(&config, &run_id, id, &sc, 0);
            let role = Role::Actor { id, scenarios: sc };
            sup.start(role, &format!("actor-{id}"), &actor_exe, &args, Restart::Always)?;
        }
        let l = Launch {
            run,
            run_id,
            config,
            sup,
            learner,
            epoch,
            counters: Counters::default(),
            recent: vec![Recent::default(); REGISTRY.len()],
            dead_cleaned: 0,
            bridge_earlier: Vec::new(),
            nonce,
        };
        l.write_pids()?;
        Ok(l)
    }

    /// `RUN_DIR/processes.json`: the pids of the run's processes now (for users and tests).
    fn write_pids(&self) -> Result<()> {
        let pid = |pick: &dyn Fn(&Role) -> bool| {
            let ws = self.sup.workers().iter().filter(|w| pick(&w.kind));
            ws.map(|w| w.pid()).collect::<Vec<_>>()
        };
        let v = json!({
            "launcher": std::process::id(),
            "learner": pid(&|k| matches!(k, Role::Learner)).first(),
            "actors": pid(&|k| matches!(k, Role::Actor { .. })),
        });
        let tmp = self.run.dir.join("processes.json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&v)?)?;
        std::fs::rename(&tmp, self.run.dir.join("processes.json"))?;
        Ok(())
    }

    /// React to every worker that exited since the last look: restart it the way its role
    /// needs, or (a learner that reported an error, or crashed too often) return why the run
    /// must end.
    fn handle_exits(&mut self, status: &Status) -> Result<Option<String>> {
        let exits = self.sup.poll();
        for ex in &exits {
            match self.sup.worker(ex.index).kind.clone() {
                Role::Learner if !ex.restart => {
                    let log = self.run.dir.join("logs/learner.log");
                    let said = std::fs::read_to_string(&log)
                        .ok()
                        .and_then(|t| {
                            t.lines().rev().find(|l| l.contains("error")).map(log_message)
                        })
                        .unwrap_or_default();
                    return Ok(Some(format!(
                        "the learner exited ({}): {said}; see {}",
                        describe(&ex.status),
                        log.display()
                    )));
                }
                Role::Learner => {
                    self.dead_cleaned += wire::clean_dead_nodes();
                    self.epoch += 1;
                    let resume = bodyguard_learner::checkpoint::load_meta(&self.run.dir).is_ok();
                    tracing::warn!(
                        "the learner {}; restarting it {}",
                        describe(&ex.status),
                        if resume {
                            "from its newest checkpoint"
                        } else {
                            "afresh (no checkpoint yet)"
                        }
                    );
                    let (run, run_id, epoch) = (self.run, &self.run_id, self.epoch);
                    self.sup.respawn(ex.index, |_| learner_args(run, run_id, epoch, resume))?;
                }
                Role::Bridge => {
                    let (Some(h), Some(nonce)) = (&self.run.hosts, self.nonce) else { continue };
                    tracing::warn!("the bridge {}; restarting it", describe(&ex.status));
                    self.dead_cleaned += wire::clean_dead_nodes();
                    // The new bridge counts from zero: what the dead one counted (refused
                    // peers among it) is kept for summary.json. Moved aside, so a successor
                    // that dies before its first write is not mistaken for it (its slot then
                    // holds null).
                    let stats = self.run.dir.join("bridge.json");
                    self.bridge_earlier.push(read_json(&stats).unwrap_or(serde_json::Value::Null));
                    let _ = std::fs::remove_file(&stats);
                    let (run, run_id) = (self.run, &self.run_id);
                    self.sup.respawn(ex.index, |_| bridge_args(run, run_id, h, nonce))?;
                }
                Role::Actor { id, scenarios } => {
                    // Whatever the dead actor reported is still queued in its publisher's
                    // segment: take it before cleaning up after its node removes that.
                    status.drain(&mut self.counters, None);
                    self.dead_cleaned += wire::clean_dead_nodes();
                    tracing::warn!(
                        "actor {id} {}; restarting it on {}",
                        describe(&ex.status),
                        names(&scenarios)
                    );
                    let (config, run_id) = (&self.config, &self.run_id);
                    self.sup.respawn(ex.index, |w| {
                        actor_args(config, run_id, id, &scenarios, w.generation)
                    })?;
                }
            }
        }
        // A restart after its back-off starts in a later poll, with no exit: its pid is new too.
        if self.sup.take_started() || !exits.is_empty() {
            self.write_pids()?;
        }
        Ok(None)
    }

    /// The progress line: env steps and updates with their rates since the last line, dropped
    /// batches, recent RT of every trained scenario.
    fn progress(&self, wall: f64, scenarios: &[usize], rate: (f64, f64)) -> String {
        let shown: Vec<String> = scenarios
            .iter()
            .map(|&i| format!("{} {:.4}", REGISTRY[i].name, self.recent[i].avg_rt))
            .collect();
        let l = &self.counters.learner;
        format!(
            "[{wall:5.0}s] env steps {:>9} ({:>6.0}/s)  updates {:>6} ({:>5.1}/s)  dropped {}  RT: {}",
            l.env_steps,
            rate.0,
            l.updates,
            rate.1,
            self.counters.actor_totals().1,
            shown.join(", ")
        )
    }

    /// What `summary.json` adds to the processes' counters about the launch itself.
    fn launch_json(&self, running: bool, training_wall_s: f64) -> serde_json::Value {
        json!({
            "running": running,
            "learner_restarts": self.sup.worker(self.learner).generation,
            "learner_epoch": self.epoch,
            "dead_nodes_cleaned": self.dead_cleaned,
            "resumed": self.run.resume,
            "training_wall_s": training_wall_s,
        })
    }

    /// Stop the actors first (so every batch they sent can still be received), then the
    /// learner, which writes the final checkpoint, then the bridge. Whether the learner
    /// stopped in time.
    fn stop(&mut self, control: &Publisher<ControlMsg>, status: &Status) -> bool {
        let _ = control.send_copy(ControlMsg::new(wire::ALL_ACTORS, Control::Stop));
        let is_actor = |k: &Role| matches!(k, Role::Actor { .. });
        // One deadline for all of them (they stop in parallel): 2 s.
        let killed = self.sup.reap(is_actor, Duration::from_secs(2));
        if killed > 0 {
            tracing::warn!("{killed} actor(s) did not stop in time and were killed");
        }
        std::thread::sleep(Duration::from_millis(100));
        // The learner runs the updates still owed (at most 2 s of them) and writes the final
        // checkpoint. The deadline is generous: `reap` returns as soon as it exits, and on a
        // loaded machine (a CI run beside a training run) 4 s was once too short: the
        // learner had written its checkpoint but not exited, and the run ended in an error.
        let is_learner = |k: &Role| *k == Role::Learner;
        self.sup.signal(is_learner, libc::SIGTERM);
        let learner_clean = self.sup.reap(is_learner, Duration::from_secs(20)) == 0;
        let deadline = Instant::now() + Duration::from_millis(500);
        while Instant::now() < deadline {
            status.drain(&mut self.counters, None);
            std::thread::sleep(Duration::from_millis(20));
        }
        if self.run.hosts.is_some() {
            // STOP went out through the bridge (control blocks until delivered); then it goes.
            std::thread::sleep(Duration::from_millis(300));
            self.sup.signal(|k| *k == Role::Bridge, libc::SIGTERM);
            self.sup.reap(|k| *k == Role::Bridge, Duration::from_secs(2));
        }
        learner_clean
    }

    /// The bridge's stats (`bridge.json`) with the earlier incarnations' beside them.
    fn bridge_json(&self) -> Option<serde_json::Value> {
        let mut stats = read_json(&self.run.dir.join("bridge.json"));
        if let Some(serde_json::Value::Object(b)) = stats.as_mut() {
            b.insert("restarts".into(), json!(self.bridge_earlier.len()));
            b.insert("earlier_incarnations".into(), json!(self.bridge_earlier));
        }
        stats
    }
}

/// Run the learner and actors until the budget is spent or Ctrl-C. Returns whether it was
/// interrupted.
pub fn launch(run: &Run, scenarios: &[usize], quiet: bool) -> Result<bool> {
    let cfg = &run.cfg;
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
    // Resuming: the learner continues from the checkpoint, and so do the wall clock of a time
    // budget and the learner's incarnation count.
    let meta =
        run.resume.then(|| bodyguard_learner::checkpoint::load_meta(&run.dir)).transpose()?;
    let (wall_before, epoch) = meta.as_ref().map_or((0.0, 0), |m| (m.wall_s, m.epoch + 1));
    let wire::MonitorPorts { node, episodes, actors, learner, control } =
        wire::MonitorPorts::open(&run_id, "launcher", cfg.actors)?;
    let status = Status { actors, learner };

    let mut l = Launch::start(run, run_id.clone(), scenarios, epoch)?;
    if let Some(m) = &meta {
        // What the checkpoint holds, until the resumed learner reports (it continues these
        // counters): a run resumed with its budget already spent stops before it does, and
        // its summary must still say what it trained.
        l.counters.learner = m.learner_status();
    }
    let mut metrics = super::metrics::Metrics::open(&run.dir, run.resume)?;
    let mut ttq = if run.hosts.is_none() {
        super::ttq::TimeToQlb::open(&run.dir, cfg, scenarios, run.resume, wall_before)?
    } else {
        None
    };
    // Training wall time when the loop last looked (the final metrics row's time).
    let mut end_wall = wall_before;
    let start = Instant::now();
    let mut last_report = Instant::now();
    let (mut last_steps, mut last_updates) = (0u64, 0u64);
    let progress = match cfg.budget {
        Budget::Seconds(s) => crate::progress::Progress::new(s.ceil() as u64, Unit::Seconds, quiet),
        Budget::EnvSteps(n) => crate::progress::Progress::new(n, Unit::EnvSteps, quiet),
    };
    let mut interrupted = false;
    let mut spent = false;
    let mut failure: Option<String> = None;
    loop {
        if node.wait(Duration::from_millis(100)).is_err() {
            interrupted = true;
            break;
        }
        while let Ok(Some(e)) = episodes.receive() {
            let e = *e.payload();
            l.recent[e.scenario as usize % REGISTRY.len()].push((&e).into());
        }
        status.drain(&mut l.counters, Some(&mut l.sup));
        if let Some(f) = l.handle_exits(&status)? {
            failure = Some(f);
            break;
        }
        let wall = wall_before + start.elapsed().as_secs_f64();
        end_wall = wall;
        let done = match cfg.budget {
            Budget::Seconds(s) => wall >= s,
            Budget::EnvSteps(n) => l.counters.learner.env_steps >= n,
        };
        if last_report.elapsed() >= Duration::from_secs(2) || done {
            let dt = last_report.elapsed().as_secs_f64();
            // A live summary (what the processes reported so far), so a running run can be
            // inspected; the final one below replaces it.
            let mut live = l.launch_json(true, wall);
            if let Some(t) = ttq.as_mut() {
                // An evaluation that fails (a checkpoint being replaced) waits for the next.
                if let Err(e) = t.poll(&run.dir, wall) {
                    tracing::warn!("time-to-QLB evaluation: {e:#}");
                }
                live["time_to_qlb"] = t.json();
            }
            let elapsed = start.elapsed().as_secs_f64();
            write_summary(run, &run_id, &l.counters, &l.sup, elapsed, live)?;
            metrics_row(&mut metrics, wall, &l.counters, &l.recent)?;
            let (steps, updates) = (l.counters.learner.env_steps, l.counters.learner.updates);
            let rate = (
                steps.saturating_sub(last_steps) as f64 / dt,
                updates.saturating_sub(last_updates) as f64 / dt,
            );
            let position = match cfg.budget {
                Budget::Seconds(_) => wall as u64,
                Budget::EnvSteps(_) => steps,
            };
            progress.update(position, &l.progress(wall, scenarios, rate));
            (last_steps, last_updates) = (steps, updates);
            last_report = Instant::now();
        }
        if done {
            spent = true;
            break;
        }
    }

    progress.finish();
    let stop = Instant::now();
    let learner_clean = l.stop(&control, &status);
    drop((episodes, status, control));
    drop(node);
    l.dead_cleaned += wire::clean_dead_nodes();
    let (nodes_left, services_left) = wire::leftovers(&run_id);
    if !nodes_left.is_empty() || !services_left.is_empty() {
        tracing::warn!(
            "iceoryx2 still lists {} node(s) and {} service(s) of this run",
            nodes_left.len(),
            services_left.len()
        );
    }
    let mut extra = l.launch_json(false, wall_before + start.elapsed().as_secs_f64());
    if let serde_json::Value::Object(o) = &mut extra {
        o.insert("bridge".into(), json!(l.bridge_json()));
        o.insert("stop_s".into(), json!(stop.elapsed().as_secs_f64()));
        let leftovers = json!({ "nodes": nodes_left, "services": services_left });
        o.insert("iceoryx2_leftovers".into(), leftovers);
        // Whether this run trained its whole budget (what `bodyguard sweep` skips a run on):
        // not interrupted, no failure, the learner stopped cleanly.
        if let Some(t) = &ttq {
            o.insert("time_to_qlb".into(), t.json());
        }
        o.insert("budget".into(), json!(cfg.budget.to_string()));
        o.insert("budget_spent".into(), json!(spent && failure.is_none() && learner_clean));
    }
    write_summary(run, &run_id, &l.counters, &l.sup, start.elapsed().as_secs_f64(), extra)?;
    // The learner's last message (sent after the stop, with its final counters and the
    // diagnostics of its last updates) as the final metrics row: the loop's rows are 2 s
    // apart and its last one may predate the end of a short run.
    metrics_row(&mut metrics, end_wall, &l.counters, &l.recent)?;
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

/// The launcher's two status subscriptions.
struct Status {
    actors: Sub<ActorStatus>,
    learner: Sub<LearnerStatus>,
}

impl Status {
    /// Take every queued status message into `counters`, and each actor's current scenarios
    /// into the supervisor's actor workers (when given).
    fn drain(&self, counters: &mut Counters, mut sup: Option<&mut Supervisor<Role>>) {
        while let Ok(Some(s)) = self.learner.receive() {
            counters.absorb_learner(*s.payload());
        }
        while let Ok(Some(s)) = self.actors.receive() {
            let s = *s.payload();
            counters.absorb_actor(s);
            let Some(sup) = sup.as_deref_mut() else { continue };
            // Only the running generation's report says what it runs now.
            let current = sup.workers_mut().iter_mut().find(|w| {
                matches!(w.kind, Role::Actor { id, .. } if id == s.id as usize)
                    && u64::from(w.generation) == s.generation
            });
            if let Some(Role::Actor { scenarios, .. }) = current.map(|w| &mut w.kind) {
                let sc = from_mask(s.scenarios);
                if !sc.is_empty() {
                    *scenarios = sc;
                }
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
        updates: counters.learner.updates,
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
    sup: &Supervisor<Role>,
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
                .filter(|(g, _)| *g < s.generation)
                .map(|(g, r)| {
                    json!({
                        "generation": g,
                        "batches_sent": r.last.batches_sent,
                        "batches_dropped": r.last.batches_dropped,
                        "env_steps": r.last.env_steps,
                        "episodes": r.last.episodes,
                        "reports": r.reports,
                        "last_report_uptime_s": r.last.uptime_s,
                        "final": r.last.final_msg == 1,
                    })
                })
                .collect();
            json!({
                "id": id,
                "scenarios": from_mask(s.scenarios).iter().map(|&i| REGISTRY[i].name).collect::<Vec<_>>(),
                "batches_sent": s.batches_sent,
                "batches_dropped": s.batches_dropped,
                "env_steps": s.env_steps,
                "weights_version": s.weights_version,
                "weights_rejected": s.weights_rejected,
                "episodes": s.episodes,
                "final": s.final_msg == 1,
                "generation": s.generation,
                "reports": r.reports,
                "restarts": actor_restarts(sup, id as usize),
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
            "batches_lost_in_transit": l.lost,
            "batches_rejected": l.rejected,
            "env_steps_received": l.env_steps,
            "updates": l.updates,
            "updates_skipped": l.skipped,
            "update_busy_s": l.busy_s,
            // Where the learner's time went, seconds: updates, taking batches in, credit,
            // broadcasts, checkpoints, waiting for data (nothing queued, no update due), and
            // the rest of its uptime (status messages, the loop itself).
            "time_s": {
                "uptime": l.uptime_s,
                "updates": l.busy_s,
                "receive": l.receive_s,
                "credit": l.credit_s,
                "broadcast": l.broadcast_s,
                "checkpoint": l.checkpoint_s,
                "waiting_for_data": l.idle_s,
                "other": (l.uptime_s - l.busy_s - l.receive_s - l.credit_s - l.broadcast_s
                    - l.checkpoint_s - l.idle_s).max(0.0),
            },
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

/// How often actor `id` was restarted (0 for one on another host).
fn actor_restarts(sup: &Supervisor<Role>, id: usize) -> u32 {
    let w = sup.workers().iter().find(|w| matches!(w.kind, Role::Actor { id: i, .. } if i == id));
    w.map(|w| w.generation).unwrap_or(0)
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
    let node = wire::run_node(run_id.trim(), "swap")?;
    let ctl = wire::control(&node, run_id.trim(), wire::Sizing { actors: cfg.actors })?;
    let p = ctl.publisher_builder().create().context("the control publisher")?;
    let sizing = wire::Sizing { actors: cfg.actors };
    let ast = wire::actor_status(&node, run_id.trim(), sizing)?;
    let status = ast.subscriber_builder().create().context("the actor-status subscriber")?;
    let n = p
        .send_copy(ControlMsg::new(actor, Control::Swap(id as u32)))
        .context("sending the swap")?;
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
            if s.id == actor && s.scenarios == 1 << id {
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
    use super::{log_message, LEARNER_RESTART, MAX_LEARNER_RESTARTS};
    use std::os::unix::process::ExitStatusExt;
    use std::process::ExitStatus;

    #[test]
    fn a_crashed_learner_is_restarted_a_few_times_an_erring_one_never() {
        let (sigkill, sigsegv) = (ExitStatus::from_raw(9), ExitStatus::from_raw(11));
        let erred = ExitStatus::from_raw(1 << 8);
        assert!(LEARNER_RESTART.wants(&sigkill, 0), "SIGKILL: restart from the checkpoint");
        assert!(LEARNER_RESTART.wants(&sigsegv, MAX_LEARNER_RESTARTS - 1));
        assert!(
            !LEARNER_RESTART.wants(&sigkill, MAX_LEARNER_RESTARTS),
            "a crash loop ends the run"
        );
        assert!(!LEARNER_RESTART.wants(&erred, 0), "an error it reported ends the run");
    }

    #[test]
    fn a_logged_error_is_quoted_without_its_time_and_level() {
        let line = "2026-12-15T04:00:00.123456Z ERROR learner error: the training diverged";
        assert_eq!(log_message(line), "learner error: the training diverged");
        assert_eq!(log_message("learner error: plain"), "learner error: plain");
    }
}
