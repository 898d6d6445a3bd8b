//! Helpers for the end-to-end tests: find the workspace's binaries, give each test its own
//! directory, run a command and insist it succeeds.

use std::path::PathBuf;
use std::process::Command;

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
