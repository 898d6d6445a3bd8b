//! `bodyguard bridge`: one host's iceoryx2 services <-> Zenoh, so actors on other hosts reach
//! the learner. Shared memory stays the transport inside each host; only what must cross
//! hosts goes over Zenoh, one Zenoh message per iceoryx2 sample (a transition batch stays
//! one batch), under key expressions `bodyguard/<run-id>/<service>`.
//!
//! | service       | learner host          | actor host            |
//! |---------------|-----------------------|-----------------------|
//! | `transitions` | Zenoh -> iceoryx2     | iceoryx2 -> Zenoh     |
//! | `episodes`    | Zenoh -> iceoryx2     | iceoryx2 -> Zenoh     |
//! | `status`      | Zenoh -> iceoryx2     | iceoryx2 -> Zenoh (actors' only) |
//! | `weights`     | iceoryx2 -> Zenoh     | Zenoh -> iceoryx2     |
//! | `credit`      | iceoryx2 -> Zenoh     | Zenoh -> iceoryx2     |
//! | `control`     | iceoryx2 -> Zenoh     | Zenoh -> iceoryx2     |
//!
//! The learner host also answers `bodyguard/<run-id>/config` with the run's config.toml, so
//! an actor host needs nothing but the run id and an address. Messages are the `#[repr(C)]`
//! headers' bytes followed by the payload, so the learner's layout-hash, geometry and
//! finiteness checks apply to remote batches exactly as to local ones. Zenoh's reliable
//! channel and congestion control are used as they are: data (transitions, episodes, status,
//! weights, credit) is dropped by Zenoh when the link is congested (a newer one follows),
//! control blocks until delivered. An actor host's local services live under their own
//! namespace (`--local-run-id`), so hosts that share /dev/shm (network namespaces on one
//! machine) still only meet through Zenoh.

use anyhow::{bail, Context, Result};
use bodyguard_shared::ipc::{
    self as wire, ControlMsg, CreditMsg, EpisodeMsg, StatusMsg, TransitionHeader, WeightsHeader,
};
use serde_json::json;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// `bridge` command line.
#[derive(clap::Args, Debug, Clone)]
pub struct BridgeArgs {
    /// Run id (the learner host's service namespace; also the Zenoh key prefix).
    #[arg(long = "run", alias = "run-id")]
    pub run: String,
    /// `learner-host` or `actor-host`.
    #[arg(long)]
    pub role: String,
    /// Zenoh endpoint to connect to, e.g. tcp/10.0.0.1:7447 (actor hosts).
    #[arg(long)]
    pub connect: Option<String>,
    /// Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (the learner host).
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
}

/// A Zenoh session for `connect` / `listen`, peer to peer, with multicast scouting off so
/// traffic goes only where it is pointed.
pub fn session(connect: Option<&str>, listen: Option<&str>) -> Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v).map_err(|e| anyhow::anyhow!("zenoh config {k} = {v}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    if let Some(ep) = connect {
        set(&mut c, "connect/endpoints", &format!("[\"{ep}\"]"))?;
        // Keep trying: the other host may come up later, or come back after a drop.
        set(&mut c, "connect/timeout_ms", "-1")?;
        set(&mut c, "connect/exit_on_failure", "false")?;
    }
    if let Some(ep) = listen {
        set(&mut c, "listen/endpoints", &format!("[\"{ep}\"]"))?;
    }
    zenoh::open(c).wait().map_err(|e| anyhow::anyhow!("opening a zenoh session: {e}"))
}

fn bytes_of<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: T is one of the plain `#[repr(C)]` message structs of `bodyguard_shared::ipc`
    // (integers and floats, no padding-dependent invariants); reading its bytes is sound.
    unsafe { std::slice::from_raw_parts(v as *const T as *const u8, std::mem::size_of::<T>()) }
}

fn from_bytes<T: Copy + Default>(b: &[u8]) -> Option<T> {
    if b.len() < std::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: length checked; every bit pattern is a valid value of these structs.
    Some(unsafe { std::ptr::read_unaligned(b.as_ptr() as *const T) })
}

