//! The wire: service names, message types and service settings every process agrees on.
//!
//! Every service lives under `bodyguard/<run-id>/`, so two runs (and parallel tests) never
//! see each other. Payload types are `#[repr(C)]`, pointer-free, and named (the type name is
//! part of a service's identity in iceoryx2).
//!
//! | service        | direction          | payload                          | policy                      |
//! |----------------|--------------------|----------------------------------|-----------------------------|
//! | `transitions`  | actors -> learner  | `[f32]` rows + [`TransitionHeader`] | buffer 256 batches; a full buffer drops the new batch (counted by the actor) |
//! | `weights`      | learner -> actors  | `[f32]` + [`WeightsHeader`]      | history 1, newest wins      |
//! | `control`      | launcher -> actors | [`ControlMsg`]                   | buffer 64, no overwrite     |
//! | `episodes`     | actors -> launcher | [`EpisodeMsg`]                   | buffer 1024, drops when full |
//! | `actor-status` | actors -> launcher | [`ActorStatus`]                  | buffer 256, drops when full |
//! | `learner-status` | learner -> launcher | [`LearnerStatus`]              | buffer 256, drops when full |
//! | `credit`       | learner -> actors  | [`CreditMsg`]                    | history 1, newest wins      |

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::prelude::*;

/// Prefix of every service of the project.
pub const PREFIX: &str = "bodyguard";

/// Batches the learner's transition buffer holds before actors' new batches are dropped.
pub const TRANSITION_BUFFER: usize = 256;

/// Header of one batch of transitions (one `VecEnv` step of one actor: K rows).
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("bodyguard::TransitionHeader")]
pub struct TransitionHeader {
    /// Layout hash of the sender's networks (must equal the learner's).
    pub layout_hash: u64,
    /// Per-actor batch sequence number, from 0; a gap means lost batches.
    pub seq: u64,
    /// Version of the weights that chose these actions.
    pub policy_version: u64,
    /// Actor index.
    pub actor_id: u32,
    /// Scenario id of every row.
    pub scenario: u32,
    /// Rows in the payload.
    pub rows: u32,
    /// Floats per row ([`row_len`]).
    pub row_len: u32,
    /// Observation width.
    pub obs_dim: u32,
    /// Restart generation of the actor (0 for its first life).
    pub generation: u32,
}

/// Header of a weight broadcast.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("bodyguard::WeightsHeader")]
pub struct WeightsHeader {
    /// Layout hash of the networks.
    pub layout_hash: u64,
    /// Updates applied when these weights were taken (monotone).
    pub version: u64,
    /// Floats in the payload.
    pub len: u64,
    /// Learner incarnation (0, then +1 per restart): a new one may start from an older
    /// checkpoint, so actors accept its weights whatever their version.
    pub epoch: u64,
}

/// What the launcher (or `bodyguard swap`) tells actors.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("bodyguard::ControlMsg")]
pub struct ControlMsg {
    /// One of the `CONTROL_*` constants.
    pub kind: u32,
    /// Actor index, or [`ALL_ACTORS`].
    pub actor: u32,
    /// Scenario id for [`CONTROL_SWAP`].
    pub scenario: u32,
    /// Unused; keeps the layout explicit.
    pub _pad: u32,
}

/// Control kinds.
pub const CONTROL_SWAP: u32 = 1;
/// Stop stepping until resumed.
pub const CONTROL_PAUSE: u32 = 2;
/// Resume stepping.
pub const CONTROL_RESUME: u32 = 3;
/// Finish the current step, publish final counters, exit.
pub const CONTROL_STOP: u32 = 4;
/// `ControlMsg::actor` value addressing every actor.
pub const ALL_ACTORS: u32 = u32::MAX;

/// What a control message asks, typed: build messages with [`ControlMsg::new`] and read them
/// with [`ControlMsg::control`]; the `CONTROL_*` numbers are only the wire's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Run only this scenario id from now on.
    Swap(u32),
    /// Stop stepping until resumed.
    Pause,
    /// Resume stepping.
    Resume,
    /// Finish the current step, publish final counters, exit.
    Stop,
}

