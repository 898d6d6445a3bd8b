//! `bodyguard actors`: an actor host of a multi-host run. It fetches the run's config.toml
//! from the learner host over Zenoh, starts its bridge and N actors (ids `first_id..`, the
//! scenarios the learner host would have given them), restarts any that die, and stops when
//! the learner host says STOP (all actors exit) or on Ctrl-C / SIGTERM.

use super::launcher::{assign, describe, reap, sibling, signal, spawn, spawn_actor};
use super::Run;
use anyhow::{bail, Context, Result};
use bodyguard_actor::scenario::parse_scenarios;
use bodyguard_shared::ipc as wire;
use bodyguard_shared::TrainConfig;
use serde_json::json;
use std::path::PathBuf;
use std::process::Child;
use std::time::Duration;

/// `actors` command line.
#[derive(clap::Args, Debug)]
pub struct ActorsArgs {
    /// The run id (`run_id` of the learner host's hosts file).
    #[arg(long = "run", alias = "run-id")]
    pub run: String,
    /// The learner host's bridge, e.g. tls/10.0.0.1:7447 (the address must be a name in the
    /// learner host's certificate).
    #[arg(long)]
    pub connect: String,
    /// Id of this host's first actor (the hosts file's order decides).
    #[arg(long)]
    pub first_id: usize,
    /// Actor processes on this host.
    #[arg(long)]
    pub count: usize,
    /// Local directory for config, logs and counters (default runs/remote-<run>).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Give up if no learner host answers within this many seconds.
    #[arg(long, default_value_t = 300.0)]
    pub wait_s: f64,
    /// This host's certificate files (`bodyguard certs issue DIR --host NAME --role actors`).
    #[command(flatten)]
    pub tls: crate::certs::TlsFiles,
    /// Plain TCP to a `tcp/` endpoint, no certificates (warns at every start).
    #[arg(long)]
    pub insecure: bool,
    /// The host's name in the learner host's hosts.toml (default: the host of its
    /// certificate; required with --insecure).
    #[arg(long)]
    pub name: Option<String>,
}

/// Bridge flags for certificate files, or `--insecure`.
pub fn tls_args(files: Option<&crate::certs::TlsFiles>, insecure: bool) -> Vec<String> {
    if insecure {
        return vec!["--insecure".into()];
    }
    let mut v = Vec::new();
    if let Some(f) = files {
        for (flag, p) in [("--ca", &f.ca), ("--cert", &f.cert), ("--key", &f.key)] {
            if let Some(p) = p {
                v.push(flag.to_string());
                v.push(p.display().to_string());
            }
        }
    }
    v
}

