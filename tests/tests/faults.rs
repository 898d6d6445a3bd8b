//! Faults on the real binaries: processes killed with SIGKILL, the launcher interrupted,
//! runs resumed, two runs side by side, bad data injected, stale state of a crashed run.
//! The tests here run one at a time (they kill processes and count what iceoryx2 lists).

use bodyguard_shared::ipc as wire;
use bodyguard_tests::{alive, bin, json, kill, live_actor, run_ok, temp_dir, wait_for};
use serde_json::Value;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Small networks, frequent checkpoints, an exact replay ratio of 1 (batch 64).
fn config(dir: &Path, extra: &str) -> PathBuf {
    let p = dir.join("train.toml");
    std::fs::write(
        &p,
        format!(
            "actors = 2\nenvs_per_actor = 4\npublish_every = 2\ncheckpoint_every_s = 0.5\n\
             eval_episodes = 2\n{extra}\n[learn]\nbatch_size = 64\nlearning_starts = 512\n\
             replay_ratio = 1.0\nhidden = 16\n[sim]\nmax_steps = 60\n"
        ),
    )
    .unwrap();
    p
}

fn spawn_train(cfg: &Path, run: &Path, args: &[&str]) -> Child {
    bin("bodyguard")
        .args(["train", "--quiet", "--config"])
        .arg(cfg)
        .arg("--run-dir")
        .arg(run)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap()
}

fn pids(run: &Path) -> Value {
    json(&run.join("processes.json"))
}

