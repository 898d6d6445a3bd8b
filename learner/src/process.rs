//! The learner process (the `learner` binary; the launcher spawns it): drain every transition batch the actors published (checking layout,
//! sequence and values), update when due (MADDPG: sampled transitions kept at
//! `replay_ratio` times the env steps received; MAPPO: a full rollout, rows from a policy
//! beyond `ppo.max_policy_lag` dropped), broadcast the actor weights every `publish_every`
//! updates (every round for MAPPO), checkpoint every `checkpoint_every_s` and at exit.

use crate::checkpoint::{self, meta_for};
use crate::credit::{headroom_batches, Credit};
use crate::learn::{Learner, Pushed};
use crate::maddpg::DiagSum;
use crate::ppo::stream_key;
use anyhow::{bail, Result};
use bodyguard_shared::ipc::{self as wire, LearnerStatus, TransitionHeader, WeightsHeader};
use bodyguard_shared::{Budget, RowLayout, TrainConfig, TrainSpec, N_SCENARIOS};
use clap::Parser;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `learner` command line (the launcher fills it in).
#[derive(Parser, Debug)]
#[command(name = "learner", about = "bodyguard learner process")]
pub struct LearnerArgs {
    /// Run id (service namespace).
    #[arg(long)]
    pub run_id: String,
    /// The run directory (config.toml in, checkpoints out).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Continue from the run's latest checkpoint (networks, targets, Adam state, counters).
    #[arg(long)]
    pub resume: bool,
    /// Incarnation of the learner in this run (the launcher counts restarts).
    #[arg(long, default_value_t = 0)]
    pub epoch: u64,
}

/// The run configuration (the run directory's config.toml), and what it trains.
pub fn load_run_config(path: &Path) -> Result<(TrainConfig, TrainSpec)> {
    let cfg = TrainConfig::load(path)?;
    cfg.validate()?;
    let spec = TrainSpec::from_config(&cfg);
    Ok((cfg, spec))
}

/// Consecutive updates with a non-finite loss after which the learner gives up: the
/// training has diverged, and the last checkpoint (written before it) is kept.
pub const MAX_NONFINITE_STREAK: u64 = 50;

/// Why a batch is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Reject {
    /// Built with other network shapes.
    Layout,
    /// Header and payload disagree (rows x row length != floats).
    Shape,
    /// NaN or infinity in the payload.
    NonFinite,
    /// An actor id at or past [`wire::MAX_ACTORS`].
    ActorId,
    /// A scenario id that does not exist.
    Scenario,
}

/// Check one batch against the learner's layout: the header must carry the same layout hash
/// and geometry, the payload exactly `rows` rows, every value finite.
pub fn check_batch(
    h: &TransitionHeader,
    payload: &[f32],
    hash: u64,
    row: usize,
    obs_dim: usize,
) -> Result<(), Reject> {
    if h.layout_hash != hash || h.row_len as usize != row || h.obs_dim as usize != obs_dim {
        return Err(Reject::Layout);
    }
    if payload.len() != h.rows as usize * row || h.rows == 0 {
        return Err(Reject::Shape);
    }
    if payload.iter().any(|x| !x.is_finite()) {
        return Err(Reject::NonFinite);
    }
    Ok(())
}

/// Scenarios each actor steps when `scenarios` are spread round-robin over `actors`.
pub fn scenarios_per_actor(scenarios: usize, actors: usize) -> usize {
    scenarios.div_ceil(actors).max(1)
}

/// What the learner keeps of one actor id: its newest generation's next sequence number,
/// the batches of that generation lost so far, and each scenario stream's lost count at its
/// last batch (a stream's batch continues its previous one when no batch was lost since).
#[derive(Debug, Clone, Copy)]
struct Sender {
    generation: u32,
    next_seq: u64,
    lost: u64,
    stream_lost: [Option<u64>; N_SCENARIOS],
}

/// Every actor's [`Sender`], one slot per actor id: fixed at [`wire::MAX_ACTORS`] slots, so
/// nothing a batch claims (any actor id, generation or sequence number) grows it. Only an
/// actor's newest generation is tracked: a restarted actor (a higher generation) starts
/// afresh, and late batches of an older one count no gap and continue no stream.
struct Senders(Box<[Option<Sender>; wire::MAX_ACTORS]>);

