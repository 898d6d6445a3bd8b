//! Two "hosts" as two network namespaces joined by a veth pair: the learner (and its Zenoh
//! bridge) in one, two actors (and theirs) in the other, traffic only over the pair's own
//! addresses. Transitions must arrive, weights must come back, and after the link is cut for
//! a few seconds the run must recover. Needs root and iproute2; skips (saying why) without.

use bodyguard_tests::{bin, temp_dir, wait_for};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

struct Netns {
    a: String,
    b: String,
}

impl Drop for Netns {
    fn drop(&mut self) {
        for n in [&self.a, &self.b] {
            let _ = Command::new("ip").args(["netns", "del", n]).status();
        }
    }
}

fn ip(args: &[&str]) {
    let st = Command::new("ip").args(args).status().expect("ip");
    assert!(st.success(), "ip {args:?} failed");
}

fn env_steps(run: &Path) -> u64 {
    std::fs::read_to_string(run.join("metrics.csv"))
        .ok()
        .and_then(|t| t.lines().last().map(String::from))
        .and_then(|l| l.split(',').nth(1).and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

fn flow(stats: &Path, name: &str) -> u64 {
    std::fs::read_to_string(stats)
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .and_then(|v| v["flows"][name]["forwarded"].as_u64())
        .unwrap_or(0)
}

#[test]
fn actors_in_another_network_namespace_train_through_zenoh_and_survive_a_cut() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("SKIPPED: creating network namespaces needs root");
        return;
    }
    if Command::new("ip").arg("-V").output().is_err() {
        eprintln!("SKIPPED: iproute2 (`ip`) is not installed (deploy/setup.sh installs it)");
        return;
    }
    let pid = std::process::id();
    let ns = Netns { a: format!("bgA{pid}"), b: format!("bgB{pid}") };
    let (va, vb) = (format!("bgva{pid}"), format!("bgvb{pid}"));
    let net = pid % 250 + 1;
    let (addr_a, addr_b) = (format!("10.213.{net}.1"), format!("10.213.{net}.2"));
    ip(&["netns", "add", &ns.a]);
    ip(&["netns", "add", &ns.b]);
    ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb]);
    ip(&["link", "set", &va, "netns", &ns.a]);
    ip(&["link", "set", &vb, "netns", &ns.b]);
    ip(&["-n", &ns.a, "addr", "add", &format!("{addr_a}/24"), "dev", &va]);
    ip(&["-n", &ns.b, "addr", "add", &format!("{addr_b}/24"), "dev", &vb]);
    for (n, v) in [(&ns.a, &va), (&ns.b, &vb)] {
        ip(&["-n", n, "link", "set", v, "up"]);
        ip(&["-n", n, "link", "set", "lo", "up"]);
    }

    let dir = temp_dir("multihost");
    let run_id = format!("mh{pid}");
    let hosts = dir.join("hosts.toml");
    std::fs::write(
        &hosts,
        format!(
            "run_id = \"{run_id}\"\nlisten = \"tcp/{addr_a}:7447\"\nlocal_actors = 0\n\
             [[remote]]\nname = \"b\"\nactors = 2\n"
        ),
    )
    .unwrap();
    let cfg = dir.join("train.toml");
    std::fs::write(
        &cfg,
        "envs_per_actor = 4\npublish_every = 2\ncheckpoint_every_s = 1.0\n\
         scenarios = \"street,pie-in-the-face\"\n[learn]\nbatch_size = 64\n\
         learning_starts = 512\nreplay_ratio = 1.0\nhidden = 16\n[sim]\nmax_steps = 60\n",
    )
    .unwrap();
    let exe = bin("bodyguard").get_program().to_owned();
    let run = dir.join("run");
    let learner_host = Command::new("ip")
        .args(["netns", "exec", &ns.a])
        .arg(&exe)
        .args(["train", "--quiet", "--no-eval", "--budget", "40s", "--hosts"])
        .arg(&hosts)
        .arg("--config")
        .arg(&cfg)
        .arg("--run-dir")
        .arg(&run)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let remote = dir.join("remote");
    let actor_host = Command::new("ip")
        .args(["netns", "exec", &ns.b])
        .arg(&exe)
        .args(["actors", "--run", &run_id, "--connect", &format!("tcp/{addr_a}:7447")])
        .args(["--first-id", "0", "--count", "2", "--wait-s", "60", "--dir"])
        .arg(&remote)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

    // Transitions arrive at the learner, weights come back to the actor host.
    wait_for("transitions at the learner", Duration::from_secs(40), || env_steps(&run) > 2000);
    wait_for("weights at the actor host", Duration::from_secs(20), || {
        flow(&remote.join("bridge.json"), "weights_in") > 0
    });
    // Over the pair's own addresses: the learner host's bridge has a TCP connection from B.
    let ss = Command::new("ip").args(["netns", "exec", &ns.a, "ss", "-tn"]).output().unwrap();
    let ss = String::from_utf8_lossy(&ss.stdout);
    assert!(
        ss.lines().any(|l| l.contains("ESTAB") && l.contains(&addr_a) && l.contains(&addr_b)),
        "no connection between {addr_a} and {addr_b}:\n{ss}"
    );

    // Cut the link for 4 s, then show the run recovers.
    ip(&["-n", &ns.b, "link", "set", &vb, "down"]);
    std::thread::sleep(Duration::from_secs(4));
    let during = env_steps(&run);
    ip(&["-n", &ns.b, "link", "set", &vb, "up"]);
    wait_for("the run to recover after the cut", Duration::from_secs(25), || {
        env_steps(&run) > during + 2000
    });

    let out = learner_host.wait_with_output().unwrap();
    assert!(out.status.success(), "learner host: {}", String::from_utf8_lossy(&out.stderr));
    let out = actor_host.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.contains("stopped the run"), "actor host: {err}");
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["learner"]["batches_rejected"], 0, "{s}");
    let actors = s["actors"].as_array().unwrap();
    assert_eq!(actors.len(), 2, "both remote actors reported: {s}");
    for a in actors {
        assert!(a["weights_version"].as_u64().unwrap() > 0, "weights crossed back: {a}");
    }
    assert!(s["bridge"]["flows"]["transitions_in"]["forwarded"].as_u64().unwrap() > 0);
}
