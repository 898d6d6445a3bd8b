//! iceoryx2 across processes, on the run's own services (`transitions`, `weights`) with their
//! production sizes and back-pressure. Peers are this executable (`bodyguard bench ipc-peer`);
//! a timestamp (CLOCK_MONOTONIC, one clock for all processes) rides in the header's version
//! field, which the benchmark owns.
//!
//! - throughput: P = 1, 2, 4 publishers send batches of K = 8 transitions (MAUPG rows of 369
//!   floats, 11.8 kB per batch) as fast as they can for a few seconds; this process receives;
//! - batch latency: one publisher at 1000 batches/s, send to receive;
//! - weight broadcast latency: this process publishes the actor weights (4 x MAUPG actor,
//!   hidden 64) at 50 Hz to 2 subscriber processes, send to receive.

use super::{monotonic_ns, percentile, Opts, Part};
use anyhow::{Context, Result};
use bodyguard_run::table;
use bodyguard_shared::ipc::{self as wire, TransitionHeader, WeightsHeader};
use bodyguard_shared::{LearnConfig, NetLayout, TrainConfig, TrainSpec, ACT_DIM, N_GUARDS};
use serde_json::{json, Value};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Rows per batch (the default `envs_per_actor`).
pub const ROWS: usize = 8;

/// MAUPG's networks at the reference config (SPEC's: hidden 64, one network per guard), the
/// layout the IPC and learner benches measure.
pub(crate) fn layout() -> NetLayout {
    let cfg = TrainConfig { learn: LearnConfig::reference(), ..TrainConfig::default() };
    TrainSpec::from_config(&cfg).layout()
}

fn row() -> usize {
    wire::row_len(N_GUARDS, layout().obs_dim, ACT_DIM)
}

/// Arguments of the hidden `bench ipc-peer`.
#[derive(clap::Args, Debug)]
pub struct PeerArgs {
    /// Service namespace.
    #[arg(long)]
    pub run_id: String,
    /// `publisher` (transitions) or `weights-subscriber`.
    #[arg(long)]
    pub role: String,
    /// How long to run.
    #[arg(long)]
    pub seconds: f64,
    /// Batches per second (publisher; 0 = as fast as possible).
    #[arg(long, default_value_t = 0.0)]
    pub rate: f64,
    /// Publisher id.
    #[arg(long, default_value_t = 0)]
    pub id: u32,
    /// Publishers the service is sized for.
    #[arg(long, default_value_t = 4)]
    pub publishers: usize,
}

/// The peer process: publish transitions, or receive weights and print latencies (JSON).
pub fn peer(a: PeerArgs) -> Result<()> {
    wire::quiet_logs();
    let node = wire::run_node(&a.run_id, &format!("peer-{}-{}", a.role, a.id))?;
    let sizing = wire::Sizing { actors: a.publishers };
    // Each role's clock starts once its port is open: on a loaded machine opening the
    // service can take longer than a quick run's whole window.
    let window = Duration::from_secs_f64(a.seconds);
    match a.role.as_str() {
        "publisher" => {
            let svc = wire::transitions(&node, &a.run_id, sizing)?;
            let p = svc
                .publisher_builder()
                .initial_max_slice_len(ROWS * row())
                .backpressure_strategy(wire::BACKPRESSURE)
                .create()
                .context("creating a publisher")?;
            let mut sent = 0u64;
            let period =
                if a.rate > 0.0 { Duration::from_secs_f64(1.0 / a.rate) } else { Duration::ZERO };
            let mut next = Instant::now();
            let end = next + window;
            // At least two batches, so the receiver always has an interval to time.
            while sent < 2 || Instant::now() < end {
                let mut s = p.loan_slice(ROWS * row()).context("loaning a sample")?;
                s.payload_mut().fill(0.5);
                *s.user_header_mut() = TransitionHeader {
                    seq: sent,
                    policy_version: monotonic_ns(),
                    actor_id: a.id,
                    rows: ROWS as u32,
                    row_len: row() as u32,
                    ..TransitionHeader::default()
                };
                s.send().context("sending a sample")?;
                sent += 1;
                if a.rate > 0.0 {
                    next += period;
                    while Instant::now() < next {
                        std::hint::spin_loop();
                    }
                }
            }
            println!("{}", json!({ "sent": sent }));
        }
        "weights-subscriber" => {
            let svc = wire::weights(&node, &a.run_id, sizing)?;
            let s = svc.subscriber_builder().create().context("creating a subscriber")?;
            let end = Instant::now() + window;
            let started = monotonic_ns();
            let mut lat = Vec::new();
            while Instant::now() < end {
                while let Ok(Some(w)) = s.receive() {
                    let h = *w.user_header();
                    // The history sample sent before we subscribed is not a broadcast latency.
                    if h.version > started {
                        lat.push((monotonic_ns() - h.version) as f64 / 1e3);
                    }
                }
                std::hint::spin_loop();
            }
            println!("{}", json!({ "latencies_us": lat }));
        }
        other => anyhow::bail!("unknown peer role {other}"),
    }
    Ok(())
}

