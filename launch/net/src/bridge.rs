//! `bodyguard bridge`: one host's iceoryx2 services <-> Zenoh, so actors on other hosts reach
//! the learner. Shared memory stays the transport inside each host; only what must cross
//! hosts goes over Zenoh, one Zenoh message per iceoryx2 sample (a transition batch stays
//! one batch).
//!
//! | service       | key                                   | learner host      | actor host        |
//! |---------------|---------------------------------------|-------------------|-------------------|
//! | `transitions` | `bodyguard/<run>/host/<host>/transitions` | Zenoh -> iceoryx2 | iceoryx2 -> Zenoh |
//! | `episodes`    | `bodyguard/<run>/host/<host>/episodes`    | Zenoh -> iceoryx2 | iceoryx2 -> Zenoh |
//! | `status`      | `bodyguard/<run>/host/<host>/status`      | Zenoh -> iceoryx2 | iceoryx2 -> Zenoh (actors' only) |
//! | `weights`     | `bodyguard/<run>/learner/weights`     | iceoryx2 -> Zenoh | Zenoh -> iceoryx2 |
//! | `credit`      | `bodyguard/<run>/learner/credit`      | iceoryx2 -> Zenoh | Zenoh -> iceoryx2 |
//! | `control`     | `bodyguard/<run>/learner/control`     | iceoryx2 -> Zenoh | Zenoh -> iceoryx2 |
//!
//! The learner host also answers `bodyguard/<run>/learner/config` with the run's config.toml,
//! so an actor host needs nothing but the run id, an address and its certificate files.
//!
//! Security (see the book's threat model, docs/book/src/operations/threat-model.md). Links are mutual TLS by default: both sides
//! present a certificate of the deployment's CA (`bodyguard certs`), whose common name is
//! `<role>@<host>`. Authorisation has two layers:
//! - Zenoh's access control on the learner host, by certificate common name: the actor host
//!   `b` of hosts.toml (`actors@b`) may publish only under `host/b/`, may subscribe to and
//!   query only `learner/`; every other peer (another host of the CA that hosts.toml does not
//!   list, or a learner certificate) may do nothing, and nothing is sent to it. Its messages
//!   are dropped inside Zenoh; the bridge sees such a peer among its links, logs it once and
//!   counts it (`refused_peers`).
//! - The bridge's own checks on every message from outside: the sending host (from the key)
//!   is in hosts.toml, the message fits the size limit and the host's rate limit, its length
//!   is exactly what its header says, and the actor ids, scenario and role it claims belong
//!   to that host. Every refused message is counted by reason (`refused`) and logged once per
//!   peer and reason.
//!
//! An actor host listens nowhere (`listen/endpoints = []`, TLS the only protocol) and carries
//! an access control of its own (`actor_acl`): only the learner host's certificate
//! (`--learner`, which `bodyguard actors` takes from the link that served the config) may
//! send it anything or receive anything from it, checked by Zenoh per message.
//!
//! Messages are the run's nonce ([`Nonce`]), then the `#[repr(C)]` headers' bytes followed by
//! the payload, so the learner's layout-hash, geometry and finiteness checks apply to remote
//! batches exactly as to local ones. Nothing is allocated from a length a message claims: a payload is copied into an
//! iceoryx2 sample sized by the bytes that arrived (at most the size limit, which Zenoh also
//! enforces when it reassembles fragments). Zenoh's congestion control is used as it is: data
//! is dropped when the link is congested (a newer one follows), control blocks until
//! delivered. An actor host's local services live under their own namespace
//! (`--local-run-id`), so hosts that share /dev/shm still only meet through Zenoh.

use crate::certs::{check_identity, parse_common_name, Identity, Role, TlsFiles};
use anyhow::{bail, Context, Result};
use bodyguard_shared::ipc::{
    self as wire, ActorStatus, Control, ControlMsg, CreditMsg, EpisodeMsg, LearnerStatus,
    TransitionHeader, WeightsHeader,
};
use bodyguard_shared::ipc::{Pub as IoxPub, Sub as IoxSub};
use serde_json::json;
use std::collections::{BTreeMap, HashSet};
use std::ops::Range;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Peers whose refusals are counted apart (more are counted together).
pub const MAX_PEERS: usize = 256;

/// Largest config.toml an actor host accepts from the learner host.
pub const MAX_CONFIG_BYTES: usize = 1 << 20;

/// A run's nonce: random at the run's start and kept with it (`RUN/run_nonce`), so that a
/// new run with an earlier one's run id and layout takes nothing from the earlier run's
/// actor hosts, nor they from it. Every Zenoh message between hosts starts with its 8 bytes
/// (little-endian); the config reply carries it as its attachment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nonce(pub u64);

impl Nonce {
    /// Bytes it takes at the front of a message.
    pub const LEN: usize = 8;

    /// A fresh one, from the operating system's randomness.
    pub fn random() -> Self {
        use rand::Rng;
        Nonce(rand::rng().random())
    }

    /// 16 hex digits.
    pub fn parse(s: &str) -> Result<Self> {
        let s = s.trim();
        if s.len() != 16 {
            bail!("a run nonce is 16 hex digits, not `{s}`");
        }
        u64::from_str_radix(s, 16).map(Nonce).with_context(|| format!("run nonce `{s}`"))
    }

    /// As 16 hex digits.
    pub fn hex(self) -> String {
        format!("{:016x}", self.0)
    }

    /// The nonce, then `bytes`.
    pub fn seal(self, bytes: &[u8]) -> Vec<u8> {
        let mut v = Vec::with_capacity(Self::LEN + bytes.len());
        v.extend_from_slice(&self.0.to_le_bytes());
        v.extend_from_slice(bytes);
        v
    }

    /// What follows this nonce in `b`; refused when `b` is shorter than a nonce or starts with
    /// another.
    pub fn open(self, b: &[u8]) -> Result<&[u8], Refusal> {
        let (head, rest) = b.split_at_checked(Self::LEN).ok_or(Refusal::Length)?;
        if head != self.0.to_le_bytes() {
            return Err(Refusal::OtherRun);
        }
        Ok(rest)
    }
}

/// The run nonce kept in `run_dir` (`run_nonce`, owner-only), made on first use.
pub fn run_nonce(run_dir: &std::path::Path) -> Result<Nonce> {
    let p = run_dir.join("run_nonce");
    match std::fs::read_to_string(&p) {
        Ok(s) => Nonce::parse(&s).with_context(|| format!("{} is corrupt", p.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let n = Nonce::random();
            crate::certs::write_private(&p, format!("{}\n", n.hex()).as_bytes())?;
            Ok(n)
        }
        Err(e) => Err(e).with_context(|| format!("reading {}", p.display())),
    }
}

/// `bridge` command line.
#[derive(clap::Args, Debug, Clone)]
pub struct BridgeArgs {
    /// Run id (the learner host's service namespace; also the Zenoh key prefix).
    #[arg(long = "run", alias = "run-id")]
    pub run: String,
    /// `learner-host` or `actor-host`.
    #[arg(long)]
    pub role: String,
    /// Zenoh endpoint to connect to, e.g. tls/10.0.0.1:7447 (actor hosts).
    #[arg(long)]
    pub connect: Option<String>,
    /// Zenoh endpoint to listen on, e.g. tls/0.0.0.0:7447 (the learner host).
    #[arg(long)]
    pub listen: Option<String>,
    /// iceoryx2 namespace of this host's processes (default: the run id on the learner host,
    /// `<run>-<role>-<pid>` on an actor host).
    #[arg(long)]
    pub local_run_id: Option<String>,
    /// Actors the run has in all (sizes the local services).
    #[arg(long, default_value_t = 8)]
    pub actors: usize,
    /// The run's config.toml, served to actor hosts (learner host).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write the bridge's counters here as JSON every 2 s.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// Learner host: an actor host that may publish, as NAME:FIRST:COUNT (its name in
    /// hosts.toml and its certificate, and its actor ids FIRST..FIRST+COUNT). Repeatable.
    #[arg(long = "remote", value_name = "NAME:FIRST:COUNT")]
    pub remote: Vec<String>,
    /// Actor host: the host name it publishes under (default: the host of its certificate;
    /// the learner host accepts only that one).
    #[arg(long)]
    pub name: Option<String>,
    /// Actor host over TLS: the learner host's name, the host of its certificate
    /// (`learner@NAME`); only that certificate may send to this host or receive from it.
    /// `bodyguard actors` fills it in from the link that served the config.
    #[arg(long, value_name = "NAME")]
    pub learner: Option<String>,
    /// The run's nonce (16 hex digits, `RUN/run_nonce`): every message between hosts starts
    /// with it, and one of another run (the same run id, an earlier run) is refused. The
    /// launcher and `bodyguard actors` fill it in.
    #[arg(long, value_name = "HEX")]
    pub nonce: String,
    #[command(flatten)]
    pub tls: TlsFiles,
    /// Plain TCP, no authentication, no encryption (warns at every start).
    #[arg(long)]
    pub insecure: bool,
    #[command(flatten)]
    pub limits: Limits,
}

/// Messages per second one actor may send by default. One actor core steps at most 87K env
/// steps/s at 8 envs (`bench actor`: 11K batches/s), but credit holds actors to what the
/// learner takes in: the fastest real run (universal MAPPO, 16K env steps/s from all actors
/// together) is 2K batches/s in all, so this is twice that for every actor.
pub const MSGS_PER_S_PER_ACTOR: f64 = 4_000.0;
/// Bytes per second one actor may send by default (4,000 batches of 8 rows of the MAUPG
/// layout, 11.8 KB each, are 47 MB/s).
pub const BYTES_PER_S_PER_ACTOR: f64 = 64e6;
/// Largest message without a run config to size it by.
pub const MAX_MSG_BYTES: usize = 16 << 20;
/// Bytes one host's queue of one service may hold (its messages beyond are dropped, oldest
/// first), at least [`MIN_QUEUE`] messages.
pub const QUEUE_BYTES: usize = 32 << 20;
/// The fewest messages a host's queue holds.
pub const MIN_QUEUE: usize = 16;
/// Messages of one host's queue taken in one turn of the learner host's loop, before the next
/// host's: every listed host is served in turn, however much one of them sends.
pub const FAIR_SHARE: usize = 64;

/// Per-peer limits of the learner host's bridge.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct Limits {
    /// Largest message accepted, bytes (also Zenoh's reassembly limit). Default: the run's
    /// largest transition batch (header and envs_per_actor x n_step rows, from --config),
    /// else 16 MiB.
    #[arg(long)]
    pub max_msg_bytes: Option<usize>,
    /// Messages per second each actor of an actor host may send: a host may send its actors'
    /// count times this (bursts up to one second's worth).
    #[arg(long, default_value_t = MSGS_PER_S_PER_ACTOR)]
    pub max_msgs_per_s_per_actor: f64,
    /// Bytes per second each actor of an actor host may send.
    #[arg(long, default_value_t = BYTES_PER_S_PER_ACTOR)]
    pub max_bytes_per_s_per_actor: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_msg_bytes: None,
            max_msgs_per_s_per_actor: MSGS_PER_S_PER_ACTOR,
            max_bytes_per_s_per_actor: BYTES_PER_S_PER_ACTOR,
        }
    }
}