/// How one batch continues its sender's sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Seen {
    /// Batches of this sender lost just before it.
    gap: u64,
    /// Lost batches of its actor generation so far, `None` for an older generation's batch.
    lost: Option<u64>,
}

impl Senders {
    fn new() -> Self {
        Self(Box::new([None; wire::MAX_ACTORS]))
    }

    /// Record batch `h` (its actor id below [`wire::MAX_ACTORS`], else `None`). The first
    /// batch seen of a generation sets its baseline: what it sent before this learner
    /// subscribed had no receiver and is counted as dropped by the actor itself. A batch from
    /// the past (reordered) is no gap. Sequence numbers saturate at `u64::MAX`.
    fn see(&mut self, h: &TransitionHeader) -> Option<Seen> {
        let slot = self.0.get_mut(h.actor_id as usize)?;
        let fresh = Sender {
            generation: h.generation,
            next_seq: h.seq,
            lost: 0,
            stream_lost: [None; N_SCENARIOS],
        };
        let s = match slot {
            Some(s) if s.generation > h.generation => return Some(Seen { gap: 0, lost: None }),
            Some(s) if s.generation == h.generation => s,
            _ => slot.insert(fresh),
        };
        let gap = h.seq.saturating_sub(s.next_seq);
        s.next_seq = s.next_seq.max(h.seq.saturating_add(1));
        s.lost = s.lost.saturating_add(gap);
        Some(Seen { gap, lost: Some(s.lost) })
    }

    /// Whether the batch of `h` (just [`Senders::see`]n, lost count `lost`) continues its
    /// scenario stream's previous batch; records it as that stream's last.
    fn continues(&mut self, h: &TransitionHeader, lost: u64) -> bool {
        let slot = self.0.get_mut(h.actor_id as usize).and_then(|s| s.as_mut());
        let Some(s) = slot.filter(|s| s.generation == h.generation) else { return false };
        let Some(last) = s.stream_lost.get_mut(h.scenario as usize) else { return false };
        last.replace(lost) == Some(lost)
    }
}

/// One step of work (an update on a sampled batch, or one minibatch step of a MAPPO round);
/// a non-finite loss skips the update (counted), and a streak of [`MAX_NONFINITE_STREAK`] ends the learner with an error.
fn update(
    m: &mut Learner,
    st: &mut LearnerStatus,
    streak: &mut u64,
    diag: &mut DiagSum,
) -> Result<()> {
    let t0 = Instant::now();
    let u = m.step(st.env_steps);
    st.busy_s += t0.elapsed().as_secs_f64();
    let Some(u) = u else {
        return Ok(()); // a MAPPO round goes on
    };
    diag.add(&u);
    if u.applied {
        *streak = 0;
        return Ok(());
    }
    *streak += 1;
    let skipped = m.skipped();
    if skipped <= 10 || skipped.is_multiple_of(100) {
        tracing::warn!("learner: skipped an update with a non-finite loss ({skipped} so far)");
    }
    if *streak >= MAX_NONFINITE_STREAK {
        bail!(
            "{MAX_NONFINITE_STREAK} updates in a row had non-finite losses after update {}: the \
             training diverged (try a lower learning rate); the last checkpoint is kept",
            m.version()
        );
    }
    Ok(())
}

/// Checkpoint with the learner's counters.
fn save(
    a: &LearnerArgs,
    spec: &TrainSpec,
    m: &Learner,
    st: &LearnerStatus,
    wall_s: f64,
) -> Result<()> {
    let mut meta = meta_for(spec, m.nets(), st.env_steps, wall_s);
    meta.batches_received = st.batches;
    meta.env_steps_by_scenario = st.per_scenario.to_vec();
    meta.epoch = a.epoch;
    checkpoint::save(&a.run_dir, m.nets(), &meta)?;
    Ok(())
}

/// Updates run before the learner looks for new transitions again.
const UPDATES_PER_POLL: u32 = 1;

/// The learner's iceoryx2 ports ([`wire::LearnerPorts`]).
type Ports = wire::LearnerPorts;

