//! `bodyguard train`: the serial trainer (actors and learner in one process) with a budget,
//! periodic checkpoints and metrics, ending in the evaluation table against QLB and random.

use crate::progress::{Progress, Unit};
use anyhow::{bail, Context, Result};
use bodyguard_actor::control::ControllerKind;
use bodyguard_actor::eval::{evaluate, EvalRow, Evaluee};
use bodyguard_actor::policy::PolicyController;
use bodyguard_actor::scenario::REGISTRY;
use bodyguard_shared::{Budget, ConfigLayer, TrainConfig, TrainSpec};
use serial::Trainer;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

mod counters;
pub mod launcher;
pub mod metrics;
pub mod procs;
pub mod remote;
pub mod serial;
pub mod supervisor;
pub mod teacher;
pub mod ttq;

/// The resolved inputs of one run.
pub struct Run {
    /// The configuration (file, then flags).
    pub cfg: TrainConfig,
    /// The layer `cfg` was resolved from (the file and the flags that choose defaults): a
    /// teacher stage of another algorithm resolves its `[sim]` from it.
    pub layer: ConfigLayer,
    /// Where everything goes.
    pub dir: PathBuf,
    /// Continue the run in `dir` from its latest checkpoint (`train --resume`).
    pub resume: bool,
    /// Actors on other hosts, reached through the Zenoh bridge (`train --hosts`).
    pub hosts: Option<Hosts>,
}

/// `train --hosts FILE`: this host runs the learner, its bridge and `local_actors` actors;
/// every `[[remote]]` host runs `bodyguard actors` with the ids given to it here.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Hosts {
    /// The run id every host uses (service namespace and Zenoh key prefix).
    pub run_id: String,
    /// Zenoh endpoint of this host's bridge, e.g. `tls/0.0.0.0:7447` (`tcp/` only with
    /// `train --insecure`).
    pub listen: String,
    /// Actors on this host (ids 0..local_actors).
    #[serde(default)]
    pub local_actors: usize,
    /// This host's certificate files (`bodyguard certs`): `ca`, `cert` (role learner), `key`;
    /// paths relative to the hosts file's directory. Required unless `--insecure`.
    #[serde(default)]
    pub tls: Option<bodyguard_net::certs::TlsFiles>,
    /// The other hosts, in id order.
    #[serde(default)]
    pub remote: Vec<RemoteHost>,
    /// `train --insecure`: plain TCP between hosts (not part of the file).
    #[serde(skip)]
    pub insecure: bool,
}

/// One actor host of [`Hosts`].
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RemoteHost {
    /// Its name: the host of its certificate (`certs issue --host NAME --role actors`); only
    /// a peer with that certificate may publish as it.
    pub name: String,
    /// Actor processes on it.
    pub actors: usize,
}

impl Hosts {
    /// Read and check a hosts file; `insecure` allows a `tcp/` listen endpoint without
    /// certificates.
    pub fn load(path: &Path, insecure: bool) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading hosts file {}", path.display()))?;
        let mut h = Self::parse(&text, insecure)
            .with_context(|| format!("hosts file {} is not valid", path.display()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        h.tls = h.tls.map(|t| t.relative_to(base));
        h.auth()?;
        Ok(h)
    }

    /// Parse and check the text of a hosts file (certificate files are checked by
    /// [`Hosts::auth`]).
    pub fn parse(text: &str, insecure: bool) -> Result<Self> {
        let mut h: Hosts = toml::from_str(text)?;
        h.insecure = insecure;
        if h.run_id.is_empty()
            || h.run_id.len() > 64
            || !h.run_id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            bail!("run_id `{}` must be 1 to 64 letters, digits, - or _", h.run_id);
        }
        if h.total_actors() == 0 {
            bail!("no actors (local_actors and every remote's actors are 0)");
        }
        if h.total_actors() > bodyguard_shared::ipc::MAX_ACTORS {
            bail!(
                "{} actors in all; a run has at most {}",
                h.total_actors(),
                bodyguard_shared::ipc::MAX_ACTORS
            );
        }
        let mut seen = std::collections::HashSet::new();
        for r in &h.remote {
            bodyguard_net::certs::check_host(&r.name)
                .with_context(|| format!("[[remote]] name `{}`", r.name))?;
            if !seen.insert(r.name.as_str()) {
                bail!("[[remote]] name `{}` appears twice", r.name);
            }
            if r.actors == 0 {
                bail!("[[remote]] `{}` has no actors", r.name);
            }
        }
        Ok(h)
    }