/// The largest message an actor host of the run `cfg` sends: a transition batch's header and
/// its most rows (envs_per_actor, times n_step with n-step windows), or a fixed message.
pub fn largest_message(cfg: &bodyguard_shared::TrainConfig) -> Result<usize> {
    let spec = bodyguard_shared::TrainSpec::from_config(cfg);
    let rl = spec.rows();
    let windows = bodyguard_actor::nstep::NStep::for_run(rl, &cfg.learn, cfg.envs_per_actor);
    let rows = bodyguard_actor::nstep::NStep::step_capacity(windows.as_ref(), cfg.envs_per_actor);
    let batch = size_of::<TransitionHeader>() + 4 * rows * rl.len();
    Ok(Nonce::LEN + batch.max(size_of::<EpisodeMsg>()).max(size_of::<ActorStatus>()))
}

/// Messages one queue of a host holds when messages are at most `max_msg_bytes`.
pub fn queue_len(max_msg_bytes: usize) -> usize {
    (QUEUE_BYTES / max_msg_bytes.max(1)).max(MIN_QUEUE)
}

/// How a host's links are protected.
#[derive(Debug, Clone)]
pub enum Auth {
    /// Mutual TLS with these files; the certificate says this.
    Mtls(TlsFiles, Identity),
    /// `--insecure`: plain TCP.
    Insecure,
}

impl Auth {
    /// Check the endpoint and the certificate files of a host of role `want`: `tls/`
    /// endpoints with valid files, or `tcp/` only with `insecure` (which warns).
    pub fn resolve(files: &TlsFiles, insecure: bool, endpoint: &str, want: Role) -> Result<Auth> {
        let proto = endpoint.split('/').next().unwrap_or("");
        if insecure {
            if proto != "tcp" {
                bail!("--insecure runs plain TCP: give a tcp/HOST:PORT endpoint, not `{endpoint}`");
            }
            if files.ca.is_some() || files.cert.is_some() || files.key.is_some() {
                bail!("--insecure and certificate files together: choose one");
            }
            tracing::warn!(
                "--insecure: the link {endpoint} is plain TCP, neither authenticated nor \
                 encrypted; anyone who reaches it can read this run's traffic, fetch its config \
                 and weights, and publish transitions and control messages"
            );
            return Ok(Auth::Insecure);
        }
        match proto {
            "tls" => {}
            "tcp" => bail!(
                "`{endpoint}` is plain TCP; links between hosts are mutual TLS: use \
                 tls/HOST:PORT with --ca, --cert and --key (from `bodyguard certs`), or give \
                 --insecure to run unauthenticated"
            ),
            _ => bail!("unsupported endpoint `{endpoint}`: expected tls/HOST:PORT"),
        }
        let id = check_identity(files, want)?;
        Ok(Auth::Mtls(files.clone(), id))
    }

    /// The certificate's identity, when there is one.
    pub fn identity(&self) -> Option<&Identity> {
        match self {
            Auth::Mtls(_, id) => Some(id),
            Auth::Insecure => None,
        }
    }
}

/// One actor host allowed to publish: `--remote NAME:FIRST:COUNT`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AllowedHost {
    /// Its name (hosts.toml, certificate).
    pub name: String,
    /// Its actor ids.
    pub ids: Range<u32>,
}

/// Parse `NAME:FIRST:COUNT`.
pub fn parse_remote(s: &str) -> Result<AllowedHost> {
    let mut it = s.rsplitn(3, ':');
    let (count, first, name) = match (it.next(), it.next(), it.next()) {
        (Some(c), Some(f), Some(n)) => (c, f, n),
        _ => bail!("--remote `{s}`: expected NAME:FIRST:COUNT"),
    };
    crate::certs::check_host(name)?;
    let first: u32 = first.parse().with_context(|| format!("--remote `{s}`: FIRST"))?;
    let count: u32 = count.parse().with_context(|| format!("--remote `{s}`: COUNT"))?;
    let end = first.checked_add(count).filter(|e| *e as usize <= wire::MAX_ACTORS);
    let Some(end) = end else { bail!("--remote `{s}`: ids past {}", wire::MAX_ACTORS) };
    Ok(AllowedHost { name: name.to_string(), ids: first..end })
}

/// Key of a learner-host service.
pub fn learner_key(run: &str, service: &str) -> String {
    format!("bodyguard/{run}/learner/{service}")
}

/// Key of an actor host's service.
pub fn host_key(run: &str, host: &str, service: &str) -> String {
    format!("bodyguard/{run}/host/{host}/{service}")
}

/// The host of `bodyguard/<run>/host/<host>/<service>`.
pub fn host_of_key<'a>(run: &str, key: &'a str, service: &str) -> Option<&'a str> {
    let rest = key.strip_prefix("bodyguard/")?.strip_prefix(run)?.strip_prefix("/host/")?;
    let (host, svc) = rest.split_once('/')?;
    (svc == service && !host.is_empty()).then_some(host)
}

/// Every kind of message Zenoh's access control names.
fn acl_messages() -> serde_json::Value {
    json!([
        "put",
        "delete",
        "declare_subscriber",
        "query",
        "declare_queryable",
        "reply",
        "liveliness_token",
        "declare_liveliness_subscriber",
        "liveliness_query"
    ])
}

/// The learner host's Zenoh access control: each listed actor host may publish under its own
/// `host/<name>/` and subscribe to and query `learner/`; the learner host sends only to
/// them; everyone else may do nothing.
pub fn learner_acl(run: &str, hosts: &[AllowedHost]) -> serde_json::Value {
    let all = acl_messages();
    let mut rules = vec![
        json!({"id": "out", "messages": all, "flows": ["egress"], "permission": "allow",
               "key_exprs": [format!("bodyguard/{run}/**")]}),
        json!({"id": "fetch", "messages": ["declare_subscriber", "query"], "flows": ["ingress"],
               "permission": "allow", "key_exprs": [format!("bodyguard/{run}/learner/*")]}),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for (i, h) in hosts.iter().enumerate() {
        rules.push(json!({"id": format!("in{i}"), "messages": ["put"], "flows": ["ingress"],
                          "permission": "allow",
                          "key_exprs": [format!("bodyguard/{run}/host/{}/*", h.name)]}));
        subjects.push(json!({"id": format!("host{i}"),
                             "cert_common_names": [crate::certs::common_name(Role::Actors, &h.name)]}));
        policies.push(json!({"id": format!("p{i}"), "rules": ["out", "fetch", format!("in{i}")],
                             "subjects": [format!("host{i}")]}));
    }
    json!({"enabled": true, "default_permission": "deny", "rules": rules,
           "subjects": subjects, "policies": policies})
}

/// An actor host's Zenoh access control: the learner host (the peer whose certificate's
/// common name is `learner_cn`) may send and receive everything of the run; every other peer
/// nothing. Zenoh checks it per message and per link, so weights, credit, control and the
/// learner's status are taken only from the learner's certificate, and transitions, episodes
/// and statuses go only to it.
pub fn actor_acl(run: &str, learner_cn: &str) -> serde_json::Value {
    let all = acl_messages();
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [{"id": "run", "messages": all, "flows": ["egress", "ingress"],
                   "permission": "allow", "key_exprs": [format!("bodyguard/{run}/**")]}],
        "subjects": [{"id": "learner", "cert_common_names": [learner_cn]}],
        "policies": [{"id": "learner", "rules": ["run"], "subjects": ["learner"]}],
    })
}