impl ControlMsg {
    /// The message asking `actor` (or [`ALL_ACTORS`]) for `c`.
    pub fn new(actor: u32, c: Control) -> Self {
        let (kind, scenario) = match c {
            Control::Swap(s) => (CONTROL_SWAP, s),
            Control::Pause => (CONTROL_PAUSE, 0),
            Control::Resume => (CONTROL_RESUME, 0),
            Control::Stop => (CONTROL_STOP, 0),
        };
        ControlMsg { kind, actor, scenario, _pad: 0 }
    }

    /// What it asks, or `None` for a kind this build does not know.
    pub fn control(&self) -> Option<Control> {
        match self.kind {
            CONTROL_SWAP => Some(Control::Swap(self.scenario)),
            CONTROL_PAUSE => Some(Control::Pause),
            CONTROL_RESUME => Some(Control::Resume),
            CONTROL_STOP => Some(Control::Stop),
            _ => None,
        }
    }

    /// Whether `actor` is addressed.
    pub fn is_for(&self, actor: u32) -> bool {
        self.actor == ALL_ACTORS || self.actor == actor
    }
}

/// Most actor processes one run may have (the credit message has a slot per actor).
pub const MAX_ACTORS: usize = 64;

/// Flow control from the learner: up to which batch sequence number each actor may send. The
/// learner grants more only while it is not behind its replay ratio, so actors wait instead
/// of producing data that would be dropped, and leave the CPU to the learner.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("bodyguard::CreditMsg")]
pub struct CreditMsg {
    /// Actor i may send batches with sequence number `seq < allow[i]` (its current
    /// generation's numbering, as in [`TransitionHeader::seq`]); `u64::MAX` = not limited yet.
    pub allow: [u64; MAX_ACTORS],
    /// The generation of actor i that `allow[i]` refers to.
    pub generation: [u32; MAX_ACTORS],
    /// Learner incarnation that sent it (0, +1 per restart).
    pub epoch: u64,
}

impl Default for CreditMsg {
    fn default() -> Self {
        Self { allow: [0; MAX_ACTORS], generation: [0; MAX_ACTORS], epoch: 0 }
    }
}

/// One finished episode.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("bodyguard::EpisodeMsg")]
pub struct EpisodeMsg {
    /// Weights version the episode ended under.
    pub policy_version: u64,
    /// Actor index.
    pub actor_id: u32,
    /// Scenario id.
    pub scenario: u32,
    /// Steps.
    pub len: u32,
    /// 1 if the VIP reached its goal.
    pub goal_reached: u32,
    /// mean_t RT_t.
    pub avg_rt: f32,
    /// mean_t TT_t.
    pub avg_tt: f32,
    /// Team return.
    pub team_return: f32,
    /// Share of guard-steps in the ring 0.2 <= d(guard, VIP) <= 0.4.
    pub ring_frac: f32,
    /// Mean over steps with TT > 0 of 1 - RT/TT (0 when the VIP never met a threat).
    pub cover_frac: f32,
    /// Mean guard-VIP distance over guard-steps.
    pub mean_guard_dist: f32,
    /// Unused.
    pub _pad: u32,
}

/// The learner's diagnostics: means over the updates applied since its previous status
/// message (all zero, `updates == 0`, when none was).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("bodyguard::LearnDiag")]
pub struct LearnDiag {
    /// Updates these means are over.
    pub updates: u32,
    /// Mean squared TD error, summed over agents (on-policy: the value loss).
    pub critic_loss: f32,
    /// -Q(o, mu(o)) plus the logit regulariser, summed over agents (on-policy: the clipped
    /// surrogate loss with the entropy bonus).
    pub actor_loss: f32,
    /// Mean Q(o, a) over agents and batch (on-policy: mean V(o), in return units).
    pub q_mean: f32,
    /// Entropy (nats) of the policy's movement distribution, mean over agents and batch
    /// (at most ln 5 = 1.61).
    pub entropy_move: f32,
    /// Entropy (nats) of the message distribution (at most ln 4 = 1.39).
    pub entropy_msg: f32,
    /// Critics' gradient norm before clipping, mean over agents.
    pub grad_norm_critic: f32,
    /// Actors' gradient norm before clipping, mean over agents.
    pub grad_norm_actor: f32,
    /// On-policy: mean over minibatch steps of the approximate KL divergence
    /// E[log pi_old - log pi_new] between the policy that acted and the updated one.
    pub approx_kl: f32,
    /// On-policy: share of samples whose ratio was outside the clip range.
    pub clip_frac: f32,
}

