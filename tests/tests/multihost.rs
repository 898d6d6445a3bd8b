//! Three "hosts" as three network namespaces: the learner (and its Zenoh bridge) in A, two
//! actors (and theirs) in B, joined by a veth pair, and an intruder's namespace C on a second
//! pair to A. Links are mutual TLS with a CA made by `bodyguard certs`. Transitions must
//! arrive, weights must come back, and after the link to B is cut for a few seconds the run
//! must recover. From C: a plain-TCP peer (no certificate) and a peer with a certificate of
//! another CA cannot connect; a peer with a valid certificate of a host that hosts.toml does
//! not list cannot fetch the config, and the transitions it publishes (even under B's name)
//! never reach the learner; the learner host counts it as a refused peer. Needs root and
//! iproute2; skips (saying why) without. Two more tests run on loopback (no namespaces, no
//! root): universal MAPPO trains through the bridge over mutual TLS, and a fully loaded TLS
//! link keeps both bridges up.

use bodyguard_tests::{bin, run_ok, temp_dir, wait_for, TempDir};
use serde_json::Value;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::Duration;

/// The two tests of this file one at a time: each spawns a learner host and an actor host,
/// and on 2 cores side by side they would time each other out.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

struct Netns {
    names: Vec<String>,
}

impl Drop for Netns {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).status();
        }
    }
}

/// Children killed at the end whatever happens.
struct Killer(Vec<Child>);

