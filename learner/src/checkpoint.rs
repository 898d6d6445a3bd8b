//! Checkpoints: every tensor of the learner (networks, targets, Adam moments) in one
//! safetensors file, and `latest.json` beside it with the counters, seeds, resolved
//! configuration and the name of that tensor file. A save writes a new tensor file
//! (`tensors-<updates>.safetensors`, through a temporary name and a rename), then replaces
//! `latest.json` the same way: that rename is the commit. A crash at any point leaves a
//! `latest.json` that names a complete tensor file of the same save, so the previous checkpoint
//! stays whole and loadable. The previous tensor file is kept, older ones are removed.
//!
//! The file format and its read side (metadata, tensors by name) are the contract in
//! `bodyguard_shared::checkpoint`, re-exported here; this module writes, and loads into
//! libtorch tensors for a resume.

use crate::maddpg::Maddpg;
use crate::nets::StackedMlp;
use crate::ppo::Mappo;
pub use bodyguard_shared::checkpoint::{
    checkpoint_dir, load_meta, read_actor, read_tensors, CheckpointError, CheckpointMeta,
    FORMAT_VERSION,
};
use bodyguard_shared::scenario::SCENARIO_NAMES;
use bodyguard_shared::{NetLayout, TrainSpec};
use safetensors::tensor::{Dtype, TensorView};
use std::collections::HashMap;
use std::path::Path;
use tch::Tensor;

/// A learner's state as a checkpoint holds it: every tensor by name, and its counters.
pub trait Checkpointed {
    /// The networks' layout.
    fn layout(&self) -> NetLayout;
    /// Every tensor (networks, targets, optimiser moments, statistics), by name: shallow
    /// clones, so loading writes into the learner's own storage.
    fn named_tensors(&self) -> Vec<(String, Tensor)>;
    /// Updates applied, updates skipped, Adam steps (actor, critic).
    fn counters(&self) -> (u64, u64, [i64; 2]);
    /// Restore the counters.
    fn set_counters(&mut self, updates: u64, skipped: u64, adam: [i64; 2]);
}

fn add_named(out: &mut Vec<(String, Tensor)>, prefix: &str, names: &[String], ts: &[Tensor]) {
    for (n, t) in names.iter().zip(ts) {
        out.push((format!("{prefix}{n}"), t.shallow_clone()));
    }
}

impl Checkpointed for Maddpg {
    fn layout(&self) -> NetLayout {
        self.layout
    }

    fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        add_named(&mut out, "", &self.actor.names, &self.actor.params);
        add_named(&mut out, "", &self.critic.names, &self.critic.params);
        add_named(&mut out, "target.", &self.target_actor.names, &self.target_actor.params);
        add_named(&mut out, "target.", &self.target_critic.names, &self.target_critic.params);
        add_named(&mut out, "adam.m.", &self.actor.names, &self.actor_opt.m);
        add_named(&mut out, "adam.v.", &self.actor.names, &self.actor_opt.v);
        add_named(&mut out, "adam.m.", &self.critic.names, &self.critic_opt.m);
        add_named(&mut out, "adam.v.", &self.critic.names, &self.critic_opt.v);
        if let Some(t) = &self.twin {
            add_named(&mut out, "twin.", &t.critic.names, &t.critic.params);
            add_named(&mut out, "target.twin.", &t.target.names, &t.target.params);
            add_named(&mut out, "adam.m.twin.", &t.critic.names, &t.opt.m);
            add_named(&mut out, "adam.v.twin.", &t.critic.names, &t.opt.v);
        }
        if let Some(l) = &self.local {
            // Named `local.*` by the layout.
            add_named(&mut out, "", &l.critic.names, &l.critic.params);
            add_named(&mut out, "target.", &l.target.names, &l.target.params);
            add_named(&mut out, "adam.m.", &l.critic.names, &l.opt.m);
            add_named(&mut out, "adam.v.", &l.critic.names, &l.opt.v);
        }
        out
    }

    fn counters(&self) -> (u64, u64, [i64; 2]) {
        (self.updates, self.skipped, [self.actor_opt.t, self.critic_opt.t])
    }

    fn set_counters(&mut self, updates: u64, skipped: u64, adam: [i64; 2]) {
        (self.updates, self.skipped) = (updates, skipped);
        (self.actor_opt.t, self.critic_opt.t) = (adam[0], adam[1]);
        if let Some(t) = self.twin.as_mut() {
            // The twin critics step with the first ones.
            t.opt.t = adam[1];
        }
        if let Some(l) = self.local.as_mut() {
            // So do the local critics.
            l.opt.t = adam[1];
        }
    }
}