/// A Zenoh session for `connect` / `listen`, peer to peer, with multicast and gossip
/// scouting off so traffic goes only where it is pointed; mutual TLS unless `Insecure`.
pub fn session(
    connect: Option<&str>,
    listen: Option<&str>,
    auth: &Auth,
    acl: Option<&serde_json::Value>,
    max_msg_bytes: usize,
) -> Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v).map_err(|e| anyhow::anyhow!("zenoh config {k} = {v}: {e}"))
    };
    let s = |p: &std::path::Path| serde_json::Value::String(p.display().to_string()).to_string();
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    set(&mut c, "transport/link/rx/max_message_size", &max_msg_bytes.to_string())?;
    if let Auth::Mtls(files, _) = auth {
        let (ca, cert, key) = files.paths()?;
        set(&mut c, "transport/link/tls/root_ca_certificate", &s(ca))?;
        set(&mut c, "transport/link/tls/enable_mtls", "true")?;
        set(&mut c, "transport/link/tls/verify_name_on_connect", "true")?;
        set(&mut c, "transport/link/tls/close_link_on_expiration", "true")?;
        if listen.is_some() {
            set(&mut c, "transport/link/tls/listen_certificate", &s(cert))?;
            set(&mut c, "transport/link/tls/listen_private_key", &s(key))?;
        }
        set(&mut c, "transport/link/tls/connect_certificate", &s(cert))?;
        set(&mut c, "transport/link/tls/connect_private_key", &s(key))?;
    }
    if let Some(acl) = acl {
        set(&mut c, "access_control", &acl.to_string())?;
    }
    if let Some(ep) = connect {
        set(&mut c, "connect/endpoints", &serde_json::json!([ep]).to_string())?;
        // Keep trying: the other host may come up later, or come back after a drop.
        set(&mut c, "connect/timeout_ms", "-1")?;
        set(&mut c, "connect/exit_on_failure", "false")?;
    }
    // Closed by default: a session listens only where it is told to (Zenoh's peer default
    // is tcp/[::]:0, every interface), and speaks only the one protocol of its endpoints.
    let listen = match listen {
        Some(ep) => serde_json::json!([ep]),
        None => serde_json::json!([]),
    };
    set(&mut c, "listen/endpoints", &listen.to_string())?;
    let proto = if matches!(auth, Auth::Mtls(..)) { "tls" } else { "tcp" };
    set(&mut c, "transport/link/protocols", &serde_json::json!([proto]).to_string())?;
    zenoh::open(c).wait().map_err(|e| anyhow::anyhow!("opening a zenoh session: {e}"))
}

/// The learner host this session is linked to: the common name and Zenoh id of its one
/// link when that link's certificate is a learner's of this host's CA (an actor host
/// listens nowhere and connects to one address, so it has at most one link). `None` with no
/// link, with several, or with one that is not a learner's. Without TLS there is nothing to
/// check: any one peer is taken as the learner host.
pub fn learner_link(z: &zenoh::Session, auth: &Auth) -> Option<(String, zenoh::session::ZenohId)> {
    let links: Vec<_> = z.info().links().wait().collect();
    let [l] = links.as_slice() else { return None };
    match auth {
        Auth::Insecure => Some(("(insecure)".to_string(), *l.zid())),
        Auth::Mtls(..) => {
            let cn = l.auth_identifier()?;
            matches!(parse_common_name(cn), Some((Role::Learner, _)))
                .then(|| (cn.to_string(), *l.zid()))
        }
    }
}

/// Why a message from outside was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Refusal {
    /// The sending host is not in hosts.toml.
    UnlistedHost,
    /// Larger than `--max-msg-bytes`.
    TooBig,
    /// Over the host's message or byte rate.
    RateLimited,
    /// Shorter than its header, or not header + whole floats, or (fixed messages) not exactly
    /// the message's size.
    Length,
    /// Header and payload disagree (rows x row length != floats, no rows, weights' length).
    Shape,
    /// An actor id outside the sending host's ids.
    ActorId,
    /// A scenario id that does not exist.
    Scenario,
    /// A control message of an unknown kind.
    ControlKind,
    /// An episode's or a status's statistics not finite (NaN or infinity).
    NonFinite,
    /// A reply to the config query from a peer that is not the learner host of this CA.
    NotLearner,
    /// A message of another run: its nonce is not this run's.
    OtherRun,
}

impl Refusal {
    /// Its name in bridge.json.
    pub fn as_str(self) -> &'static str {
        match self {
            Refusal::UnlistedHost => "unlisted_host",
            Refusal::TooBig => "too_big",
            Refusal::RateLimited => "rate_limited",
            Refusal::Length => "length",
            Refusal::Shape => "shape",
            Refusal::ActorId => "actor_id",
            Refusal::Scenario => "scenario",
            Refusal::ControlKind => "control_kind",
            Refusal::NonFinite => "non_finite",
            Refusal::NotLearner => "not_learner",
            Refusal::OtherRun => "other_run",
        }
    }
}

fn bytes_of<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: T is one of the plain `#[repr(C)]` message structs of `bodyguard_shared::ipc`
    // (integers and floats, no padding-dependent invariants); reading its bytes is sound.
    unsafe { std::slice::from_raw_parts(v as *const T as *const u8, size_of::<T>()) }
}

fn read_header<T: Copy>(b: &[u8]) -> Option<T> {
    if b.len() < size_of::<T>() {
        return None;
    }
    // SAFETY: length checked; every bit pattern is a valid value of these structs (integers
    // and floats only).
    Some(unsafe { std::ptr::read_unaligned(b.as_ptr() as *const T) })
}

/// A fixed-size message: exactly `size_of::<T>()` bytes.
pub fn decode_fixed<T: Copy>(b: &[u8]) -> Result<T, Refusal> {
    if b.len() != size_of::<T>() {
        return Err(Refusal::Length);
    }
    read_header(b).ok_or(Refusal::Length)
}

/// Header and the payload's bytes (a whole number of f32) of a slice message.
fn split_slice<H: Copy>(b: &[u8]) -> Result<(H, &[u8]), Refusal> {
    let h: H = read_header(b).ok_or(Refusal::Length)?;
    let rest = &b[size_of::<H>()..];
    if rest.is_empty() || !rest.len().is_multiple_of(4) {
        return Err(Refusal::Length);
    }
    Ok((h, rest))
}

/// A transition batch from an actor host whose actors are `ids`: the header, and its
/// payload's bytes, exactly `rows x row_len` floats. (Layout hash and finiteness are the
/// learner's checks.)
pub fn decode_transitions<'a>(
    b: &'a [u8],
    ids: &Range<u32>,
    scenarios: u32,
) -> Result<(TransitionHeader, &'a [u8]), Refusal> {
    let (h, rest) = split_slice::<TransitionHeader>(b)?;
    let floats = (rest.len() / 4) as u64;
    if h.rows == 0 || h.rows as u64 * h.row_len as u64 != floats {
        return Err(Refusal::Shape);
    }
    if !ids.contains(&h.actor_id) {
        return Err(Refusal::ActorId);
    }
    if h.scenario >= scenarios {
        return Err(Refusal::Scenario);
    }
    Ok((h, rest))
}

/// A weight broadcast: the header and its payload's bytes, exactly `len` floats.
pub fn decode_weights(b: &[u8]) -> Result<(WeightsHeader, &[u8]), Refusal> {
    let (h, rest) = split_slice::<WeightsHeader>(b)?;
    if h.len != (rest.len() / 4) as u64 {
        return Err(Refusal::Shape);
    }
    Ok((h, rest))
}

/// An episode of one of `ids`' actors, its statistics finite.
pub fn check_episode(m: &EpisodeMsg, ids: &Range<u32>, scenarios: u32) -> Result<(), Refusal> {
    if !ids.contains(&m.actor_id) {
        return Err(Refusal::ActorId);
    }
    if m.scenario >= scenarios {
        return Err(Refusal::Scenario);
    }
    let stats = [m.avg_rt, m.avg_tt, m.team_return, m.ring_frac, m.cover_frac, m.mean_guard_dist];
    if !stats.iter().all(|x| x.is_finite()) {
        return Err(Refusal::NonFinite);
    }
    Ok(())
}

/// An actor's status of one of `ids` (a remote host's key carries only actors' statuses, so
/// it cannot speak for the learner).
pub fn check_status(m: &ActorStatus, ids: &Range<u32>) -> Result<(), Refusal> {
    if !ids.contains(&m.id) {
        return Err(Refusal::ActorId);
    }
    if !m.uptime_s.is_finite() {
        return Err(Refusal::NonFinite);
    }
    Ok(())
}

/// A control message of a known kind.
pub fn check_control(m: &ControlMsg) -> Result<(), Refusal> {
    m.control().map(|_| ()).ok_or(Refusal::ControlKind)
}

/// Little-endian f32s of `src` into `dst` (the same number of floats).
fn copy_floats(dst: &mut [f32], src: &[u8]) {
    for (d, c) in dst.iter_mut().zip(src.chunks_exact(4)) {
        *d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    }
}

/// Header bytes + f32 payload bytes (no nonce).
#[cfg(test)]
fn encode<H: Copy>(h: &H, payload: &[f32]) -> Vec<u8> {
    encode_sealed(None, h, payload)
}

/// The nonce (when given), header bytes and f32 payload bytes, in one allocation.
fn encode_sealed<H: Copy>(nonce: Option<Nonce>, h: &H, payload: &[f32]) -> Vec<u8> {
    let mut v = Vec::with_capacity(Nonce::LEN + size_of::<H>() + 4 * payload.len());
    if let Some(n) = nonce {
        v.extend_from_slice(&n.0.to_le_bytes());
    }
    v.extend_from_slice(bytes_of(h));
    for x in payload {
        v.extend_from_slice(&x.to_le_bytes());
    }
    v
}

/// A token bucket: `rate` per second, bursts up to one second's worth.
#[derive(Debug, Clone, Copy)]
pub struct Bucket {
    rate: f64,
    tokens: f64,
    at: Instant,
}

impl Bucket {
    /// Full.
    pub fn new(rate: f64) -> Self {
        Bucket { rate, tokens: rate, at: Instant::now() }
    }