/// Run this host's share of the actors.
pub fn actors(a: ActorsArgs) -> Result<()> {
    wire::quiet_logs();
    if a.count == 0 {
        bail!("--count must be at least 1");
    }
    // Files of this host's share of the run (config, counters) are owner-only.
    // SAFETY: umask(2) has no preconditions.
    unsafe { libc::umask(0o077) };
    let auth =
        crate::bridge::Auth::resolve(&a.tls, a.insecure, &a.connect, crate::certs::Role::Actors)?;
    if a.insecure && a.name.is_none() {
        bail!("--insecure actor hosts need --name NAME (their name in the hosts file)");
    }
    let z = crate::bridge::session(
        Some(&a.connect),
        None,
        &auth,
        None,
        crate::bridge::Limits::default().max_msg_bytes,
    )?;
    tracing::info!("asking {} for run {} ...", a.connect, a.run);
    let text = crate::bridge::fetch_config(&z, &a.run, Duration::from_secs_f64(a.wait_s), &auth)?;
    drop(z);
    let cfg: TrainConfig =
        toml::from_str(&text).context("the learner host sent an invalid config")?;
    cfg.validate()?;
    if a.first_id + a.count > cfg.actors {
        bail!(
            "the run has actors 0..{}; ids {}..{} are not in it",
            cfg.actors,
            a.first_id,
            a.first_id + a.count
        );
    }
    let dir =
        a.dir.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("remote-{}", a.run)));
    std::fs::create_dir_all(dir.join("logs"))?;
    std::fs::write(dir.join("config.toml"), &text)?;
    let run = Run { cfg: cfg.clone(), dir: dir.clone(), resume: false, hosts: None };
    let scenarios = parse_scenarios(&cfg.scenarios)?;
    // This host's own iceoryx2 namespace: only the bridge connects it to the run.
    let local = format!("{}-h{}", a.run, std::process::id());
    let exe = std::env::current_exe()?;
    let bridge_args = |stats: &PathBuf| -> Vec<String> {
        let mut v: Vec<String> = vec![
            "bridge".into(),
            "--run".into(),
            a.run.clone(),
            "--role".into(),
            "actor-host".into(),
            "--connect".into(),
            a.connect.clone(),
            "--local-run-id".into(),
            local.clone(),
            "--actors".into(),
            cfg.actors.to_string(),
            "--stats".into(),
            stats.display().to_string(),
        ];
        v.extend(tls_args(Some(&a.tls), a.insecure));
        if let Some(n) = &a.name {
            v.push("--name".into());
            v.push(n.clone());
        }
        v
    };
    let stats = dir.join("bridge.json");
    let node = wire::run_node(&local, "actors").map_err(anyhow::Error::msg)?;
    let mut bridge = spawn(&run, &exe, "bridge", &bridge_args(&stats))?;
    let actor_exe = sibling("actor")?;
    let mut procs: Vec<(usize, Child, u32, bool)> = Vec::new();
    for i in a.first_id..a.first_id + a.count {
        let sc = assign(&scenarios, i, cfg.actors);
        procs.push((i, spawn_actor(&run, &actor_exe, &local, i, &sc, 0)?, 0, true));
    }
    // How often the bridge died and was restarted (in processes.json beside its pid).
    let mut bridge_restarts = 0u32;
    let write_pids = |procs: &[(usize, Child, u32, bool)], bridge: &Child, restarts: u32| {
        let v = json!({
            "bridge": bridge.id(),
            "bridge_restarts": restarts,
            "actors": procs.iter().map(|p| json!({"id": p.0, "pid": p.1.id(), "generation": p.2})).collect::<Vec<_>>(),
        });
        std::fs::write(dir.join("processes.json"), serde_json::to_string_pretty(&v)?)?;
        anyhow::Ok(())
    };
    write_pids(&procs, &bridge, bridge_restarts)?;
    tracing::info!(
        "running actors {}..{} of run {}; logs in {}",
        a.first_id,
        a.first_id + a.count,
        a.run,
        dir.display()
    );
    let mut interrupted = false;
    loop {
        if node.wait(Duration::from_millis(100)).is_err() {
            interrupted = true;
            break;
        }
        if let Ok(Some(st)) = bridge.try_wait() {
            tracing::warn!("the bridge {}; restarting it", describe(&st));
            wire::clean_dead_nodes();
            bridge = spawn(&run, &exe, "bridge", &bridge_args(&stats))?;
            bridge_restarts += 1;
            write_pids(&procs, &bridge, bridge_restarts)?;
        }
        let mut changed = false;
        for (i, child, generation, running) in procs.iter_mut() {
            if !*running {
                continue;
            }
            if let Ok(Some(st)) = child.try_wait() {
                if st.success() {
                    // Told to stop by the learner host.
                    *running = false;
                    continue;
                }
                wire::clean_dead_nodes();
                *generation += 1;
                tracing::warn!("actor {i} {}; restarting it", describe(&st));
                let sc = assign(&scenarios, *i, cfg.actors);
                *child = spawn_actor(&run, &actor_exe, &local, *i, &sc, *generation)?;
                changed = true;
            }
        }
        if changed {
            write_pids(&procs, &bridge, bridge_restarts)?;
        }
        if procs.iter().all(|p| !p.3) {
            tracing::info!("the learner host stopped the run");
            break;
        }
    }
    for (_, child, _, running) in procs.iter_mut() {
        if *running {
            signal(child, libc::SIGTERM);
            reap(child, Duration::from_secs(3));
        }
    }
    signal(&bridge, libc::SIGTERM);
    reap(&mut bridge, Duration::from_secs(3));
    if interrupted {
        tracing::info!("interrupted: this host's actors and bridge stopped");
    }
    Ok(())
}