    /// The listen endpoint and certificate files checked: `tls/` with valid learner
    /// certificate files, or `tcp/` with `--insecure`.
    pub fn auth(&self) -> Result<bodyguard_net::bridge::Auth> {
        let files = self.tls.clone().unwrap_or_default();
        bodyguard_net::bridge::Auth::resolve(
            &files,
            self.insecure,
            &self.listen,
            bodyguard_net::certs::Role::Learner,
        )
        .context("hosts file: listen / [tls]")
    }

    /// Actors across all hosts.
    pub fn total_actors(&self) -> usize {
        self.local_actors + self.remote.iter().map(|r| r.actors).sum::<usize>()
    }

    /// (name, first id, count) of every remote host.
    pub fn remote_ids(&self) -> Vec<(String, usize, usize)> {
        let mut first = self.local_actors;
        self.remote
            .iter()
            .map(|r| {
                let v = (r.name.clone(), first, r.actors);
                first += r.actors;
                v
            })
            .collect()
    }
}

/// `runs/{scenarios}__{algo}__{seed}__{unix time}` under `root`.
pub fn default_run_dir(root: &Path, cfg: &TrainConfig) -> PathBuf {
    let t = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let sc = cfg.scenarios.to_string().replace(',', "+");
    root.join(format!("{sc}__{}__{}__{t}", cfg.algo, cfg.seed))
}

/// Does the run directory `dir`, or its teacher stage, hold a checkpoint to continue from
/// (`train --resume`)?
pub fn resumable(dir: &Path) -> bool {
    let latest = |d: &Path| d.join("checkpoints").join("latest.json").exists();
    latest(dir) || latest(&dir.join(teacher::TEACHER_DIR))
}

/// Move the run directory `dir`, cut short before its first checkpoint, aside to
/// `DIR.interrupted-UNIXTIME`, so that the run can start again there; returns where it went.
pub fn set_aside(dir: &Path) -> Result<PathBuf> {
    let t = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let aside = dir.with_extension(format!("interrupted-{t}"));
    std::fs::rename(dir, &aside).with_context(|| format!("moving {} aside", dir.display()))?;
    Ok(aside)
}

/// How a training phase ended.
#[derive(Debug, Clone, Copy)]
pub struct Fit {
    /// Stopped by Ctrl-C / SIGTERM before the budget was spent (a checkpoint was written).
    pub interrupted: bool,
    /// Wall time of the training phase, seconds.
    pub wall_s: f64,
}

/// Train (distributed unless `serial`), checkpoint, evaluate. Returns the evaluation rows.
pub fn train(run: &Run, serial: bool, quiet: bool) -> Result<Vec<EvalRow>> {
    let scenarios = run.cfg.scenarios.ids().to_vec();
    let fit = fit(run, serial, quiet)?;
    if fit.interrupted && !run.dir.join("checkpoints").join("latest.json").exists() {
        bail!(
            "interrupted in the teacher stage; its checkpoint is in {}: continue the run with \
             `bodyguard train --resume {}`",
            run.dir.join(teacher::TEACHER_DIR).display(),
            run.dir.display()
        );
    }
    let rows =
        evaluate_against_baselines(&run.dir, &scenarios, run.cfg.eval_episodes, run.cfg.seed + 1)?;
    std::fs::create_dir_all(run.dir.join("eval"))?;
    std::fs::write(run.dir.join("eval").join("table.md"), crate::table::eval_table(&rows))?;
    Ok(rows)
}