/// Header bytes + f32 payload bytes.
fn encode<H: Copy>(h: &H, payload: &[f32]) -> Vec<u8> {
    let mut v = Vec::with_capacity(std::mem::size_of::<H>() + 4 * payload.len());
    v.extend_from_slice(bytes_of(h));
    for x in payload {
        v.extend_from_slice(&x.to_le_bytes());
    }
    v
}

fn decode<H: Copy + Default>(b: &[u8]) -> Option<(H, Vec<f32>)> {
    let h: H = from_bytes(b)?;
    let rest = &b[std::mem::size_of::<H>()..];
    if !rest.len().is_multiple_of(4) {
        return None;
    }
    Some((h, rest.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()))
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

/// Run the bridge until SIGINT/SIGTERM.
pub fn run(a: BridgeArgs) -> Result<()> {
    wire::quiet_logs();
    let learner_host = match a.role.as_str() {
        "learner-host" => true,
        "actor-host" => false,
        r => bail!("unknown --role `{r}`: expected learner-host or actor-host"),
    };
    if a.connect.is_none() && a.listen.is_none() {
        bail!("give --connect tcp/HOST:PORT or --listen tcp/ADDR:PORT");
    }
    let local = a.local_run_id.clone().unwrap_or_else(|| a.run.clone());
    let z = session(a.connect.as_deref(), a.listen.as_deref())?;
    let key = |what: &str| format!("bodyguard/{}/{what}", a.run);
    let node = wire::run_node(&local, "bridge").map_err(anyhow::Error::msg)?;
    let sizing = wire::Sizing { actors: a.actors };
    let tx = wire::transitions(&node, &local, sizing).map_err(anyhow::Error::msg)?;
    let wt = wire::weights(&node, &local, sizing).map_err(anyhow::Error::msg)?;
    let ep = wire::episodes(&node, &local, sizing).map_err(anyhow::Error::msg)?;
    let stp = wire::status(&node, &local, sizing).map_err(anyhow::Error::msg)?;
    let ctl = wire::control(&node, &local, sizing).map_err(anyhow::Error::msg)?;
    let cr = wire::credit(&node, &local, sizing).map_err(anyhow::Error::msg)?;
    let e = |e: &dyn std::fmt::Debug| anyhow::anyhow!("{e:?}");
    let zput = |k: String, cc: CongestionControl| -> Result<zenoh::pubsub::Publisher<'static>> {
        z.declare_publisher(k)
            .congestion_control(cc)
            .wait()
            .map_err(|err| anyhow::anyhow!("zenoh publisher: {err}"))
    };
    let zsub = |k: String| {
        z.declare_subscriber(k).wait().map_err(|err| anyhow::anyhow!("zenoh subscriber: {err}"))
    };
    let mut flows: std::collections::BTreeMap<&'static str, Flow> = Default::default();
    let started = Instant::now();
    let mut last_stats = Instant::now();
    let write_stats = |flows: &std::collections::BTreeMap<&'static str, Flow>| -> Result<()> {
        if let Some(p) = &a.stats {
            let v = json!({
                "role": a.role,
                "run": a.run,
                "uptime_s": started.elapsed().as_secs_f64(),
                "flows": flows.iter().map(|(k, f)| (k.to_string(), f.json())).collect::<serde_json::Map<_, _>>(),
            });
            let tmp = p.with_extension("tmp");
            std::fs::write(&tmp, serde_json::to_string_pretty(&v)?)?;
            std::fs::rename(&tmp, p)?;
        }
        Ok(())
    };

    if learner_host {
        // Remote -> local.
        let z_tx = zsub(key("transitions"))?;
        let z_ep = zsub(key("episodes"))?;
        let z_st = zsub(key("status"))?;
        let p_tx = tx
            .publisher_builder()
            .initial_max_slice_len(1)
            .allocation_strategy(iceoryx2::prelude::AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(wire::BACKPRESSURE)
            .create()
            .map_err(|x| e(&x))?;
        let p_ep = ep
            .publisher_builder()
            .backpressure_strategy(wire::BACKPRESSURE)
            .create()
            .map_err(|x| e(&x))?;
        let p_st = stp
            .publisher_builder()
            .backpressure_strategy(wire::BACKPRESSURE)
            .create()
            .map_err(|x| e(&x))?;
        // Local -> remote.
        let s_w = wt.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_cr = cr.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_ctl = ctl.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_st = stp.subscriber_builder().create().map_err(|x| e(&x))?;
        let z_w = zput(key("weights"), CongestionControl::Drop)?;
        let z_cr = zput(key("credit"), CongestionControl::Drop)?;
        let z_ctl = zput(key("control"), CongestionControl::Block)?;
        let z_lst = zput(key("learner-status"), CongestionControl::Drop)?;
        let config = match &a.config {
            Some(p) => {
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
            }
            None => String::new(),
        };
        let cfg_key = key("config");
        let _q = z
            .declare_queryable(cfg_key.clone())
            .callback(move |q| {
                let _ = q.reply(cfg_key.clone(), config.clone()).wait();
            })
            .wait()
            .map_err(|err| anyhow::anyhow!("zenoh queryable: {err}"))?;
        while node.wait(Duration::from_micros(200)).is_ok() {
            while let Ok(Some(s)) = z_tx.try_recv() {
                slice_in::<TransitionHeader>(&s, &p_tx, flows.entry("transitions_in").or_default());
            }
            fixed_in::<EpisodeMsg>(&z_ep, &p_ep, flows.entry("episodes_in").or_default());
            fixed_in::<StatusMsg>(&z_st, &p_st, flows.entry("status_in").or_default());
            // The learner's own status goes out too (actor hosts may show it); actors' statuses
            // came from there and are not sent back.
            while let Ok(Some(s)) = s_st.receive() {
                let m = *s.payload();
                if m.role == wire::ROLE_LEARNER {
                    let _ = z_lst.put(bytes_of(&m).to_vec()).wait();
                }
            }
            let mut newest = None;
            while let Ok(Some(s)) = s_w.receive() {
                newest = Some(s);
            }
            if let Some(s) = newest {
                slice_out(
                    s.user_header(),
                    s.payload(),
                    &z_w,
                    flows.entry("weights_out").or_default(),
                );
            }
            fixed_out::<CreditMsg>(&s_cr, &z_cr, flows.entry("credit_out").or_default());
            fixed_out::<ControlMsg>(&s_ctl, &z_ctl, flows.entry("control_out").or_default());
            if last_stats.elapsed() >= Duration::from_secs(2) {
                write_stats(&flows)?;
                last_stats = Instant::now();
            }
        }
    } else {
        // Local -> remote.
        let s_tx = tx.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_ep = ep.subscriber_builder().create().map_err(|x| e(&x))?;
        let s_st = stp.subscriber_builder().create().map_err(|x| e(&x))?;
        let z_tx = zput(key("transitions"), CongestionControl::Drop)?;
        let z_ep = zput(key("episodes"), CongestionControl::Drop)?;
        let z_st = zput(key("status"), CongestionControl::Drop)?;
        // Remote -> local.
        let z_w = zsub(key("weights"))?;
        let z_cr = zsub(key("credit"))?;
        let z_ctl = zsub(key("control"))?;
        let p_w = wt
            .publisher_builder()
            .initial_max_slice_len(1)
            .allocation_strategy(iceoryx2::prelude::AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|x| e(&x))?;
        let p_cr = cr.publisher_builder().create().map_err(|x| e(&x))?;
        let p_ctl = ctl.publisher_builder().create().map_err(|x| e(&x))?;
        while node.wait(Duration::from_micros(200)).is_ok() {
            while let Ok(Some(s)) = s_tx.receive() {
                slice_out(
                    s.user_header(),
                    s.payload(),
                    &z_tx,
                    flows.entry("transitions_out").or_default(),
                );
            }
            fixed_out::<EpisodeMsg>(&s_ep, &z_ep, flows.entry("episodes_out").or_default());
            fixed_out::<StatusMsg>(&s_st, &z_st, flows.entry("status_out").or_default());
            let mut newest = None;
            while let Ok(Some(s)) = z_w.try_recv() {
                newest = Some(s);
            }
            if let Some(s) = newest {
                slice_in::<WeightsHeader>(&s, &p_w, flows.entry("weights_in").or_default());
            }
            fixed_in::<CreditMsg>(&z_cr, &p_cr, flows.entry("credit_in").or_default());
            fixed_in::<ControlMsg>(&z_ctl, &p_ctl, flows.entry("control_in").or_default());
            if last_stats.elapsed() >= Duration::from_secs(2) {
                write_stats(&flows)?;
                last_stats = Instant::now();
            }
        }
    }
    write_stats(&flows)?;
    Ok(())
}