    /// Take `n` tokens if there are; refills first.
    pub fn take(&mut self, n: f64, now: Instant) -> bool {
        let dt = now.saturating_duration_since(self.at).as_secs_f64();
        self.at = now;
        self.tokens = (self.tokens + dt * self.rate).min(self.rate);
        if self.tokens >= n {
            self.tokens -= n;
            true
        } else {
            false
        }
    }
}

/// Counters of one direction of one service.
#[derive(Default, Clone, Copy)]
struct Flow {
    forwarded: u64,
    dropped: u64,
    bytes: u64,
    busy_s: f64,
}

impl Flow {
    fn json(&self) -> serde_json::Value {
        json!({
            "forwarded": self.forwarded,
            "dropped": self.dropped,
            "bytes": self.bytes,
            "mean_forward_us": if self.forwarded > 0 { 1e6 * self.busy_s / self.forwarded as f64 } else { 0.0 },
        })
    }
}

/// One actor host as the learner host's bridge sees it.
struct HostState {
    ids: Range<u32>,
    msgs: Bucket,
    bytes: Bucket,
    forwarded: u64,
    refused: u64,
    bytes_in: u64,
}

/// What the bridge refused, by reason and by peer, logged once per peer and reason.
#[derive(Default)]
pub struct Refusals {
    by_reason: BTreeMap<Refusal, u64>,
    by_peer: BTreeMap<String, u64>,
    logged: HashSet<(String, Refusal)>,
    /// Peers connected with a certificate that gives them no rights here (common name, or
    /// "(none)"), with their Zenoh id, first seen at (bridge uptime, s).
    refused_peers: BTreeMap<String, (String, f64)>,
    /// Authorised peers seen (common name -> Zenoh id).
    peers: BTreeMap<String, String>,
}

impl Refusals {
    /// Count one refused message of `peer`; log the first of each reason per peer.
    pub fn refuse(&mut self, peer: &str, why: Refusal) {
        // Peer names come from outside (a key's host segment without TLS): keep at most
        // MAX_PEERS of them apart, the rest together.
        let peer = if self.by_peer.len() < MAX_PEERS || self.by_peer.contains_key(peer) {
            peer
        } else {
            "(others)"
        };
        let n = self.by_reason.entry(why).or_default();
        *n = n.saturating_add(1);
        let n = self.by_peer.entry(peer.to_string()).or_default();
        *n = n.saturating_add(1);
        if self.logged.insert((peer.to_string(), why)) {
            tracing::warn!(
                "bridge: refused a message of {peer}: {} (further ones are only counted)",
                why.as_str()
            );
        }
    }

    /// Messages refused in all.
    pub fn total(&self) -> u64 {
        self.by_reason.values().sum()
    }

    /// Count of one reason.
    pub fn count(&self, why: Refusal) -> u64 {
        self.by_reason.get(&why).copied().unwrap_or(0)
    }

    fn json(&self) -> serde_json::Value {
        json!({
            "refused_total": self.total(),
            "refused": self.by_reason.iter().map(|(k, v)| (k.as_str().to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
            "refused_by_peer": self.by_peer,
            "refused_peers": self.refused_peers.iter().map(|(cn, (zid, t))| json!({"peer": cn, "zid": zid, "first_seen_s": t})).collect::<Vec<_>>(),
            "peers": self.peers.iter().map(|(cn, zid)| json!({"peer": cn, "zid": zid})).collect::<Vec<_>>(),
        })
    }
}

/// User and system CPU seconds of this process so far (all its threads).
pub fn cpu_seconds() -> f64 {
    // SAFETY: getrusage writes one rusage struct into the zeroed one given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: a valid pointer to a rusage; RUSAGE_SELF has no other precondition.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// The learner host's view of its links: which peers are listed actor hosts. Logs each
/// refused peer once.
fn audit_links(z: &zenoh::Session, hosts: &BTreeMap<String, HostState>, r: &mut Refusals, t: f64) {
    for l in z.info().links().wait() {
        let zid = l.zid().to_string();
        let cn = l.auth_identifier().unwrap_or("(no certificate)").to_string();
        let ok = matches!(parse_common_name(&cn), Some((Role::Actors, h)) if hosts.contains_key(h));
        if ok {
            r.peers.insert(cn, zid);
        } else if !r.refused_peers.contains_key(&cn) && r.refused_peers.len() < MAX_PEERS {
            tracing::warn!(
                "bridge: refused peer {cn} (zenoh id {zid}, from {}): its certificate gives it no \
                 rights in this run (not an actor host of hosts.toml); it can neither publish \
                 nor receive",
                l.dst()
            );
            r.refused_peers.insert(cn, (zid, t));
        }
    }
}

/// A Zenoh publisher of the bridge (keys are owned strings).
type ZPub = zenoh::pubsub::Publisher<'static>;
/// A Zenoh subscriber of the bridge, queueing samples for `try_recv`.
type ZSub = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;
/// A subscriber with a bounded queue that drops its oldest sample when full: one per listed
/// host and service on the learner host, so no host's messages wait behind another's and a
/// flood costs at most its own queue.
type ZRing = zenoh::pubsub::Subscriber<zenoh::handlers::RingChannelHandler<zenoh::sample::Sample>>;

/// One listed actor host's queues on the learner host.
struct HostQueues {
    transitions: ZRing,
    episodes: ZRing,
    status: ZRing,
}

/// The learner host's admission of actor-host messages: the host (from the key) listed in
/// hosts.toml, the message within the size limit and the host's rate limits.
struct Gate {
    refusals: Refusals,
    hosts: BTreeMap<String, HostState>,
    max_msg_bytes: usize,
}

impl Gate {
    /// Each host's rates are its actors' count times the per-actor limits (episodes and
    /// statuses, a few per second, count in the same budget).
    fn new(allowed: &[AllowedHost], limits: Limits, max_msg_bytes: usize) -> Self {
        let hosts = (allowed.iter())
            .map(|h| {
                let n = h.ids.len().max(1) as f64;
                let st = HostState {
                    ids: h.ids.clone(),
                    msgs: Bucket::new(n * limits.max_msgs_per_s_per_actor),
                    bytes: Bucket::new(n * limits.max_bytes_per_s_per_actor),
                    forwarded: 0,
                    refused: 0,
                    bytes_in: 0,
                };
                (h.name.clone(), st)
            })
            .collect();
        Self { refusals: Refusals::default(), hosts, max_msg_bytes }
    }

    /// A message of `len` bytes on `key` (of `service`): its host and that host's actor ids
    /// when admitted; a refusal counted otherwise.
    fn admit(
        &mut self,
        run: &str,
        key: &str,
        service: &str,
        len: usize,
    ) -> Option<(String, Range<u32>)> {
        let Some(host) = host_of_key(run, key, service) else {
            self.refusals.refuse(key, Refusal::UnlistedHost);
            return None;
        };
        let Some(st) = self.hosts.get_mut(host) else {
            self.refusals.refuse(host, Refusal::UnlistedHost);
            return None;
        };
        let now = Instant::now();
        let why = if len > self.max_msg_bytes {
            Some(Refusal::TooBig)
        } else if !st.msgs.take(1.0, now) || !st.bytes.take(len as f64, now) {
            Some(Refusal::RateLimited)
        } else {
            None
        };
        if let Some(why) = why {
            st.refused = st.refused.saturating_add(1);
            self.refusals.refuse(host, why);
            return None;
        }
        st.bytes_in = st.bytes_in.saturating_add(len as u64);
        Some((host.to_string(), st.ids.clone()))
    }

    /// An admitted message of `host` that its checks refused.
    fn refuse_admitted(&mut self, host: &str, why: Refusal) {
        if let Some(st) = self.hosts.get_mut(host) {
            st.refused = st.refused.saturating_add(1);
        }
        self.refusals.refuse(host, why);
    }

    fn forwarded(&mut self, host: &str) {
        if let Some(st) = self.hosts.get_mut(host) {
            st.forwarded = st.forwarded.saturating_add(1);
        }
    }
}

/// What the bridge counts: per flow, and the gate's refusals and hosts.
struct Counts {
    flows: BTreeMap<&'static str, Flow>,
    gate: Gate,
}

/// The `--stats` file: the counters, the security setup and the limits, rewritten every 2 s
/// and at exit.
struct StatsFile<'a> {
    a: &'a BridgeArgs,
    auth: &'a Auth,
    started: Instant,
}

impl StatsFile<'_> {
    fn write(&self, c: &Counts) -> Result<()> {
        let (a, auth) = (self.a, self.auth);
        let Some(p) = &a.stats else { return Ok(()) };
        let v = json!({
            "role": a.role,
            "run": a.run,
            "uptime_s": self.started.elapsed().as_secs_f64(),
            "cpu_s": cpu_seconds(),
            "flows": c.flows.iter().map(|(k, f)| (k.to_string(), f.json())).collect::<serde_json::Map<_, _>>(),
            "security": {
                "mode": if matches!(auth, Auth::Insecure) { "insecure" } else { "mtls" },
                "identity": auth.identity().map(|i| i.common_name.clone()),
                "ca_fingerprint": auth.identity().map(|i| i.ca_fingerprint.clone()),
                "cert_not_after_unix": auth.identity().map(|i| i.not_after),
                "limits": {
                    "max_msg_bytes": c.gate.max_msg_bytes,
                    "max_msgs_per_s_per_actor": a.limits.max_msgs_per_s_per_actor,
                    "max_bytes_per_s_per_actor": a.limits.max_bytes_per_s_per_actor,
                    "queue_len": queue_len(c.gate.max_msg_bytes),
                    "fair_share": FAIR_SHARE,
                },
                "refusals": c.gate.refusals.json(),
            },
            "hosts": c.gate.hosts.iter().map(|(k, h)| (k.clone(), json!({
                "ids": [h.ids.start, h.ids.end],
                "forwarded": h.forwarded,
                "refused": h.refused,
                "bytes": h.bytes_in,
            }))).collect::<serde_json::Map<_, _>>(),
        });
        let tmp = p.with_extension("tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&v)?)?;
        std::fs::rename(&tmp, p)?;
        Ok(())
    }
}

/// Both ends of the bridge: the Zenoh session and the host's iceoryx2 node, and the
/// host's counters.
struct Ends<'a> {
    a: &'a BridgeArgs,
    auth: &'a Auth,
    z: &'a zenoh::Session,
    node: &'a wire::IpcNode,
    /// The local services' run id (`--local-run-id`, else the run's).
    local: &'a str,
    sizing: wire::Sizing,
    stats: StatsFile<'a>,
    counts: Counts,
    /// Scenario ids a remote message may name.
    scenarios: u32,
    /// The run's nonce: at the front of every message out, checked on every message in.
    nonce: Nonce,
}

impl Ends<'_> {
    fn zput(&self, k: String, cc: CongestionControl) -> Result<ZPub> {
        (self.z.declare_publisher(k).congestion_control(cc).wait())
            .map_err(|err| anyhow::anyhow!("zenoh publisher: {err}"))
    }