/// Updates in the run's newest checkpoint (0 before the first).
fn ckpt_updates(run: &Path) -> u64 {
    std::fs::read_to_string(run.join("checkpoints/latest.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .and_then(|v| v["updates"].as_u64())
        .unwrap_or(0)
}

fn finish(child: Child) -> String {
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "train failed ({}): {err}", out.status);
    err
}

#[test]
fn a_killed_actor_is_restarted_within_two_seconds_and_the_learner_carries_on() {
    let _g = serial();
    let dir = temp_dir("fault-actor");
    let run = dir.join("run");
    // The test stops the run itself once the new generation reported; the budget is a bound.
    let child = spawn_train(&config(&dir, ""), &run, &["--budget", "120s"]);
    wait_for("updates", Duration::from_secs(60), || ckpt_updates(&run) > 100);
    // The victim has reported to the launcher (every 0.5 s) a few times before it dies: the
    // launcher's live summary (rewritten every 2 s) shows it.
    let before = pids(&run);
    let victim = before["actors"][0].as_i64().unwrap();
    wait_for("actor 0's reports in the live summary", Duration::from_secs(30), || {
        live_actor(&run, 0)
            .is_some_and(|a| a["generation"] == 0 && a["reports"].as_u64() >= Some(3))
    });
    assert!(alive(victim), "actor 0 died before it was killed");
    kill(victim, libc::SIGKILL);
    let t = Instant::now();
    wait_for("the actor's replacement", Duration::from_secs(10), || {
        pids(&run)["actors"][0].as_i64() != Some(victim)
    });
    let restart = t.elapsed();
    eprintln!("measured: actor restart {:.0} ms after SIGKILL", restart.as_secs_f64() * 1e3);
    assert!(restart <= Duration::from_secs(2), "restart took {restart:?}");
    wait_for("the new generation's reports", Duration::from_secs(60), || {
        live_actor(&run, 0).is_some_and(|a| a["generation"] == 1)
    });
    kill(pids(&run)["launcher"].as_i64().unwrap(), libc::SIGINT);
    finish(child);
    let s = json(&run.join("summary.json"));
    assert_eq!(pids(&run)["learner"], before["learner"], "the learner never stopped");
    assert_eq!(s["learner_restarts"], 0);
    let a0 = s["actors"].as_array().unwrap().iter().find(|a| a["id"] == 0).unwrap();
    assert_eq!(a0["restarts"], 1, "{s}");
    assert_eq!(a0["generation"], 1);
    // Actor 0 of 2 steps scenarios 0 and 2 of the four, before and after its restart.
    assert_eq!(a0["scenarios"], serde_json::json!(["random-landmark", "street"]));
    assert!(a0["batches_sent"].as_u64().unwrap() > 0, "the new generation publishes: {a0}");
    assert!(a0["final"].as_bool().unwrap(), "the new generation stopped cleanly: {a0}");
    // The killed generation's last report is kept, under its own generation.
    let earlier = &a0["earlier_generations"];
    let g0 = &earlier["generations"][0];
    assert_eq!(g0["generation"], 0, "{a0}");
    assert!(g0["reports"].as_u64().unwrap() >= 3, "{a0}");
    assert_eq!(g0["final"], false, "a SIGKILLed actor sends no final report: {a0}");
    let killed_sent = g0["batches_sent"].as_u64().unwrap();
    assert!(killed_sent > 0, "{a0}");
    assert_eq!(earlier["batches_sent"].as_u64().unwrap(), killed_sent);
    // Every batch an actor reported as delivered reached the learner; the learner also got
    // what the killed generation sent after its last report (at most 0.5 s of it), which is
    // fewer batches than that generation reported over its 1.5 s and more.
    let delivered = s["batches_sent"].as_u64().unwrap() - s["batches_dropped"].as_u64().unwrap();
    let l = &s["learner"];
    let received =
        l["batches_received"].as_u64().unwrap() + l["batches_lost_in_transit"].as_u64().unwrap();
    assert!(received >= delivered, "received {received} < reported delivered {delivered}: {s}");
    let unreported = received - delivered;
    eprintln!(
        "measured: {killed_sent} batches reported by the killed generation, {unreported} after"
    );
    assert!(unreported < killed_sent, "a generation's counters are missing: {s}");
    assert_eq!(s["learner"]["batches_rejected"], 0, "no partial batch accepted or seen");
    assert!(s["dead_nodes_cleaned"].as_u64().unwrap() >= 1, "{s}");
    let run_id = s["run_id"].as_str().unwrap();
    assert_eq!(wire::leftovers(run_id), (vec![], vec![]), "the dead actor's node is cleaned");
}

#[test]
fn a_killed_learner_restarts_from_its_checkpoint_and_counters_continue() {
    let _g = serial();
    let dir = temp_dir("fault-learner");
    let run = dir.join("run");
    // An env-step budget is exact, so the final counters are known in advance: 30000 env
    // steps at replay ratio 1 with batch 64 are floor(30000 / 64) = 468 updates.
    let child = spawn_train(&config(&dir, ""), &run, &["--budget", "30k"]);
    wait_for("a checkpoint with updates", Duration::from_secs(30), || ckpt_updates(&run) > 20);
    let learner = pids(&run)["learner"].as_i64().unwrap();
    let actors = pids(&run)["actors"].clone();
    kill(learner, libc::SIGKILL);
    finish(child);
    let s = json(&run.join("summary.json"));
    assert_eq!(s["learner_restarts"], 1, "{s}");
    assert_eq!(s["learner"]["epoch"], 1);
    assert_eq!(pids(&run)["actors"], actors, "actors were not restarted");
    let log = std::fs::read_to_string(run.join("logs/learner.log")).unwrap();
    let line = log.lines().find(|l| l.contains("resumed from update")).expect(&log);
    let resumed_at: u64 = resumed_update(line);
    assert!(resumed_at > 20, "restarted from the checkpoint, not from scratch: {line}");
    assert_eq!(s["learner"]["env_steps_received"], 30_000, "{s}");
    assert_eq!(s["learner"]["updates"], 468, "{s}");
    for a in s["actors"].as_array().unwrap() {
        assert!(a["weights_version"].as_u64().unwrap() > 0, "{a}");
    }
}

/// The update a learner's "resumed from update N at ..." log line names.
fn resumed_update(line: &str) -> u64 {
    let (_, rest) = line.split_once("resumed from update ").expect(line);
    rest.split_whitespace().next().and_then(|n| n.parse().ok()).expect(line)
}

#[test]
fn mappo_survives_a_killed_learner_and_a_killed_actor() {
    let _g = serial();
    let dir = temp_dir("fault-mappo");
    let run = dir.join("run");
    let cfg = config(&dir, "algo = \"mappo\"\n[ppo]\nrollout = 128\nepochs = 2");
    // Long enough that the kill lands mid-run: on a 2-core AMD EPYC this MAPPO takes 30k env
    // steps in about a second, and a learner killed after its final checkpoint has nothing
    // left to resume (the run ended before the restart could log).
    let child = spawn_train(&cfg, &run, &["--budget", "200k"]);
    wait_for("a checkpoint with rounds", Duration::from_secs(30), || ckpt_updates(&run) > 10);
    kill(pids(&run)["learner"].as_i64().unwrap(), libc::SIGKILL);
    wait_for("the learner's restart", Duration::from_secs(30), || {
        std::fs::read_to_string(run.join("logs/learner.log"))
            .is_ok_and(|l| l.contains("resumed from update"))
    });
    let actor = pids(&run)["actors"][0].as_i64().unwrap();
    kill(actor, libc::SIGKILL);
    finish(child);
    let s = json(&run.join("summary.json"));
    assert_eq!(s["learner_restarts"], 1, "{s}");
    let actor_restarts: u64 =
        s["actors"].as_array().unwrap().iter().map(|a| a["restarts"].as_u64().unwrap()).sum();
    assert_eq!(actor_restarts, 1, "{s}");
    let log = std::fs::read_to_string(run.join("logs/learner.log")).unwrap();
    let line = log.lines().find(|l| l.contains("resumed from update")).expect(&log);
    let resumed_at: u64 = resumed_update(line);
    assert!(resumed_at > 10, "restarted from the checkpoint, not from scratch: {line}");
    // The budget is exact whatever was lost; the rounds went on after both restarts.
    assert_eq!(s["learner"]["env_steps_received"], 200_000, "{s}");
    assert!(s["learner"]["updates"].as_u64().unwrap() > resumed_at + 10, "{s}");
    assert_eq!(s["learner"]["batches_rejected"], 0, "{s}");
    let meta = json(&run.join("checkpoints/latest.json"));
    assert_eq!(meta["algo"], "mappo");
    assert_eq!(meta["epoch"], 1, "written by the restarted learner");
}

#[test]
fn interrupt_stops_everything_in_5s_and_resume_matches_an_unbroken_run() {
    let _g = serial();
    let dir = temp_dir("fault-resume");
    let cfg = config(&dir, "");
    let budget = ["--budget", "24k"];
    // 24000 / 64 = 375 updates, with or without a stop in between.
    let unbroken = dir.join("unbroken");
    finish(spawn_train(&cfg, &unbroken, &budget));
    let u = json(&unbroken.join("summary.json"))["learner"]["updates"].clone();
    assert_eq!(u, 375);

    for (sig, name) in [(libc::SIGINT, "stopped-int"), (libc::SIGTERM, "stopped-term")] {
        let run = dir.join(name);
        let child = spawn_train(&cfg, &run, &budget);
        wait_for("progress", Duration::from_secs(30), || ckpt_updates(&run) > 60);
        let p = pids(&run);
        let all: Vec<i64> = std::iter::once(p["learner"].as_i64().unwrap())
            .chain(p["actors"].as_array().unwrap().iter().map(|a| a.as_i64().unwrap()))
            .collect();
        kill(p["launcher"].as_i64().unwrap(), sig);
        let t = Instant::now();
        wait_for("every process to stop", Duration::from_secs(10), || {
            all.iter().all(|&pid| gone(pid))
        });
        let took = t.elapsed();
        eprintln!("measured: every process gone {:.2} s after {name}", took.as_secs_f64());
        assert!(took <= Duration::from_secs(5), "stop took {took:?}");
        let err = finish(child);
        assert!(err.contains("interrupted"), "{err}");
        let s = json(&run.join("summary.json"));
        assert!(s["learner"]["final"].as_bool().unwrap(), "final checkpoint written: {s}");
        let mid = ckpt_updates(&run);
        assert_eq!(
            s["learner"]["updates"].as_u64(),
            Some(mid),
            "the final checkpoint is the last state"
        );
        assert!(mid < 375, "stopped before the budget");
        let run_id = s["run_id"].as_str().unwrap();
        assert_eq!(wire::leftovers(run_id), (vec![], vec![]), "nothing of the run is left");

        let out =
            bin("bodyguard").args(["train", "--quiet", "--resume"]).arg(&run).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let s = json(&run.join("summary.json"));
        assert_eq!(s["resumed"], true);
        assert_eq!(s["learner"]["updates"], u, "resumed run: {s}");
        assert_eq!(s["learner"]["env_steps_received"], 24_000);
    }
}

/// Whether process `pid` has exited: no such process, or a zombie (exited, not yet reaped by
/// whoever it was reparented to).
fn gone(pid: i64) -> bool {
    let zombie = || {
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .map(|s| s.rsplit(')').next().is_some_and(|r| r.trim_start().starts_with('Z')))
            .unwrap_or(true)
    };
    !alive(pid) || zombie()
}

#[test]
fn two_runs_at_once_do_not_see_each_other() {
    let _g = serial();
    let dir = temp_dir("fault-two");
    let cfg = config(&dir, "behaviour = \"qlb\"");
    let (a, b) = (dir.join("a"), dir.join("b"));
    let ca = spawn_train(&cfg, &a, &["--scenarios", "street", "--budget", "8s"]);
    let cb = spawn_train(&cfg, &b, &["--scenarios", "pie-in-the-face", "--budget", "8s"]);
    finish(ca);
    finish(cb);
    let (sa, sb) = (json(&a.join("summary.json")), json(&b.join("summary.json")));
    assert_ne!(sa["run_id"], sb["run_id"]);
    let by = |s: &Value, sc: &str| s["learner"]["env_steps_by_scenario"][sc].as_u64().unwrap();
    assert!(by(&sa, "street") > 0 && by(&sb, "pie-in-the-face") > 0);
    assert_eq!(by(&sa, "pie-in-the-face"), 0, "run a received run b's transitions");
    assert_eq!(by(&sb, "street"), 0, "run b received run a's transitions");
    for (s, other) in [(&sa, &sb), (&sb, &sa)] {
        let own = s["learner"]["updates"].as_u64().unwrap();
        for act in s["actors"].as_array().unwrap() {
            assert!(act["weights_version"].as_u64().unwrap() <= own, "foreign weights: {act}");
        }
        assert_eq!(s["learner"]["batches_rejected"], 0, "{other}");
    }
}

#[test]
fn bad_batches_from_a_broken_actor_are_rejected_counted_and_named() {
    let _g = serial();
    let dir = temp_dir("fault-bad");
    let run = dir.join("run");
    // The test stops the run once every fault was seen; the budget is only a bound.
    let child = spawn_train(&config(&dir, ""), &run, &["--budget", "120s"]);
    wait_for("the run", Duration::from_secs(60), || ckpt_updates(&run) > 0);
    let run_id = std::fs::read_to_string(run.join("run_id")).unwrap();
    let mut broken = Vec::new();
    for (i, fault) in ["wrong-layout", "nan", "short"].iter().enumerate() {
        let log = std::fs::File::create(dir.join(format!("{fault}.log"))).unwrap();
        broken.push(
            bin("actor")
                .args(["--run-id", run_id.trim(), "--config"])
                .arg(run.join("config.toml"))
                .args(["--actor-id", &(10 + i).to_string(), "--scenarios", "street"])
                .args(["--fault", fault])
                .stderr(log)
                .spawn()
                .unwrap(),
        );
    }
    let log_path = run.join("logs/learner.log");
    let named = |why: &str| {
        std::fs::read_to_string(&log_path).is_ok_and(|l| l.contains(&format!(": {why} ")))
    };
    let took = wait_for("every fault named in the learner's log", Duration::from_secs(90), || {
        ["Layout", "NonFinite", "Shape"].iter().all(|w| named(w))
    });
    eprintln!(
        "measured: all three rejections logged {:.1} s after the broken actors started",
        took.as_secs_f64()
    );
    kill(child.id() as i64, libc::SIGINT);
    finish(child);
    for mut b in broken {
        let _ = b.kill();
        let _ = b.wait();
    }
    let s = json(&run.join("summary.json"));
    assert!(s["learner"]["batches_rejected"].as_u64().unwrap() >= 3, "{s}");
    let log = std::fs::read_to_string(run.join("logs/learner.log")).unwrap();
    for why in ["Layout", "NonFinite", "Shape"] {
        assert!(log.contains(&format!(": {why} ")), "no {why} rejection in the log:\n{log}");
    }
    // Only the two real actors' rows were trained on.
    let by = &s["learner"]["env_steps_by_scenario"];
    let total: u64 = by.as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(Some(total), s["learner"]["env_steps_received"].as_u64());
}

#[test]
fn a_diverging_learner_fails_loudly_and_keeps_its_checkpoint() {
    let _g = serial();
    let dir = temp_dir("fault-nan");
    let run = dir.join("run");
    let cfg = dir.join("diverge.toml");
    std::fs::write(
        &cfg,
        "envs_per_actor = 4\ncheckpoint_every_s = 0.2\neval_episodes = 2\n[learn]\n\
         lr = 1e30\nbatch_size = 64\nlearning_starts = 512\nreplay_ratio = 1.0\nhidden = 16\n",
    )
    .unwrap();
    let out = bin("bodyguard")
        .args(["train", "--quiet", "--scenarios", "street", "--budget", "40s", "--config"])
        .arg(&cfg)
        .arg("--run-dir")
        .arg(&run)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a diverged run must not end as a success");
    assert!(err.contains("non-finite"), "the error names the problem: {err}");
    // Whatever was checkpointed before is whole and finite: it still evaluates.
    if run.join("checkpoints/latest.json").exists() {
        run_ok(
            bin("bodyguard")
                .args(["eval", "--controller", "policy", "--episodes", "2", "--scenario"])
                .args(["street", "--checkpoint"])
                .arg(&run),
        );
    }
}

#[test]
fn resume_refuses_bad_checkpoints_and_changes_nothing() {
    let _g = serial();
    let dir = temp_dir("fault-resume-bad");
    let run = dir.join("run");
    finish(spawn_train(&config(&dir, "behaviour = \"qlb\""), &run, &["--budget", "6k"]));
    let meta_before = std::fs::read(run.join("checkpoints/latest.json")).unwrap();
    // Another network shape in config.toml than in the checkpoint.
    let cfg_path = run.join("config.toml");
    let original = std::fs::read_to_string(&cfg_path).unwrap();
    std::fs::write(&cfg_path, original.replace("hidden = 16", "hidden = 32")).unwrap();
    let fail = |needle: &str| {
        let out = bin("bodyguard").args(["train", "--resume"]).arg(&run).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(needle), "wanted {needle:?}: {err}");
    };
    fail("networks");
    std::fs::write(&cfg_path, &original).unwrap();
    // A torn tensor file.
    let meta = json(&run.join("checkpoints/latest.json"));
    let tensors = run.join("checkpoints").join(meta["tensors"].as_str().unwrap());
    let bytes = std::fs::read(&tensors).unwrap();
    std::fs::write(&tensors, &bytes[..bytes.len() / 2]).unwrap();
    fail("corrupt checkpoint");
    std::fs::write(&tensors, &bytes).unwrap();
    assert_eq!(std::fs::read(run.join("checkpoints/latest.json")).unwrap(), meta_before);
    // Not a run at all; flags that would change a run's identity.
    let nowhere = dir.join("nowhere");
    let out = bin("bodyguard").args(["train", "--resume"]).arg(&nowhere).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a run directory"));
    let out = bin("bodyguard")
        .args(["train", "--algo", "maddpg", "--resume"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let out = bin("bodyguard").args(["train", "--actors", "-1"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("-1"));
}

#[test]
fn a_crashed_run_does_not_stop_the_next() {
    let _g = serial();
    let dir = temp_dir("fault-stale");
    let cfg = config(&dir, "behaviour = \"qlb\"");
    let crashed = dir.join("crashed");
    let mut child = spawn_train(&cfg, &crashed, &["--budget", "60s"]);
    wait_for("the run", Duration::from_secs(30), || ckpt_updates(&crashed) > 0);
    let run_id = std::fs::read_to_string(crashed.join("run_id")).unwrap();
    // SIGKILL the whole process group: launcher, learner and actors die without cleaning up.
    kill(-(child.id() as i64), libc::SIGKILL);
    let _ = child.wait();
    let p = pids(&crashed);
    wait_for("the children to die", Duration::from_secs(5), || {
        gone(p["learner"].as_i64().unwrap())
    });
    let (nodes, _) = wire::leftovers(run_id.trim());
    assert!(!nodes.is_empty(), "a crash leaves iceoryx2 state behind");
    let next = dir.join("next");
    let err = finish(spawn_train(&cfg, &next, &["--budget", "3s"]));
    assert!(!err.contains("error"), "{err}");
    assert_eq!(wire::leftovers(run_id.trim()), (vec![], vec![]), "the next run cleaned it up");
}

#[test]
fn a_sigkilled_launcher_takes_its_children_down_cleanly() {
    let _g = serial();
    let dir = temp_dir("fault-orphans");
    let cfg = config(&dir, "");
    let run = dir.join("run");
    let mut child = spawn_train(&cfg, &run, &["--budget", "60s"]);
    wait_for("the first checkpoint", Duration::from_secs(30), || ckpt_updates(&run) > 0);
    let p = pids(&run);
    let learner = p["learner"].as_i64().unwrap();
    let actors: Vec<i64> =
        p["actors"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    assert_eq!(actors.len(), 2);
    // Only the launcher: its children are not in the signal's way.
    kill(child.id() as i64, libc::SIGKILL);
    let _ = child.wait();
    let t = wait_for("the learner and actors to exit", Duration::from_secs(15), || {
        gone(learner) && actors.iter().all(|&a| gone(a))
    });
    eprintln!(
        "measured: children gone {:.0} ms after the launcher's SIGKILL",
        t.as_secs_f64() * 1e3
    );
    // They were told (SIGTERM), not killed: the learner wrote its final checkpoint.
    let log = std::fs::read_to_string(run.join("logs/learner.log")).unwrap();
    assert!(log.contains("checkpoint written"), "the learner stopped cleanly: {log}");
}