/// Check a warm start's source (`[learn] init_from`) before anything starts: a checkpoint
/// there (missing or corrupt: its error), networks of this run's layout and the same extra
/// critics. Returns its absolute path, which the run's config.toml records (the learner
/// process loads it from there).
fn warm_start_source(src: &Path, cfg: &TrainConfig) -> Result<PathBuf> {
    let want = TrainSpec::from_config(cfg).layout();
    let meta = bodyguard_learner::checkpoint::warm_start_meta(src, want)
        .with_context(|| format!("[learn] init_from = {}", src.display()))?;
    for (key, theirs, ours) in [
        ("twin_critics", meta.learn.twin_critics, cfg.learn.twin_critics),
        ("decomposed_critics", meta.learn.decomposed_critics, cfg.learn.decomposed_critics),
    ] {
        if theirs != ours {
            bail!(
                "cannot initialise from {}: it was trained with [learn] {key} = {theirs}, this \
                 run has {ours}",
                src.display()
            );
        }
    }
    Ok(src.canonicalize()?)
}

/// Check a cloning teacher (`[learn.bc_policy]`) before anything starts: a checkpoint there
/// (missing or corrupt: its error) whose actor reads this run's observations. Returns its
/// absolute path, which the run's config.toml records.
fn teacher_source(src: &Path, cfg: &TrainConfig) -> Result<PathBuf> {
    let spec = TrainSpec::from_config(cfg);
    bodyguard_learner::checkpoint::teacher_meta(src, spec.layout(), spec.scenarios.len())
        .with_context(|| format!("[learn.bc_policy] checkpoint = {}", src.display()))?;
    Ok(src.canonicalize()?)
}

/// The training phase alone: set up the run directory, train until the budget is spent or an
/// interrupt, leave the checkpoint, metrics and learning curve. A run with a teacher stage
/// ([`TrainConfig::teacher_plan`]) first trains its teacher into `RUN/teacher/` (or continues
/// it), then itself, the student, cloning it; `Fit` covers both.
pub fn fit(run: &Run, serial: bool, quiet: bool) -> Result<Fit> {
    // A run's files hold its weights (checkpoints) and configuration: owner-only, for this
    // process and every process it spawns (they inherit the mask).
    // SAFETY: umask(2) has no preconditions.
    unsafe { libc::umask(0o077) };
    if !run.resume {
        refuse_occupied(&run.dir)?;
    }
    // A resumed run whose student has started continues as any run (its config.toml names
    // its teacher); otherwise the plan says whether a teacher stage comes first.
    let plan = if run.resume && run.dir.join("checkpoints").join("latest.json").exists() {
        None
    } else {
        run.cfg.validate()?;
        let placement = match (serial, run.hosts.is_some()) {
            (true, _) => bodyguard_shared::Placement::Serial,
            (false, true) => bodyguard_shared::Placement::MultiHost,
            (false, false) => bodyguard_shared::Placement::Distributed,
        };
        run.cfg.teacher_plan(placement)?
    };
    let Some(plan) = plan else {
        return fit_one(run, serial, quiet);
    };
    if !run.resume {
        refuse_existing(&run.dir)?;
    }
    let teacher_dir = run.dir.join(teacher::TEACHER_DIR);
    std::fs::create_dir_all(&teacher_dir)
        .with_context(|| format!("cannot create run directory {}", teacher_dir.display()))?;
    // The teacher's configuration first: a resumed run's own config.toml sets every key, so
    // the teacher's defaults could not be told from this run's choices there.
    if !teacher_dir.join("config.toml").exists() {
        let cfg = run.cfg.teacher_config(&run.layer, plan.teacher);
        std::fs::write(teacher_dir.join("config.toml"), cfg.to_toml())?;
    }
    // The plan in absolute budgets, so that `--resume` continues either stage from here; the
    // student's own start rewrites it with its teacher.
    std::fs::write(run.dir.join("config.toml"), run.cfg.with_plan(plan).to_toml())?;
    let start = Instant::now();
    let Some(cfg) = teacher::stage(run, plan, serial, quiet)? else {
        return Ok(Fit { interrupted: true, wall_s: start.elapsed().as_secs_f64() });
    };
    if !quiet {
        eprintln!("student: {} on {}, {}", cfg.algo, cfg.scenarios, cfg.budget);
    }
    let student =
        Run { cfg, layer: run.layer.clone(), dir: run.dir.clone(), resume: false, hosts: None };
    let fit = fit_one(&student, serial, quiet)?;
    Ok(Fit { interrupted: fit.interrupted, wall_s: start.elapsed().as_secs_f64() })
}

