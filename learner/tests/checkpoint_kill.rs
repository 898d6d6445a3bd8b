//! A process saving checkpoints in a loop is SIGKILLed at random moments, many times; after
//! every kill the latest checkpoint must load, and its tensors must be the ones its metadata
//! describes (each save k fills every tensor with k and records `updates = k`), so a torn
//! pair of files (new tensors with old metadata, or a half-written file) fails the test.

use bodyguard_learner::checkpoint::{self, meta_for};
use bodyguard_learner::maddpg::Maddpg;
use bodyguard_shared::{TrainConfig, TrainSpec};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn spec() -> TrainSpec {
    TrainSpec::from_config(&TrainConfig::default())
}

fn fill(m: &mut Maddpg, v: f64) {
    tch::no_grad(|| {
        for t in m
            .actor
            .params
            .iter_mut()
            .chain(m.critic.params.iter_mut())
            .chain(m.target_actor.params.iter_mut())
            .chain(m.target_critic.params.iter_mut())
        {
            let _ = t.fill_(v);
        }
    });
}

/// The child: save checkpoints k, k+1, ... until killed. Run only by the test below.
#[test]
#[ignore = "helper process of kill_during_save_leaves_a_whole_checkpoint"]
fn save_loop_child() {
    let dir = PathBuf::from(std::env::var_os("BG_SAVE_LOOP_DIR").expect("run by the parent test"));
    let s = spec();
    let mut m = Maddpg::new(s.layout(), s.learn.clone(), 0);
    let mut k = checkpoint::load_meta(&dir).map(|meta| meta.updates + 1).unwrap_or(1);
    loop {
        fill(&mut m, k as f64);
        m.updates = k;
        checkpoint::save(&dir, &m, &meta_for(&s, &m, k, 0.0)).unwrap();
        k += 1;
    }
}

fn check_whole(dir: &Path) -> u64 {
    let meta = checkpoint::load_meta(dir).expect("latest.json parses after a kill");
    let s = spec();
    let mut m = Maddpg::new(s.layout(), s.learn.clone(), 1);
    checkpoint::load_into(dir, &mut m, false).expect("tensors load after a kill");
    for t in m.actor.params.iter().chain(m.critic.params.iter()) {
        let lo = t.min().double_value(&[]);
        let hi = t.max().double_value(&[]);
        assert!(
            lo == meta.updates as f64 && hi == meta.updates as f64,
            "tensors of save {lo}..{hi} under metadata of save {}",
            meta.updates
        );
    }
    meta.updates
}

#[test]
fn kill_during_save_leaves_a_whole_checkpoint() {
    let dir = tempfile::Builder::new().prefix("bg-ckpt-kill-").tempdir().unwrap().keep();
    let exe = std::env::current_exe().unwrap();
    let mut last = 0;
    for round in 0..12u64 {
        let mut child = Command::new(&exe)
            .args(["--ignored", "--exact", "save_loop_child", "--nocapture"])
            .env("BG_SAVE_LOOP_DIR", &dir)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        // Wait for this child's first save, then kill it at a moment that varies per round.
        let t = Instant::now();
        while checkpoint::load_meta(&dir).map(|m| m.updates).unwrap_or(0) <= last {
            assert!(t.elapsed() < Duration::from_secs(60), "the child never saved");
            std::thread::sleep(Duration::from_millis(2));
        }
        std::thread::sleep(Duration::from_micros(3_000 + 2_357 * round));
        child.kill().unwrap();
        child.wait().unwrap();
        let k = check_whole(&dir);
        assert!(k > last, "round {round}: checkpoint went back from {last} to {k}");
        last = k;
    }
    // Old tensor files are pruned: a save keeps its own and the previous save's; a save cut
    // short may have added one more, removed by the next save.
    let tensors = std::fs::read_dir(dir.join("checkpoints"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with(".safetensors"))
        .count();
    assert!(tensors <= 3, "{tensors} tensor files kept");
    std::fs::remove_dir_all(&dir).unwrap();
}