impl LearnDiag {
    /// Column names, in the order of [`LearnDiag::values`].
    pub const COLUMNS: [&'static str; 9] = [
        "critic_loss",
        "actor_loss",
        "q_mean",
        "entropy_move",
        "entropy_msg",
        "grad_norm_critic",
        "grad_norm_actor",
        "approx_kl",
        "clip_frac",
    ];

    /// The diagnostics in [`LearnDiag::COLUMNS`] order.
    pub fn values(&self) -> [f32; 9] {
        [
            self.critic_loss,
            self.actor_loss,
            self.q_mean,
            self.entropy_move,
            self.entropy_msg,
            self.grad_norm_critic,
            self.grad_norm_actor,
            self.approx_kl,
            self.clip_frac,
        ]
    }
}

/// Periodic counters of one actor process incarnation, cumulative since it started (the last
/// one is sent at exit).
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("bodyguard::ActorStatus")]
pub struct ActorStatus {
    /// Actor index.
    pub id: u32,
    /// Bit mask of the scenario ids it runs now.
    pub scenarios: u32,
    /// 1 in the last message before exit.
    pub final_msg: u32,
    /// Zero (keeps the layout free of padding).
    pub reserved: u32,
    /// Its restart generation (0 for the first incarnation).
    pub generation: u64,
    /// Env steps taken.
    pub env_steps: u64,
    /// Batches sent.
    pub batches_sent: u64,
    /// Batches sent that no learner took (its buffer was full, or it was not there).
    pub batches_dropped: u64,
    /// Weights version in use.
    pub weights_version: u64,
    /// Weight vectors rejected (wrong layout or length, non-finite values).
    pub weights_rejected: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Seconds since the process started.
    pub uptime_s: f64,
    /// Seconds spent stepping (policy, simulation, publishing).
    pub busy_s: f64,
    /// Seconds of `busy_s` spent loaning, filling and sending transition samples.
    pub publish_s: f64,
}

/// Periodic counters of one learner incarnation (continued from its checkpoint when it was
/// restarted; the last one is sent at exit).
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("bodyguard::LearnerStatus")]
pub struct LearnerStatus {
    /// 1 in the last message before exit.
    pub final_msg: u32,
    /// Zero (keeps the layout free of padding).
    pub reserved: u32,
    /// Its incarnation (0 for the first; the launcher counts restarts).
    pub epoch: u64,
    /// Env steps received (rows accepted).
    pub env_steps: u64,
    /// Batches received.
    pub batches: u64,
    /// Batches lost in transit (sequence gaps).
    pub lost: u64,
    /// Batches rejected (wrong layout, non-finite values).
    pub rejected: u64,
    /// Updates applied (the weights version).
    pub updates: u64,
    /// Updates skipped because a loss was not finite.
    pub skipped: u64,
    /// Transitions in the replay buffer (on-policy: in the rollout being gathered).
    pub replay_len: u64,
    /// Rows received per scenario id (up to 8 scenarios).
    pub per_scenario: [u64; 8],
    /// Seconds since the process started.
    pub uptime_s: f64,
    /// Seconds spent in updates.
    pub busy_s: f64,
    /// Seconds spent taking batches in (checks, the replay or rollout push).
    pub receive_s: f64,
    /// Seconds spent granting credit to the actors.
    pub credit_s: f64,
    /// Seconds spent broadcasting weights.
    pub broadcast_s: f64,
    /// Seconds spent writing checkpoints.
    pub checkpoint_s: f64,
    /// Seconds waiting with nothing to do: no batch queued and no update due (the learner
    /// waits for data).
    pub idle_s: f64,
    /// Batches' rows that arrived after the env-step budget was reached (not trained on).
    pub over_budget: u64,
    /// On-policy: rows dropped because the policy that acted was more than
    /// `ppo.max_policy_lag` versions old.
    pub stale: u64,
    /// Diagnostics of the updates since its previous message.
    pub diag: LearnDiag,
}