/// A fresh run starts in a directory that does not exist yet or is empty, and is not a
/// symlink: it never writes into what holds anything else (another run, a file of the user's)
/// or, through a link, somewhere else. `--resume` is the way to continue a run.
pub fn refuse_occupied(dir: &Path) -> Result<()> {
    let meta = match std::fs::symlink_metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", dir.display())),
    };
    if meta.file_type().is_symlink() {
        bail!(
            "the run directory {} is a symlink; give the directory it points to, or another \
             --run-dir",
            dir.display()
        );
    }
    if !meta.is_dir() {
        bail!("the run directory {} exists and is not a directory", dir.display());
    }
    let mut entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    if entries.next().is_some() {
        bail!(
            "the run directory {} exists and is not empty; continue a run in it with --resume \
             {0}, or choose another --run-dir",
            dir.display()
        );
    }
    Ok(())
}

/// A fresh run may not start in a directory that holds one.
fn refuse_existing(dir: &Path) -> Result<()> {
    if dir.join("checkpoints").exists() {
        bail!(
            "{} already holds a run (checkpoints/); continue it with --resume {0} or choose \
             another --run-dir",
            dir.display()
        );
    }
    Ok(())
}

/// One run's training phase (no teacher stage; [`fit`] has set the umask).
fn fit_one(run: &Run, serial: bool, quiet: bool) -> Result<Fit> {
    let cfg = &run.cfg;
    cfg.validate()?;
    let scenarios = cfg.scenarios.ids().to_vec();
    if run.resume {
        if serial {
            bail!("--resume continues a distributed run; serial runs cannot be resumed");
        }
        // Fails with a clear error (missing, corrupt, other shapes) before anything starts.
        let meta = bodyguard_learner::checkpoint::load_meta(&run.dir)?;
        let want = TrainSpec::from_config(cfg).layout();
        if meta.layout() != want {
            bail!(
                "cannot resume {}: its checkpoint holds networks {:?}, its config.toml asks for \
                 {want:?}",
                run.dir.display(),
                meta.layout()
            );
        }
        // A budget given on the command line extends (or shortens) the run.
        std::fs::write(run.dir.join("config.toml"), cfg.to_toml())?;
    } else {
        refuse_existing(&run.dir)?;
        // Checked before the run directory is made.
        let init_from = match &cfg.learn.init_from {
            Some(src) => Some(warm_start_source(src, cfg)?),
            None => None,
        };
        let bc_policy = match &cfg.learn.bc_policy {
            Some(p) => Some(bodyguard_shared::BcPolicy {
                checkpoint: teacher_source(&p.checkpoint, cfg)?,
                ..p.clone()
            }),
            None => None,
        };
        std::fs::create_dir_all(run.dir.join("logs"))
            .with_context(|| format!("cannot create run directory {}", run.dir.display()))?;
        // The run's config records what `auto` chose on this machine, so a resumed run (or
        // the learner process) uses the same.
        let mut resolved = cfg.clone();
        let (p, why) = bodyguard_learner::precision::resolve(cfg.learn.precision);
        resolved.learn.precision = p;
        resolved.learn.init_from = init_from;
        resolved.learn.bc_policy = bc_policy;
        if !quiet {
            tracing::info!("learner precision: {why}");
        }
        std::fs::write(run.dir.join("config.toml"), resolved.to_toml())?;
    }
    let start = Instant::now();
    let interrupted = if serial {
        train_serial(run, quiet)?;
        false
    } else {
        launcher::launch(run, &scenarios, quiet)?
    };
    let wall_s = start.elapsed().as_secs_f64();
    std::fs::create_dir_all(run.dir.join("eval"))?;
    let title = format!("{}: training curves", cfg.algo);
    if let Err(e) = crate::figures::learning_curve(
        &run.dir.join("metrics.csv"),
        &run.dir.join("eval").join("learning_curve.png"),
        &title,
    ) {
        tracing::warn!("no learning curve: {e:#}");
    }
    Ok(Fit { interrupted, wall_s })
}