/// The learner's view of every actor's batches: sequence gaps (lost batches) per actor
/// generation, whether a stream's batch continues its previous one, and the rejections. Its
/// memory is fixed: one slot per actor id and one counter per reason.
struct Intake {
    hash: u64,
    row: usize,
    obs_dim: usize,
    senders: Senders,
    /// Rejected batches by reason (the first few of each are logged).
    rejections: HashMap<Reject, u64>,
}

/// A batch let in: its stream, and whether it continues that stream's previous batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Admitted {
    stream: u64,
    contiguous: bool,
}

impl Intake {
    fn new(hash: u64, row: usize, obs_dim: usize) -> Self {
        Self { hash, row, obs_dim, senders: Senders::new(), rejections: HashMap::new() }
    }

    /// Account for one received batch (its sequence gap goes into `st.lost`) and check it;
    /// `None` when it is refused (counted in `st.rejected`). A batch whose actor id or
    /// scenario is out of range is refused before anything is recorded of it.
    fn admit(
        &mut self,
        h: &TransitionHeader,
        p: &[f32],
        st: &mut LearnerStatus,
    ) -> Option<Admitted> {
        let checked = if h.scenario as usize >= N_SCENARIOS {
            Err(Reject::Scenario)
        } else {
            self.senders.see(h).ok_or(Reject::ActorId)
        };
        let seen = checked.and_then(|seen| {
            st.lost = st.lost.saturating_add(seen.gap);
            check_batch(h, p, self.hash, self.row, self.obs_dim).map(|()| seen)
        });
        let seen = match seen {
            Ok(seen) => seen,
            Err(why) => {
                st.rejected = st.rejected.saturating_add(1);
                let n = self.rejections.entry(why).or_insert(0u64);
                *n = n.saturating_add(1);
                if *n <= 3 {
                    tracing::warn!(
                        "learner: rejected batch {} of actor {} generation {}: {why:?} \
                         (layout {:016x}, ours {:016x}; scenario {}; {} rows of {} floats, \
                         payload {})",
                        h.seq,
                        h.actor_id,
                        h.generation,
                        h.layout_hash,
                        self.hash,
                        h.scenario,
                        h.rows,
                        h.row_len,
                        p.len()
                    );
                }
                return None;
            }
        };
        let stream = stream_key(h.actor_id, h.generation, h.scenario);
        let contiguous = seen.lost.is_some_and(|lost| self.senders.continues(h, lost));
        Some(Admitted { stream, contiguous })
    }
}

/// One learner process: ports, the learner, its counters and its clocks.
struct LearnerProc {
    a: LearnerArgs,
    cfg: TrainConfig,
    spec: TrainSpec,
    rl: RowLayout,
    ports: Ports,
    m: Learner,
    st: LearnerStatus,
    diag: DiagSum,
    nonfinite_streak: u64,
    grants: Credit,
    intake: Intake,
    /// An env-step budget (exact: rows past it are not trained on), or none.
    budget_steps: u64,
    hash: u64,
    /// Updates between broadcasts (MAPPO: every round, rows of older policies are dropped
    /// beyond the lag).
    publish_every: u64,
    last_published: u64,
    last_publish_at: Instant,
    /// Time trained by earlier incarnations (resume, restart).
    wall_before: f64,
    started: Instant,
    last_status: Instant,
    last_ckpt: Instant,
    last_credit: Instant,
}