/// Floats in one off-policy transition row: obs, action, reward, next obs, terminal flag
/// ([`crate::layout::RowLayout`] has the fields, and the on-policy row).
pub fn row_len(agents: usize, obs_dim: usize, act_dim: usize) -> usize {
    crate::layout::RowLayout {
        agents,
        obs_dim,
        act_dim,
        on_policy: false,
        individual: false,
        teacher: false,
    }
    .len()
}

/// Why an iceoryx2 node or service could not be had. iceoryx2's own error is kept as its
/// debug text (its error types differ per builder and call).
#[derive(Debug, Clone, thiserror::Error)]
pub enum IpcError {
    /// A run id or role that makes no valid iceoryx2 name.
    #[error("invalid iceoryx2 {kind} name `{name}`: {detail}")]
    Name {
        /// `service` or `node`.
        kind: &'static str,
        /// The name asked for.
        name: String,
        /// What iceoryx2 said.
        detail: String,
    },
    /// The node could not be created.
    #[error("cannot create the iceoryx2 node `{name}`: {detail}")]
    Node {
        /// Its name.
        name: String,
        /// What iceoryx2 said.
        detail: String,
    },
    /// The service could not be opened or created (e.g. another run's with other settings).
    #[error("cannot open the iceoryx2 {service} service: {detail}")]
    Service {
        /// Which service.
        service: String,
        /// What iceoryx2 said.
        detail: String,
    },
    /// A publisher or subscriber of one of the run's services could not be created.
    #[error("cannot create the {port} of the iceoryx2 {service} service: {detail}")]
    Port {
        /// Which service.
        service: &'static str,
        /// `publisher` or `subscriber`.
        port: &'static str,
        /// What iceoryx2 said.
        detail: String,
    },
    /// iceoryx2's root directory is not this user's own.
    #[error("iceoryx2's root directory {path}: {detail}")]
    Root {
        /// The directory.
        path: String,
        /// What is wrong with it.
        detail: String,
    },
}

/// iceoryx2's root directory of the user with id `uid`: its nodes' and services' files.
pub fn root_dir(uid: u32) -> std::path::PathBuf {
    std::path::PathBuf::from(format!("/tmp/iceoryx2-{uid}"))
}

/// Make `dir` the private root of user `uid`, or refuse it: created owner-only (0700) if
/// missing; an existing one must be a directory (not a symlink) owned by `uid` with no
/// group or other permissions, else another user could read, replace or pre-create this
/// user's services.
pub fn claim_root(dir: &std::path::Path, uid: u32) -> Result<(), IpcError> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    let err = |detail: String| IpcError::Root { path: dir.display().to_string(), detail };
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(err(format!("cannot create it: {e}"))),
    }
    let m = std::fs::symlink_metadata(dir).map_err(|e| err(format!("cannot read it: {e}")))?;
    if m.file_type().is_symlink() || !m.is_dir() {
        return Err(err("is not a directory (a symlink or a file); remove it".into()));
    }
    if m.uid() != uid {
        return Err(err(format!(
            "belongs to user {}, not to this user ({uid}); remove it, or run as its owner",
            m.uid()
        )));
    }
    let mode = m.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(err(format!(
            "has mode {mode:o}; it must be owner-only (chmod 700 it, or remove it)"
        )));
    }
    Ok(())
}

/// The iceoryx2 configuration every process of this user shares: iceoryx2's defaults (or the
/// user's config file) with the root directory [`root_dir`] of this user, claimed by
/// [`claim_root`], and shared-memory names prefixed with the user's id, so two users of one
/// machine never meet through iceoryx2. Checked once per process.
pub fn config() -> Result<&'static Config, IpcError> {
    static CONFIG: std::sync::OnceLock<Result<Config, IpcError>> = std::sync::OnceLock::new();
    let made = CONFIG.get_or_init(|| {
        // SAFETY: geteuid has no preconditions and cannot fail.
        let uid = unsafe { libc::geteuid() };
        let dir = root_dir(uid);
        claim_root(&dir, uid)?;
        let bad = |what: &str, detail: String| IpcError::Root {
            path: dir.display().to_string(),
            detail: format!("{what}: {detail}"),
        };
        let mut c = Config::global_config().clone();
        let path = Path::new(format!("{}/", dir.display()).as_bytes())
            .map_err(|e| bad("not an iceoryx2 path", format!("{e:?}")))?;
        c.global.set_root_path(&path);
        c.global.prefix = FileName::new(format!("iox2_{uid}_").as_bytes())
            .map_err(|e| bad("no valid iceoryx2 prefix", format!("{e:?}")))?;
        Ok(c)
    });
    made.as_ref().map_err(Clone::clone)
}