/// One `metrics.csv` row of the serial trainer; returns the recent-RT cells of `scenarios`.
fn metrics_row(
    metrics: &mut metrics::Metrics,
    wall: f64,
    t: &mut Trainer,
    scenarios: &[usize],
) -> Result<Vec<String>> {
    let diag = t.diag.latest();
    metrics.row(&metrics::Row {
        wall_s: wall,
        env_steps: t.env_steps,
        updates: t.learner.version(),
        replay_len: t.learner.held() as u64,
        dropped: 0,
        diag: &diag,
        recent: &t.recent,
    })?;
    Ok(scenarios.iter().map(|&i| format!("{:.4}", t.recent[i].avg_rt)).collect())
}

/// Serial mode: simulation and learning in this process.
fn train_serial(run: &Run, quiet: bool) -> Result<()> {
    let cfg = &run.cfg;
    let budget = cfg.budget;
    bodyguard_learner::init_torch_threads();

    let spec = TrainSpec::from_config(cfg);
    let scenarios = spec.scenarios.clone();
    let mut t = Trainer::new(spec);
    if let Some(src) = &cfg.learn.init_from {
        t.learner.init_from(src)?;
    }
    t.learner.load_bc_policy(&cfg.learn, scenarios.len())?;
    let mut metrics = metrics::Metrics::open(&run.dir, false)?;
    let names: Vec<&str> = scenarios.iter().map(|&i| REGISTRY[i].name).collect();

    let progress = match budget {
        Budget::Seconds(s) => Progress::new(s.ceil() as u64, Unit::Seconds, quiet),
        Budget::EnvSteps(n) => Progress::new(n, Unit::EnvSteps, quiet),
    };
    let start = Instant::now();
    let mut last_report = 0.0;
    let mut last_ckpt = 0.0;
    let mut last_steps = 0u64;
    let mut last_updates = 0u64;
    loop {
        let wall = start.elapsed().as_secs_f64();
        let done = match budget {
            Budget::Seconds(s) => wall >= s,
            Budget::EnvSteps(n) => t.env_steps >= n,
        };
        if done {
            break;
        }
        t.step();
        let wall = start.elapsed().as_secs_f64();
        if wall - last_report >= 2.0 {
            let dt = wall - last_report;
            let rts = metrics_row(&mut metrics, wall, &mut t, &scenarios)?;
            let rt_str: Vec<String> =
                names.iter().zip(&rts).map(|(n, r)| format!("{n} {r}")).collect();
            let line = format!(
                "[{wall:6.0}s] env steps {:>9} ({:>6.0}/s)  updates {:>6} ({:>5.1}/s)  recent RT: {}",
                t.env_steps,
                (t.env_steps - last_steps) as f64 / dt,
                t.learner.version(),
                (t.learner.version() - last_updates) as f64 / dt,
                rt_str.join(", ")
            );
            let position = match budget {
                Budget::Seconds(_) => wall as u64,
                Budget::EnvSteps(_) => t.env_steps,
            };
            progress.update(position, &line);
            last_report = wall;
            last_steps = t.env_steps;
            last_updates = t.learner.version();
        }
        if wall - last_ckpt >= cfg.checkpoint_every_s {
            t.save(&run.dir, wall)?;
            last_ckpt = wall;
        }
    }
    progress.finish();
    let wall = start.elapsed().as_secs_f64();
    metrics_row(&mut metrics, wall, &mut t, &scenarios)?;
    t.save(&run.dir, wall)?;
    if !quiet {
        eprintln!(
            "trained {:.0}s: {} env steps, {} updates ({} skipped); checkpoint in {}",
            wall,
            t.env_steps,
            t.learner.version(),
            t.learner.skipped(),
            run.dir.join("checkpoints").display()
        );
    }
    Ok(())
}

