//! A run's training log: `metrics.csv` (one row every 2 s) and the same numbers as
//! TensorBoard scalars in `tb/`. The serial trainer and the launcher write the same columns:
//!
//! `wall_s, env_steps, updates, replay_len, dropped_batches`, the learner's diagnostics
//! (`critic_loss, actor_loss, q_mean, entropy_move, entropy_msg, grad_norm_critic,
//! grad_norm_actor`: means over the updates of the last status window), then per scenario
//! the recent episodes' moving averages `rt_<s>`, `ring_<s>`, `cover_<s>`, `dist_<s>`,
//! `return_<s>` (0 for a scenario with no finished episode yet).

use super::serial::Recent;
use crate::tfevents::EventWriter;
use anyhow::Result;
use bodyguard_actor::scenario::REGISTRY;
use bodyguard_shared::ipc::LearnDiag;
use std::io::Write;
use std::path::Path;

/// One row's worth of counters.
pub struct Row<'a> {
    /// Training wall time (continues across a resume).
    pub wall_s: f64,
    /// Env steps the learner received.
    pub env_steps: u64,
    /// Updates applied.
    pub updates: u64,
    /// Transitions held in the replay buffer.
    pub replay_len: u64,
    /// Batches dropped on the way (actors' full-buffer refusals).
    pub dropped: u64,
    /// The learner's latest diagnostics.
    pub diag: &'a LearnDiag,
    /// Recent episodes per scenario id (`REGISTRY` order).
    pub recent: &'a [Recent],
}

/// The header line of `metrics.csv`.
pub fn header() -> String {
    let mut h: Vec<String> = ["wall_s", "env_steps", "updates", "replay_len", "dropped_batches"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    h.extend(LearnDiag::COLUMNS.iter().map(|s| s.to_string()));
    for p in Recent::PREFIXES {
        h.extend(REGISTRY.iter().map(|e| format!("{p}_{}", e.name)));
    }
    h.join(",")
}

/// Writes `metrics.csv` and the TensorBoard event file of one run.
pub struct Metrics {
    csv: std::fs::File,
    tb: Option<EventWriter>,
}

impl Metrics {
    /// Open the run's log; `resume` appends to an existing `metrics.csv` (whose header must
    /// be this version's) and adds a new event file beside the earlier ones.
    pub fn open(run_dir: &Path, resume: bool) -> Result<Self> {
        let path = run_dir.join("metrics.csv");
        let append = resume && path.exists();
        if append {
            let old = std::fs::read_to_string(&path)?;
            let first = old.lines().next().unwrap_or_default();
            if first != header() {
                anyhow::bail!(
                    "{} has other columns than this version writes; resume the run with the \
                     version that started it, or move the file away",
                    path.display()
                );
            }
        }
        let csv = crate::files::open_csv(&path, &header(), append)?;
        // TensorBoard is a convenience: a run goes on without it (the CSV has everything).
        let tb = match EventWriter::create(&run_dir.join("tb")) {
            Ok(w) => Some(w),
            Err(e) => {
                tracing::warn!("no TensorBoard event file ({e}); metrics.csv has the same");
                None
            }
        };
        Ok(Self { csv, tb })
    }

    /// Append one row (and one TensorBoard event at step `env_steps`).
    pub fn row(&mut self, r: &Row) -> Result<()> {
        let mut line =
            format!("{:.1},{},{},{},{}", r.wall_s, r.env_steps, r.updates, r.replay_len, r.dropped);
        for v in r.diag.values() {
            line.push_str(&format!(",{v:.6}"));
        }
        for (k, _) in Recent::PREFIXES.iter().enumerate() {
            for rec in r.recent.iter().take(REGISTRY.len()) {
                line.push_str(&format!(",{:.4}", rec.values()[k]));
            }
        }
        writeln!(self.csv, "{line}")?;
        if let Some(tb) = self.tb.as_mut() {
            let mut s: Vec<(String, f32)> = vec![
                ("train/updates".into(), r.updates as f32),
                ("train/replay_len".into(), r.replay_len as f32),
                ("train/dropped_batches".into(), r.dropped as f32),
            ];
            if r.diag.updates > 0 {
                s.extend(
                    LearnDiag::COLUMNS
                        .iter()
                        .zip(r.diag.values())
                        .map(|(c, v)| (format!("learner/{c}"), v)),
                );
            }
            for (e, rec) in REGISTRY.iter().zip(r.recent).filter(|(_, rec)| rec.episodes > 0) {
                for (p, v) in Recent::PREFIXES.iter().zip(rec.values()) {
                    s.push((format!("{p}/{}", e.name), v as f32));
                }
            }
            if let Err(e) = tb.scalars(r.env_steps, s.iter().map(|(t, v)| (t.as_str(), *v))) {
                tracing::warn!("TensorBoard event file no longer written: {e}");
                self.tb = None;
            }
        }
        Ok(())
    }
}