fn service_error(service: &str, e: impl std::fmt::Debug) -> IpcError {
    IpcError::Service { service: service.into(), detail: format!("{e:?}") }
}

/// `bodyguard/<run>/<what>`.
pub fn service_name(run_id: &str, what: &str) -> Result<ServiceName, IpcError> {
    let s = format!("{PREFIX}/{run_id}/{what}");
    ServiceName::new(&s).map_err(|e| IpcError::Name {
        kind: "service",
        name: s.clone(),
        detail: format!("{e:?}"),
    })
}

/// Quiet iceoryx2's own logging (it warns about its missing config file otherwise).
pub fn quiet_logs() {
    set_log_level(LogLevel::Error);
}

/// A node named after its role, for the process's whole life.
pub fn node(name: &str) -> Result<Node<ipc::Service>, IpcError> {
    let n = NodeName::new(name).map_err(|e| IpcError::Name {
        kind: "node",
        name: name.into(),
        detail: format!("{e:?}"),
    })?;
    NodeBuilder::new()
        .config(config()?)
        .name(&n)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Node { name: name.into(), detail: format!("{e:?}") })
}

/// The node of `role` in run `run_id`: named `<run_id>/<role>`, so what a run leaves behind
/// can be told from other runs' (see [`leftovers`]).
pub fn run_node(run_id: &str, role: &str) -> Result<Node<ipc::Service>, IpcError> {
    node(&format!("{run_id}/{role}"))
}

/// What of run `run_id` is still registered with iceoryx2: node names (alive or dead) and
/// service names. Empty once every process of the run exited cleanly or was cleaned up.
pub fn leftovers(run_id: &str) -> (Vec<String>, Vec<String>) {
    quiet_logs();
    let Ok(config) = config() else { return (Vec::new(), Vec::new()) };
    let node_prefix = format!("{run_id}/");
    let service_prefix = format!("{PREFIX}/{run_id}/");
    let mut nodes = Vec::new();
    let _ = Node::<ipc::Service>::list(config, |state| {
        let details = match &state {
            NodeState::<ipc::Service>::Alive(v) => iceoryx2::node::NodeView::details(v).clone(),
            NodeState::<ipc::Service>::Dead(v) => iceoryx2::node::NodeView::details(v).clone(),
            _ => None,
        };
        if let Some(d) = details {
            let name = d.name().to_string();
            if name.starts_with(&node_prefix) {
                nodes.push(name);
            }
        }
        CallbackProgression::Continue
    });
    let mut services = Vec::new();
    let _ = ipc::Service::list(config, |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&service_prefix) {
            services.push(name);
        }
        CallbackProgression::Continue
    });
    (nodes, services)
}

/// Remove what dead processes (of any run) left behind, so a crashed run cannot wedge the next.
/// Returns how many dead nodes were cleaned.
pub fn clean_dead_nodes() -> usize {
    let mut n = 0;
    let Ok(config) = config() else { return 0 };
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                n += 1;
            }
        }
        CallbackProgression::Continue
    });
    n
}

/// How many processes a run may have, for sizing services.
#[derive(Debug, Clone, Copy)]
pub struct Sizing {
    /// Actor processes.
    pub actors: usize,
}

impl Sizing {
    fn endpoints(&self) -> usize {
        // Restarted actors may overlap briefly with their dead predecessor until it is
        // cleaned up; the launcher, `swap` and the learner come on top.
        2 * self.actors + 4
    }
}

type PubSub<P, H> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, P, H>;