    fn zring(&self, k: String, len: usize) -> Result<ZRing> {
        (self.z.declare_subscriber(k).with(zenoh::handlers::RingChannel::new(len)).wait())
            .map_err(|err| anyhow::anyhow!("zenoh subscriber: {err}"))
    }

    fn zsub(&self, k: String) -> Result<ZSub> {
        self.z
            .declare_subscriber(k)
            .wait()
            .map_err(|err| anyhow::anyhow!("zenoh subscriber: {err}"))
    }

    /// One of the host's iceoryx2 services (`wire::transitions`, ...).
    fn service<T>(
        &self,
        open: impl Fn(&wire::IpcNode, &str, wire::Sizing) -> Result<T, wire::IpcError>,
    ) -> Result<T> {
        Ok(open(self.node, self.local, self.sizing)?)
    }

    fn flow(&mut self, name: &'static str) -> &mut Flow {
        self.counts.flows.entry(name).or_default()
    }

    /// One actor host's transitions message into iceoryx2: admitted, decoded, its actor ids
    /// and scenario checked.
    fn transitions_in(&mut self, s: &zenoh::sample::Sample, p: &IoxPub<[f32], TransitionHeader>) {
        let t = Instant::now();
        let b = s.payload().to_bytes();
        let (run, scenarios) = (&self.a.run, self.scenarios);
        let c = &mut self.counts;
        let f = c.flows.entry("transitions_in").or_default();
        let Some((host, ids)) = c.gate.admit(run, s.key_expr().as_str(), "transitions", b.len())
        else {
            f.dropped += 1;
            return;
        };
        match self.nonce.open(&b).and_then(|m| decode_transitions(m, &ids, scenarios)) {
            Ok((h, payload)) => match p.loan_slice(payload.len() / 4) {
                Ok(mut smp) => {
                    *smp.user_header_mut() = h;
                    copy_floats(smp.payload_mut(), payload);
                    let _ = smp.send();
                    f.forwarded += 1;
                    f.bytes += b.len() as u64;
                    c.gate.forwarded(&host);
                }
                Err(_) => f.dropped += 1,
            },
            Err(why) => {
                f.dropped += 1;
                c.gate.refuse_admitted(&host, why);
            }
        }
        f.busy_s += t.elapsed().as_secs_f64();
    }

