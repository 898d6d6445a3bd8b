//! The workspace's structure, checked on what cargo and the linker actually see: the crates
//! depend on each other one way only (`shared` <- `actor`, `shared` <- `learner`, everything
//! <- `launch`), and the `actor` executable links no libtorch.

use bodyguard_tests::bin_path;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

/// Workspace packages and the workspace packages each one depends on (any kind: normal,
/// build or dev), from `cargo metadata`.
fn workspace_graph() -> BTreeMap<String, BTreeSet<String>> {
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
                .filter(|d| names.contains(d))
                .collect();
            (p["name"].as_str().unwrap().to_string(), deps)
        })
        .collect()
}

#[test]
fn actor_and_learner_meet_only_through_shared_and_nothing_depends_on_launch() {
    let g = workspace_graph();
    let deps = |p: &str| g.get(p).unwrap_or_else(|| panic!("no package {p} in {g:?}")).clone();
    let shared = BTreeSet::from(["bodyguard-shared".to_string()]);
    assert!(
        deps("bodyguard-shared").is_empty(),
        "shared depends on {:?}",
        deps("bodyguard-shared")
    );
    assert_eq!(deps("bodyguard-actor"), shared, "actor");
    assert_eq!(deps("bodyguard-learner"), shared, "learner");
    // `bodyguard` is the launch crate, the composition root.
    assert!(deps("bodyguard").contains("bodyguard-actor"));
    assert!(deps("bodyguard").contains("bodyguard-learner"));
    for (p, d) in &g {
        assert!(!d.contains("bodyguard"), "{p} depends on the launch crate: {d:?}");
    }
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
