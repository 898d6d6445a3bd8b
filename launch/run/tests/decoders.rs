//! Property tests of the parsers of bytes from outside the process, beside the bridge's own
//! (in `src/bridge.rs`): the learner's transition batch check, checkpoint loading, the train
//! config and the hosts file. Random and mutated inputs must never panic, must never make the
//! parser allocate from a length they claim, and are refused with a reason. Bounded: a few
//! hundred cases each, seconds in all.

use bodyguard_learner::checkpoint::{self, meta_for};
use bodyguard_learner::maddpg::Maddpg;
use bodyguard_learner::process::{check_batch, Reject};
use bodyguard_run::train::Hosts;
use bodyguard_shared::ipc::TransitionHeader;
use bodyguard_shared::{TrainConfig, TrainSpec};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn mutate(mut b: Vec<u8>, flips: &[(usize, u8)], cut: usize, extra: &[u8]) -> Vec<u8> {
    for &(i, x) in flips {
        if !b.is_empty() {
            let n = b.len();
            b[i % n] ^= x;
        }
    }
    b.truncate(b.len().saturating_sub(cut));
    b.extend_from_slice(extra);
    b
}

fn mutations() -> impl Strategy<Value = (Vec<(usize, u8)>, usize, Vec<u8>)> {
    (
        proptest::collection::vec((any::<usize>(), any::<u8>()), 0..6),
        0usize..32,
        proptest::collection::vec(any::<u8>(), 0..12),
    )
}

const HOSTS: &str = "run_id = \"exp1\"\nlisten = \"tls/10.0.0.1:7447\"\nlocal_actors = 1\n\
                     [tls]\nca = \"ca.pem\"\ncert = \"a.pem\"\nkey = \"a.key\"\n\
                     [[remote]]\nname = \"b\"\nactors = 4\n";

/// A small real checkpoint (MADDPG, hidden 8) to mutate.
fn checkpoint_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir =
            tempfile::Builder::new().prefix("bg-decoders-").tempdir().unwrap().keep().join("run");
        let mut cfg = TrainConfig::default();
        cfg.learn.hidden = 8;
        let s = TrainSpec::from_config(&cfg);
        let m = Maddpg::new(s.layout(), s.learn.clone(), 0);
        checkpoint::save(&dir, &m, &meta_for(&s, &m, 100, 1.0)).unwrap();
        dir
    })
}

fn copy_checkpoint(to: &Path) -> (PathBuf, PathBuf) {
    let from = checkpoint::checkpoint_dir(checkpoint_dir());
    let dst = checkpoint::checkpoint_dir(to);
    let _ = std::fs::remove_dir_all(to);
    std::fs::create_dir_all(&dst).unwrap();
    let meta = checkpoint::load_meta(checkpoint_dir()).unwrap();
    for f in ["latest.json".to_string(), meta.tensors.clone()] {
        std::fs::copy(from.join(&f), dst.join(&f)).unwrap();
    }
    (dst.join("latest.json"), dst.join(meta.tensors))
}

#[test]
fn the_unmutated_checkpoint_loads() {
    let (meta, _) = checkpoint::read_actor(checkpoint_dir()).unwrap();
    assert_eq!(meta.hidden, 8);
}