/// A node of the run's services (iceoryx2's inter-process variant), nameable where iceoryx2
/// is not a dependency.
pub type IpcNode = Node<ipc::Service>;
/// A publisher on one of the run's services (payload `P`, user header `H`).
pub type Pub<P, H = ()> = iceoryx2::port::publisher::Publisher<ipc::Service, P, H>;
/// A subscriber to one of the run's services (payload `P`, user header `H`).
pub type Sub<P, H = ()> = iceoryx2::port::subscriber::Subscriber<ipc::Service, P, H>;

/// The transitions service.
pub fn transitions(
    node: &Node<ipc::Service>,
    run_id: &str,
    s: Sizing,
) -> Result<PubSub<[f32], TransitionHeader>, IpcError> {
    node.service_builder(&service_name(run_id, "transitions")?)
        .publish_subscribe::<[f32]>()
        .user_header::<TransitionHeader>()
        .max_publishers(s.endpoints())
        .max_subscribers(4)
        .max_nodes(s.endpoints() + 4)
        .subscriber_max_buffer_size(TRANSITION_BUFFER)
        .history_size(0)
        .enable_safe_overflow(false)
        .open_or_create()
        .map_err(|e| service_error("transitions", e))
}

/// The weights service.
pub fn weights(
    node: &Node<ipc::Service>,
    run_id: &str,
    s: Sizing,
) -> Result<PubSub<[f32], WeightsHeader>, IpcError> {
    node.service_builder(&service_name(run_id, "weights")?)
        .publish_subscribe::<[f32]>()
        .user_header::<WeightsHeader>()
        .max_publishers(4)
        .max_subscribers(s.endpoints())
        .max_nodes(s.endpoints() + 4)
        .subscriber_max_buffer_size(1)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| service_error("weights", e))
}

fn fixed<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    run_id: &str,
    what: &str,
    s: Sizing,
    buffer: usize,
) -> Result<PubSub<T, ()>, IpcError> {
    node.service_builder(&service_name(run_id, what)?)
        .publish_subscribe::<T>()
        .max_publishers(s.endpoints())
        .max_subscribers(s.endpoints())
        .max_nodes(s.endpoints() + 4)
        .subscriber_max_buffer_size(buffer)
        .history_size(0)
        .enable_safe_overflow(false)
        .open_or_create()
        .map_err(|e| service_error(what, e))
}

/// The control service.
pub fn control(
    node: &Node<ipc::Service>,
    run_id: &str,
    s: Sizing,
) -> Result<PubSub<ControlMsg, ()>, IpcError> {
    fixed(node, run_id, "control", s, 64)
}

/// The episodes service.
pub fn episodes(
    node: &Node<ipc::Service>,
    run_id: &str,
    s: Sizing,
) -> Result<PubSub<EpisodeMsg, ()>, IpcError> {
    fixed(node, run_id, "episodes", s, 1024)
}

/// The credit service (latest value only).
pub fn credit(
    node: &Node<ipc::Service>,
    run_id: &str,
    s: Sizing,
) -> Result<PubSub<CreditMsg, ()>, IpcError> {
    node.service_builder(&service_name(run_id, "credit")?)
        .publish_subscribe::<CreditMsg>()
        .max_publishers(4)
        .max_subscribers(s.endpoints())
        .max_nodes(s.endpoints() + 4)
        .subscriber_max_buffer_size(1)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| service_error("credit", e))
}

/// The actors' status service.
pub fn actor_status(
    node: &Node<ipc::Service>,
    run_id: &str,
    s: Sizing,
) -> Result<PubSub<ActorStatus, ()>, IpcError> {
    fixed(node, run_id, "actor-status", s, 256)
}

/// The learner's status service.
pub fn learner_status(
    node: &Node<ipc::Service>,
    run_id: &str,
    s: Sizing,
) -> Result<PubSub<LearnerStatus, ()>, IpcError> {
    fixed(node, run_id, "learner-status", s, 256)
}

/// Publishers never block: a full subscriber buffer refuses the sample (and the sender
/// counts it), so a slow learner slows nobody down.
pub const BACKPRESSURE: BackpressureStrategy = BackpressureStrategy::DiscardData;

fn port_error(service: &'static str, port: &'static str, e: impl std::fmt::Debug) -> IpcError {
    IpcError::Port { service, port, detail: format!("{e:?}") }
}