impl LearnerProc {
    fn new(a: LearnerArgs) -> Result<Self> {
        let (cfg, spec) = load_run_config(&a.run_dir.join("config.toml"))?;
        let layout = spec.layout();
        let ports = Ports::open(&a.run_id, cfg.actors, layout.actor_len())?;
        // The replay buffer is not checkpointed: it refills, and updates wait for
        // `learning_starts` transitions again. Its sampling stream differs per incarnation.
        let mut m = Learner::new(&spec, cfg.seed.wrapping_add(a.epoch.wrapping_mul(0x9E37_79B9)));
        let mut st = LearnerStatus { epoch: a.epoch, ..LearnerStatus::default() };
        let mut wall_before = 0.0;
        if a.resume {
            let meta = m.resume(&a.run_dir)?;
            st = LearnerStatus { epoch: a.epoch, ..meta.learner_status() };
            wall_before = meta.wall_s;
            tracing::info!(
                "learner: resumed from update {} at {} env steps (epoch {})",
                meta.updates,
                meta.env_steps,
                a.epoch
            );
        } else if let Some(src) = &spec.learn.init_from {
            let from = m.init_from(src)?;
            tracing::info!(
                "learner: networks from {} ({} updates, {} env steps)",
                src.display(),
                from.updates,
                from.env_steps
            );
        }
        if let (Some(t), Some(p)) =
            (m.load_bc_policy(&spec.learn, spec.scenarios.len())?, &spec.learn.bc_policy)
        {
            tracing::info!(
                "learner: cloning teacher of {:?}: the {} actor of {} ({} env steps)",
                p.scenarios,
                t.algo,
                p.checkpoint.display(),
                t.env_steps
            );
        }
        let budget_steps = match cfg.budget {
            Budget::EnvSteps(n) => n,
            Budget::Seconds(_) => u64::MAX,
        };
        // Env steps each actor may run ahead of what has arrived here: a few of its batches,
        // plus two updates' worth at the replay ratio (MADDPG) or its share of a rollout
        // (MAPPO). Credit (crate::credit) counts in each actor's own batch numbering.
        let per_actor_scenarios = scenarios_per_actor(spec.scenarios.len(), cfg.actors) as u64;
        let headroom = 4 * cfg.envs_per_actor as u64 * per_actor_scenarios + m.headroom(cfg.actors);
        let grants =
            Credit::new(a.epoch, cfg.actors, headroom_batches(headroom, cfg.envs_per_actor));
        let rl = spec.rows();
        let hash = layout.hash();
        let publish_every = if spec.algo.on_policy() { 1 } else { cfg.publish_every };
        let now = Instant::now();
        Ok(Self {
            intake: Intake::new(hash, rl.len(), layout.obs_dim),
            a,
            cfg,
            spec,
            rl,
            ports,
            m,
            st,
            diag: DiagSum::default(),
            nonfinite_streak: 0,
            grants,
            budget_steps,
            hash,
            publish_every,
            last_published: 0,
            last_publish_at: now,
            wall_before,
            started: now,
            last_status: now,
            last_ckpt: now,
            last_credit: now,
        })
    }

    /// Broadcast the actor weights.
    fn publish(&mut self) -> Result<()> {
        let flat = self.m.actor().to_flat();
        let mut s = (self.ports.weights)
            .loan_slice(flat.len())
            .map_err(|e| anyhow::anyhow!("loan weights sample: {e:?}"))?;
        *s.user_header_mut() = WeightsHeader {
            layout_hash: self.hash,
            version: self.m.version(),
            len: flat.len() as u64,
            epoch: self.a.epoch,
        };
        s.payload_mut().copy_from_slice(&flat);
        s.send().map_err(|e| anyhow::anyhow!("send weights: {e:?}"))?;
        self.last_published = self.m.version();
        self.last_publish_at = Instant::now();
        Ok(())
    }

    /// Take every queued batch into the learner; how many arrived.
    fn receive(&mut self) -> u32 {
        let mut got = 0;
        while let Ok(Some(sample)) = self.ports.transitions.receive() {
            got += 1;
            let st = &mut self.st;
            st.batches += 1;
            let (h, p) = (*sample.user_header(), sample.payload());
            let Some(admitted) = self.intake.admit(&h, p, st) else { continue };
            // An env-step budget is exact: rows past it are not trained on.
            let take = (h.rows as u64).min(self.budget_steps.saturating_sub(st.env_steps)) as usize;
            st.over_budget += h.rows as u64 - take as u64;
            let pushed = if take == 0 {
                Pushed::default()
            } else {
                let rows = &p[..take * self.rl.len()];
                let (stream, contiguous) = (admitted.stream, admitted.contiguous);
                (self.m).push_batch(
                    &self.rl,
                    stream,
                    contiguous,
                    h.policy_version,
                    h.scenario as u8,
                    rows,
                )
            };
            st.stale += pushed.stale;
            st.env_steps += pushed.accepted;
            self.grants.received(h.actor_id, h.generation, h.seq);
            if let Some(n) = st.per_scenario.get_mut(h.scenario as usize) {
                *n += pushed.accepted;
            }
        }
        got
    }

