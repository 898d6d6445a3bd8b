//! `bodyguard bench flood`: a hostile peer for measuring what a flood costs the authorised
//! actors (`deploy/bench-tls.sh --flood listed|unlisted`). It connects to a learner host as
//! any host its certificate names and publishes bad transition batches (random bytes, of a
//! real batch's size unless told otherwise) under a host's key as fast as it can, or at
//! `--rate`. What the learner host does with them is its business: an unlisted host's are
//! denied by Zenoh's access control at ingress, a listed host's reach the bridge's rate limit
//! and checks and are refused with a counted reason. With `--service control|weights|credit`
//! it impersonates the learner instead: well-formed STOP and SWAP messages, weights or grants
//! under the learner's keys, which no actor host may take from anyone but the learner's certificate.
//! Prints one JSON line: what it sent, and the CPU it took.

use crate::bridge::{host_key, learner_key, session, Auth, Nonce};
use crate::certs::{Role, TlsFiles};
use anyhow::{bail, Result};
use rand::{Rng, SeedableRng};
use serde_json::json;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// `bench flood` command line.
#[derive(clap::Args, Debug, Clone)]
pub struct FloodArgs {
    /// Run id of the learner host (the Zenoh key prefix).
    #[arg(long = "run")]
    pub run: String,
    /// The learner host's endpoint, e.g. tls/10.0.0.1:7447.
    #[arg(long)]
    pub connect: String,
    /// Host name to publish under (`bodyguard/<run>/host/<NAME>/transitions`).
    #[arg(long)]
    pub host: String,
    /// What to send: bad `transitions` under the host's key, or well-formed learner messages
    /// (`control`: STOP and SWAP to every actor; `weights`; `credit`) under the learner's keys.
    #[arg(long, value_enum, default_value_t = Service::Transitions)]
    pub service: Service,
    #[command(flatten)]
    pub tls: TlsFiles,
    /// Plain TCP (the learner host must be insecure too).
    #[arg(long)]
    pub insecure: bool,
    /// Bytes per message (default: a batch of 8 transition rows of the MAUPG layout).
    #[arg(long, default_value_t = 11_808)]
    pub bytes: usize,
    /// Messages per second; 0: as fast as this process can.
    #[arg(long, default_value_t = 0.0)]
    pub rate: f64,
    /// Seconds to flood, from the moment the link is up.
    #[arg(long, default_value_t = 30.0)]
    pub secs: f64,
    /// Seconds to wait for the link.
    #[arg(long, default_value_t = 30.0)]
    pub wait_s: f64,
    /// The run nonce to put at the front of each message (16 hex digits: the run's
    /// `run_nonce`, to reach the checks past it); default: a random one, another run's.
    #[arg(long, value_name = "HEX")]
    pub nonce: Option<String>,
}

/// What a flood sends.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Service {
    /// Random bytes of `--bytes` as an actor host's transition batches.
    Transitions,
    /// STOP and SWAP to every actor in turn, as the learner's control messages.
    Control,
    /// A weight broadcast of `--bytes` (header and zeros).
    Weights,
    /// A grant with no limits.
    Credit,
}

/// The key and the messages (a few, sent in turn) of `a`'s flood.
fn messages(a: &FloodArgs, rng: &mut impl Rng) -> (String, Vec<Vec<u8>>) {
    use bodyguard_shared::ipc::{Control, ControlMsg, CreditMsg, WeightsHeader, ALL_ACTORS};
    fn bytes<T: Copy>(v: &T) -> Vec<u8> {
        // SAFETY: T is a plain `#[repr(C)]` message struct of `bodyguard_shared::ipc`.
        unsafe { std::slice::from_raw_parts(v as *const T as *const u8, size_of::<T>()) }.to_vec()
    }
    match a.service {
        Service::Transitions => (
            host_key(&a.run, &a.host, "transitions"),
            (0..16).map(|_| (0..a.bytes).map(|_| rng.random::<u8>()).collect()).collect(),
        ),
        Service::Control => (
            learner_key(&a.run, "control"),
            vec![
                bytes(&ControlMsg::new(ALL_ACTORS, Control::Stop)),
                bytes(&ControlMsg::new(ALL_ACTORS, Control::Swap(0))),
            ],
        ),
        Service::Weights => {
            let floats = (a.bytes.saturating_sub(size_of::<WeightsHeader>()) / 4).max(1);
            let h = WeightsHeader {
                layout_hash: 0,
                version: u64::MAX / 2,
                len: floats as u64,
                epoch: 0,
            };
            let mut m = bytes(&h);
            m.resize(m.len() + 4 * floats, 0);
            (learner_key(&a.run, "weights"), vec![m])
        }
        Service::Credit => {
            let mut g = CreditMsg { epoch: u64::MAX / 2, ..CreditMsg::default() };
            g.allow.fill(u64::MAX);
            (learner_key(&a.run, "credit"), vec![bytes(&g)])
        }
    }
}

/// Flood until `secs` have passed; print `{sent, secs, msgs_per_s, bytes_per_msg}`.
pub fn run(a: FloodArgs) -> Result<()> {
    if a.bytes == 0 || a.bytes > 16 << 20 {
        bail!("--bytes must be between 1 and 16 MiB, not {}", a.bytes);
    }
    let auth = Auth::resolve(&a.tls, a.insecure, &a.connect, Role::Actors)?;
    let z = session(Some(a.connect.as_str()), None, &auth, None, 16 << 20)?;
    let deadline = Instant::now() + Duration::from_secs_f64(a.wait_s);
    while z.info().peers_zid().wait().next().is_none() {
        if Instant::now() > deadline {
            bail!("no peer at {} within {} s", a.connect, a.wait_s);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(0x00f1_00d5);
    let nonce = match &a.nonce {
        Some(h) => Nonce::parse(h)?,
        None => Nonce::random(),
    };
    let (key, bufs) = messages(&a, &mut rng);
    let mut bufs: Vec<Vec<u8>> = bufs.iter().map(|b| nonce.seal(b)).collect();
    let publisher = z
        .declare_publisher(key)
        .congestion_control(CongestionControl::Drop)
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh publisher: {e}"))?;
    let start = Instant::now();
    let mut sent = 0u64;
    while start.elapsed().as_secs_f64() < a.secs {
        let n = bufs.len();
        let b = &mut bufs[sent as usize % n];
        if a.service == Service::Transitions {
            // Each random message sent with a fresh byte flipped: bad headers, bad lengths.
            let at = rng.random_range(Nonce::LEN..b.len());
            b[at] ^= 0xff;
        }
        publisher.put(b.clone()).wait().map_err(|e| anyhow::anyhow!("zenoh put: {e}"))?;
        sent += 1;
        if a.rate > 0.0 {
            let due = start + Duration::from_secs_f64(sent as f64 / a.rate);
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
    }
    let secs = start.elapsed().as_secs_f64();
    // What the flood cost this process (on one machine, CPU taken from the hosts it attacks).
    let cpu_s = crate::bridge::cpu_seconds();
    println!(
        "{}",
        json!({"sent": sent, "secs": secs, "msgs_per_s": sent as f64 / secs,
               "bytes_per_msg": a.bytes, "cpu_s": cpu_s, "cpu_share": cpu_s / secs})
    );
    Ok(())
}
