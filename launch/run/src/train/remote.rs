//! `bodyguard actors`: an actor host of a multi-host run. It fetches the run's config.toml
//! from the learner host over Zenoh, starts its bridge and N actors (ids `first_id..`, the
//! scenarios the learner host would have given them), restarts any that die, and stops when
//! the learner host says STOP (all actors exit) or on Ctrl-C / SIGTERM.

use super::procs::{actor_args, assign, sibling};
use super::supervisor::{describe, Restart, Supervisor};
use anyhow::{bail, Context, Result};
use bodyguard_shared::ipc as wire;
use bodyguard_shared::TrainConfig;
use serde_json::json;
use std::path::PathBuf;
use std::time::Duration;

/// What each of an actor host's workers is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    Bridge,
    Actor(usize),
}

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
    pub tls: bodyguard_net::certs::TlsFiles,
    /// Plain TCP to a `tcp/` endpoint, no certificates (warns at every start).
    #[arg(long)]
    pub insecure: bool,
    /// The host's name in the learner host's hosts.toml (default: the host of its
    /// certificate; required with --insecure).
    #[arg(long)]
    pub name: Option<String>,
}

/// Bridge flags for certificate files, or `--insecure`.
pub fn tls_args(files: Option<&bodyguard_net::certs::TlsFiles>, insecure: bool) -> Vec<String> {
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
    let auth = bodyguard_net::bridge::Auth::resolve(
        &a.tls,
        a.insecure,
        &a.connect,
        bodyguard_net::certs::Role::Actors,
    )?;
    if a.insecure && a.name.is_none() {
        bail!("--insecure actor hosts need --name NAME (their name in the hosts file)");
    }
    let z = bodyguard_net::bridge::session(
        Some(&a.connect),
        None,
        &auth,
        None,
        bodyguard_net::bridge::MAX_MSG_BYTES,
    )?;
    tracing::info!("asking {} for run {} ...", a.connect, a.run);
    let fetched =
        bodyguard_net::bridge::fetch_config(&z, &a.run, Duration::from_secs_f64(a.wait_s), &auth)?;
    drop(z);
    let text = fetched.text;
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
    let scenarios = cfg.scenarios.ids().to_vec();
    // This host's own iceoryx2 namespace: only the bridge connects it to the run.
    let local = format!("{}-h{}", a.run, std::process::id());
    let exe = std::env::current_exe()?;
    let stats = dir.join("bridge.json");
    let bridge_args = || -> Vec<String> {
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
        v.push("--nonce".into());
        v.push(fetched.nonce.hex());
        // Only the certificate that served the config may send to this host's bridge.
        if let Some(l) = &fetched.learner {
            v.push("--learner".into());
            v.push(l.clone());
        }
        v
    };
    let node = wire::run_node(&local, "actors")?;
    let mut sup = Supervisor::new(dir.join("logs"))?;
    let bridge = sup.start(Role::Bridge, "bridge", &exe, &bridge_args(), Restart::Always)?;
    let actor_exe = sibling("actor")?;
    let config = dir.join("config.toml");
    let actor = |id: usize, generation: u32| {
        actor_args(&config, &local, id, &assign(&scenarios, id, cfg.actors), generation)
    };
    for id in a.first_id..a.first_id + a.count {
        // Told to stop by the learner host, an actor exits 0: that one is not restarted.
        sup.start(
            Role::Actor(id),
            &format!("actor-{id}"),
            &actor_exe,
            &actor(id, 0),
            Restart::OnFailure,
        )?;
    }
    // processes.json: the bridge's pid and how often it died and was restarted, each actor's.
    let write_pids = |sup: &Supervisor<Role>| {
        let actors: Vec<serde_json::Value> = sup
            .workers()
            .iter()
            .filter_map(|w| match w.kind {
                Role::Actor(id) => {
                    Some(json!({"id": id, "pid": w.pid(), "generation": w.generation}))
                }
                Role::Bridge => None,
            })
            .collect();
        let b = sup.worker(bridge);
        let v = json!({ "bridge": b.pid(), "bridge_restarts": b.generation, "actors": actors });
        std::fs::write(dir.join("processes.json"), serde_json::to_string_pretty(&v)?)?;
        anyhow::Ok(())
    };
    write_pids(&sup)?;
    tracing::info!(
        "running actors {}..{} of run {}; logs in {}",
        a.first_id,
        a.first_id + a.count,
        a.run,
        dir.display()
    );
    let is_actor = |k: &Role| matches!(k, Role::Actor(_));
    let mut interrupted = false;
    loop {
        if node.wait(Duration::from_millis(100)).is_err() {
            interrupted = true;
            break;
        }
        let exits = sup.poll();
        for ex in exits.iter().filter(|ex| ex.restart) {
            wire::clean_dead_nodes();
            match sup.worker(ex.index).kind {
                Role::Bridge => {
                    tracing::warn!("the bridge {}; restarting it", describe(&ex.status));
                    sup.respawn(ex.index, |_| bridge_args())?;
                }
                Role::Actor(id) => {
                    tracing::warn!("actor {id} {}; restarting it", describe(&ex.status));
                    sup.respawn(ex.index, |w| actor(id, w.generation))?;
                }
            }
        }
        if sup.take_started() || !exits.is_empty() {
            write_pids(&sup)?;
        }
        if !sup.workers().iter().any(|w| w.running && is_actor(&w.kind)) {
            tracing::info!("the learner host stopped the run");
            break;
        }
    }
    sup.signal(is_actor, libc::SIGTERM);
    sup.reap(is_actor, Duration::from_secs(3));
    sup.signal(|k| *k == Role::Bridge, libc::SIGTERM);
    sup.reap(|k| *k == Role::Bridge, Duration::from_secs(3));
    if interrupted {
        tracing::info!("interrupted: this host's actors and bridge stopped");
    }
    Ok(())
}
