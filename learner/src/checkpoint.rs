//! Checkpoints: every tensor of the learner (networks, targets, Adam moments) in one
//! safetensors file, and `latest.json` beside it with the counters, seeds, resolved
//! configuration and the name of that tensor file. A save writes a new tensor file
//! (`tensors-<updates>.safetensors`, through a temporary name and a rename), then replaces
//! `latest.json` the same way: that rename is the commit. A crash at any point leaves a
//! `latest.json` that names a complete tensor file of the same save, so the previous checkpoint
//! stays whole and loadable. The previous tensor file is kept, older ones are removed.

use crate::maddpg::Maddpg;
use crate::nets::StackedMlp;
use crate::ppo::Mappo;
use crate::serial::Algo;
use bodyguard_shared::{LearnConfig, NetLayout, PpoConfig, SimConfig};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tch::Tensor;

/// Bumped whenever the file layout changes.
pub const FORMAT_VERSION: u32 = 1;

/// Widest network (observation, action, hidden units) a checkpoint may describe.
pub const MAX_DIM: usize = 4096;
/// Most agents a checkpoint may describe.
pub const MAX_AGENTS: usize = 64;

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// No checkpoint where one was expected.
    #[error("no checkpoint in {0} (expected checkpoints/latest.json and its tensor file)")]
    Missing(String),
    /// A tensor holds NaN or infinity: refused rather than written over a good checkpoint.
    #[error("refusing to checkpoint non-finite values in {0} (the previous checkpoint is kept)")]
    NonFinite(String),
    /// Reading or writing failed.
    #[error("checkpoint I/O on {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// The file exists but cannot be parsed.
    #[error("corrupt checkpoint {path}: {message}")]
    Corrupt {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// The checkpoint holds networks of another shape than asked for.
    #[error("checkpoint network layout mismatch: {0}")]
    Layout(String),
}

/// The JSON half of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// `maddpg`, `maupg`, `mappo` or `ippo`.
    pub algo: String,
    /// Scenario names trained on.
    pub scenarios: Vec<String>,
    /// Agents in the layout.
    pub agents: usize,
    /// Observation width (41 when the one-hot is appended).
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Hidden units.
    pub hidden: usize,
    /// One actor and one critic for all agents, with the agent index as input.
    #[serde(default)]
    pub shared: bool,
    /// Layout hash, hex.
    pub layout_hash: String,
    /// Does the policy take the scenario one-hot?
    pub onehot: bool,
    /// Updates applied.
    pub updates: u64,
    /// Updates skipped for non-finite losses.
    pub skipped_updates: u64,
    /// Env steps received.
    pub env_steps: u64,
    /// Adam step counters (actor, critic).
    pub adam_steps: [i64; 2],
    /// Run seed.
    pub seed: u64,
    /// Wall time trained, seconds.
    pub wall_s: f64,
    /// Hyper-parameters.
    pub learn: LearnConfig,
    /// MAPPO / IPPO hyper-parameters (defaults in checkpoints written before they existed).
    #[serde(default)]
    pub ppo: PpoConfig,
    /// Simulator parameters.
    pub sim: SimConfig,
    /// The tensor file of this checkpoint, in the same folder.
    #[serde(default = "legacy_tensor_file")]
    pub tensors: String,
    /// Transition batches received (learner counter, continued on resume).
    #[serde(default)]
    pub batches_received: u64,
    /// Env steps received per scenario id.
    #[serde(default)]
    pub env_steps_by_scenario: Vec<u64>,
    /// Learner incarnation that wrote it (0, +1 per restart or resume).
    #[serde(default)]
    pub epoch: u64,
}

fn legacy_tensor_file() -> String {
    "latest.safetensors".into()
}