    /// The updates due, at most [`UPDATES_PER_POLL`]; how many ran.
    fn train(&mut self) -> Result<u32> {
        let mut ran = 0;
        while ran < UPDATES_PER_POLL && self.m.due(self.st.env_steps) {
            update(&mut self.m, &mut self.st, &mut self.nonfinite_streak, &mut self.diag)?;
            ran += 1;
        }
        Ok(ran)
    }

    /// Grants go out when something changed, and at least every 200 ms: a grant lost on the
    /// way (a Zenoh bridge across a cut link) must not leave an actor waiting forever.
    fn grant(&mut self, changed: bool) {
        if changed || self.last_credit.elapsed() >= Duration::from_millis(200) {
            self.last_credit = Instant::now();
            let behind = self.m.throttle(self.st.env_steps);
            let _ = self.ports.credit.send_copy(self.grants.grant(behind));
        }
    }

    /// Broadcast every `publish_every` updates, and also every second whatever the updates:
    /// an actor that missed the broadcasts (one started after them) would otherwise act on
    /// its own weights until the next update, and for MAPPO, whose rows from such an actor
    /// are all stale, that never comes.
    fn publish_when_due(&mut self) -> Result<()> {
        if self.m.version() >= self.last_published + self.publish_every
            || self.last_publish_at.elapsed() >= Duration::from_secs(1)
        {
            self.publish()?;
        }
        Ok(())
    }

    /// Publish the counters (every 500 ms, and a last time with `final_msg`). A window
    /// without updates repeats the last diagnostics it had.
    fn status(&mut self, last: bool) {
        if !last && self.last_status.elapsed() < Duration::from_millis(500) {
            return;
        }
        let st = &mut self.st;
        st.diag = self.diag.latest();
        st.updates = self.m.version();
        st.skipped = self.m.skipped();
        st.replay_len = self.m.held() as u64;
        st.uptime_s = self.started.elapsed().as_secs_f64();
        st.final_msg = u32::from(last);
        let _ = self.ports.status.send_copy(*st);
        self.last_status = Instant::now();
    }