fn spawn_peer(run_id: &str, role: &str, seconds: f64, rate: f64, id: u32) -> Result<Child> {
    let exe = std::env::current_exe()?;
    Command::new(exe)
        .args(["bench", "ipc-peer", "--run-id", run_id, "--role", role])
        .args([
            "--seconds",
            &seconds.to_string(),
            "--rate",
            &rate.to_string(),
            "--id",
            &id.to_string(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("spawning an ipc peer")
}

fn peer_json(c: Child) -> Result<Value> {
    let out = c.wait_with_output()?;
    anyhow::ensure!(out.status.success(), "an ipc peer failed ({})", out.status);
    Ok(serde_json::from_slice(&out.stdout)?)
}

/// Receive transitions from `publishers` peers sending for `seconds`.
fn throughput(tag: &str, publishers: usize, seconds: f64, rate: f64) -> Result<(Value, Vec<f64>)> {
    let run_id = format!("bench-ipc-{}-{tag}", std::process::id());
    let node = wire::run_node(&run_id, "sub")?;
    let svc = wire::transitions(&node, &run_id, wire::Sizing { actors: 4 })?;
    let sub = svc.subscriber_builder().create().context("creating a subscriber")?;
    let peers: Vec<Child> = (0..publishers)
        .map(|i| spawn_peer(&run_id, "publisher", seconds, rate, i as u32))
        .collect::<Result<_>>()?;
    let (mut batches, mut floats) = (0u64, 0u64);
    let mut lat = Vec::new();
    let (mut first, mut last) = (None, Instant::now());
    let deadline = Instant::now() + Duration::from_secs_f64(seconds + 10.0);
    let mut peers_left = peers;
    let mut done = Vec::new();
    while !peers_left.is_empty() && Instant::now() < deadline {
        let mut got = false;
        while let Ok(Some(s)) = sub.receive() {
            let now = monotonic_ns();
            got = true;
            batches += 1;
            floats += s.payload().len() as u64;
            lat.push((now.saturating_sub(s.user_header().policy_version)) as f64 / 1e3);
            first.get_or_insert_with(Instant::now);
            last = Instant::now();
        }
        if !got {
            let mut i = 0;
            while i < peers_left.len() {
                if peers_left[i].try_wait()?.is_some() {
                    done.push(peers_left.swap_remove(i));
                } else {
                    i += 1;
                }
            }
            std::hint::spin_loop();
        }
    }
    let mut sent = 0u64;
    for c in done.into_iter().chain(peers_left) {
        sent += peer_json(c)?["sent"].as_u64().unwrap_or(0);
    }
    let wall = first.map(|f| (last - f).as_secs_f64()).unwrap_or(f64::NAN).max(1e-9);
    let rows = batches * ROWS as u64;
    Ok((
        json!({
            "publishers": publishers,
            "batches_sent": sent,
            "batches_received": batches,
            "transitions_per_s": rows as f64 / wall,
            "batches_per_s": batches as f64 / wall,
            "bytes_per_s": floats as f64 * 4.0 / wall,
            "received_fraction": if sent > 0 { batches as f64 / sent as f64 } else { 0.0 },
        }),
        lat,
    ))
}

fn weights_latency(seconds: f64) -> Result<Vec<f64>> {
    let run_id = format!("bench-ipc-{}-w", std::process::id());
    let node = wire::run_node(&run_id, "pub")?;
    let svc = wire::weights(&node, &run_id, wire::Sizing { actors: 4 })?;
    let len = layout().actor_len();
    let p = svc
        .publisher_builder()
        .initial_max_slice_len(len)
        .create()
        .context("creating a publisher")?;
    let peers: Vec<Child> = (0..2)
        .map(|i| spawn_peer(&run_id, "weights-subscriber", seconds + 1.0, 0.0, i))
        .collect::<Result<_>>()?;
    std::thread::sleep(Duration::from_millis(500));
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let flat = vec![0.25f32; len];
    while Instant::now() < end {
        let mut s = p.loan_slice(len).context("loaning a sample")?;
        s.payload_mut().copy_from_slice(&flat);
        *s.user_header_mut() =
            WeightsHeader { layout_hash: 0, version: monotonic_ns(), len: len as u64, epoch: 0 };
        s.send().context("sending a sample")?;
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut lat = Vec::new();
    for c in peers {
        let v = peer_json(c)?;
        lat.extend(v["latencies_us"].as_array().into_iter().flatten().filter_map(|x| x.as_f64()));
    }
    Ok(lat)
}

/// The ipc part.
pub fn run(o: Opts) -> Result<Part> {
    wire::quiet_logs();
    let secs = if o.quick { 0.3 } else { 2.0 };
    let mut rows = Vec::new();
    for p in [1usize, 2, 4] {
        rows.push(throughput(&format!("p{p}"), p, secs, 0.0)?.0);
    }
    let (_, mut lat) = throughput("lat", 1, secs, 1000.0)?;
    let mut wlat = weights_latency(secs)?;
    let batch_bytes = ROWS * row() * 4;
    let wbytes = layout().actor_len() * 4;
    let (l50, l99) = (percentile(&mut lat, 0.5), percentile(&mut lat, 0.99));
    let (w50, w99) = (percentile(&mut wlat, 0.5), percentile(&mut wlat, 0.99));
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r["publishers"].to_string(),
                format!("{:.0}", r["transitions_per_s"].as_f64().unwrap_or(0.0)),
                format!("{:.0}", r["bytes_per_s"].as_f64().unwrap_or(0.0) / 1e6),
                format!("{:.0}", r["batches_per_s"].as_f64().unwrap_or(0.0)),
                format!("{:.3}", r["received_fraction"].as_f64().unwrap_or(0.0)),
            ]
        })
        .collect();
    let table = format!(
        "ipc: processes over iceoryx2; transition = one env step's row ({} floats), batch = {ROWS} \
         rows ({batch_bytes} B)\n{}latency send->receive: transition batch p50 {l50:.1} us, p99 \
         {l99:.1} us (1000 batches/s); weight broadcast ({wbytes} B) p50 {w50:.1} us, p99 {w99:.1} us \
         (50 Hz, 2 subscriber processes)\n",
        row(),
        table::render(&["publishers", "transitions/s", "MB/s", "batches/s", "received/sent"], &body)
    );
    Ok(Part {
        key: "ipc",
        json: json!({
            "unit": "transitions/s (one transition = one env step's row for 4 agents), bytes/s of payload, latencies in microseconds",
            "row_floats": row(),
            "batch_rows": ROWS,
            "batch_bytes": batch_bytes,
            "throughput": rows,
            "batch_latency_us": { "p50": l50, "p99": l99, "rate_per_s": 1000, "samples": lat.len() },
            "weights_latency_us": { "p50": w50, "p99": w99, "bytes": wbytes, "rate_hz": 50, "subscribers": 2, "samples": wlat.len() },
        }),
        table,
    })
}
