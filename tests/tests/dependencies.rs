//! The dependency graph's promises that `cargo deny` (deploy/deps.sh, deny.toml) cannot see:
//! the patched zenoh-link-tls of third_party/ is the one built (a zenoh bump past it would
//! otherwise drop the patch with only a warning), and the code behind the one advisory deny.toml
//! accepts is not compiled in.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

/// `cargo metadata` of the whole graph, resolved from the committed Cargo.lock.
fn metadata() -> Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--locked", "--offline", "--manifest-path"])
        .arg(root().join("Cargo.toml"))
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata --locked (does Cargo.lock still match the manifests and patches?): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("cargo metadata's JSON")
}

fn packages<'a>(meta: &'a Value, name: &str) -> Vec<&'a Value> {
    let all = meta["packages"].as_array().expect("packages");
    all.iter().filter(|p| p["name"] == name).collect()
}

#[test]
fn zenoh_link_tls_resolves_to_the_patched_copy_of_the_zenoh_release_in_use() {
    let meta = metadata();
    let tls = packages(&meta, "zenoh-link-tls");
    assert_eq!(tls.len(), 1, "one zenoh-link-tls in the graph: {tls:?}");
    let tls = tls[0];
    assert!(
        tls["source"].is_null(),
        "zenoh-link-tls comes from {} instead of third_party/",
        tls["source"]
    );
    let manifest = PathBuf::from(tls["manifest_path"].as_str().unwrap());
    let want = root().join("third_party/zenoh-link-tls/Cargo.toml");
    assert_eq!(manifest.canonicalize().unwrap(), want.canonicalize().unwrap());
    // The patch is a copy of the zenoh release the graph uses, not of another one.
    let zenoh = packages(&meta, "zenoh");
    assert_eq!(zenoh.len(), 1);
    assert_eq!(tls["version"], zenoh[0]["version"], "the patch is of another zenoh release");
    // Cargo records a patch that matched nothing here rather than failing.
    let lock = std::fs::read_to_string(root().join("Cargo.lock")).unwrap();
    assert!(!lock.contains("[[patch.unused]]"), "Cargo.lock lists an unused patch");
}

#[test]
fn zenoh_is_built_without_transport_compression() {
    // deny.toml accepts RUSTSEC-2026-0041 (lz4_flex's block decompression) because zenoh only
    // calls it with `transport_compression`: this must stay off.
    let meta = metadata();
    let id = packages(&meta, "zenoh-transport")[0]["id"].as_str().unwrap().to_string();
    let nodes = meta["resolve"]["nodes"].as_array().expect("resolve");
    let node = nodes.iter().find(|n| n["id"] == id.as_str()).expect("zenoh-transport resolved");
    let features: Vec<&str> =
        node["features"].as_array().unwrap().iter().filter_map(|f| f.as_str()).collect();
    assert!(features.contains(&"transport_tls"), "features seen: {features:?}");
    assert!(!features.contains(&"transport_compression"), "features: {features:?}");
}
