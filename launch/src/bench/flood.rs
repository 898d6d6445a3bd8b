//! `bodyguard bench flood`: a hostile peer for measuring what a flood costs the authorised
//! actors (`deploy/bench-tls.sh --flood listed|unlisted`). It connects to a learner host as
//! any host its certificate names and publishes bad transition batches (random bytes, of a
//! real batch's size unless told otherwise) under a host's key as fast as it can, or at
//! `--rate`. What the learner host does with them is its business: an unlisted host's are
//! denied by Zenoh's access control at ingress, a listed host's reach the bridge's rate limit
//! and checks and are refused with a counted reason. Prints one JSON line: what it sent.

use crate::bridge::{host_key, session, Auth};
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
    let publisher = z
        .declare_publisher(host_key(&a.run, &a.host, "transitions"))
        .congestion_control(CongestionControl::Drop)
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh publisher: {e}"))?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(0x00f1_00d5);
    // A few random messages, each sent with a fresh byte flipped: bad headers, bad lengths.
    let mut bufs: Vec<Vec<u8>> =
        (0..16).map(|_| (0..a.bytes).map(|_| rng.random::<u8>()).collect()).collect();
    let start = Instant::now();
    let mut sent = 0u64;
    while start.elapsed().as_secs_f64() < a.secs {
        let b = &mut bufs[(sent % 16) as usize];
        let at = rng.random_range(0..b.len());
        b[at] ^= 0xff;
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
    println!(
        "{}",
        json!({"sent": sent, "secs": secs, "msgs_per_s": sent as f64 / secs, "bytes_per_msg": a.bytes})
    );
    Ok(())
}
