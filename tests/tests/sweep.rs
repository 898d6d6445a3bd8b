//! `bodyguard sweep` end to end: a grid of two points x one seed under an env-step budget,
//! real `bodyguard train` runs (learner and actors over iceoryx2), interrupted by SIGINT in the
//! middle of its second run and resumed by the same command, which trains nothing twice and
//! ends in the ranked table and sweep.json.

use bodyguard_tests::{bin, json, run_ok, temp_dir, wait_for};
use std::path::Path;
use std::time::Duration;

fn tiny_config(dir: &Path) -> std::path::PathBuf {
    let p = dir.join("base.toml");
    std::fs::write(
        &p,
        r#"algo = "maddpg"
scenarios = "street"
actors = 1
envs_per_actor = 2
publish_every = 2
checkpoint_every_s = 1.0
[teacher]
algo = "none"
[learn]
batch_size = 64
learning_starts = 256
replay_ratio = 1.0
hidden = 16
[sim]
max_steps = 60
"#,
    )
    .unwrap();
    p
}

#[test]
fn a_sweep_interrupted_by_sigint_resumes_without_retraining_and_ranks_its_points() {
    let dir = temp_dir("sweep");
    let base = tiny_config(&dir);
    let out = dir.join("sweep");
    let args = |c: &mut std::process::Command| {
        c.args(["sweep", "--set", "learn.bc_coef=0,5", "--seeds", "7", "--budget", "60k"])
            .args(["--episodes", "6", "--config"])
            .arg(&base)
            .arg("--out")
            .arg(&out);
    };
    let first = out.join("runs/learn.bc_coef=0__seed7");
    let second = out.join("runs/learn.bc_coef=5__seed7");
    let mut c = bin("bodyguard");
    args(&mut c);
    let mut child = c.stderr(std::process::Stdio::piped()).spawn().expect("spawn sweep");
    // Once the second run has started training (its first checkpoint is written), stop the
    // sweep as a terminal's Ctrl-C would.
    wait_for("the second run's first checkpoint", Duration::from_secs(240), || {
        second.join("checkpoints/latest.json").exists()
    });
    let first_summary = std::fs::read(first.join("summary.json")).expect("the first run is done");
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let status = child.wait().expect("wait");
    let stderr = std::io::read_to_string(child.stderr.take().unwrap()).unwrap();
    assert!(!status.success(), "an interrupted sweep exits non-zero: {stderr}");
    assert!(stderr.contains("rerun the same command to continue"), "{stderr}");
    let s = json(&second.join("summary.json"));
    assert_eq!(s["budget_spent"], false, "the second run was stopped short: {s}");
    let plan = json(&out.join("sweep.json"));
    let states: Vec<&str> =
        plan["runs"].as_array().unwrap().iter().map(|r| r["state"].as_str().unwrap()).collect();
    assert_eq!(states, ["done", "interrupted"], "{plan}");

    // The same command again: the first run is skipped (its summary untouched), the second
    // continues from its checkpoint, and the sweep ends in its table.
    let mut c = bin("bodyguard");
    args(&mut c);
    let table = run_ok(&mut c);
    assert_eq!(std::fs::read(first.join("summary.json")).unwrap(), first_summary, "retrained");
    let s = json(&second.join("summary.json"));
    assert_eq!((s["budget_spent"].as_bool(), s["resumed"].as_bool()), (Some(true), Some(true)));
    assert!(s["learner"]["env_steps_received"].as_u64().unwrap() >= 60_000, "{s}");
    for point in ["learn.bc_coef=0", "learn.bc_coef=5"] {
        assert!(table.contains(point), "{table}");
    }
    assert!(table.contains("RT / QLB") && table.contains("1/1"), "{table}");
    let doc = json(&out.join("sweep.json"));
    let ranking = doc["ranking"].as_array().unwrap();
    assert_eq!(ranking.len(), 2, "{doc}");
    let scores: Vec<f64> = ranking.iter().map(|r| r["rt_over_qlb"].as_f64().unwrap()).collect();
    assert!(scores[0] <= scores[1] && scores.iter().all(|s| s.is_finite() && *s > 0.0), "{doc}");
    for r in doc["runs"].as_array().unwrap() {
        assert_eq!(r["state"], "done", "{r}");
        let rows = r["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 1, "trained on street only: {r}");
        assert_eq!(
            (rows[0]["scenario"].as_str(), rows[0]["episodes"].as_u64()),
            (Some("street"), Some(6))
        );
    }
    // QLB on the same held-out episodes, in the points' simulator.
    let qlb = json(&out.join("eval/qlb__learn.bc_coef=0.json"));
    assert_eq!(qlb[0]["controller"], "qlb");
    // The points' configs are what `train --config` read: the base's keys and the point's.
    let cfg = std::fs::read_to_string(out.join("configs/learn.bc_coef=5.toml")).unwrap();
    assert!(cfg.contains("bc_coef = 5") && cfg.contains("hidden = 16"), "{cfg}");

    // A third time: nothing to train; another budget is refused, naming the difference.
    let mut c = bin("bodyguard");
    args(&mut c);
    let again = c.output().unwrap();
    assert!(again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("2 of 2 runs already trained"));
    let o = bin("bodyguard")
        .args(["sweep", "--set", "learn.bc_coef=0,5", "--seeds", "7", "--budget", "20k"])
        .arg("--config")
        .arg(&base)
        .args(["--episodes", "6", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--budget 60k (now 20k)"), "{err}");
    // A key the configuration does not have fails before anything runs.
    let o = bin("bodyguard")
        .args(["sweep", "--set", "learn.bogus=1", "--budget", "1k", "--out"])
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("bogus"), "{err}");
    assert!(
        !dir.join("bad/runs").exists()
            || std::fs::read_dir(dir.join("bad/runs")).unwrap().next().is_none()
    );
}
