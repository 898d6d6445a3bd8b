//! Helpers for the end-to-end tests: find the workspace's binaries, give each test its own
//! directory, run a command and insist it succeeds.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The directory cargo put this test binary's sibling executables in (`target/<profile>`).
fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    // target/<profile>/deps/<test>-<hash>
    exe.parent().and_then(|d| d.parent()).expect("target dir").to_path_buf()
}

/// A command for workspace binary `name`. The binaries must have been built in the same
/// profile (the README's test command runs `cargo build --bins` first).
pub fn bin(name: &str) -> Command {
    let path = bin_dir().join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.exists(),
        "{} not found: build the binaries first (`cargo build --workspace --bins`)",
        path.display()
    );
    Command::new(path)
}

/// A fresh, empty directory for one test.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bodyguard-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Run `cmd`, assert it exits 0, return its stdout.
pub fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().expect("spawn");
    assert!(
        out.status.success(),
        "{:?} failed ({}):\n{}",
        cmd,
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 stdout")
}

/// Poll `f` every 20 ms until it holds; fail the test naming `what` after `limit`. Limits
/// are generous (a loaded 2-core machine must meet them); the time taken is returned so a
/// test can report it.
pub fn wait_for(what: &str, limit: Duration, mut f: impl FnMut() -> bool) -> Duration {
    let t = Instant::now();
    while !f() {
        assert!(t.elapsed() < limit, "timed out after {limit:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
    t.elapsed()
}

/// A JSON file, or the test fails naming it.
pub fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The run's summary.json while it runs (the launcher rewrites it every 2 s, whole), or
/// `None` before the first one.
pub fn live_summary(run: &Path) -> Option<Value> {
    let text = std::fs::read_to_string(run.join("summary.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// Actor `id` in the run's live summary, once it has reported.
pub fn live_actor(run: &Path, id: u64) -> Option<Value> {
    live_summary(run)?["actors"].as_array()?.iter().find(|a| a["id"] == id).cloned()
}

/// Send signal `sig` to process `pid` (one this test started, directly or through the
/// launcher).
pub fn kill(pid: i64, sig: i32) {
    // SAFETY: kill(2) has no memory-safety preconditions.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}