/// An actor's ports: rows, episodes and status out; weights, control and credit in.
/// Publishers of data discard rather than block ([`BACKPRESSURE`]).
pub struct ActorPorts {
    /// The actor's node.
    pub node: IpcNode,
    /// Batches of transition rows out (samples of up to the `max_floats` it was opened with).
    pub transitions: Pub<[f32], TransitionHeader>,
    /// The learner's weights in.
    pub weights: Sub<[f32], WeightsHeader>,
    /// Swap, pause, resume, stop in.
    pub control: Sub<ControlMsg>,
    /// Finished episodes out.
    pub episodes: Pub<EpisodeMsg>,
    /// The learner's send grants in.
    pub credit: Sub<CreditMsg>,
    /// The actor's status out.
    pub status: Pub<ActorStatus>,
}

impl ActorPorts {
    /// Open (or create) run `run_id`'s services for `actors` actors and actor `actor_id`'s
    /// ports on them.
    pub fn open(
        run_id: &str,
        actor_id: u32,
        actors: usize,
        max_floats: usize,
    ) -> Result<Self, IpcError> {
        let s = Sizing { actors };
        let node = run_node(run_id, &format!("actor-{actor_id}"))?;
        Ok(Self {
            transitions: transitions(&node, run_id, s)?
                .publisher_builder()
                .initial_max_slice_len(max_floats)
                .backpressure_strategy(BACKPRESSURE)
                .create()
                .map_err(|x| port_error("transitions", "publisher", x))?,
            weights: weights(&node, run_id, s)?
                .subscriber_builder()
                .create()
                .map_err(|x| port_error("weights", "subscriber", x))?,
            control: control(&node, run_id, s)?
                .subscriber_builder()
                .create()
                .map_err(|x| port_error("control", "subscriber", x))?,
            episodes: episodes(&node, run_id, s)?
                .publisher_builder()
                .backpressure_strategy(BACKPRESSURE)
                .create()
                .map_err(|x| port_error("episodes", "publisher", x))?,
            credit: credit(&node, run_id, s)?
                .subscriber_builder()
                .create()
                .map_err(|x| port_error("credit", "subscriber", x))?,
            status: actor_status(&node, run_id, s)?
                .publisher_builder()
                .backpressure_strategy(BACKPRESSURE)
                .create()
                .map_err(|x| port_error("actor-status", "publisher", x))?,
            node,
        })
    }
}

/// The learner's ports: rows in; weights, send grants and status out.
pub struct LearnerPorts {
    /// The learner's node.
    pub node: IpcNode,
    /// Batches of transition rows in.
    pub transitions: Sub<[f32], TransitionHeader>,
    /// Weights out (samples of `actor_len` floats).
    pub weights: Pub<[f32], WeightsHeader>,
    /// Send grants out.
    pub credit: Pub<CreditMsg>,
    /// The learner's status out.
    pub status: Pub<LearnerStatus>,
}

impl LearnerPorts {
    /// Open (or create) run `run_id`'s services for `actors` actors and the learner's ports.
    pub fn open(run_id: &str, actors: usize, actor_len: usize) -> Result<Self, IpcError> {
        let s = Sizing { actors };
        let node = run_node(run_id, "learner")?;
        Ok(Self {
            transitions: transitions(&node, run_id, s)?
                .subscriber_builder()
                .create()
                .map_err(|x| port_error("transitions", "subscriber", x))?,
            weights: weights(&node, run_id, s)?
                .publisher_builder()
                .initial_max_slice_len(actor_len)
                .create()
                .map_err(|x| port_error("weights", "publisher", x))?,
            credit: credit(&node, run_id, s)?
                .publisher_builder()
                .create()
                .map_err(|x| port_error("credit", "publisher", x))?,
            status: learner_status(&node, run_id, s)?
                .publisher_builder()
                .backpressure_strategy(BACKPRESSURE)
                .create()
                .map_err(|x| port_error("learner-status", "publisher", x))?,
            node,
        })
    }
}

