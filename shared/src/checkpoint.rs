//! Checkpoints as every reader sees them: `checkpoints/latest.json` (the counters, seeds,
//! resolved configuration and the name of its tensor file) and that safetensors file, read
//! with the `safetensors` crate. The learner writes them (`bodyguard_learner::checkpoint`,
//! with the write protocol); an evaluation reads the actor's tensors here, with no libtorch.

use crate::spec::Algo;
use crate::{LearnConfig, NetLayout, PpoConfig, SimConfig};
use safetensors::tensor::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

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
    /// The learner's counters this checkpoint holds (updates, env steps, batches received,
    /// env steps per scenario), in the incarnation that wrote it: what a resumed learner
    /// continues, and what its launcher reports until that learner does.
    pub fn learner_status(&self) -> crate::ipc::LearnerStatus {
        let mut st = crate::ipc::LearnerStatus {
            epoch: self.epoch,
            updates: self.updates,
            env_steps: self.env_steps,
            batches: self.batches_received,
            ..Default::default()
        };
        for (d, s) in st.per_scenario.iter_mut().zip(&self.env_steps_by_scenario) {
            *d = *s;
        }
        st
    }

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

/// `RUN_DIR/checkpoints`.
pub fn checkpoint_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints")
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io { path: path.display().to_string(), source }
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
        return Err(CheckpointError::Corrupt {
            path: path.display().to_string(),
            message: e.to_string(),
        });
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

/// The named tensors `wanted` (name, shape) of the run's latest checkpoint, each as its f32
/// values in row-major order. A tensor that is missing, of another shape or dtype, or holds a
/// non-finite value is an error naming it.
pub fn read_tensors(
    run_dir: &Path,
    wanted: &[(String, Vec<usize>)],
) -> Result<Vec<Vec<f32>>, CheckpointError> {
    let meta = load_meta(run_dir)?;
    let path = checkpoint_dir(run_dir).join(&meta.tensors);
    if !path.exists() {
        return Err(CheckpointError::Missing(run_dir.display().to_string()));
    }
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    let corrupt =
        |message: String| CheckpointError::Corrupt { path: path.display().to_string(), message };
    let st = SafeTensors::deserialize(&bytes).map_err(|e| corrupt(e.to_string()))?;
    let mut out = Vec::with_capacity(wanted.len());
    for (name, want) in wanted {
        let view = st.tensor(name).map_err(|e| corrupt(format!("{name}: {e}")))?;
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
        out.push(vals);
    }
    Ok(out)
}

/// The actor networks of the run's latest checkpoint, for evaluation: its metadata and the
/// flat weight vector in the layout's order (what the learner broadcasts to actors).
pub fn read_actor(run_dir: &Path) -> Result<(CheckpointMeta, Vec<f32>), CheckpointError> {
    let meta = load_meta(run_dir)?;
    let flat = read_tensors(run_dir, &meta.layout().actor_tensors())?.concat();
    Ok((meta, flat))
}

