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

/// The path of workspace binary `name`. The binaries must have been built in the same
/// profile (the README's test command runs `cargo build --bins` first).
pub fn bin_path(name: &str) -> PathBuf {
    let path = bin_dir().join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.exists(),
        "{} not found: build the binaries first (`cargo build --workspace --bins`)",
        path.display()
    );
    path
}

/// A command for workspace binary `name` (see [`bin_path`]).
pub fn bin(name: &str) -> Command {
    Command::new(bin_path(name))
}

/// A test's own directory: fresh and empty at the start, removed when the test passes, kept
/// (and named on stderr) when it fails, so its logs and run files can be read.
pub struct TempDir(Option<tempfile::TempDir>);

impl TempDir {
    fn path(&self) -> &Path {
        self.0.as_ref().expect("temp dir").path()
    }
}

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.path()
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        self.path()
    }
}

impl AsRef<std::ffi::OsStr> for TempDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.path().as_os_str()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            if let Some(d) = self.0.take() {
                eprintln!("kept {} for inspection (the test failed)", d.keep().display());
            }
        }
    }
}

/// A fresh, empty directory for one test (see [`TempDir`]): an unpredictable name under the
/// system's temp dir (`tempfile`), owner-only.
pub fn temp_dir(tag: &str) -> TempDir {
    let d = tempfile::Builder::new().prefix(&format!("bodyguard-test-{tag}-")).tempdir();
    TempDir(Some(d.expect("temp dir")))
}

/// Whether process `pid` exists (a zombie counts until its parent reaps it).
pub fn alive(pid: i64) -> bool {
    // SAFETY: kill(2) with signal 0 only checks that the pid exists.
    unsafe { libc::kill(pid as i32, 0) == 0 }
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

/// The Python of the project's virtual environment (`target/py`, made by `deploy/setup.sh`
/// with the packages the tests need: TensorBoard).
pub fn venv_python() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root");
    let py = root.join("target/py/bin/python");
    assert!(
        py.exists(),
        "{} not found: run ./deploy/setup.sh (it makes the virtual environment the tests use)",
        py.display()
    );
    py
}

/// Every scalar series in the TensorBoard event files under `dir`, read by TensorBoard's own
/// `EventAccumulator`: `{tag: [[step, value], ...]}`.
pub fn tensorboard_scalars(dir: &Path) -> Value {
    let script = r#"
import json, sys
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
ea = EventAccumulator(sys.argv[1], size_guidance={"scalars": 0})
ea.Reload()
print(json.dumps({t: [[e.step, e.value] for e in ea.Scalars(t)] for t in ea.Tags()["scalars"]}))
"#;
    let out = run_ok(Command::new(venv_python()).arg("-c").arg(script).arg(dir));
    serde_json::from_str(&out).expect("the reader's JSON")
}

/// The named column of a CSV file with a header line, parsed as numbers.
pub fn csv_column(path: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(path).expect("csv file");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let i = header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    lines.map(|l| l.split(',').nth(i).expect("cell").parse().expect("number")).collect()
}