/// The checkpoint's policy beside QLB and random on each scenario, on the same episodes.
pub fn evaluate_against_baselines(
    run_dir: &Path,
    scenarios: &[usize],
    episodes: u64,
    seed: u64,
) -> Result<Vec<EvalRow>> {
    let mut policy = PolicyController::load(run_dir)?;
    let sim = policy.meta.sim.clone();
    let label = policy.meta.algo.clone();
    let mut rows = Vec::new();
    for &id in scenarios {
        rows.push(evaluate(id, Evaluee::Policy(&mut policy), &label, episodes, seed, &sim));
        for kind in [ControllerKind::Qlb, ControllerKind::Random] {
            let who = Evaluee::Scripted(kind);
            rows.push(evaluate(id, who, &kind.to_string(), episodes, seed, &sim));
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod hosts_tests {
    use super::Hosts;

    const OK: &str = "run_id = \"exp1\"\nlisten = \"tls/10.0.0.1:7447\"\nlocal_actors = 1\n\
                      [tls]\nca = \"ca.pem\"\ncert = \"a.pem\"\nkey = \"a.key\"\n\
                      [[remote]]\nname = \"b\"\nactors = 4\n[[remote]]\nname = \"c\"\nactors = 2\n";

    fn err(text: &str, insecure: bool) -> String {
        format!("{:#}", Hosts::parse(text, insecure).and_then(|h| h.auth().map(|_| h)).unwrap_err())
    }

    #[test]
    fn a_hosts_file_gives_each_remote_its_ids() {
        let h = Hosts::parse(OK, false).unwrap();
        assert_eq!(h.total_actors(), 7);
        assert_eq!(h.remote_ids(), [("b".into(), 1, 4), ("c".into(), 5, 2)]);
        assert!(h.tls.as_ref().unwrap().cert.as_ref().unwrap().ends_with("a.pem"));
    }

    #[test]
    fn malformed_or_insecure_hosts_files_are_refused_by_name() {
        let tcp = OK.replace("tls/", "tcp/");
        assert!(err(&tcp, false).contains("plain TCP"), "{}", err(&tcp, false));
        let no_tls = "run_id = \"r\"\nlisten = \"tls/1.2.3.4:7447\"\nlocal_actors = 1\n";
        assert!(
            err(no_tls, false).contains("missing --ca, --cert, --key"),
            "{}",
            err(no_tls, false)
        );
        // --insecure with certificate files is a contradiction.
        assert!(err(&tcp, true).contains("choose one"), "{}", err(&tcp, true));
        let files = OK.replace("tls/10.0.0.1:7447", "tls/10.0.0.1:1");
        assert!(err(&files, false).contains("ca.pem"), "the missing CA file is named");
        assert!(err(&OK.replace("\"c\"", "\"b\""), false).contains("appears twice"));
        assert!(err(&OK.replace("\"c\"", "\"c/d\""), false).contains("c/d"));
        assert!(err(&OK.replace("actors = 2", "actors = 0"), false).contains("no actors"));
        assert!(err(&OK.replace("actors = 4", "actors = 400"), false).contains("at most 64"));
        assert!(err(&OK.replace("local_actors", "locale_actors"), false).contains("unknown field"));
        assert!(err(&OK.replace("exp1", "exp 1"), false).contains("run_id"));
    }
}

#[cfg(test)]
mod run_dir_tests {
    use super::refuse_occupied;

    #[test]
    fn a_fresh_run_takes_only_a_missing_or_empty_directory_and_never_a_symlink() {
        let d = tempfile::tempdir().unwrap();
        let d = d.path();
        assert!(refuse_occupied(&d.join("new")).is_ok(), "missing: made by the run");
        assert!(refuse_occupied(d).is_ok(), "empty");
        std::fs::write(d.join("notes.txt"), "mine").unwrap();
        let e = format!("{:#}", refuse_occupied(d).unwrap_err());
        assert!(e.contains("is not empty") && e.contains("--resume"), "{e}");
        assert_eq!(std::fs::read_to_string(d.join("notes.txt")).unwrap(), "mine", "kept");
        let empty = d.join("empty");
        std::fs::create_dir(&empty).unwrap();
        std::os::unix::fs::symlink(&empty, d.join("link")).unwrap();
        let e = format!("{:#}", refuse_occupied(&d.join("link")).unwrap_err());
        assert!(e.contains("is a symlink"), "{e}");
        let e = format!("{:#}", refuse_occupied(&d.join("notes.txt")).unwrap_err());
        assert!(e.contains("not a directory"), "{e}");
    }
}