impl Drop for Killer {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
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

fn json(p: &Path) -> Value {
    std::fs::read_to_string(p)
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .unwrap_or(Value::Null)
}

fn flow(stats: &Path, name: &str) -> u64 {
    json(stats)["flows"][name]["forwarded"].as_u64().unwrap_or(0)
}

fn refused_peers(stats: &Path) -> Vec<String> {
    json(stats)["security"]["refusals"]["refused_peers"]
        .as_array()
        .map(|v| v.iter().filter_map(|p| p["peer"].as_str().map(String::from)).collect())
        .unwrap_or_default()
}

fn private(p: &Path) -> bool {
    std::fs::metadata(p).map(|m| m.permissions().mode() & 0o077 == 0).unwrap_or(false)
}

/// `bodyguard actors` in namespace `ns` (stderr captured).
fn actors<S: AsRef<std::ffi::OsStr>>(exe: &Path, ns: &str, args: &[S], dir: &Path) -> Child {
    Command::new("ip")
        .args(["netns", "exec", ns])
        .arg(exe)
        .arg("actors")
        .args(args)
        .arg("--dir")
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The child's output once it exited; killed (and the output kept) after `limit`.
fn exit_within(mut c: Child, limit: Duration) -> std::process::Output {
    let t = std::time::Instant::now();
    while c.try_wait().unwrap().is_none() && t.elapsed() < limit {
        std::thread::sleep(Duration::from_millis(50));
    }
    if c.try_wait().unwrap().is_none() {
        let _ = c.kill();
        eprintln!("killed a process that did not exit within {limit:?}");
    }
    c.wait_with_output().unwrap()
}

fn failed_with(c: Child, what: &str, needle: &str) {
    let out = exit_within(c, Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains(needle), "{what}: expected `{needle}`:\n{err}");
}

#[test]
fn actors_in_another_network_namespace_train_over_mutual_tls_and_intruders_get_nothing() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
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
    let ns = Netns { names: vec![format!("bgA{pid}"), format!("bgB{pid}"), format!("bgC{pid}")] };
    let (na, nb, nc) = (&ns.names[0], &ns.names[1], &ns.names[2]);
    let net = pid % 250 + 1;
    let (addr_a, addr_b) = (format!("10.213.{net}.1"), format!("10.213.{net}.2"));
    let (addr_ac, addr_c) = (format!("10.214.{net}.1"), format!("10.214.{net}.2"));
    let (va, vb, wa, wc) =
        (format!("bgva{pid}"), format!("bgvb{pid}"), format!("bgwa{pid}"), format!("bgwc{pid}"));
    for n in &ns.names {
        ip(&["netns", "add", n]);
    }
    ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb]);
    ip(&["link", "add", &wa, "type", "veth", "peer", "name", &wc]);
    for (v, n, addr) in
        [(&va, na, &addr_a), (&vb, nb, &addr_b), (&wa, na, &addr_ac), (&wc, nc, &addr_c)]
    {
        ip(&["link", "set", v, "netns", n]);
        ip(&["-n", n, "addr", "add", &format!("{addr}/24"), "dev", v]);
        ip(&["-n", n, "link", "set", v, "up"]);
    }
    for n in &ns.names {
        ip(&["-n", n, "link", "set", "lo", "up"]);
    }

    let dir = temp_dir("multihost");
    let exe = bin("bodyguard").get_program().to_owned();
    let exe = PathBuf::from(exe);
    let certs = |args: &[&str]| {
        run_ok(Command::new(&exe).arg("certs").args(args));
    };
    // The deployment's CA and its hosts; a second CA with its own "c".
    let (ca, ca2) = (dir.join("ca"), dir.join("ca2"));
    let s = |p: &Path| p.display().to_string();
    certs(&["init", &s(&ca)]);
    certs(&[
        "issue",
        &s(&ca),
        "--host",
        "a",
        "--role",
        "learner",
        "--san",
        &format!("{addr_a},{addr_ac}"),
    ]);
    certs(&["issue", &s(&ca), "--host", "b", "--role", "actors"]);
    certs(&["issue", &s(&ca), "--host", "c", "--role", "actors"]);
    certs(&["init", &s(&ca2), "--name", "other"]);
    certs(&["issue", &s(&ca2), "--host", "c", "--role", "actors"]);
    for k in ["ca.key", "a.key", "b.key", "c.key"] {
        assert!(private(&ca.join(k)), "{k} is owner-only");
    }
    let shown = run_ok(Command::new(&exe).args(["certs", "show"]).arg(&ca));
    assert!(shown.contains("role        actors") && shown.contains("host        b"), "{shown}");
    assert!(shown.contains("fingerprint (SHA-256)"), "{shown}");
    // C trusts both CAs, so it accepts A's certificate, but presents one of the other CA.
    let both = dir.join("both-cas.pem");
    let bundle = std::fs::read_to_string(ca.join("ca.pem")).unwrap()
        + &std::fs::read_to_string(ca2.join("ca.pem")).unwrap();
    std::fs::write(&both, bundle).unwrap();

    let run_id = format!("mh{pid}");
    let hosts = dir.join("hosts.toml");
    std::fs::write(
        &hosts,
        format!(
            "run_id = \"{run_id}\"\nlisten = \"tls/0.0.0.0:7447\"\nlocal_actors = 0\n\
             [tls]\nca = \"ca/ca.pem\"\ncert = \"ca/a.pem\"\nkey = \"ca/a.key\"\n\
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
    let run = dir.join("run");
    let learner_host = Command::new("ip")
        .args(["netns", "exec", na])
        .arg(&exe)
        .args(["train", "--quiet", "--no-eval", "--budget", "80s", "--hosts"])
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
    let connect_b = format!("tls/{addr_a}:7447");
    let (ca_pem, b_pem, b_key) =
        (s(&ca.join("ca.pem")), s(&ca.join("b.pem")), s(&ca.join("b.key")));
    let b_args: [&str; 16] = [
        "--run",
        &run_id,
        "--connect",
        &connect_b,
        "--ca",
        &ca_pem,
        "--cert",
        &b_pem,
        "--key",
        &b_key,
        "--first-id",
        "0",
        "--count",
        "2",
        "--wait-s",
        "60",
    ];
    let actor_host = actors(&exe, nb, &b_args, &remote);

    // Transitions arrive at the learner, weights come back to the actor host.
    wait_for("transitions at the learner", Duration::from_secs(60), || env_steps(&run) > 2000);
    wait_for("weights at the actor host", Duration::from_secs(20), || {
        flow(&remote.join("bridge.json"), "weights_in") > 0
    });
    // Over the pair's own addresses: the learner host's bridge has a TCP connection from B.
    let ss = Command::new("ip").args(["netns", "exec", na, "ss", "-tn"]).output().unwrap();
    let ss = String::from_utf8_lossy(&ss.stdout);
    assert!(
        ss.lines().any(|l| l.contains("ESTAB") && l.contains(&addr_a) && l.contains(&addr_b)),
        "no connection between {addr_a} and {addr_b}:\n{ss}"
    );
    // The actor host listens nowhere: in its namespace no socket is listening (Zenoh's peer
    // default would listen on every interface).
    let ss = Command::new("ip").args(["netns", "exec", nb, "ss", "-ltnpH"]).output().unwrap();
    let listening = String::from_utf8_lossy(&ss.stdout);
    assert!(ss.status.success() && listening.trim().is_empty(), "B listens:\n{listening}");
    let bridge_a = run.join("bridge.json");
    let sec = json(&bridge_a)["security"].clone();
    assert_eq!(sec["mode"], "mtls", "{sec}");
    assert_eq!(sec["identity"], "learner@a", "{sec}");

    // The intruders in C, all at once.
    let connect_c = format!("tls/{addr_ac}:7447");
    let (c_pem, c_key) = (s(&ca.join("c.pem")), s(&ca.join("c.key")));
    let (c2_pem, c2_key) = (s(&ca2.join("c.pem")), s(&ca2.join("c.key")));
    let both = s(&both);
    let with = |more: &[&str]| -> Vec<String> {
        ["--run", run_id.as_str(), "--first-id", "0", "--count", "1", "--wait-s", "10"]
            .iter()
            .chain(more)
            .map(|x| x.to_string())
            .collect()
    };
    let plain_tcp = format!("tcp/{addr_ac}:7447");
    let no_cert = actors(
        &exe,
        nc,
        &with(&["--connect", &plain_tcp, "--insecure", "--name", "c"]),
        &dir.join("c-plain"),
    );
    let other_ca = actors(
        &exe,
        nc,
        &with(&["--connect", &connect_c, "--ca", &both, "--cert", &c2_pem, "--key", &c2_key]),
        &dir.join("c-other-ca"),
    );
    let unlisted = actors(
        &exe,
        nc,
        &with(&["--connect", &connect_c, "--ca", &ca_pem, "--cert", &c_pem, "--key", &c_key]),
        &dir.join("c-unlisted"),
    );
    // An unlisted host that does not ask for the config: its own actor (the run's layout,
    // the id of one of B's actors) and a bridge publishing under B's name.
    let c_local = format!("{run_id}-intruder");
    let c_stats = dir.join("c-bridge.json");
    let mut intruders = Killer(Vec::new());
    intruders.0.push(
        Command::new("ip")
            .args(["netns", "exec", nc])
            .arg(&exe)
            .args(["bridge", "--run", &run_id, "--role", "actor-host", "--connect", &connect_c])
            .args(["--ca", &ca_pem, "--cert", &c_pem, "--key", &c_key, "--name", "b"])
            .args(["--learner", "a", "--nonce", "0123456789abcdef"])
            .args(["--local-run-id", &c_local, "--actors", "2", "--stats"])
            .arg(&c_stats)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    intruders.0.push(
        Command::new("ip")
            .args(["netns", "exec", nc])
            .arg(exe.with_file_name("actor"))
            .args(["--run-id", &c_local, "--config"])
            .arg(&cfg)
            .args(["--actor-id", "1", "--scenarios", "street", "--generation", "0"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    failed_with(no_cert, "a plain-TCP peer", "no learner host answered");
    failed_with(other_ca, "a peer of another CA", "no learner host answered");
    failed_with(unlisted, "a peer not in hosts.toml", "no learner host answered");
    // No learner grants it credit, so the intruder's actor sends its initial allowance (64
    // batches in a run of 2 actors) and then a probe every 500 ms.
    wait_for("the intruder's transitions to go out", Duration::from_secs(20), || {
        flow(&c_stats, "transitions_out") > 48
    });
    wait_for("the learner host to count the intruder", Duration::from_secs(10), || {
        refused_peers(&bridge_a).iter().any(|p| p == "actors@c")
    });
    let intruder_sent = flow(&c_stats, "transitions_out");
    drop(intruders);
    // A stranger with a certificate of the deployment's CA (the actors role), linked to the
    // learner host, impersonates the learner: STOP and SWAP to every actor, then weights, then
    // an unlimited grant. None of it reaches B, whose actors go on stepping.
    // A stale actor host of an earlier run with the same run id (B's own certificate, its
    // name and ids; another nonce): nothing of it is taken, and it takes nothing.
    let stale_local = format!("{run_id}-stale");
    let stale_stats = dir.join("stale-bridge.json");
    let mut stale = Killer(Vec::new());
    stale.0.push(
        Command::new("ip")
            .args(["netns", "exec", nb])
            .arg(&exe)
            .args(["bridge", "--run", &run_id, "--role", "actor-host", "--connect", &connect_b])
            .args(["--ca", &ca_pem, "--cert", &b_pem, "--key", &b_key, "--learner", "a"])
            .args(["--nonce", "00000000000000aa", "--local-run-id", &stale_local])
            .args(["--actors", "2", "--stats"])
            .arg(&stale_stats)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    stale.0.push(
        Command::new("ip")
            .args(["netns", "exec", nb])
            .arg(exe.with_file_name("actor"))
            .args(["--run-id", &stale_local, "--config"])
            .arg(&cfg)
            .args(["--actor-id", "1", "--scenarios", "street", "--generation", "0"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let other_run = |p: &Path| json(p)["security"]["refusals"]["refused"]["other_run"].as_u64();
    wait_for(
        "the learner host to refuse the stale host's batches",
        Duration::from_secs(30),
        || other_run(&bridge_a).unwrap_or(0) > 10,
    );
    wait_for("the stale host to refuse the run's weights", Duration::from_secs(30), || {
        other_run(&stale_stats).unwrap_or(0) > 0
    });
    assert_eq!(flow(&stale_stats, "weights_in"), 0, "the stale host loaded this run's weights");
    drop(stale);
    let control_before = flow(&remote.join("bridge.json"), "control_in");
    for service in ["control", "weights", "credit"] {
        let out = Command::new("ip")
            .args(["netns", "exec", nc])
            .arg(&exe)
            .args(["bench", "flood", "--run", &run_id, "--connect", &connect_c, "--host", "c"])
            .args(["--ca", &ca_pem, "--cert", &c_pem, "--key", &c_key, "--service", service])
            .args(["--bytes", "4096", "--rate", "200", "--secs", "2", "--wait-s", "10"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "the {service} stranger: {err}");
        let sent: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(sent["sent"].as_u64().unwrap() > 100, "the {service} stranger sent: {sent}");
    }
    let after_flood = env_steps(&run);
    wait_for("B's actors to go on after the stranger's STOPs", Duration::from_secs(20), || {
        env_steps(&run) > after_flood + 2000
    });
    assert_eq!(
        flow(&remote.join("bridge.json"), "control_in"),
        control_before,
        "a control message reached the actor host"
    );
    // The other CA's peer never got a link: A's bridge lists only B and the valid-cert C.
    let peers = json(&bridge_a)["security"]["refusals"]["peers"].clone();
    assert_eq!(peers.as_array().map(|v| v.len()), Some(1), "authorised peers: {peers}");
    assert_eq!(peers[0]["peer"], "actors@b", "{peers}");

    // Cut the link for 4 s, then show the run recovers.
    ip(&["-n", nb, "link", "set", &vb, "down"]);
    std::thread::sleep(Duration::from_secs(4));
    let during = env_steps(&run);
    ip(&["-n", nb, "link", "set", &vb, "up"]);
    wait_for("the run to recover after the cut", Duration::from_secs(30), || {
        env_steps(&run) > during + 2000
    });

    let out = exit_within(learner_host, Duration::from_secs(90));
    assert!(out.status.success(), "learner host: {}", String::from_utf8_lossy(&out.stderr));
    let out = exit_within(actor_host, Duration::from_secs(30));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.contains("stopped the run"), "actor host: {err}");
    let s: Value = json(&run.join("summary.json"));
    assert_eq!(s["learner"]["batches_rejected"], 0, "{s}");
    let actors = s["actors"].as_array().unwrap();
    assert_eq!(actors.len(), 2, "both remote actors reported: {s}");
    for a in actors {
        assert!(a["weights_version"].as_u64().unwrap() > 0, "weights crossed back: {a}");
    }
    // Nothing of the intruder's reached the replay: the learner received no more batches than
    // B's actors sent (it would have, by the intruder's tens).
    let sent: u64 = actors.iter().map(|a| a["batches_sent"].as_u64().unwrap()).sum();
    let received = s["learner"]["batches_received"].as_u64().unwrap();
    assert!(
        received <= sent,
        "learner received {received} batches, B's actors sent {sent} (the intruder sent {intruder_sent})"
    );
    let b = &s["bridge"];
    assert!(b["flows"]["transitions_in"]["forwarded"].as_u64().unwrap() > 0);
    assert_eq!(b["hosts"].as_object().map(|h| h.len()), Some(1), "{b}");
    assert!(b["hosts"]["b"]["forwarded"].as_u64().unwrap() > 0, "{b}");
    // Refused peers over every bridge incarnation: a bridge that died was restarted, and
    // summary.json keeps what it counted (the bridge died once of SIGILL inside zenoh's
    // TLS stack, in `rustls::Error::clone`, while refusing the other CA's handshakes).
    let mut refused: Vec<&str> = std::iter::once(b)
        .chain(b["earlier_incarnations"].as_array().unwrap().iter())
        .flat_map(|i| i["security"]["refusals"]["refused_peers"].as_array().unwrap().iter())
        .filter_map(|p| p["peer"].as_str())
        .collect();
    refused.sort_unstable();
    refused.dedup();
    assert_eq!(refused, ["actors@c"], "refused peers in summary.json: {b}");
    if b["restarts"].as_u64() != Some(0) {
        eprintln!("note: the learner host's bridge was restarted {} time(s)", b["restarts"]);
    }
    // The run's files that hold weights, keys or configuration are owner-only.
    assert!(private(&run.join("config.toml")), "config.toml is owner-only");
    for e in std::fs::read_dir(run.join("checkpoints")).unwrap().flatten() {
        assert!(private(&e.path()), "{} is owner-only", e.path().display());
    }
    assert!(private(&remote.join("config.toml")), "the actor host's config.toml is owner-only");
}

/// A learner host and an actor host with 2 actors on loopback over mutual TLS (no namespaces,
/// no root), running: `train --hosts` with `cfg` and `budget`, `bodyguard actors` beside it.
/// hosts.toml also lists each of `extra` (name, actors) with a certificate of the CA, for
/// whatever the test runs as that host.
struct Loopback {
    dir: TempDir,
    exe: PathBuf,
    ca: PathBuf,
    run_id: String,
    connect: String,
    run: PathBuf,
    remote: PathBuf,
    learner_host: Killer,
    actor_host: Killer,
}

impl Loopback {
    fn start(tag: &str, cfg: &str, budget: &str, extra: &[(&str, usize)]) -> Self {
        let dir = temp_dir(&format!("multihost-{tag}"));
        let exe = PathBuf::from(bin("bodyguard").get_program().to_owned());
        let ca = dir.join("ca");
        let s = |p: &Path| p.display().to_string();
        let certs = |args: &[&str]| {
            run_ok(Command::new(&exe).arg("certs").args(args));
        };
        certs(&["init", &s(&ca)]);
        certs(&["issue", &s(&ca), "--host", "a", "--role", "learner", "--san", "127.0.0.1"]);
        certs(&["issue", &s(&ca), "--host", "b", "--role", "actors"]);
        let mut listed = String::from("[[remote]]\nname = \"b\"\nactors = 2\n");
        for (name, n) in extra {
            certs(&["issue", &s(&ca), "--host", name, "--role", "actors"]);
            listed += &format!("[[remote]]\nname = \"{name}\"\nactors = {n}\n");
        }
        let run_id = format!("mh{tag}{}", std::process::id());
        // A free port of its own (the namespace test listens on 7447 inside its namespace).
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let hosts = dir.join("hosts.toml");
        std::fs::write(
            &hosts,
            format!(
                "run_id = \"{run_id}\"\nlisten = \"tls/127.0.0.1:{port}\"\nlocal_actors = 0\n\
                 [tls]\nca = \"ca/ca.pem\"\ncert = \"ca/a.pem\"\nkey = \"ca/a.key\"\n{listed}"
            ),
        )
        .unwrap();
        let cfg_path = dir.join("train.toml");
        std::fs::write(&cfg_path, cfg).unwrap();
        let run = dir.join("run");
        let remote = dir.join("remote");
        let learner_host = Command::new(&exe)
            .args(["train", "--quiet", "--no-eval", "--budget", budget, "--hosts"])
            .arg(&hosts)
            .arg("--config")
            .arg(&cfg_path)
            .arg("--run-dir")
            .arg(&run)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let connect = format!("tls/127.0.0.1:{port}");
        let actor_host = Command::new(&exe)
            .args(["actors", "--run", &run_id, "--connect", &connect])
            .args(["--ca", &s(&ca.join("ca.pem")), "--cert", &s(&ca.join("b.pem"))])
            .args(["--key", &s(&ca.join("b.key")), "--first-id", "0", "--count", "2"])
            .args(["--wait-s", "60", "--dir"])
            .arg(&remote)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Loopback {
            dir,
            exe,
            ca,
            run_id,
            connect,
            run,
            remote,
            learner_host: Killer(vec![learner_host]),
            actor_host: Killer(vec![actor_host]),
        }
    }

    /// Both hosts must exit cleanly: the learner host's summary.json, its run directory, the
    /// actor host's directory, and the test directory that holds both (removed when dropped).
    fn finish(mut self) -> (Value, PathBuf, PathBuf, TempDir) {
        let out = exit_within(self.learner_host.0.pop().unwrap(), Duration::from_secs(120));
        assert!(out.status.success(), "learner host: {}", String::from_utf8_lossy(&out.stderr));
        let out = exit_within(self.actor_host.0.pop().unwrap(), Duration::from_secs(30));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success() && err.contains("stopped the run"), "actor host: {err}");
        (json(&self.run.join("summary.json")), self.run, self.remote, self.dir)
    }
}

/// [`Loopback`] with no extra host, run to its end.
fn loopback_tls_run(tag: &str, cfg: &str, budget: &str) -> (Value, PathBuf, PathBuf, TempDir) {
    Loopback::start(tag, cfg, budget, &[]).finish()
}

/// Universal MAPPO across the bridge (loopback, mutual TLS): trajectory rows with their
/// log-probabilities and policy versions cross Zenoh, the learner updates on rollouts, the
/// weights it publishes every round reach the remote actors, and the stale-row rule holds
/// the lag.
#[test]
fn mappo_trains_through_the_bridge_over_mutual_tls() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (s, run, _, _dir) = loopback_tls_run(
        "ppo",
        "algo = \"mappo\"\nenvs_per_actor = 4\ncheckpoint_every_s = 1.0\n\
         scenarios = \"street,shopping-mall\"\n[learn]\nhidden = 16\n[sim]\nmax_steps = 60\n\
         [ppo]\nrollout = 256\nepochs = 2\n",
        "20k",
    );
    let l = &s["learner"];
    assert_eq!(l["env_steps_received"], 20000, "{s}");
    assert_eq!(l["batches_rejected"], 0, "{s}");
    // Every round trains on at least a rollout of 256 rows.
    let updates = l["updates"].as_u64().unwrap();
    let stale = l["rows_stale_dropped"].as_u64().unwrap();
    assert!((10..=20000 / 256).contains(&updates), "updates {updates}: {s}");
    // Rows acted by a policy beyond the lag are dropped, not trained on; across the link's
    // latency many may be, but credit keeps the actors close enough that most are not wasted.
    assert!(stale < 4 * 20000, "stale rows {stale} beside 20000 accepted: {s}");
    let actors = s["actors"].as_array().unwrap();
    assert_eq!(actors.len(), 2, "both remote actors reported: {s}");
    for a in actors {
        assert!(a["weights_version"].as_u64().unwrap() > 0, "weights crossed back: {a}");
    }
    let meta = json(&run.join("checkpoints/latest.json"));
    assert_eq!(meta["algo"], "mappo", "{meta}");
    assert_eq!(meta["updates"].as_u64(), Some(updates), "{meta}");
    assert!(s["bridge"]["flows"]["transitions_in"]["forwarded"].as_u64().unwrap() > 0, "{s}");
}

/// Mutual TLS under full load in both directions (transition batches in, credit and weights
/// out, the learner not training so nothing throttles the actors): neither bridge may die.
/// zenoh-link-tls 1.10.2 read and wrote one rustls connection from two tasks at once
/// (eclipse-zenoh/zenoh#2557); under this load the actor host's bridge aborted several times
/// a minute ("memory allocation of <pointer-sized number> bytes failed", SIGILL) and was
/// restarted, which cost 84% of TLS's throughput. The patched copy in third_party/ splits
/// the stream; this test fails if the race (or any other crash of a bridge) comes back.
#[test]
fn a_fully_loaded_mutual_tls_link_keeps_both_bridges_up() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (s, _, remote, _dir) = loopback_tls_run(
        "load",
        "envs_per_actor = 8\n[learn]\nlearning_starts = 1000000000\n",
        "20s",
    );
    let received = s["learner"]["env_steps_received"].as_u64().unwrap();
    assert!(received > 20_000, "env steps delivered over TLS in 20 s: {received}: {s}");
    assert_eq!(s["bridge"]["restarts"], 0, "the learner host's bridge died: {s}");
    let procs = json(&remote.join("processes.json"));
    assert_eq!(procs["bridge_restarts"], 0, "the actor host's bridge died: {procs}");
}

/// Resident memory (MiB) of process `pid` and every process below it, and each one's by its
/// command's name.
fn tree_rss_mib(pid: u32) -> (f64, Vec<(String, f64)>) {
    let mut each = Vec::new();
    let mut todo = vec![pid];
    while let Some(p) = todo.pop() {
        let status = std::fs::read_to_string(format!("/proc/{p}/status")).unwrap_or_default();
        let kb = status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok());
        let name = status.lines().find_map(|l| l.strip_prefix("Name:")).unwrap_or("?");
        each.push((format!("{}[{p}]", name.trim()), kb.unwrap_or(0.0) / 1024.0));
        for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
            let Ok(child) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
            let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
            // pid (comm) state ppid ...: the comm may hold spaces, so split after its ')'.
            let ppid = stat.rsplit_once(')').and_then(|(_, r)| r.split_whitespace().nth(1));
            if ppid.and_then(|x| x.parse::<u32>().ok()) == Some(p) {
                todo.push(child);
            }
        }
    }
    (each.iter().map(|(_, m)| m).sum(), each)
}

/// A listed actor host (c, one actor id) floods the learner host with everything it may
/// send, at full speed, with this run's nonce so its batches reach every check: batches of a
/// real batch's size, batches of the largest size the learner host takes, and batches past
/// it. The learner host's resident memory stays under 1 GiB, its bridge is never restarted,
/// the flood is refused with counted reasons, and the authorised host's batches keep
/// arriving. (What share of their delivery they keep under a flood at a given rate is
/// measured by `deploy/bench-tls.sh --flood listed`, not asserted here.)
#[test]
fn a_listed_host_flooding_at_full_speed_leaves_the_learner_host_bounded() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let l = Loopback::start(
        "flood",
        // A replay of 20K transitions (about 30 MB): the learner's own memory is then small,
        // and what the floods add shows.
        "envs_per_actor = 8\n[learn]\nlearning_starts = 1000000000\nreplay_capacity = 20000\n",
        "60s",
        &[("c", 1)],
    );
    let (run, stats) = (l.run.clone(), l.run.join("bridge.json"));
    wait_for("transitions at the learner", Duration::from_secs(60), || env_steps(&run) > 2000);
    let launcher = l.learner_host.0[0].id();
    let nonce = std::fs::read_to_string(run.join("run_nonce")).unwrap();
    wait_for("the bridge's counters", Duration::from_secs(10), || {
        json(&stats)["security"]["limits"]["max_msg_bytes"].is_u64()
    });
    let limits = json(&stats)["security"]["limits"].clone();
    let max = limits["max_msg_bytes"].as_u64().unwrap() as usize;
    assert!(max < 64 << 10, "the run's largest batch sizes the limit, not 16 MiB: {limits}");
    let s = |p: PathBuf| p.display().to_string();
    let (mut peak, mut at_peak) = tree_rss_mib(launcher);
    eprintln!("learner host before the floods: {peak:.0} MiB: {at_peak:?}");
    // Bytes per message before the nonce: a real batch, the largest taken, four times that.
    for bytes in [11_808, max - 8, 4 * max] {
        let before = env_steps(&run);
        let mut flooder = Killer(vec![Command::new(&l.exe)
            .args(["bench", "flood", "--run", &l.run_id, "--connect", &l.connect, "--host", "c"])
            .args(["--ca", &s(l.ca.join("ca.pem")), "--cert", &s(l.ca.join("c.pem"))])
            .args(["--key", &s(l.ca.join("c.key")), "--nonce", nonce.trim()])
            .args(["--bytes", &bytes.to_string(), "--secs", "8", "--wait-s", "20"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()]);
        let child = flooder.0.pop().unwrap();
        let t = std::time::Instant::now();
        while t.elapsed() < Duration::from_secs(9) {
            let (now, each) = tree_rss_mib(launcher);
            if now > peak {
                (peak, at_peak) = (now, each);
            }
            std::thread::sleep(Duration::from_millis(250));
        }
        let out = exit_within(child, Duration::from_secs(30));
        let sent: Value = serde_json::from_slice(&out.stdout).unwrap_or(Value::Null);
        let delivered = env_steps(&run) - before;
        eprintln!(
            "flood of {bytes}-byte messages: {sent}; {delivered} env steps of b delivered meanwhile; \
             learner host's peak RSS so far {peak:.0} MiB"
        );
        assert!(out.status.success(), "flooder: {}", String::from_utf8_lossy(&out.stderr));
        assert!(sent["sent"].as_u64().unwrap_or(0) > 100, "the flooder sent: {sent}");
        assert!(delivered > 1000, "b's batches stopped arriving under the flood: {delivered}");
    }
    let refused = json(&stats)["security"]["refusals"].clone();
    let host_c = json(&stats)["hosts"]["c"].clone();
    let (s, _, _, _dir) = l.finish();
    eprintln!("learner host's peak RSS: {peak:.0} MiB ({at_peak:?}); refused: {refused}");
    assert!(peak < 1024.0, "the learner host's resident memory reached {peak:.0} MiB");
    assert_eq!(s["bridge"]["restarts"], 0, "the learner host's bridge died: {s}");
    assert!(host_c["refused"].as_u64().unwrap() > 100, "c's flood refused: {host_c}");
    assert_eq!(host_c["forwarded"], 0, "a random batch of c passed every check: {host_c}");
    assert_eq!(s["learner"]["batches_rejected"], 0, "{s}");
    assert!(s["bridge"]["hosts"]["b"]["forwarded"].as_u64().unwrap() > 0, "{s}");
}