impl CheckpointMeta {
    /// The layout this checkpoint's networks have.
    pub fn layout(&self) -> NetLayout {
        NetLayout {
            agents: self.agents,
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            hidden: self.hidden,
            shared: self.shared,
            critic: Algo::parse(&self.algo).map(Algo::critic).unwrap_or_default(),
        }
    }
}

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
        out
    }

    fn counters(&self) -> (u64, u64, [i64; 2]) {
        (self.updates, self.skipped, [self.actor_opt.t, self.critic_opt.t])
    }

    fn set_counters(&mut self, updates: u64, skipped: u64, adam: [i64; 2]) {
        (self.updates, self.skipped) = (updates, skipped);
        (self.actor_opt.t, self.critic_opt.t) = (adam[0], adam[1]);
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

/// `RUN_DIR/checkpoints`.
pub fn checkpoint_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints")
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

/// Read the run's latest checkpoint's metadata.
pub fn load_meta(run_dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let path = checkpoint_dir(run_dir).join("latest.json");
    if !path.exists() {
        return Err(CheckpointError::Missing(run_dir.display().to_string()));
    }
    let text = std::fs::read(&path).map_err(io(&path))?;
    let meta: CheckpointMeta = serde_json::from_slice(&text).map_err(|e| {
        CheckpointError::Corrupt { path: path.display().to_string(), message: e.to_string() }
    })?;
    if meta.format_version != FORMAT_VERSION {
        return Err(CheckpointError::Corrupt {
            path: path.display().to_string(),
            message: format!(
                "format version {} (this build reads {FORMAT_VERSION})",
                meta.format_version
            ),
        });
    }
    if let Err(e) = Algo::parse(&meta.algo) {
        return Err(CheckpointError::Corrupt { path: path.display().to_string(), message: e });
    }
    // The tensor file is a file of this folder, never a path elsewhere.
    let t = &meta.tensors;
    if t.is_empty() || t.starts_with('.') || t.contains(['/', '\\']) || !t.ends_with(".safetensors")
    {
        return Err(CheckpointError::Corrupt {
            path: path.display().to_string(),
            message: format!("tensor file `{t}` is not a .safetensors file of this folder"),
        });
    }
    // Networks are made from these sizes before a tensor is read: bound them, so a forged
    // file cannot ask for terabytes.
    let dims = [meta.agents, meta.obs_dim, meta.act_dim, meta.hidden];
    if dims.iter().any(|&d| d == 0 || d > MAX_DIM) || meta.agents > MAX_AGENTS {
        return Err(CheckpointError::Corrupt {
            path: path.display().to_string(),
            message: format!(
                "networks of {} agents, observation {}, action {}, hidden {}: outside 1..={MAX_DIM} \
                 (agents at most {MAX_AGENTS})",
                meta.agents, meta.obs_dim, meta.act_dim, meta.hidden
            ),
        });
    }
    if meta.layout_hash != format!("{:016x}", meta.layout().hash()) {
        return Err(CheckpointError::Layout(format!(
            "{} records hash {} for its own layout, which hashes to {:016x}",
            path.display(),
            meta.layout_hash,
            meta.layout().hash()
        )));
    }
    Ok(meta)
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
    let meta = load_meta(run_dir)?;
    let path = checkpoint_dir(run_dir).join(&meta.tensors);
    if !path.exists() {
        return Err(CheckpointError::Missing(run_dir.display().to_string()));
    }
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    let corrupt =
        |message: String| CheckpointError::Corrupt { path: path.display().to_string(), message };
    let st = SafeTensors::deserialize(&bytes).map_err(|e| corrupt(e.to_string()))?;
    for (name, dst) in targets {
        if actor_only && !name.starts_with("actor.") {
            continue;
        }
        let view = st.tensor(&name).map_err(|e| corrupt(format!("{name}: {e}")))?;
        let want: Vec<usize> = dst.size().iter().map(|&d| d as usize).collect();
        if view.shape() != want.as_slice() || view.dtype() != Dtype::F32 {
            return Err(CheckpointError::Layout(format!(
                "{name} is {:?} {:?} in the file, {want:?} F32 here",
                view.shape(),
                view.dtype()
            )));
        }
        let vals: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if vals.iter().any(|v| !v.is_finite()) {
            return Err(corrupt(format!("{name} holds non-finite values")));
        }
        let mut dst = dst;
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

/// The actor networks of a checkpoint, for evaluation.
pub fn load_actor(run_dir: &Path) -> Result<(CheckpointMeta, StackedMlp), CheckpointError> {
    let meta = load_meta(run_dir)?;
    let actor = StackedMlp::new(&meta.layout().actor_tensors());
    let targets = actor
        .names
        .iter()
        .zip(&actor.params)
        .map(|(n, t)| (n.clone(), t.shallow_clone()))
        .collect();
    load_named(run_dir, targets, true)?;
    Ok((meta, actor))
}