    /// One actor host's fixed-size message (`service`, counted in `flow`) into iceoryx2:
    /// admitted, decoded, then `check`ed against the host's actor ids.
    fn fixed_in<T: Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
        &mut self,
        s: &zenoh::sample::Sample,
        service: &str,
        flow: &'static str,
        p: &IoxPub<T>,
        check: impl Fn(&T, &Range<u32>) -> Result<(), Refusal>,
    ) {
        let b = s.payload().to_bytes();
        let run = &self.a.run;
        let c = &mut self.counts;
        let nonce = self.nonce;
        let f = c.flows.entry(flow).or_default();
        let Some((host, ids)) = c.gate.admit(run, s.key_expr().as_str(), service, b.len()) else {
            f.dropped += 1;
            return;
        };
        let m =
            (nonce.open(&b)).and_then(decode_fixed::<T>).and_then(|m| check(&m, &ids).map(|_| m));
        forward_fixed(m, p, f, b.len(), &host, &mut c.gate.refusals);
    }

    /// The learner host: actor hosts' transitions, episodes and status in (each message
    /// admitted by the gate and checked); the learner's weights, credit, control and status
    /// out, and the run's config.toml to whoever may query it.
    fn serve_learner_host(&mut self) -> Result<()> {
        let e = |e: &dyn std::fmt::Debug| anyhow::anyhow!("{e:?}");
        let run = self.a.run.clone();
        // Remote -> local: each listed host's own keys into its own bounded queues (nothing
        // else is subscribed to, so nothing else is queued), every message checked.
        let len = queue_len(self.counts.gate.max_msg_bytes);
        let names: Vec<String> = self.counts.gate.hosts.keys().cloned().collect();
        let queues = (names.iter())
            .map(|h| {
                Ok(HostQueues {
                    transitions: self.zring(host_key(&run, h, "transitions"), len)?,
                    episodes: self.zring(host_key(&run, h, "episodes"), MIN_QUEUE * 4)?,
                    status: self.zring(host_key(&run, h, "status"), MIN_QUEUE * 4)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let p_tx = (self.service(wire::transitions)?)
            .publisher_builder()
            .initial_max_slice_len(1)
            .allocation_strategy(iceoryx2::prelude::AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(wire::BACKPRESSURE)
            .create()
            .map_err(|x| e(&x))?;
        let p_ep = (self.service(wire::episodes)?)
            .publisher_builder()
            .backpressure_strategy(wire::BACKPRESSURE)
            .create()
            .map_err(|x| e(&x))?;
        let p_st = (self.service(wire::actor_status)?)
            .publisher_builder()
            .backpressure_strategy(wire::BACKPRESSURE)
            .create()
            .map_err(|x| e(&x))?;
        // Local -> remote.
        let s_w = self.service(wire::weights)?.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_cr = self.service(wire::credit)?.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_ctl =
            self.service(wire::control)?.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_lst =
            self.service(wire::learner_status)?.subscriber_builder().create().map_err(|x| e(&x))?;
        let z_w = self.zput(learner_key(&run, "weights"), CongestionControl::Drop)?;
        let z_cr = self.zput(learner_key(&run, "credit"), CongestionControl::Drop)?;
        let z_ctl = self.zput(learner_key(&run, "control"), CongestionControl::Block)?;
        let z_lst = self.zput(learner_key(&run, "status"), CongestionControl::Drop)?;
        let config = match &self.a.config {
            Some(p) => {
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
            }
            None => String::new(),
        };
        let cfg_key = learner_key(&run, "config");
        let nonce = self.nonce.0.to_le_bytes();
        let _q = (self.z)
            .declare_queryable(cfg_key.clone())
            .callback(move |q| {
                let _ = q.reply(cfg_key.clone(), config.clone()).attachment(&nonce[..]).wait();
            })
            .wait()
            .map_err(|err| anyhow::anyhow!("zenoh queryable: {err}"))?;
        let scenarios = self.scenarios;
        let mut stop: Option<(ControlMsg, Instant)> = None;
        let mut last_stats = Instant::now();
        let mut last_audit = Instant::now() - Duration::from_secs(10);
        while self.node.wait(Duration::from_micros(200)).is_ok() {
            // Fair service: each host in turn, at most FAIR_SHARE of its messages a turn,
            // until every queue is empty.
            loop {
                let mut took = 0;
                for q in &queues {
                    for _ in 0..FAIR_SHARE {
                        let Ok(Some(s)) = q.transitions.try_recv() else { break };
                        self.transitions_in(&s, &p_tx);
                        took += 1;
                    }
                    for _ in 0..FAIR_SHARE {
                        let Ok(Some(s)) = q.episodes.try_recv() else { break };
                        self.fixed_in(
                            &s,
                            "episodes",
                            "episodes_in",
                            &p_ep,
                            |m: &EpisodeMsg, ids| check_episode(m, ids, scenarios),
                        );
                        took += 1;
                    }
                    for _ in 0..FAIR_SHARE {
                        let Ok(Some(s)) = q.status.try_recv() else { break };
                        self.fixed_in(&s, "status", "status_in", &p_st, check_status);
                        took += 1;
                    }
                }
                if took == 0 {
                    break;
                }
            }
            // The learner's own status goes out too (its last one stops the actor hosts).
            while let Ok(Some(s)) = s_lst.receive() {
                let _ = z_lst.put(self.nonce.seal(bytes_of(s.payload()))).wait();
            }
            let mut newest = None;
            while let Ok(Some(s)) = s_w.receive() {
                newest = Some(s);
            }
            if let Some(s) = newest {
                let n = self.nonce;
                slice_out(n, s.user_header(), s.payload(), &z_w, self.flow("weights_out"));
            }
            fixed_out::<CreditMsg>(self.nonce, &s_cr, &z_cr, self.flow("credit_out"));
            let n = self.nonce;
            let f = self.flow("control_out");
            while let Ok(Some(m)) = s_ctl.receive() {
                let m = *m.payload();
                put_control(n, &m, &z_ctl, f);
                if m.control() == Some(Control::Stop) {
                    stop = Some((m, Instant::now()));
                }
            }
            // A STOP is the end of the run: repeated every 200 ms until this bridge exits, so
            // an actor host whose link was re-established just then still gets it (one sent
            // once was seen lost after a link cut). Actors exit on the first.
            if let Some((m, at)) = stop.as_mut() {
                if at.elapsed() >= Duration::from_millis(200) {
                    put_control(n, m, &z_ctl, f);
                    *at = Instant::now();
                }
            }
            if matches!(self.auth, Auth::Mtls(..)) && last_audit.elapsed() >= Duration::from_secs(1)
            {
                let t = self.stats.started.elapsed().as_secs_f64();
                let g = &mut self.counts.gate;
                audit_links(self.z, &g.hosts, &mut g.refusals, t);
                last_audit = Instant::now();
            }
            if last_stats.elapsed() >= Duration::from_secs(2) {
                self.stats.write(&self.counts)?;
                last_stats = Instant::now();
            }
        }
        Ok(())
    }

    /// The host name an actor host publishes under: `--name`, else its certificate's.
    fn actor_host_name(&self) -> Result<String> {
        let name = match (&self.a.name, self.auth.identity()) {
            (Some(n), Some(id)) if *n != id.host => {
                tracing::warn!(
                    "bridge: publishing as host `{n}` with a certificate for `{}`: the learner \
                     host will refuse everything",
                    id.host
                );
                n.clone()
            }
            (Some(n), _) => n.clone(),
            (None, Some(id)) => id.host.clone(),
            (None, None) => {
                bail!("--insecure actor hosts need --name NAME (their hosts.toml name)")
            }
        };
        crate::certs::check_host(&name)?;
        Ok(name)
    }

    /// An actor host: its actors' transitions, episodes and status out; the learner's
    /// weights, credit and control in. Zenoh's access control (`actor_acl`) admits them only
    /// from the learner's certificate and sends the actors' messages only to it.
    fn serve_actor_host(&mut self) -> Result<()> {
        let e = |e: &dyn std::fmt::Debug| anyhow::anyhow!("{e:?}");
        let name = self.actor_host_name()?;
        let run = self.a.run.clone();
        let peer = "the learner host";
        // Local -> remote.
        let s_tx =
            self.service(wire::transitions)?.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_ep =
            self.service(wire::episodes)?.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_st =
            self.service(wire::actor_status)?.subscriber_builder().create().map_err(|x| e(&x))?;
        let z_tx = self.zput(host_key(&run, &name, "transitions"), CongestionControl::Drop)?;
        let z_ep = self.zput(host_key(&run, &name, "episodes"), CongestionControl::Drop)?;
        let z_st = self.zput(host_key(&run, &name, "status"), CongestionControl::Drop)?;
        // Remote -> local.
        let z_w = self.zsub(learner_key(&run, "weights"))?;
        let z_cr = self.zsub(learner_key(&run, "credit"))?;
        let z_ctl = self.zsub(learner_key(&run, "control"))?;
        let z_lst = self.zsub(learner_key(&run, "status"))?;
        let p_w = (self.service(wire::weights)?)
            .publisher_builder()
            .initial_max_slice_len(1)
            .allocation_strategy(iceoryx2::prelude::AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|x| e(&x))?;
        let p_cr = self.service(wire::credit)?.publisher_builder().create().map_err(|x| e(&x))?;
        let p_ctl = self.service(wire::control)?.publisher_builder().create().map_err(|x| e(&x))?;
        let mut stopped = false;
        let mut last_stats = Instant::now();
        while self.node.wait(Duration::from_micros(200)).is_ok() {
            while let Ok(Some(s)) = s_tx.receive() {
                let n = self.nonce;
                slice_out(n, s.user_header(), s.payload(), &z_tx, self.flow("transitions_out"));
            }
            fixed_out::<EpisodeMsg>(self.nonce, &s_ep, &z_ep, self.flow("episodes_out"));
            fixed_out::<ActorStatus>(self.nonce, &s_st, &z_st, self.flow("status_out"));
            let (c, n) = (&mut self.counts, self.nonce);
            let mut newest = None;
            while let Ok(Some(s)) = z_w.try_recv() {
                newest = Some(s);
            }
            if let Some(s) = newest {
                let b = s.payload().to_bytes();
                let f = c.flows.entry("weights_in").or_default();
                match n.open(&b).and_then(decode_weights) {
                    Ok((h, payload)) => match p_w.loan_slice(payload.len() / 4) {
                        Ok(mut smp) => {
                            *smp.user_header_mut() = h;
                            copy_floats(smp.payload_mut(), payload);
                            let _ = smp.send();
                            f.forwarded += 1;
                            f.bytes += b.len() as u64;
                        }
                        Err(_) => f.dropped += 1,
                    },
                    Err(why) => {
                        f.dropped += 1;
                        c.gate.refusals.refuse(peer, why);
                    }
                }
            }
            while let Ok(Some(s)) = z_cr.try_recv() {
                let b = s.payload().to_bytes();
                let f = c.flows.entry("credit_in").or_default();
                let m = n.open(&b).and_then(decode_fixed::<CreditMsg>);
                forward_fixed(m, &p_cr, f, b.len(), peer, &mut c.gate.refusals);
            }
            while let Ok(Some(s)) = z_ctl.try_recv() {
                let b = s.payload().to_bytes();
                let f = c.flows.entry("control_in").or_default();
                let m = (n.open(&b))
                    .and_then(decode_fixed::<ControlMsg>)
                    .and_then(|m| check_control(&m).map(|_| m));
                forward_fixed(m, &p_ctl, f, b.len(), peer, &mut c.gate.refusals);
            }
            // The learner's last status (sent when the run stops) also stops this host's
            // actors: a second path beside the STOP control message.
            while let Ok(Some(s)) = z_lst.try_recv() {
                let b = s.payload().to_bytes();
                let m = n.open(&b).and_then(decode_fixed::<LearnerStatus>);
                if let Err(why) = m {
                    c.gate.refusals.refuse(peer, why);
                }
                let last = m.is_ok_and(|m| m.final_msg == 1);
                if last && !stopped {
                    let stop = ControlMsg::new(wire::ALL_ACTORS, Control::Stop);
                    let f = c.flows.entry("stop_from_learner_status").or_default();
                    forward_fixed(Ok(stop), &p_ctl, f, b.len(), peer, &mut c.gate.refusals);
                    stopped = true;
                }
            }
            if last_stats.elapsed() >= Duration::from_secs(2) {
                self.stats.write(&self.counts)?;
                last_stats = Instant::now();
            }
        }
        Ok(())
    }
}

/// Run the bridge until SIGINT/SIGTERM.
pub fn run(a: BridgeArgs) -> Result<()> {
    wire::quiet_logs();
    let learner_host = match a.role.as_str() {
        "learner-host" => true,
        "actor-host" => false,
        r => bail!("unknown --role `{r}`: expected learner-host or actor-host"),
    };
    let endpoint = match (&a.connect, &a.listen) {
        (Some(c), None) => c.clone(),
        (None, Some(l)) => l.clone(),
        _ => bail!("give one of --connect tls/HOST:PORT or --listen tls/ADDR:PORT"),
    };
    // Files the bridge writes (its counters) are the run's: owner-only.
    // SAFETY: umask(2) has no preconditions.
    unsafe { libc::umask(0o077) };
    let want = if learner_host { Role::Learner } else { Role::Actors };
    let auth = Auth::resolve(&a.tls, a.insecure, &endpoint, want)?;
    let nonce = Nonce::parse(&a.nonce).context("--nonce")?;
    let local = a.local_run_id.clone().unwrap_or_else(|| a.run.clone());
    let allowed: Vec<AllowedHost> =
        a.remote.iter().map(|s| parse_remote(s)).collect::<Result<_>>()?;
    if learner_host && allowed.is_empty() {
        tracing::warn!("bridge: no --remote actor hosts: no peer may publish anything here");
    }
    let acl = match (&auth, learner_host) {
        (Auth::Mtls(..), true) => Some(learner_acl(&a.run, &allowed)),
        (Auth::Mtls(..), false) => {
            let Some(l) = &a.learner else {
                bail!(
                    "an actor host over TLS needs --learner NAME, the host of the learner \
                     host's certificate (`bodyguard certs show` prints it): only that \
                     certificate may send to this host"
                )
            };
            crate::certs::check_host(l).context("--learner")?;
            Some(actor_acl(&a.run, &crate::certs::common_name(Role::Learner, l)))
        }
        (Auth::Insecure, _) => None,
    };
    // The learner host takes messages no larger than the run's largest batch (Zenoh drops
    // larger ones as it reassembles them); an actor host takes weights, up to 16 MiB.
    let max_msg_bytes = match (a.limits.max_msg_bytes, learner_host, &a.config) {
        (Some(n), _, _) => n,
        (None, true, Some(p)) => {
            let cfg = bodyguard_shared::TrainConfig::load(p)
                .with_context(|| format!("reading the run's config {}", p.display()))?;
            largest_message(&cfg)?
        }
        (None, _, _) => MAX_MSG_BYTES,
    };
    let z = session(a.connect.as_deref(), a.listen.as_deref(), &auth, acl.as_ref(), max_msg_bytes)?;
    let node = wire::run_node(&local, "bridge")?;
    let mut ends = Ends {
        a: &a,
        auth: &auth,
        z: &z,
        node: &node,
        local: &local,
        sizing: wire::Sizing { actors: a.actors },
        stats: StatsFile { a: &a, auth: &auth, started: Instant::now() },
        counts: Counts {
            flows: BTreeMap::new(),
            gate: Gate::new(&allowed, a.limits, max_msg_bytes),
        },
        scenarios: bodyguard_actor::scenario::REGISTRY.len() as u32,
        nonce,
    };
    if learner_host {
        ends.serve_learner_host()?;
    } else {
        ends.serve_actor_host()?;
    }
    ends.stats.write(&ends.counts)
}

/// A checked fixed-size message into iceoryx2, or its refusal counted.
fn forward_fixed<T: Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    m: Result<T, Refusal>,
    p: &IoxPub<T>,
    f: &mut Flow,
    len: usize,
    peer: &str,
    refusals: &mut Refusals,
) {
    match m {
        Ok(m) if p.send_copy(m).is_ok() => {
            f.forwarded += 1;
            f.bytes += len as u64;
        }
        Ok(_) => f.dropped += 1,
        Err(why) => {
            f.dropped += 1;
            refusals.refuse(peer, why);
        }
    }
}

/// One iceoryx2 slice sample (header + payload) out as one Zenoh message.
fn slice_out<H: Copy>(
    n: Nonce,
    h: &H,
    payload: &[f32],
    z: &zenoh::pubsub::Publisher<'static>,
    f: &mut Flow,
) {
    let t = Instant::now();
    let msg = encode_sealed(Some(n), h, payload);
    f.bytes += msg.len() as u64;
    match z.put(msg).wait() {
        Ok(()) => f.forwarded += 1,
        Err(_) => f.dropped += 1,
    }
    f.busy_s += t.elapsed().as_secs_f64();
}

fn fixed_out<T: Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    n: Nonce,
    s: &IoxSub<T>,
    z: &zenoh::pubsub::Publisher<'static>,
    f: &mut Flow,
) {
    while let Ok(Some(m)) = s.receive() {
        let b = n.seal(bytes_of(m.payload()));
        f.bytes += b.len() as u64;
        match z.put(b).wait() {
            Ok(()) => f.forwarded += 1,
            Err(_) => f.dropped += 1,
        }
    }
}

fn put_control(n: Nonce, m: &ControlMsg, z: &zenoh::pubsub::Publisher<'static>, f: &mut Flow) {
    f.bytes += (Nonce::LEN + size_of::<ControlMsg>()) as u64;
    match z.put(n.seal(bytes_of(m))).wait() {
        Ok(()) => f.forwarded += 1,
        Err(_) => f.dropped += 1,
    }
}

/// The run's config.toml as the learner host served it, and who served it.
#[derive(Debug, Clone)]
pub struct Fetched {
    /// The config's text.
    pub text: String,
    /// The learner host's name (the host of its certificate); `None` without TLS.
    pub learner: Option<String>,
    /// The run's nonce, from the reply's attachment.
    pub nonce: Nonce,
}

/// Fetch the run's config.toml from the learner host, retrying until `timeout`. With TLS,
/// only from the peer with a learner certificate of this host's CA: a reply is taken only
/// when its replier is that link's peer.
pub fn fetch_config(
    z: &zenoh::Session,
    run: &str,
    timeout: Duration,
    auth: &Auth,
) -> Result<Fetched> {
    let start = Instant::now();
    let k = learner_key(run, "config");
    let mut warned = false;
    while start.elapsed() < timeout {
        let Some((cn, zid)) = learner_link(z, auth) else {
            if !warned && z.info().links().wait().next().is_some() {
                tracing::warn!("connected, but the peer is not a learner host of this CA; waiting");
                warned = true;
            }
            std::thread::sleep(Duration::from_millis(500));
            continue;
        };
        if let Ok(replies) = z.get(&k).timeout(Duration::from_secs(2)).wait() {
            while let Ok(r) = replies.recv() {
                if r.replier_id().map(|id| id.zid()) != Some(zid) {
                    tracing::warn!("a config reply not from {cn} ignored");
                    continue;
                }
                if let Ok(s) = r.result() {
                    let b = s.payload().to_bytes();
                    if b.len() > MAX_CONFIG_BYTES {
                        bail!(
                            "the learner host sent a config of {} bytes (limit {MAX_CONFIG_BYTES})",
                            b.len()
                        );
                    }
                    let text = std::str::from_utf8(&b)
                        .context("the learner host sent a config that is not UTF-8")?;
                    let nonce = s.attachment().map(|a| a.to_bytes());
                    let nonce = match nonce.as_deref().map(<[u8; Nonce::LEN]>::try_from) {
                        Some(Ok(n)) => Nonce(u64::from_le_bytes(n)),
                        _ => bail!(
                            "the learner host's config came without a run nonce: it runs another \
                             version of bodyguard; run the same version on every host"
                        ),
                    };
                    if !text.is_empty() {
                        let learner = match auth {
                            Auth::Mtls(..) => parse_common_name(&cn).map(|(_, h)| h.to_string()),
                            Auth::Insecure => None,
                        };
                        return Ok(Fetched { text: text.to_string(), learner, nonce });
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    bail!(
        "no learner host answered for run `{run}` within {:.0} s (is it up, is this host in its \
         hosts.toml, and are both certificates from the same CA?)",
        timeout.as_secs_f64()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn header(rows: u32, row_len: u32, actor: u32, scenario: u32) -> TransitionHeader {
        TransitionHeader {
            layout_hash: 7,
            seq: 1,
            policy_version: 0,
            actor_id: actor,
            scenario,
            rows,
            row_len,
            obs_dim: 3,
            generation: 0,
        }
    }

    #[test]
    fn a_well_formed_batch_round_trips_and_each_lie_is_refused_by_name() {
        let payload: Vec<f32> = (0..12).map(|i| i as f32 * 0.5).collect();
        let ids = 2..4;
        let b = encode(&header(3, 4, 2, 1), &payload);
        let (h, rest) = decode_transitions(&b, &ids, 4).unwrap();
        assert_eq!((h.rows, h.row_len, h.actor_id), (3, 4, 2));
        let mut out = vec![0.0f32; rest.len() / 4];
        copy_floats(&mut out, rest);
        assert_eq!(out, payload);
        let bad = |h: TransitionHeader, p: &[f32]| {
            decode_transitions(&encode(&h, p), &ids, 4).map(|(h, _)| h)
        };
        assert_eq!(bad(header(4, 4, 2, 1), &payload).unwrap_err(), Refusal::Shape);
        assert_eq!(bad(header(0, 4, 2, 1), &[]).unwrap_err(), Refusal::Length);
        assert_eq!(bad(header(0, 4, 2, 1), &payload).unwrap_err(), Refusal::Shape);
        assert_eq!(bad(header(3, 4, 4, 1), &payload).unwrap_err(), Refusal::ActorId);
        assert_eq!(bad(header(3, 4, 2, 4), &payload).unwrap_err(), Refusal::Scenario);
        // A header claiming 2^32 - 1 rows of 2^32 - 1 floats is refused from the length that
        // arrived, before anything is allocated.
        assert_eq!(bad(header(u32::MAX, u32::MAX, 2, 1), &payload).unwrap_err(), Refusal::Shape);
        assert_eq!(decode_transitions(&b[..b.len() - 1], &ids, 4).unwrap_err(), Refusal::Length);
        assert_eq!(decode_transitions(&b[..10], &ids, 4).unwrap_err(), Refusal::Length);
    }

    #[test]
    fn fixed_messages_must_be_exactly_their_size() {
        let m = ControlMsg::new(1, Control::Stop);
        let b = bytes_of(&m).to_vec();
        assert_eq!(decode_fixed::<ControlMsg>(&b).unwrap().control(), Some(Control::Stop));
        let mut long = b.clone();
        long.push(0);
        assert_eq!(decode_fixed::<ControlMsg>(&long).unwrap_err(), Refusal::Length);
        assert_eq!(decode_fixed::<ControlMsg>(&b[..15]).unwrap_err(), Refusal::Length);
        let bad = ControlMsg { kind: 99, ..m };
        assert_eq!(check_control(&bad).unwrap_err(), Refusal::ControlKind);
        let st = ActorStatus { id: 1, ..Default::default() };
        assert!(check_status(&st, &(0..2)).is_ok());
        let st = ActorStatus { id: 5, ..Default::default() };
        assert_eq!(check_status(&st, &(0..2)).unwrap_err(), Refusal::ActorId);
        let ep = EpisodeMsg { actor_id: 1, scenario: 9, ..Default::default() };
        assert_eq!(check_episode(&ep, &(0..2), 4).unwrap_err(), Refusal::Scenario);
        let ep = EpisodeMsg { actor_id: 1, scenario: 1, ..Default::default() };
        assert!(check_episode(&ep, &(0..2), 4).is_ok());
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let ep = EpisodeMsg { avg_rt: bad, ..ep };
            assert_eq!(check_episode(&ep, &(0..2), 4).unwrap_err(), Refusal::NonFinite);
            let ep = EpisodeMsg { cover_frac: bad, ..ep };
            assert_eq!(check_episode(&ep, &(0..2), 4).unwrap_err(), Refusal::NonFinite);
        }
        let st = ActorStatus { id: 1, uptime_s: f64::NAN, ..Default::default() };
        assert_eq!(check_status(&st, &(0..2)).unwrap_err(), Refusal::NonFinite);
    }

    #[test]
    fn weights_must_carry_exactly_their_length() {
        let h = WeightsHeader { layout_hash: 1, version: 3, len: 5, epoch: 0 };
        let b = encode(&h, &[1.0; 5]);
        assert_eq!(decode_weights(&b).unwrap().1.len(), 20);
        assert_eq!(decode_weights(&encode(&h, &[1.0; 4])).unwrap_err(), Refusal::Shape);
        let huge = WeightsHeader { len: u64::MAX, ..h };
        assert_eq!(decode_weights(&encode(&huge, &[1.0; 5])).unwrap_err(), Refusal::Shape);
    }

    #[test]
    fn keys_name_their_host_and_nothing_else_passes() {
        assert_eq!(host_of_key("r1", "bodyguard/r1/host/b/transitions", "transitions"), Some("b"));
        assert_eq!(host_of_key("r1", "bodyguard/r1/host/b/episodes", "transitions"), None);
        assert_eq!(host_of_key("r1", "bodyguard/r2/host/b/transitions", "transitions"), None);
        assert_eq!(host_of_key("r1", "bodyguard/r1/host//transitions", "transitions"), None);
        assert_eq!(host_of_key("r1", "bodyguard/r1/learner/weights", "weights"), None);
        assert_eq!(host_of_key("r1", "bodyguard/r1/host/b/x/transitions", "transitions"), None);
    }

    #[test]
    fn remotes_parse_and_bad_ones_are_named() {
        assert_eq!(parse_remote("b:1:4").unwrap(), AllowedHost { name: "b".into(), ids: 1..5 });
        assert_eq!(parse_remote("10.0.0.2:0:2").unwrap().name, "10.0.0.2");
        for bad in ["b", "b:1", "b:x:2", ":1:2", "b:60:10", "b@c:1:1"] {
            assert!(parse_remote(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_acl_gives_each_listed_host_its_own_prefix_only() {
        let hosts = [parse_remote("b:0:2").unwrap(), parse_remote("c:2:2").unwrap()];
        let acl = learner_acl("r1", &hosts);
        assert_eq!(acl["default_permission"], "deny");
        let rules = acl["rules"].as_array().unwrap();
        let r = rules.iter().find(|r| r["id"] == "in1").unwrap();
        assert_eq!(r["key_exprs"][0], "bodyguard/r1/host/c/*");
        assert_eq!(r["flows"][0], "ingress");
        assert_eq!(acl["subjects"][1]["cert_common_names"][0], "actors@c");
        assert_eq!(acl["policies"][1]["rules"], json!(["out", "fetch", "in1"]));
        // Zenoh itself accepts it.
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &acl.to_string()).unwrap();
    }

    #[test]
    fn an_actor_host_takes_everything_from_the_learner_certificate_and_nothing_else() {
        let acl = actor_acl("r1", "learner@a");
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["subjects"].as_array().map(|v| v.len()), Some(1));
        assert_eq!(acl["subjects"][0]["cert_common_names"], json!(["learner@a"]));
        assert_eq!(acl["rules"][0]["key_exprs"], json!(["bodyguard/r1/**"]));
        assert_eq!(acl["rules"][0]["flows"], json!(["egress", "ingress"]));
        assert_eq!(acl["policies"][0]["subjects"], json!(["learner"]));
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &acl.to_string()).unwrap();
    }

    #[test]
    fn a_session_without_listen_listens_nowhere_and_speaks_one_protocol() {
        // An insecure session (no certificate files needed) that only connects: it opens, and
        // Zenoh reports no locator it listens on.
        let z = session(Some("tcp/127.0.0.1:9"), None, &Auth::Insecure, None, 1 << 20).unwrap();
        let locators = z.info().locators().wait();
        assert!(locators.is_empty(), "listening on {locators:?}");
        z.close().wait().unwrap();
    }

    #[test]
    fn a_message_of_another_run_or_without_a_nonce_is_refused() {
        let (ours, theirs) = (Nonce(0x0123_4567_89ab_cdef), Nonce(7));
        let sealed = ours.seal(b"batch");
        assert_eq!(sealed.len(), Nonce::LEN + 5);
        assert_eq!(ours.open(&sealed), Ok(&b"batch"[..]));
        assert_eq!(theirs.open(&sealed), Err(Refusal::OtherRun));
        assert_eq!(ours.open(&sealed[..7]), Err(Refusal::Length));
        assert_eq!(ours.open(&[]), Err(Refusal::Length));
        assert_eq!(Nonce::parse(&ours.hex()).unwrap(), ours);
        assert_eq!(ours.hex(), "0123456789abcdef");
        for bad in ["", "123", "0123456789abcdeg", "0123456789abcdef0"] {
            assert!(Nonce::parse(bad).is_err(), "{bad}");
        }
        let h = header(2, 3, 1, 0);
        let m = encode_sealed(Some(ours), &h, &[1.0; 6]);
        let (got, rest) = decode_transitions(ours.open(&m).unwrap(), &(0..2), 4).unwrap();
        assert_eq!((got.rows, rest.len()), (2, 24));
        // A run's nonce is made once and kept: the same on every later read.
        let d = tempfile::tempdir().unwrap();
        let d = d.path();
        let n = run_nonce(d).unwrap();
        assert_eq!(run_nonce(d).unwrap(), n);
        let other = tempfile::tempdir().unwrap();
        let other = other.path();
        assert_ne!(run_nonce(other).unwrap(), n, "another run, another nonce");
        std::fs::write(d.join("run_nonce"), "junk").unwrap();
        assert!(format!("{:#}", run_nonce(d).unwrap_err()).contains("is corrupt"));
    }

    #[test]
    fn the_learner_host_takes_messages_no_larger_than_the_runs_largest_batch() {
        let mut cfg = bodyguard_shared::TrainConfig::default();
        let one = largest_message(&cfg).unwrap();
        let rl = bodyguard_shared::TrainSpec::from_config(&cfg).rows();
        let want = Nonce::LEN + size_of::<TransitionHeader>() + 4 * cfg.envs_per_actor * rl.len();
        assert_eq!(one, want);
        cfg.envs_per_actor *= 4;
        assert!(largest_message(&cfg).unwrap() > 3 * one);
        // Queues hold QUEUE_BYTES of such messages, and never fewer than MIN_QUEUE.
        assert_eq!(queue_len(one), QUEUE_BYTES / one);
        assert_eq!(queue_len(MAX_MSG_BYTES * 4), MIN_QUEUE);
    }

    #[test]
    fn a_bucket_allows_its_rate_and_refuses_past_it() {
        let t0 = Instant::now();
        let mut b = Bucket::new(100.0);
        let ok = (0..150).filter(|_| b.take(1.0, t0)).count();
        assert_eq!(ok, 100);
        assert!(b.take(50.0, t0 + Duration::from_millis(500)));
        assert!(!b.take(1.0, t0 + Duration::from_millis(500)));
    }

    #[test]
    fn refusals_are_counted_per_reason_and_peer() {
        let mut r = Refusals::default();
        for _ in 0..3 {
            r.refuse("c", Refusal::UnlistedHost);
        }
        r.refuse("b", Refusal::Shape);
        assert_eq!(r.total(), 4);
        assert_eq!(r.count(Refusal::UnlistedHost), 3);
        let j = r.json();
        assert_eq!(j["refused_by_peer"]["c"], 3);
        assert_eq!(j["refused"]["shape"], 1);
        // Names from outside cannot grow the tables without bound.
        for i in 0..10 * MAX_PEERS {
            r.refuse(&format!("h{i}"), Refusal::UnlistedHost);
        }
        assert_eq!(r.by_peer.len(), MAX_PEERS + 1);
        assert!(r.logged.len() <= MAX_PEERS + 2);
        assert_eq!(r.count(Refusal::UnlistedHost), 3 + 10 * MAX_PEERS as u64);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        /// Random bytes: every decoder answers (no panic), and what it accepts is consistent
        /// with the bytes that arrived.
        #[test]
        fn random_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..512)) {
            if let Ok((h, rest)) = decode_transitions(&b, &(0..64), 4) {
                prop_assert_eq!(h.rows as u64 * h.row_len as u64, rest.len() as u64 / 4);
                prop_assert!(h.rows > 0 && h.actor_id < 64 && h.scenario < 4);
            }
            if let Ok((h, rest)) = decode_weights(&b) {
                prop_assert_eq!(h.len, rest.len() as u64 / 4);
            }
            let _ = decode_fixed::<ControlMsg>(&b).and_then(|m| check_control(&m));
            let _ = decode_fixed::<CreditMsg>(&b);
            let _ = decode_fixed::<ActorStatus>(&b).and_then(|m| check_status(&m, &(0..64)));
            let _ = decode_fixed::<EpisodeMsg>(&b).and_then(|m| check_episode(&m, &(0..64), 4));
        }

        /// A valid batch with bytes flipped, cut or appended: accepted only when it still
        /// describes exactly the bytes that arrived; otherwise refused with a reason.
        #[test]
        fn mutated_batches_are_refused_or_consistent(
            rows in 1u32..8,
            row_len in 1u32..16,
            flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
            cut in 0usize..64,
            extra in proptest::collection::vec(any::<u8>(), 0..16),
        ) {
            let payload = vec![0.25f32; (rows * row_len) as usize];
            let mut b = encode(&header(rows, row_len, 1, 2), &payload);
            for (i, x) in flips {
                let n = b.len();
                b[i % n] ^= x;
            }
            b.truncate(b.len().saturating_sub(cut));
            b.extend_from_slice(&extra);
            match decode_transitions(&b, &(0..4), 4) {
                Ok((h, rest)) => {
                    prop_assert_eq!(h.rows as u64 * h.row_len as u64, rest.len() as u64 / 4);
                    prop_assert_eq!(rest.len() % 4, 0);
                }
                Err(why) => prop_assert!(matches!(
                    why,
                    Refusal::Length | Refusal::Shape | Refusal::ActorId | Refusal::Scenario
                )),
            }
        }
    }
}