    fn checkpoint(&mut self) -> Result<()> {
        let t0 = Instant::now();
        let wall = self.wall_before + self.started.elapsed().as_secs_f64();
        save(&self.a, &self.spec, &self.m, &self.st, wall)?;
        self.last_ckpt = Instant::now();
        self.st.checkpoint_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Until SIGINT/SIGTERM: receive, update, grant, broadcast, report, checkpoint. Where the
    /// time goes is counted in the status (`LearnerStatus::receive_s` and on).
    fn run(&mut self) -> Result<()> {
        self.publish()?;
        let _ = self.ports.credit.send_copy(self.grants.initial());
        let secs = |t: Instant| t.elapsed().as_secs_f64();
        while self.ports.node.wait(Duration::ZERO).is_ok() {
            let t = Instant::now();
            let got = self.receive();
            self.st.receive_s += secs(t);
            let ran = self.train()?;
            let t = Instant::now();
            self.grant(got > 0 || ran > 0);
            self.st.credit_s += secs(t);
            let t = Instant::now();
            self.publish_when_due()?;
            self.st.broadcast_s += secs(t);
            self.status(false);
            if self.last_ckpt.elapsed().as_secs_f64() >= self.cfg.checkpoint_every_s {
                self.checkpoint()?;
            }
            if got == 0 && ran == 0 {
                let t = Instant::now();
                let stop = self.ports.node.wait(Duration::from_millis(1)).is_err();
                self.st.idle_s += secs(t);
                if stop {
                    break;
                }
            }
        }
        self.finish()
    }

    /// After the stop request: count what still arrived (received, not trained on), run the
    /// updates owed, write the final checkpoint and the last status.
    fn finish(&mut self) -> Result<()> {
        while let Ok(Some(sample)) = self.ports.transitions.receive() {
            self.st.batches += 1;
            let gap = self.intake.senders.see(sample.user_header()).map_or(0, |s| s.gap);
            self.st.lost = self.st.lost.saturating_add(gap);
            self.st.over_budget += sample.user_header().rows as u64;
        }
        // The updates the env steps received are owed (a bounded few: credit keeps actors
        // within two updates of the ratio), so a stopped-and-resumed run does as many as an
        // unbroken one.
        let drain = Instant::now();
        while self.m.due(self.st.env_steps) && drain.elapsed() < Duration::from_secs(2) {
            update(&mut self.m, &mut self.st, &mut self.nonfinite_streak, &mut self.diag)?;
        }
        self.checkpoint()?;
        self.status(true);
        tracing::info!(
            "learner: stopped after {} updates, {} env steps received; checkpoint written",
            self.m.version(),
            self.st.env_steps
        );
        Ok(())
    }
}

/// Run until SIGINT/SIGTERM, then write the final checkpoint.
pub fn run(a: LearnerArgs) -> Result<()> {
    wire::quiet_logs();
    crate::init_torch_threads();
    LearnerProc::new(a)?.run()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(rows: u32) -> TransitionHeader {
        TransitionHeader { layout_hash: 7, rows, row_len: 5, obs_dim: 2, ..Default::default() }
    }

    #[test]
    fn a_batch_is_checked_for_layout_then_shape_then_values() {
        let ok = vec![0.5f32; 10];
        assert_eq!(check_batch(&header(2), &ok, 7, 5, 2), Ok(()));
        assert_eq!(check_batch(&header(2), &ok, 8, 5, 2), Err(Reject::Layout), "hash");
        assert_eq!(check_batch(&header(2), &ok, 7, 6, 2), Err(Reject::Layout), "row length");
        assert_eq!(check_batch(&header(2), &ok, 7, 5, 3), Err(Reject::Layout), "obs width");
        assert_eq!(check_batch(&header(2), &ok[..9], 7, 5, 2), Err(Reject::Shape), "short");
        assert_eq!(check_batch(&header(0), &[], 7, 5, 2), Err(Reject::Shape), "empty");
        let mut nan = ok.clone();
        nan[9] = f32::NAN;
        assert_eq!(check_batch(&header(2), &nan, 7, 5, 2), Err(Reject::NonFinite));
        nan[9] = f32::INFINITY;
        assert_eq!(check_batch(&header(2), &nan, 7, 5, 2), Err(Reject::NonFinite));
    }

    #[test]
    fn sequence_gaps_count_per_actor_generation_from_its_first_batch() {
        let mut senders = Senders::new();
        let h = |actor_id, generation, seq| TransitionHeader {
            actor_id,
            generation,
            seq,
            ..Default::default()
        };
        let mut gap = |hd: TransitionHeader| senders.see(&hd).map(|s| s.gap);
        // The first batch seen sets the baseline, whatever its number.
        assert_eq!(gap(h(0, 0, 5)), Some(0));
        assert_eq!(gap(h(0, 0, 6)), Some(0));
        assert_eq!(gap(h(0, 0, 9)), Some(2), "7 and 8 lost");
        // A batch from the past (reordered) is no gap, and does not rewind the count.
        assert_eq!(gap(h(0, 0, 4)), Some(0));
        assert_eq!(gap(h(0, 0, 10)), Some(0));
        // Another actor, and a restarted generation of the first, count on their own.
        assert_eq!(gap(h(1, 0, 0)), Some(0));
        assert_eq!(gap(h(0, 1, 0)), Some(0));
        assert_eq!(gap(h(0, 1, 3)), Some(2));
        // A late batch of the older generation counts nothing.
        assert_eq!(gap(h(0, 0, 100)), Some(0));
        assert_eq!(gap(h(0, 1, 4)), Some(0));
        // Ids past the table are not recorded at all.
        assert_eq!(gap(h(wire::MAX_ACTORS as u32, 0, 0)), None);
        // Sequence numbers at the top of the range saturate instead of overflowing.
        assert_eq!(gap(h(2, 0, u64::MAX - 1)), Some(0));
        assert_eq!(gap(h(2, 0, u64::MAX)), Some(0));
        assert_eq!(gap(h(2, 0, u64::MAX)), Some(0));
    }

    #[test]
    fn a_million_batches_of_distinct_senders_and_extreme_numbers_leave_the_intake_bounded() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(48);
        let mut intake = Intake::new(7, 5, 2);
        let mut st = LearnerStatus::default();
        let ok = vec![0.5f32; 10];
        let extremes = [0, 1, u64::MAX / 2, u64::MAX - 1, u64::MAX];
        for i in 0..1_000_000u32 {
            // Distinct (actor id, generation) pairs: ids inside and past the table.
            let h = TransitionHeader {
                actor_id: i % (2 * wire::MAX_ACTORS as u32),
                generation: i,
                seq: if i % 2 == 0 { extremes[(i / 2) as usize % 5] } else { rng.random() },
                scenario: rng.random_range(0..2 * N_SCENARIOS as u32),
                layout_hash: if i % 7 == 0 { 8 } else { 7 },
                ..header(2)
            };
            let _ = intake.admit(&h, &ok, &mut st);
            let _ = intake.senders.see(&h);
        }
        // Every table at its bound: one slot per actor id, one counter per reason.
        assert_eq!(intake.senders.0.len(), wire::MAX_ACTORS);
        assert!(intake.senders.0.iter().all(|s| s.is_some()));
        assert!(intake.rejections.len() <= 5);
        assert!(
            intake.rejections[&Reject::ActorId] > 0 && intake.rejections[&Reject::Scenario] > 0
        );
        assert!(st.rejected > 0 && st.rejected < 1_000_000);
        // Counters saturate rather than wrap.
        let mut c = Credit::new(0, wire::MAX_ACTORS, u64::MAX);
        c.received(0, 0, u64::MAX);
        c.received(1, 0, u64::MAX - 1);
        let g = c.grant(false);
        assert_eq!((g.allow[0], g.allow[1]), (u64::MAX, u64::MAX));
    }