type ZSub = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;
type IoxPub<T> = iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, T, ()>;
type IoxSub<T> = iceoryx2::port::subscriber::Subscriber<iceoryx2::service::ipc::Service, T, ()>;

type IoxSlicePub<H> =
    iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, [f32], H>;

/// One Zenoh message (header bytes + f32 payload) into a loaned iceoryx2 slice sample.
fn slice_in<H: Copy + Default + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    s: &zenoh::sample::Sample,
    p: &IoxSlicePub<H>,
    f: &mut Flow,
) {
    let t = Instant::now();
    let b = s.payload().to_bytes();
    match decode::<H>(&b) {
        Some((h, payload)) if !payload.is_empty() => match p.loan_slice(payload.len()) {
            Ok(mut smp) => {
                *smp.user_header_mut() = h;
                smp.payload_mut().copy_from_slice(&payload);
                let _ = smp.send();
                f.forwarded += 1;
                f.bytes += b.len() as u64;
            }
            Err(_) => f.dropped += 1,
        },
        _ => f.dropped += 1,
    }
    f.busy_s += t.elapsed().as_secs_f64();
}

/// One iceoryx2 slice sample (header + payload) out as one Zenoh message.
fn slice_out<H: Copy>(h: &H, payload: &[f32], z: &zenoh::pubsub::Publisher<'static>, f: &mut Flow) {
    let t = Instant::now();
    let msg = encode(h, payload);
    f.bytes += msg.len() as u64;
    match z.put(msg).wait() {
        Ok(()) => f.forwarded += 1,
        Err(_) => f.dropped += 1,
    }
    f.busy_s += t.elapsed().as_secs_f64();
}

