//! `bodyguard bench all|sim|actor|ipc|learner|e2e`: how fast each stage is on this box, and
//! why. Every figure names its unit; the common one is the *env step*: one environment
//! advanced by one 0.1 s step (a VecEnv step of K environments counts as K env steps; a
//! transition is one env step's row for the whole team of 4).
//!
//! Parts, each a function returning its JSON and its table:
//! - [`sim`]: the simulator per scenario (stage split, bare rapier2d rate);
//! - [`actor`]: an actor's loop with policy inference and publishing, K = 1, 8, 32, 128;
//! - [`ipc`]: iceoryx2 transport across processes (throughput from 1, 2, 4 publishers,
//!   latency of a transition batch and of a weight broadcast);
//! - [`learner`]: the stacked update against a per-agent loop, batch 1024, 4 agents;
//! - [`e2e`]: learner + 1, 2, 4, 8 actors as `bodyguard train` runs them, and the serial mode.
//!
//! Not a part of `bench all`: `bench flood`, a hostile Zenoh peer for
//! `deploy/bench-tls.sh --flood`, is `bodyguard_net::flood`.

pub mod actor;
pub mod e2e;
pub mod ipc;
pub mod learner;
pub mod sim;

use anyhow::{Context, Result};
use serde_json::{json, Value};
use std::path::Path;

/// Sizes of a benchmark run.
#[derive(Debug, Clone, Copy)]
pub struct Opts {
    /// Tiny sizes (seconds, not minutes): for the test suite, numbers meaningless.
    pub quick: bool,
}

/// One part's results.
pub struct Part {
    /// Key in the combined JSON.
    pub key: &'static str,
    /// Its figures.
    pub json: Value,
    /// Its table, units in the header.
    pub table: String,
}

/// The parts, in the order `bench all` runs them.
pub const PARTS: [&str; 5] = ["sim", "actor", "ipc", "learner", "e2e"];

/// Run one part by name.
pub fn part(name: &str, o: Opts) -> Result<Part> {
    match name {
        "sim" => sim::run(o),
        "actor" => actor::run(o),
        "ipc" => ipc::run(o),
        "learner" => learner::run(o),
        "e2e" => e2e::run(o),
        other => anyhow::bail!("unknown benchmark `{other}`; valid: all, {}", PARTS.join(", ")),
    }
}

/// Percentile `q` (0..=1) of `xs` (sorted here).
pub fn percentile(xs: &mut [f64], q: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    let i = ((xs.len() - 1) as f64 * q).round() as usize;
    xs[i]
}

/// CLOCK_MONOTONIC in nanoseconds: one clock for every process on the machine, so a
/// timestamp written by one process can be compared by another.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Resident set size of process `pid`, MB (from /proc).
pub fn rss_mb(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb: f64 =
        s.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// The machine, for the record.
pub fn machine() -> Value {
    let cpu = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpu
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|m| m.trim().to_string())
        .unwrap_or_default();
    json!({
        "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
        "cpu": model,
    })
}

/// Write `bench.json`, `bench.txt` and `scaling.png` into `dir`.
pub fn save(dir: &Path, v: &Value, text: &str) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    std::fs::write(dir.join("bench.json"), serde_json::to_string_pretty(v)?)?;
    std::fs::write(dir.join("bench.txt"), text)?;
    if let Some(e) = v.get("e2e") {
        e2e::scaling_png(e, &dir.join("scaling.png"))?;
    }
    Ok(())
}
