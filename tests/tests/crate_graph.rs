//! The workspace's structure, checked on what cargo and the linker actually see: the crates
//! depend on each other one way only (`shared` <- `actor`, `learner` <- `run` <- `lab`,
//! `bench` <- the `bodyguard` binary; `net` beside `run`), the binary crate is thin, and the
//! `actor` executable links no libtorch.

use bodyguard_tests::bin_path;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

/// Workspace packages and the workspace packages each one depends on (any kind: normal,
/// build or dev), from `cargo metadata`.
fn workspace_graph() -> BTreeMap<String, BTreeSet<String>> {
    direct_dependencies(true)
}

/// Workspace packages and every package each one names in its manifest (any kind), or only
/// the workspace's own with `workspace_only`, from `cargo metadata`.
fn direct_dependencies(workspace_only: bool) -> BTreeMap<String, BTreeSet<String>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline", "--manifest-path"])
        .arg(root.join("Cargo.toml"))
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    let meta: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata's JSON");
    let packages = meta["packages"].as_array().expect("packages");
    let names: BTreeSet<String> =
        packages.iter().map(|p| p["name"].as_str().unwrap().to_string()).collect();
    packages
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d["name"].as_str().unwrap().to_string())
                .filter(|d| !workspace_only || names.contains(d))
                .collect();
            (p["name"].as_str().unwrap().to_string(), deps)
        })
        .collect()
}

#[test]
fn the_crates_depend_on_each_other_by_role_one_way_only() {
    let g = workspace_graph();
    let want: &[(&str, &[&str])] = &[
        ("bodyguard-shared", &[]),
        // The actor and the learner meet only through shared (and the bytes on the wire).
        ("bodyguard-actor", &["shared"]),
        ("bodyguard-learner", &["shared"]),
        // Other hosts: the bridge sizes its messages by the actor's n-step windows.
        ("bodyguard-net", &["shared", "actor"]),
        // One run: its processes, and a bridge for actors on other hosts.
        ("bodyguard-run", &["shared", "actor", "learner", "net"]),
        // Experiments are made of runs; benchmarks time their parts. Neither knows the other.
        ("bodyguard-lab", &["shared", "actor", "learner", "run"]),
        ("bodyguard-bench", &["shared", "actor", "learner", "run"]),
        // The binary: clap and dispatch into the floors below; nothing depends on it.
        ("bodyguard", &["shared", "actor", "run", "net", "lab", "bench"]),
        ("bodyguard-python", &["shared", "actor"]),
        ("bodyguard-tests", &["shared"]),
    ];
    let name = |d: &str| if d == "bodyguard" { d.to_string() } else { format!("bodyguard-{d}") };
    for (p, deps) in want {
        let got = g.get(*p).unwrap_or_else(|| panic!("no package {p} in {g:?}"));
        let want: BTreeSet<String> = deps.iter().map(|d| name(d)).collect();
        assert_eq!(got, &want, "{p}'s workspace dependencies");
    }
    let listed: BTreeSet<&str> = want.iter().map(|(p, _)| *p).collect();
    let all: BTreeSet<&str> = g.keys().map(String::as_str).collect();
    assert_eq!(all, listed, "a workspace package this test does not place");
}

#[test]
fn only_the_net_crate_speaks_zenoh_and_makes_certificates() {
    let all = direct_dependencies(false);
    for (p, deps) in &all {
        for other in ["zenoh", "rcgen", "x509-parser"] {
            assert!(
                p == "bodyguard-net" || !deps.contains(other),
                "{p} depends on {other}: what crosses hosts belongs in launch/net"
            );
        }
    }
    let net = &all["bodyguard-net"];
    assert!(net.contains("zenoh") && net.contains("rcgen"), "{net:?}");
}

/// Lines of Rust under `dir`.
fn rust_lines(dir: &Path) -> usize {
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() && p.file_name().is_some_and(|f| f != "target") {
            n += rust_lines(&p);
        } else if p.extension().is_some_and(|x| x == "rs") {
            n += std::fs::read_to_string(&p).unwrap().lines().count();
        }
    }
    n
}

#[test]
fn the_binary_crate_is_thin_under_a_tenth_of_the_workspace() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root");
    let members = ["shared", "actor", "learner", "launch", "tests", "python"]
        .map(|m| rust_lines(&root.join(m)));
    let total: usize = members.iter().sum();
    let bin = rust_lines(&root.join("launch/bodyguard"));
    assert!(total > 20_000, "the workspace's Rust: {total} lines");
    assert!(
        bin * 10 < total,
        "the bodyguard binary crate holds {bin} of {total} lines (at least 10%): move work into \
         the run, net, lab or bench crate"
    );
}

#[test]
fn the_actor_executable_links_no_libtorch() {
    let ldd = |exe: &Path| match Command::new("ldd").arg(exe).output() {
        Ok(out) => Some(String::from_utf8_lossy(&out.stdout).into_owned()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => panic!("ldd {}: {e}", exe.display()),
    };
    let Some(actor) = ldd(&bin_path("actor")) else {
        eprintln!("skipped: no `ldd` on this machine to list the actor's shared libraries");
        return;
    };
    let torch = |libs: &str| {
        libs.lines().filter(|l| l.contains("libtorch") || l.contains("libc10")).count()
    };
    // The check sees libtorch where it is linked: the learner's executable.
    let learner = ldd(&bin_path("learner")).expect("ldd ran once already");
    assert!(torch(&learner) > 0, "ldd shows no libtorch in the learner either:\n{learner}");
    assert_eq!(torch(&actor), 0, "the actor executable links libtorch:\n{actor}");
}