#[test]
fn a_checkpoint_naming_a_file_outside_its_folder_or_a_giant_network_is_refused() {
    let dir =
        tempfile::Builder::new().prefix("bg-decoders-names-").tempdir().unwrap().keep().join("run");
    let (json, _) = copy_checkpoint(&dir);
    let good: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    for (key, value) in [
        ("tensors", serde_json::json!("../../../etc/passwd")),
        ("tensors", serde_json::json!("/etc/passwd")),
        ("hidden", serde_json::json!(1u64 << 40)),
        ("agents", serde_json::json!(0)),
    ] {
        let mut v = good.clone();
        v[key] = value.clone();
        std::fs::write(&json, serde_json::to_vec(&v).unwrap()).unwrap();
        let e = checkpoint::read_actor(&dir).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("corrupt checkpoint"), "{key} = {value}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// The learner's batch check on any header and payload: no panic, and a batch it accepts
    /// is exactly `rows` finite rows of its layout.
    #[test]
    fn batch_check_accepts_only_consistent_batches(
        rows in any::<u32>(),
        row_len in prop_oneof![Just(10u32), any::<u32>()],
        obs_dim in prop_oneof![Just(3u32), any::<u32>()],
        hash in prop_oneof![Just(7u64), any::<u64>()],
        payload in proptest::collection::vec(
            prop_oneof![Just(0.5f32), Just(f32::NAN), Just(f32::INFINITY), any::<f32>()], 0..64),
    ) {
        let h = TransitionHeader { layout_hash: hash, rows, row_len, obs_dim, ..Default::default() };
        match check_batch(&h, &payload, 7, 10, 3) {
            Ok(()) => {
                prop_assert_eq!(payload.len(), rows as usize * 10);
                prop_assert!(payload.iter().all(|x| x.is_finite()) && rows > 0);
            }
            Err(r) => prop_assert!(matches!(r, Reject::Layout | Reject::Shape | Reject::NonFinite)),
        }
    }

    /// Random text and the default config mutated: parsing and validation answer, never
    /// panic.
    #[test]
    fn train_configs_never_panic(
        raw in proptest::collection::vec(any::<u8>(), 0..300),
        (flips, cut, extra) in mutations(),
    ) {
        let base = TrainConfig::default().to_toml().into_bytes();
        for b in [raw, mutate(base, &flips, cut, &extra)] {
            let text = String::from_utf8_lossy(&b);
            if let Ok(c) = toml::from_str::<TrainConfig>(&text) {
                let _ = c.validate();
            }
        }
    }

    /// Random text and a valid hosts file mutated: parsed or refused with a message.
    #[test]
    fn hosts_files_never_panic(
        raw in proptest::collection::vec(any::<u8>(), 0..300),
        (flips, cut, extra) in mutations(),
        insecure in any::<bool>(),
    ) {
        for b in [raw, mutate(HOSTS.as_bytes().to_vec(), &flips, cut, &extra)] {
            match Hosts::parse(&String::from_utf8_lossy(&b), insecure) {
                Ok(h) => {
                    prop_assert!(h.total_actors() > 0 && h.total_actors() <= 64);
                    let mut names = std::collections::HashSet::new();
                    prop_assert!(h.remote.iter().all(|r| r.actors > 0 && names.insert(r.name.clone())));
                }
                Err(e) => {
                    let message = format!("{e:#}");
                    prop_assert!(!message.is_empty());
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 150, ..ProptestConfig::default() })]

    /// A checkpoint with its metadata or tensor file mutated: it loads (then with the layout
    /// it claims) or is refused as missing, corrupt or of another layout; never a panic.
    #[test]
    fn mutated_checkpoints_load_or_are_refused(
        which in 0usize..2,
        (flips, cut, extra) in mutations(),
    ) {
        let dir = tempfile::Builder::new().prefix("bg-decoders-m-").tempdir().unwrap().keep().join("run");
        let (json, tensors) = copy_checkpoint(&dir);
        let target = if which == 0 { json } else { tensors };
        let b = mutate(std::fs::read(&target).unwrap(), &flips, cut, &extra);
        std::fs::write(&target, b).unwrap();
        match checkpoint::read_actor(&dir) {
            Ok((meta, flat)) => {
                let n: usize =
                    meta.layout().actor_tensors().iter().map(|(_, s)| s.iter().product::<usize>()).sum();
                prop_assert_eq!(flat.len(), n);
                prop_assert!(flat.iter().all(|x| x.is_finite()));
            }
            Err(e) => {
                let e = e.to_string();
                prop_assert!(
                    e.contains("corrupt") || e.contains("no checkpoint") || e.contains("layout"),
                    "{}", e
                );
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