    #[test]
    fn the_intake_counts_gaps_chains_streams_and_refuses_bad_batches() {
        let mut intake = Intake::new(7, 5, 2);
        let mut st = LearnerStatus::default();
        let ok = vec![0.5f32; 10];
        let h = |seq, scenario| TransitionHeader { seq, scenario, ..header(2) };
        let first = intake.admit(&h(0, 1), &ok, &mut st).unwrap();
        assert!(!first.contiguous, "a stream's first batch continues nothing");
        let next = intake.admit(&h(1, 1), &ok, &mut st).unwrap();
        assert_eq!(next, Admitted { stream: first.stream, contiguous: true });
        // Another scenario of the same actor: its own stream, whose first batch it is.
        assert!(!intake.admit(&h(2, 2), &ok, &mut st).unwrap().contiguous);
        assert!(intake.admit(&h(3, 1), &ok, &mut st).unwrap().contiguous, "no batch lost");
        // Batch 4 lost: the next of either stream does not continue it.
        assert!(!intake.admit(&h(5, 1), &ok, &mut st).unwrap().contiguous);
        assert_eq!(st.lost, 1);
        assert!(intake.admit(&h(6, 1), &ok, &mut st).unwrap().contiguous);
        // Refused batches are counted (and their gaps too), and train nothing.
        assert!(intake
            .admit(&TransitionHeader { layout_hash: 8, ..h(7, 1) }, &ok, &mut st)
            .is_none());
        assert!(intake.admit(&h(9, 1), &ok[..9], &mut st).is_none());
        assert_eq!((st.rejected, st.lost), (2, 2));
        assert_eq!(intake.rejections[&Reject::Layout], 1);
        assert_eq!(intake.rejections[&Reject::Shape], 1);
        // An actor id past the table or a scenario that does not exist: refused, and nothing
        // recorded (no gap counted).
        let far = TransitionHeader { actor_id: wire::MAX_ACTORS as u32, ..h(100, 1) };
        assert!(intake.admit(&far, &ok, &mut st).is_none());
        assert!(intake.admit(&h(100, N_SCENARIOS as u32), &ok, &mut st).is_none());
        assert_eq!((st.rejected, st.lost), (4, 2));
        assert_eq!(intake.rejections[&Reject::ActorId], 1);
        assert_eq!(intake.rejections[&Reject::Scenario], 1);
    }

    #[test]
    fn scenarios_spread_round_robin_give_each_actor_at_least_one() {
        assert_eq!(scenarios_per_actor(4, 2), 2);
        assert_eq!(scenarios_per_actor(4, 3), 2);
        assert_eq!(scenarios_per_actor(1, 8), 1);
        assert_eq!(scenarios_per_actor(4, 1), 4);
    }
}