/// A monitor's ports (the launcher's, an actor host's): episodes and both status services in;
/// control out (few messages that must arrive: its publisher keeps iceoryx2's default,
/// retrying until delivered).
pub struct MonitorPorts {
    /// The monitor's node.
    pub node: IpcNode,
    /// Finished episodes in.
    pub episodes: Sub<EpisodeMsg>,
    /// The actors' status in.
    pub actors: Sub<ActorStatus>,
    /// The learner's status in.
    pub learner: Sub<LearnerStatus>,
    /// Swap, pause, resume, stop out.
    pub control: Pub<ControlMsg>,
}

impl MonitorPorts {
    /// Open (or create) run `run_id`'s services for `actors` actors and the ports of the
    /// monitor node `role`.
    pub fn open(run_id: &str, role: &str, actors: usize) -> Result<Self, IpcError> {
        let s = Sizing { actors };
        let node = run_node(run_id, role)?;
        Ok(Self {
            episodes: episodes(&node, run_id, s)?
                .subscriber_builder()
                .create()
                .map_err(|x| port_error("episodes", "subscriber", x))?,
            actors: actor_status(&node, run_id, s)?
                .subscriber_builder()
                .create()
                .map_err(|x| port_error("actor-status", "subscriber", x))?,
            learner: learner_status(&node, run_id, s)?
                .subscriber_builder()
                .create()
                .map_err(|x| port_error("learner-status", "subscriber", x))?,
            control: control(&node, run_id, s)?
                .publisher_builder()
                .create()
                .map_err(|x| port_error("control", "publisher", x))?,
            node,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_messages_round_trip_and_unknown_kinds_are_none() {
        for c in [Control::Swap(3), Control::Pause, Control::Resume, Control::Stop] {
            let m = ControlMsg::new(2, c);
            assert_eq!(m.control(), Some(c));
            assert!(m.is_for(2) && !m.is_for(1));
        }
        assert!(ControlMsg::new(ALL_ACTORS, Control::Stop).is_for(7));
        let m = ControlMsg { kind: 99, ..ControlMsg::new(0, Control::Stop) };
        assert_eq!(m.control(), None);
        // The wire numbers are fixed: older and newer builds must agree on them.
        assert_eq!(ControlMsg::new(0, Control::Swap(1)).kind, CONTROL_SWAP);
        assert_eq!(ControlMsg::new(0, Control::Stop).kind, 4);
    }

    #[test]
    fn status_messages_have_no_padding() {
        // The bridge sends them as their raw bytes: no byte may be padding.
        assert_eq!(size_of::<ActorStatus>(), 4 * 4 + 10 * 8);
        let diag = size_of::<LearnDiag>();
        assert_eq!(size_of::<LearnerStatus>(), 2 * 4 + 8 * 8 + 8 * 8 + 9 * 8 + diag);
    }

    #[test]
    fn the_root_directory_must_be_this_users_own_and_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let t = tempfile::tempdir().unwrap();
        // SAFETY: geteuid has no preconditions.
        let me = unsafe { libc::geteuid() };
        let root = t.path().join("iox");
        claim_root(&root, me).unwrap();
        let mode = std::fs::metadata(&root).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700, "made owner-only");
        claim_root(&root, me).unwrap();
        // Another user's (as far as this check can tell: owned by another uid).
        let e = claim_root(&root, me + 1).unwrap_err().to_string();
        assert!(e.contains("belongs to user") && e.contains("iox"), "{e}");
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o755)).unwrap();
        let e = claim_root(&root, me).unwrap_err().to_string();
        assert!(e.contains("mode 755") && e.contains("owner-only"), "{e}");
        let link = t.path().join("link");
        std::os::unix::fs::symlink(&root, &link).unwrap();
        let e = claim_root(&link, me).unwrap_err().to_string();
        assert!(e.contains("not a directory"), "{e}");
        assert_eq!(root_dir(1000), std::path::PathBuf::from("/tmp/iceoryx2-1000"));
    }

    #[test]
    fn ipc_errors_name_what_failed() {
        let long = "r".repeat(ServiceName::max_len() + 1);
        let e = service_name(&long, "transitions").map(|_| ()).unwrap_err();
        assert!(e.to_string().contains("invalid iceoryx2 service name"), "{e}");
        let e = service_error("credit", "PermissionDenied");
        assert_eq!(e.to_string(), "cannot open the iceoryx2 credit service: \"PermissionDenied\"");
    }
}