impl Checkpointed for Mappo {
    fn layout(&self) -> NetLayout {
        self.layout
    }

    fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        add_named(&mut out, "", &self.actor.names, &self.actor.params);
        add_named(&mut out, "", &self.value.names, &self.value.params);
        add_named(&mut out, "adam.m.", &self.actor.names, &self.actor_opt.m);
        add_named(&mut out, "adam.v.", &self.actor.names, &self.actor_opt.v);
        add_named(&mut out, "adam.m.", &self.value.names, &self.value_opt.m);
        add_named(&mut out, "adam.v.", &self.value.names, &self.value_opt.v);
        out.push(("value_norm.stats".into(), self.value_norm.stats.shallow_clone()));
        out
    }

    fn counters(&self) -> (u64, u64, [i64; 2]) {
        (self.updates, self.skipped, [self.actor_opt.t, self.value_opt.t])
    }

    fn set_counters(&mut self, updates: u64, skipped: u64, adam: [i64; 2]) {
        (self.updates, self.skipped) = (updates, skipped);
        (self.actor_opt.t, self.value_opt.t) = (adam[0], adam[1]);
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io { path: path.display().to_string(), source }
}

fn to_bytes(t: &Tensor) -> Vec<u8> {
    let n = t.numel();
    let mut v = vec![0f32; n];
    t.detach().contiguous().copy_data(&mut v, n);
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    let f = std::fs::File::open(&tmp).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Write `m` and `meta` as the run's latest checkpoint (`meta.tensors` is set here).
pub fn save(
    run_dir: &Path,
    m: &dyn Checkpointed,
    meta: &CheckpointMeta,
) -> Result<(), CheckpointError> {
    let dir = checkpoint_dir(run_dir);
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let tensors = m.named_tensors();
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
        .iter()
        .map(|(n, t)| (n.clone(), to_bytes(t), t.size().iter().map(|&d| d as usize).collect()))
        .collect();
    for (n, b, _) in &bytes {
        let finite =
            b.chunks_exact(4).all(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]).is_finite());
        if !finite {
            return Err(CheckpointError::NonFinite(n.clone()));
        }
    }
    let views: Vec<(String, TensorView<'_>)> = bytes
        .iter()
        .map(|(n, b, s)| {
            let v = TensorView::new(Dtype::F32, s.clone(), b).expect("sizes agree by construction");
            (n.clone(), v)
        })
        .collect();
    let info = HashMap::from([("layout_hash".to_string(), meta.layout_hash.clone())]);
    let name = format!("tensors-{:010}.safetensors", meta.updates);
    let st = dir.join(&name);
    let data = safetensors::tensor::serialize(views, &Some(info)).map_err(|e| {
        CheckpointError::Corrupt { path: st.display().to_string(), message: e.to_string() }
    })?;
    let previous = load_meta(run_dir).ok().map(|p| p.tensors);
    write_atomic(&st, &data)?;
    let mut meta = meta.clone();
    meta.tensors = name.clone();
    let json = serde_json::to_vec_pretty(&meta).expect("meta serialises");
    write_atomic(&dir.join("latest.json"), &json)?;
    // Keep this save's tensors and the previous save's; remove older ones and stray temps.
    if let Ok(rd) = std::fs::read_dir(&dir) {
        for e in rd.flatten() {
            let f = e.file_name().to_string_lossy().into_owned();
            let stale_tensors =
                f.ends_with(".safetensors") && f != name && Some(f.as_str()) != previous.as_deref();
            if stale_tensors || f.ends_with(".tmp") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// Load every tensor of the run's latest checkpoint into `m`, whose layout must match.
pub fn load_into(
    run_dir: &Path,
    m: &mut dyn Checkpointed,
    actor_only: bool,
) -> Result<(), CheckpointError> {
    load_named(run_dir, m.named_tensors(), actor_only)
}

/// Load the named tensors `targets` from the run's latest checkpoint (into their storage).
fn load_named(
    run_dir: &Path,
    targets: Vec<(String, Tensor)>,
    actor_only: bool,
) -> Result<(), CheckpointError> {
    let targets: Vec<(String, Tensor)> =
        targets.into_iter().filter(|(n, _)| !actor_only || n.starts_with("actor.")).collect();
    let wanted: Vec<(String, Vec<usize>)> = targets
        .iter()
        .map(|(n, t)| (n.clone(), t.size().iter().map(|&d| d as usize).collect()))
        .collect();
    let values = read_tensors(run_dir, &wanted)?;
    for ((_, mut dst), vals) in targets.into_iter().zip(values) {
        tch::no_grad(|| {
            let src = Tensor::of_slice(&vals).reshape(&dst.size());
            dst.copy_(&src);
        });
    }
    Ok(())
}

/// Continue from the run's latest checkpoint: every tensor (networks, targets, Adam moments)
/// into `m`, whose layout must be the checkpoint's, and the update and Adam step counters.
/// Returns the metadata (the caller restores its own counters from it).
pub fn resume(run_dir: &Path, m: &mut dyn Checkpointed) -> Result<CheckpointMeta, CheckpointError> {
    let meta = load_meta(run_dir)?;
    if meta.layout() != m.layout() {
        return Err(CheckpointError::Layout(format!(
            "{} holds networks {:?} ({}), the run's config.toml asks for {:?}",
            checkpoint_dir(run_dir).display(),
            meta.layout(),
            meta.algo,
            m.layout()
        )));
    }
    load_into(run_dir, m, false)?;
    m.set_counters(meta.updates, meta.skipped_updates, meta.adam_steps);
    Ok(meta)
}

/// The metadata of a warm start's source (`[learn] init_from`), whose networks must have
/// layout `want`: what the learner loads and what the launcher checks before a run starts.
pub fn warm_start_meta(src: &Path, want: NetLayout) -> Result<CheckpointMeta, CheckpointError> {
    let meta = load_meta(src)?;
    if meta.layout() != want {
        return Err(CheckpointError::Layout(format!(
            "cannot initialise from {}: it holds networks {:?} ({}), this run asks for {want:?}",
            checkpoint_dir(src).display(),
            meta.layout(),
            meta.algo,
        )));
    }
    Ok(meta)
}

/// Warm start from another run's latest checkpoint (`[learn] init_from`): its networks and
/// their targets into `m`, whose layout must be the checkpoint's; Adam's moments and the
/// counters stay `m`'s own (fresh). Returns the source's metadata.
pub fn init_from(src: &Path, m: &mut dyn Checkpointed) -> Result<CheckpointMeta, CheckpointError> {
    let meta = warm_start_meta(src, m.layout())?;
    let nets = m.named_tensors().into_iter().filter(|(n, _)| !n.starts_with("adam.")).collect();
    load_named(src, nets, false)?;
    Ok(meta)
}

/// The metadata of a cloning teacher (`[learn.bc_policy]`) in `src`, checked against the
/// student's layout `student` and the number of scenarios of its run: the same guards and
/// action size, and observations the student's rows carry (the same; for a teacher trained
/// without the scenario one-hot, the student's without it; for a universal teacher of a
/// student without the one-hot, the student's with its one scenario's, so only for a run of
/// one scenario). What the learner loads and the launcher checks before a run.
pub fn teacher_meta(
    src: &Path,
    student: NetLayout,
    student_scenarios: usize,
) -> Result<CheckpointMeta, CheckpointError> {
    use bodyguard_shared::{scenario::N_SCENARIOS, OBS_DIM};
    let meta = load_meta(src)?;
    let t = meta.layout();
    let reads = t.obs_dim == student.obs_dim
        || (t.obs_dim == OBS_DIM && student.obs_dim == OBS_DIM + N_SCENARIOS)
        || (t.obs_dim == OBS_DIM + N_SCENARIOS
            && student.obs_dim == OBS_DIM
            && student_scenarios == 1);
    if t.agents != student.agents || t.act_dim != student.act_dim || !reads {
        return Err(CheckpointError::Layout(format!(
            "{} cannot teach this run: its {} actor takes {} floats per observation for {}              guards with {} per action, this run's rows carry {} for {} guards with {}{}",
            checkpoint_dir(src).display(),
            meta.algo,
            t.obs_dim,
            t.agents,
            t.act_dim,
            student.obs_dim,
            student.agents,
            student.act_dim,
            if t.obs_dim == OBS_DIM + N_SCENARIOS && student.obs_dim == OBS_DIM {
                " (a universal teacher needs the scenario one-hot: train the student as maupg, \
                 or on one scenario)"
            } else {
                ""
            }
        )));
    }
    Ok(meta)
}

/// A cloning teacher's frozen actor (`[learn.bc_policy]`): the actor of the latest checkpoint
/// in `src` ([`teacher_meta`] checks it first), and its layout.
pub fn load_teacher(
    src: &Path,
    student: NetLayout,
    student_scenarios: usize,
) -> Result<(StackedMlp, CheckpointMeta), CheckpointError> {
    let meta = teacher_meta(src, student, student_scenarios)?;
    let actor = StackedMlp::new(&meta.layout().actor_tensors());
    let mut named = Vec::new();
    add_named(&mut named, "", &actor.names, &actor.params);
    load_named(src, named, true)?;
    Ok((actor, meta))
}

/// Checkpoint metadata for networks `m` trained under `spec`.
pub fn meta_for(
    spec: &TrainSpec,
    m: &dyn Checkpointed,
    env_steps: u64,
    wall_s: f64,
) -> CheckpointMeta {
    let l = spec.layout();
    let (updates, skipped_updates, adam_steps) = m.counters();
    CheckpointMeta {
        format_version: FORMAT_VERSION,
        algo: spec.algo.name().to_string(),
        scenarios: spec.scenarios.iter().map(|&i| SCENARIO_NAMES[i].to_string()).collect(),
        agents: l.agents,
        obs_dim: l.obs_dim,
        act_dim: l.act_dim,
        hidden: l.hidden,
        shared: l.shared,
        layout_hash: format!("{:016x}", l.hash()),
        onehot: spec.algo.onehot(),
        updates,
        skipped_updates,
        env_steps,
        adam_steps,
        seed: spec.seed,
        wall_s,
        learn: spec.learn.clone(),
        ppo: spec.ppo.clone(),
        sim: spec.sim.clone(),
        tensors: String::new(),
        batches_received: 0,
        env_steps_by_scenario: Vec::new(),
        epoch: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bodyguard_shared::{LearnConfig, TrainConfig};

    #[test]
    fn local_critics_are_saved_and_resumed_and_a_checkpoint_without_them_is_refused() {
        let dir = tempfile::Builder::new().prefix("bg-ckpt-local-").tempdir().unwrap().keep();
        let cfg = TrainConfig {
            learn: LearnConfig { decomposed_critics: true, ..LearnConfig::default() },
            ..TrainConfig::default()
        };
        let spec = TrainSpec::from_config(&cfg);
        let m = Maddpg::new(spec.layout(), spec.learn.clone(), 1);
        save(&dir, &m, &meta_for(&spec, &m, 10, 0.0)).unwrap();
        let mut back = Maddpg::new(spec.layout(), spec.learn.clone(), 2);
        let differs = |a: &Maddpg, b: &Maddpg| {
            let (x, y) =
                (&a.local.as_ref().unwrap().critic.flat, &b.local.as_ref().unwrap().critic.flat);
            (x - y).abs().max().double_value(&[]) > 0.0
        };
        assert!(differs(&m, &back), "two seeds, two sets of local critics");
        resume(&dir, &mut back).unwrap();
        assert!(!differs(&m, &back), "resumed local critics are the saved ones");
        // A plain run's checkpoint lacks them: a decomposed resume names what is missing.
        let plain = TrainSpec::from_config(&TrainConfig::default());
        let p = Maddpg::new(plain.layout(), plain.learn.clone(), 3);
        save(&dir, &p, &meta_for(&plain, &p, 20, 0.0)).unwrap();
        let err = resume(&dir, &mut back).unwrap_err().to_string();
        assert!(err.contains("local.w0"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_warm_start_takes_the_networks_and_leaves_the_optimiser_and_counters_fresh() {
        let dir = tempfile::Builder::new().prefix("bg-ckpt-init-").tempdir().unwrap().keep();
        let spec = TrainSpec::from_config(&TrainConfig::default());
        let mut m = Maddpg::new(spec.layout(), spec.learn.clone(), 1);
        // A trained source: moments and counters that a warm start must not take.
        tch::no_grad(|| {
            for t in m.actor_opt.m.iter_mut().chain(m.critic_opt.v.iter_mut()) {
                let _ = t.fill_(0.5);
            }
        });
        m.set_counters(40, 2, [40, 40]);
        save(&dir, &m, &meta_for(&spec, &m, 1000, 5.0)).unwrap();
        let mut w = Maddpg::new(spec.layout(), spec.learn.clone(), 2);
        let flat = |x: &StackedMlp| x.to_flat();
        assert_ne!(flat(&m.actor), flat(&w.actor), "two seeds, two sets of networks");
        let meta = init_from(&dir, &mut w).unwrap();
        assert_eq!((meta.updates, meta.env_steps), (40, 1000));
        for (a, b) in [
            (&m.actor, &w.actor),
            (&m.critic, &w.critic),
            (&m.target_actor, &w.target_actor),
            (&m.target_critic, &w.target_critic),
        ] {
            assert_eq!(flat(a), flat(b), "networks and targets are the source's");
        }
        let zero = |ts: &[Tensor]| ts.iter().all(|t| t.abs().max().double_value(&[]) == 0.0);
        assert!(zero(&w.actor_opt.m) && zero(&w.critic_opt.v), "Adam's moments start fresh");
        assert_eq!(w.counters(), (0, 0, [0, 0]), "counters start fresh");
        // Another layout (hidden 32) is refused, naming both.
        let cfg = TrainConfig {
            learn: LearnConfig { hidden: 32, ..LearnConfig::default() },
            ..TrainConfig::default()
        };
        let small = TrainSpec::from_config(&cfg);
        let mut other = Maddpg::new(small.layout(), small.learn.clone(), 3);
        let err = init_from(&dir, &mut other).unwrap_err().to_string();
        assert!(err.contains("cannot initialise from") && err.contains("hidden: 32"), "{err}");
        // A directory without a checkpoint says so.
        let err = init_from(&dir.join("nothing"), &mut other).unwrap_err().to_string();
        assert!(err.contains("nothing"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_cloning_teacher_is_another_run_s_actor_that_reads_the_student_s_observations() {
        use bodyguard_shared::Algo;
        let dir = tempfile::Builder::new().prefix("bg-ckpt-teacher-").tempdir().unwrap().keep();
        let spec_of = |algo| TrainSpec::from_config(&TrainConfig::defaults_for(algo));
        let (mappo, maupg, maddpg) =
            (spec_of(Algo::Mappo), spec_of(Algo::Maupg), spec_of(Algo::Maddpg));
        let teacher = Mappo::new(mappo.layout(), mappo.ppo.clone(), 7);
        save(&dir, &teacher, &meta_for(&mappo, &teacher, 500, 1.0)).unwrap();
        // A universal student takes the universal teacher's actor as saved.
        let (actor, meta) = load_teacher(&dir, maupg.layout(), 4).unwrap();
        assert_eq!((meta.algo.as_str(), meta.env_steps), ("mappo", 500));
        assert_eq!(meta.layout(), mappo.layout());
        assert_eq!(actor.to_flat(), teacher.actor.to_flat());
        // So does a scenario-specific student of one scenario (the learner gives the teacher
        // that scenario's one-hot); one of two scenarios has no one-hot to give: refused.
        let (actor, _) = load_teacher(&dir, maddpg.layout(), 1).unwrap();
        assert_eq!(actor.to_flat(), teacher.actor.to_flat());
        let err = load_teacher(&dir, maddpg.layout(), 2).map(|_| ()).unwrap_err().to_string();
        assert!(
            err.contains("cannot teach") && err.contains("needs the scenario one-hot"),
            "{err}"
        );
        // A MADDPG specialist teaches either student (the universal one without its one-hot).
        let specialist = Maddpg::new(maddpg.layout(), maddpg.learn.clone(), 8);
        save(&dir, &specialist, &meta_for(&maddpg, &specialist, 900, 1.0)).unwrap();
        for (student, scenarios) in [(maupg.layout(), 4), (maddpg.layout(), 1)] {
            let (actor, _) = load_teacher(&dir, student, scenarios).unwrap();
            assert_eq!(actor.to_flat(), specialist.actor.to_flat());
        }
        let err = load_teacher(&dir.join("nothing"), maupg.layout(), 4)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(err.contains("nothing"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