fn fixed_in<T: Copy + Default + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    z: &ZSub,
    p: &IoxPub<T>,
    f: &mut Flow,
) {
    while let Ok(Some(s)) = z.try_recv() {
        let b = s.payload().to_bytes();
        match from_bytes::<T>(&b) {
            Some(m) if p.send_copy(m).is_ok() => {
                f.forwarded += 1;
                f.bytes += b.len() as u64;
            }
            _ => f.dropped += 1,
        }
    }
}

fn fixed_out<T: Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    s: &IoxSub<T>,
    z: &zenoh::pubsub::Publisher<'static>,
    f: &mut Flow,
) {
    while let Ok(Some(m)) = s.receive() {
        let b = bytes_of(m.payload()).to_vec();
        f.bytes += b.len() as u64;
        match z.put(b).wait() {
            Ok(()) => f.forwarded += 1,
            Err(_) => f.dropped += 1,
        }
    }
}

/// Fetch the run's config.toml from the learner host, retrying until `timeout`.
pub fn fetch_config(z: &zenoh::Session, run: &str, timeout: Duration) -> Result<String> {
    let start = Instant::now();
    let k = format!("bodyguard/{run}/config");
    while start.elapsed() < timeout {
        if let Ok(replies) = z.get(&k).timeout(Duration::from_secs(2)).wait() {
            while let Ok(r) = replies.recv() {
                if let Ok(s) = r.result() {
                    let text = String::from_utf8_lossy(&s.payload().to_bytes()).into_owned();
                    if !text.is_empty() {
                        return Ok(text);
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    bail!("no learner host answered for run `{run}` within {:.0} s", timeout.as_secs_f64())
}