/// Write a copy of the run's latest checkpoint into `dst_run` that holds only what evaluating
/// its team needs: `checkpoints/latest.json` and a tensor file of the actor's tensors (no
/// critics, targets or optimiser state, so it cannot be resumed). Returns the tensor file's
/// size in bytes.
pub fn write_actor_only(src_run: &Path, dst_run: &Path) -> Result<u64, CheckpointError> {
    let meta = load_meta(src_run)?;
    let wanted = meta.layout().actor_tensors();
    let values = read_tensors(src_run, &wanted)?;
    let bytes: Vec<Vec<u8>> =
        values.iter().map(|v| v.iter().flat_map(|x| x.to_le_bytes()).collect()).collect();
    let mut views = Vec::with_capacity(wanted.len());
    for ((name, shape), b) in wanted.iter().zip(&bytes) {
        let view = safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), b)
            .map_err(|e| CheckpointError::Corrupt { path: name.clone(), message: e.to_string() })?;
        views.push((name.clone(), view));
    }
    let dir = checkpoint_dir(dst_run);
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let file = safetensors::tensor::serialize(views, &None).map_err(|e| {
        CheckpointError::Corrupt { path: meta.tensors.clone(), message: e.to_string() }
    })?;
    let len = file.len() as u64;
    for (name, content) in [
        (meta.tensors.clone(), file),
        ("latest.json".to_string(), serde_json::to_vec_pretty(&meta).expect("plain data")),
    ] {
        let (tmp, path) = (dir.join(format!("{name}.tmp")), dir.join(&name));
        std::fs::write(&tmp, content).map_err(io(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(io(&path))?;
    }
    Ok(len)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Critic, TrainConfig, TrainSpec};
    use safetensors::tensor::TensorView;

    /// A checkpoint of `spec`'s layout whose tensor `i` holds `i + j / 1000` at index `j`,
    /// written as the learner writes one (without libtorch), with `reshape` applied to the
    /// shapes in the file.
    fn write(run: &Path, spec: &TrainSpec, reshape: impl Fn(&str, Vec<usize>) -> Vec<usize>) {
        let l = spec.layout();
        let tensors: Vec<(String, Vec<usize>, Vec<u8>)> = l
            .actor_tensors()
            .into_iter()
            .chain(l.critic_tensors())
            .enumerate()
            .map(|(i, (n, s))| {
                let len: usize = s.iter().product();
                let bytes =
                    (0..len).flat_map(|j| (i as f32 + j as f32 / 1000.0).to_le_bytes()).collect();
                let s = reshape(&n, s);
                (n, s, bytes)
            })
            .collect();
        let views: Vec<(String, TensorView<'_>)> = tensors
            .iter()
            .map(|(n, s, b)| (n.clone(), TensorView::new(Dtype::F32, s.clone(), b).unwrap()))
            .collect();
        let dir = checkpoint_dir(run);
        std::fs::create_dir_all(&dir).unwrap();
        let name = "tensors-0000000001.safetensors".to_string();
        std::fs::write(dir.join(&name), safetensors::tensor::serialize(views, &None).unwrap())
            .unwrap();
        let meta = CheckpointMeta {
            format_version: FORMAT_VERSION,
            algo: spec.algo.name().into(),
            scenarios: vec!["street".into()],
            agents: l.agents,
            obs_dim: l.obs_dim,
            act_dim: l.act_dim,
            hidden: l.hidden,
            shared: l.shared,
            layout_hash: format!("{:016x}", l.hash()),
            onehot: spec.algo.onehot(),
            updates: 1,
            skipped_updates: 0,
            env_steps: 0,
            adam_steps: [0, 0],
            seed: 0,
            wall_s: 0.0,
            learn: spec.learn.clone(),
            ppo: spec.ppo.clone(),
            sim: spec.sim.clone(),
            tensors: name,
            batches_received: 0,
            env_steps_by_scenario: Vec::new(),
            epoch: 0,
        };
        std::fs::write(dir.join("latest.json"), serde_json::to_vec(&meta).unwrap()).unwrap();
    }

    fn temp(tag: &str) -> PathBuf {
        // A path that does not exist yet, in a fresh owner-only directory.
        let d = tempfile::Builder::new().prefix(&format!("bodyguard-ckpt-{tag}-")).tempdir();
        d.unwrap().keep().join("ckpt")
    }

    #[test]
    fn the_actor_reads_back_in_layout_order_and_bad_files_name_what_is_wrong() {
        let spec = TrainSpec::from_config(&TrainConfig::default());
        let run = temp("read");
        assert!(matches!(read_actor(&run), Err(CheckpointError::Missing(_))));
        write(&run, &spec, |_, s| s);
        let (meta, flat) = read_actor(&run).unwrap();
        assert_eq!(meta.layout(), spec.layout());
        assert_eq!(meta.layout().critic, Critic::Q);
        assert_eq!(flat.len(), spec.layout().actor_len());
        // The actor's six tensors, concatenated in order: w0 starts the vector with 0.0,
        // b0 (tensor 1) follows w0's last value, and b2 (tensor 5) ends it.
        let w0: usize = spec.layout().actor_tensors()[0].1.iter().product();
        assert_eq!((flat[0], flat[1], flat[w0]), (0.0, 0.001, 1.0));
        assert!(flat[flat.len() - 1] > 5.0 && flat[flat.len() - 1] < 6.0);

        write(&run, &spec, |n, s| if n == "actor.w0" { vec![s[0], s[2], s[1]] } else { s });
        let err = read_actor(&run).unwrap_err().to_string();
        assert!(err.contains("layout mismatch") && err.contains("actor.w0"), "{err}");

        let json = checkpoint_dir(&run).join("latest.json");
        std::fs::write(&json, b"{ not json").unwrap();
        let err = read_actor(&run).unwrap_err().to_string();
        assert!(err.starts_with("corrupt checkpoint"), "{err}");
        std::fs::remove_dir_all(&run).unwrap();
    }

    #[test]
    fn an_actor_only_copy_reads_back_the_same_actor_and_holds_nothing_else() {
        let spec = TrainSpec::from_config(&TrainConfig::default());
        let (run, copy) = (temp("full"), temp("actor-only"));
        write(&run, &spec, |_, s| s);
        let full = std::fs::metadata(checkpoint_dir(&run).join("tensors-0000000001.safetensors"));
        let len = write_actor_only(&run, &copy).unwrap();
        assert_eq!(read_actor(&copy).unwrap(), read_actor(&run).unwrap());
        assert!(len < full.unwrap().len() / 2, "{len}");
        // No critic tensor in it.
        let critic = spec.layout().critic_tensors();
        let err = read_tensors(&copy, &critic[..1]).unwrap_err().to_string();
        assert!(err.contains(&critic[0].0), "{err}");
        // A missing source is an error naming it, and writes nothing.
        let none = temp("none");
        assert!(matches!(
            write_actor_only(&none, &none.join("x")),
            Err(CheckpointError::Missing(_))
        ));
        assert!(!none.join("x").exists());
    }
}
