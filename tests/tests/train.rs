//! End-to-end training: the real `bodyguard`, `learner` and `actor` binaries talking over
//! iceoryx2 (each run in its own service namespace), and the serial trainer's learning.

use bodyguard_tests::{
    bin, csv_column, kill, live_actor, live_summary, run_ok, temp_dir, tensorboard_scalars,
    wait_for,
};
use serde_json::Value;
use std::path::Path;
use std::time::Duration;

/// A configuration small enough that updates and broadcasts happen within seconds.
fn tiny_config(dir: &Path, behaviour: &str) -> std::path::PathBuf {
    let p = dir.join("train.toml");
    std::fs::write(
        &p,
        format!("behaviour = \"{behaviour}\"\n")
            + r#"
envs_per_actor = 2
publish_every = 2
checkpoint_every_s = 1.0
eval_episodes = 2
time_to_qlb_every_s = 2.0
time_to_qlb_episodes = 2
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

fn summary(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("valid summary")
}

#[test]
fn learner_and_two_actors_exchange_transitions_and_weights() {
    let dir = temp_dir("e2e-train");
    let cfg = tiny_config(&dir, "policy");
    let run = dir.join("run");
    let table = run_ok(
        bin("bodyguard")
            .args(["train", "--config"])
            .arg(&cfg)
            .args(["--actors", "2", "--scenarios", "street,pie-in-the-face", "--budget", "8s"])
            .args(["--quiet", "--run-dir"])
            .arg(&run),
    );
    let s = summary(&run);
    // Time to QLB: the checkpoints were evaluated beside QLB while the run trained, one row of
    // eval.csv each, and the final table says where the run stands.
    let t = &s["time_to_qlb"];
    assert!(t["evaluations"].as_u64().unwrap() >= 1, "{t}");
    assert_eq!(
        (t["episodes_per_scenario"].as_u64(), t["episode_seed"].as_u64()),
        (Some(2), Some(8_000_000))
    );
    let rows = csv_column(&run.join("eval.csv"), "rt_street");
    assert_eq!(rows.len() as u64, t["evaluations"].as_u64().unwrap());
    assert!(csv_column(&run.join("eval.csv"), "qlb_pie-in-the-face").iter().all(|q| *q >= 0.0));
    let below = csv_column(&run.join("eval.csv"), "below_qlb");
    match t["reached"].as_object() {
        Some(r) => {
            assert!(below.contains(&1.0), "{t}");
            assert!(r["wall_s"].as_f64().unwrap() <= s["training_wall_s"].as_f64().unwrap());
        }
        None => assert!(below.iter().all(|b| *b == 0.0), "{t}"),
    }
    assert!(table.contains("time to QLB: "), "{table}");
    let sent = s["batches_sent"].as_u64().unwrap();
    let dropped = s["batches_dropped"].as_u64().unwrap();
    let received = s["learner"]["batches_received"].as_u64().unwrap();
    assert!(sent > 0 && received > 0, "{s}");
    assert_eq!(sent, received + dropped, "sent = received + dropped: {s}");
    assert_eq!(s["learner"]["batches_rejected"], 0);
    assert!(s["learner"]["updates"].as_u64().unwrap() > 0, "{s}");
    assert!(s["learner"]["final"].as_bool().unwrap());
    for a in s["actors"].as_array().unwrap() {
        assert!(a["weights_version"].as_u64().unwrap() > 0, "weights never advanced: {a}");
        assert!(a["final"].as_bool().unwrap());
    }
    let by = &s["learner"]["env_steps_by_scenario"];
    assert!(by["street"].as_u64().unwrap() > 0 && by["pie-in-the-face"].as_u64().unwrap() > 0);
    assert_eq!(by["shopping-mall"], 0);
    assert!(run.join("checkpoints/latest.json").exists());
    // The learner's diagnostics reach metrics.csv and the TensorBoard event files.
    let m = run.join("metrics.csv");
    let entropy = csv_column(&m, "entropy_move");
    let loss = csv_column(&m, "critic_loss");
    let ring = csv_column(&m, "ring_street");
    assert!(loss.iter().any(|&l| l > 0.0), "no critic loss logged: {loss:?}");
    let ln5 = 5f64.ln();
    assert!(entropy.iter().any(|&h| h > 0.0 && h <= ln5 + 1e-4), "entropy: {entropy:?}");
    assert!(ring.iter().all(|r| (0.0..=1.0).contains(r)), "ring_frac: {ring:?}");
    assert_eq!(csv_column(&m, "ring_shopping-mall").iter().sum::<f64>(), 0.0, "not trained on");
    let tb = tensorboard_scalars(&run.join("tb"));
    for tag in ["learner/critic_loss", "learner/q_mean", "learner/entropy_move", "rt/street"] {
        let points = tb[tag].as_array().unwrap_or_else(|| panic!("no {tag} in {tb}"));
        assert!(!points.is_empty(), "{tag}");
    }
    assert!(tb.get("rt/shopping-mall").is_none(), "a scenario without episodes has no series");
    let steps: Vec<u64> =
        tb["train/updates"].as_array().unwrap().iter().map(|p| p[0].as_u64().unwrap()).collect();
    assert!(steps.windows(2).all(|w| w[0] <= w[1]), "steps are env steps, in order: {steps:?}");
    assert!(run.join("eval/learning_curve.png").exists());
    assert!(run.join("eval/table.md").exists());
    assert!(run.join("logs/learner.log").exists() && run.join("logs/actor-1.log").exists());

    // The checkpoint evaluates, on a scenario it was never trained on too.
    let out = run_ok(
        bin("bodyguard")
            .args(["eval", "--controller", "policy,qlb", "--checkpoint"])
            .arg(&run)
            .args(["--scenario", "shopping-mall", "--episodes", "2", "--json"]),
    );
    let rows: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(rows[0]["controller"], "policy (maupg)");
    assert_eq!(rows[1]["controller"], "qlb");
    assert_eq!(rows[0]["mean_len"], 60.0, "the run's own sim config is used");
    // By default the policy acts with the draws it trained with; `--acting mean` takes the
    // softmax of its logits, and says so.
    let out = run_ok(
        bin("bodyguard")
            .args(["eval", "--controller", "policy", "--acting", "mean", "--checkpoint"])
            .arg(&run)
            .args(["--scenario", "street", "--episodes", "2", "--json"]),
    );
    let mean: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(mean[0]["controller"], "policy (maupg, mean)");
    assert_eq!(mean[0]["episodes"], 2);

    // The trained team can be watched: render takes the checkpoint (a MAUPG policy, so the
    // observations get the one-hot), in the run's own simulator (60-step episodes).
    let gif = dir.join("policy.gif");
    let out = run_ok(
        bin("bodyguard")
            .args(["render", "--controller", "policy", "--checkpoint"])
            .arg(&run)
            .args(["--scenario", "street", "--every", "5", "--out"])
            .arg(&gif),
    );
    assert!(out.contains("60 steps"), "{out}");
    assert_eq!(&std::fs::read(&gif).unwrap()[..6], b"GIF89a");
    let err = bin("bodyguard")
        .args(["render", "--controller", "policy", "--scenario", "street", "--out"])
        .arg(&gif)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&err.stderr).contains("--checkpoint"), "{err:?}");
}

#[test]
fn shared_networks_train_through_the_pipeline_and_evaluate() {
    let dir = temp_dir("e2e-shared");
    let cfg = tiny_config(&dir, "policy");
    let mut text = std::fs::read_to_string(&cfg).unwrap();
    text = text.replace("[learn]\n", "[learn]\nshared_networks = true\n");
    std::fs::write(&cfg, text).unwrap();
    let run = dir.join("run");
    run_ok(
        bin("bodyguard")
            .args(["train", "--config"])
            .arg(&cfg)
            .args(["--actors", "2", "--scenarios", "street", "--budget", "6s", "--quiet"])
            .arg("--run-dir")
            .arg(&run),
    );
    let s = summary(&run);
    assert!(s["learner"]["updates"].as_u64().unwrap() > 0, "{s}");
    assert_eq!(s["learner"]["batches_rejected"], 0, "actors and learner agree on the layout");
    for a in s["actors"].as_array().unwrap() {
        assert!(a["weights_version"].as_u64().unwrap() > 0, "weights never reached {a}");
        assert_eq!(a["weights_rejected"], 0, "{a}");
    }
    let meta = std::fs::read_to_string(run.join("checkpoints/latest.json")).unwrap();
    assert!(meta.contains("\"shared\": true"), "{meta}");
    let out =
        run_ok(
            bin("bodyguard")
                .args(["eval", "--controller", "policy", "--checkpoint"])
                .arg(&run)
                .args(["--scenario", "street", "--episodes", "2", "--json"]),
        );
    let rows: Value = serde_json::from_str(&out).unwrap();
    assert!(rows[0]["avg_rt"].as_f64().unwrap().is_finite());
}

#[test]
fn n_step_rows_train_through_the_pipeline_to_an_exact_budget() {
    // Three-step windows with the exploration schedule, distributed and serial: the learner
    // takes every actor's variable-length batches (0 to 3 rows per env and step, time limits
    // every 60 steps) and stops at exactly the env-step budget it counts in rows.
    let dir = temp_dir("e2e-nstep");
    let cfg = tiny_config(&dir, "policy");
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        "[learn]\n",
        "[learn]\nn_step = 3\nbc_coef = 0.0\nexplore_anneal_steps = 2000\nexplore_noise_end = 0.2\n",
    );
    std::fs::write(&cfg, text).unwrap();
    for serial in [false, true] {
        let run = dir.join(if serial { "serial" } else { "distributed" });
        let mut cmd = bin("bodyguard");
        cmd.args(["train", "--config"]).arg(&cfg).args([
            "--actors",
            "2",
            "--scenarios",
            "street",
            "--budget",
            "4000",
            "--quiet",
            "--run-dir",
        ]);
        cmd.arg(&run);
        if serial {
            cmd.arg("--serial");
        }
        run_ok(&mut cmd);
        let meta: Value = serde_json::from_str(
            &std::fs::read_to_string(run.join("checkpoints/latest.json")).unwrap(),
        )
        .unwrap();
        assert!(meta["updates"].as_u64().unwrap() > 0, "{meta}");
        assert_eq!(meta["env_steps"], 4000, "{meta}");
        assert_eq!(meta["learn"]["n_step"], 3, "{meta}");
        if !serial {
            let s = summary(&run);
            assert_eq!(s["learner"]["batches_rejected"], 0, "{s}");
            assert_eq!(s["learner"]["env_steps_by_scenario"]["street"], 4000, "{s}");
        }
        let written = std::fs::read_to_string(run.join("config.toml")).unwrap();
        assert!(written.contains("n_step = 3"), "{written}");
    }
    // MAPPO has no n-step rows: refused before anything starts, naming the key.
    let out = bin("bodyguard")
        .args(["train", "--algo", "mappo", "--config"])
        .arg(&cfg)
        .args(["--budget", "1000", "--run-dir"])
        .arg(dir.join("mappo"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("learn.n_step"), "{err}");
}

#[test]
fn decomposed_critics_and_cloning_train_through_the_pipeline_and_resume() {
    // DE-MADDPG's rows carry the individual reward beside the whole one, and with `bc_coef`
    // QLB's action beside the one taken: actors and learner must agree on the longer row (no
    // batch rejected), distributed and serial, and a resume (distributed runs resume) must
    // find the local critics in the checkpoint.
    let dir = temp_dir("e2e-decomposed");
    let cfg = tiny_config(&dir, "policy");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[learn]\n", "[learn]\ndecomposed_critics = true\nbc_coef = 1.0\n");
    std::fs::write(&cfg, text).unwrap();
    for serial in [false, true] {
        let run = dir.join(if serial { "serial" } else { "distributed" });
        let train = |budget: &str, resume: bool| {
            let mut cmd = bin("bodyguard");
            cmd.arg("train");
            if resume {
                cmd.arg("--resume").arg(&run);
            } else {
                cmd.arg("--config").arg(&cfg).args(["--actors", "2", "--scenarios", "street"]);
                cmd.arg("--run-dir").arg(&run);
            }
            if serial {
                cmd.arg("--serial");
            }
            run_ok(cmd.args(["--budget", budget, "--quiet", "--no-eval"]));
            let meta: Value = serde_json::from_str(
                &std::fs::read_to_string(run.join("checkpoints/latest.json")).unwrap(),
            )
            .unwrap();
            meta
        };
        let meta = train("3000", false);
        assert!(meta["updates"].as_u64().unwrap() > 0, "{meta}");
        assert_eq!(meta["learn"]["decomposed_critics"], true, "{meta}");
        assert_eq!(meta["learn"]["bc_coef"], 1.0, "{meta}");
        if !serial {
            let s = summary(&run);
            assert_eq!(s["learner"]["batches_rejected"], 0, "{s}");
            assert_eq!(s["learner"]["env_steps_by_scenario"]["street"], 3000, "{s}");
        }
        if !serial {
            let first = meta["updates"].as_u64().unwrap();
            let meta = train("5000", true);
            assert!(meta["updates"].as_u64().unwrap() > first, "resumed and trained on: {meta}");
            assert_eq!(meta["env_steps"], 5000, "{meta}");
        }
    }
}

#[test]
fn mappo_trains_through_the_pipeline_resumes_with_its_optimiser_and_evaluates() {
    let dir = temp_dir("e2e-mappo");
    let cfg = tiny_config(&dir, "policy");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, format!("algo = \"mappo\"\n{text}[ppo]\nrollout = 128\nepochs = 2\n"))
        .unwrap();
    let run = dir.join("run");
    let train = |budget: &str, resume: bool| {
        let mut c = bin("bodyguard");
        c.arg("train");
        if resume {
            c.arg("--resume").arg(&run);
        } else {
            c.arg("--config").arg(&cfg).args([
                "--actors",
                "2",
                "--scenarios",
                "street,shopping-mall",
            ]);
            c.arg("--run-dir").arg(&run);
        }
        run_ok(c.args(["--budget", budget, "--quiet", "--no-eval"]));
        let meta: Value = serde_json::from_str(
            &std::fs::read_to_string(run.join("checkpoints/latest.json")).unwrap(),
        )
        .unwrap();
        (summary(&run), meta)
    };
    let (s, meta) = train("6k", false);
    let l = &s["learner"];
    assert_eq!(l["env_steps_received"], 6000, "{s}");
    assert_eq!(l["batches_rejected"], 0, "actors write the rows the learner expects: {s}");
    // A round trains on the whole rollout gathered (at least 128 rows). Credit stops the
    // actors once the next rollout is full, so one gathers at most 128 rows plus what each
    // of the 2 actors may have in flight: 4 batches x 2 envs and its share of a rollout (64),
    // 144 rows in all. Before the first weights arrive the actors run on their first credit
    // grant, so the first round may take up to 1024 rows more (the start-up burst).
    let updates = l["updates"].as_u64().unwrap();
    let stale = l["rows_stale_dropped"].as_u64().unwrap();
    let held = l["replay_len"].as_u64().unwrap();
    let trained = 6000 - held;
    assert!(
        updates > 0
            && trained >= 128 * updates
            && trained <= (128 + 144) * updates + 1024
            && stale < 1500,
        "updates {updates}, {trained} rows trained on, stale rows {stale}: {s}"
    );
    for a in s["actors"].as_array().unwrap() {
        assert!(a["weights_version"].as_u64().unwrap() > 0, "weights never reached {a}");
    }
    assert_eq!(meta["algo"], "mappo");
    assert_eq!(meta["updates"].as_u64(), Some(updates));
    // Both optimisers stepped: 2 epochs x 1 minibatch per round.
    assert_eq!(meta["adam_steps"][0].as_u64(), Some(2 * updates), "{meta}");
    // The last row carries the learner's final diagnostics: a value loss, the policy's
    // entropy, and the round's KL (tiny at these sizes, but a number).
    let metrics = run.join("metrics.csv");
    let kl = csv_column(&metrics, "approx_kl");
    assert!(kl.iter().all(|&x| x.is_finite() && x >= 0.0), "{kl:?}");
    assert!(*csv_column(&metrics, "critic_loss").last().unwrap() > 0.0);
    let h = *csv_column(&metrics, "entropy_move").last().unwrap();
    assert!(h > 1.0 && h <= 5f64.ln() + 1e-6, "movement entropy {h}");

    // Resume to a larger budget: counters, Adam state and value statistics carry on.
    let (s2, meta2) = train("9k", true);
    assert_eq!(s2["learner"]["env_steps_received"], 9000, "{s2}");
    let u2 = meta2["updates"].as_u64().unwrap();
    assert!(u2 > updates, "resumed training updated further: {u2} vs {updates}");
    assert_eq!(meta2["adam_steps"][0].as_u64(), Some(2 * u2), "Adam's step count continued");

    let out =
        run_ok(
            bin("bodyguard")
                .args(["eval", "--controller", "policy", "--checkpoint"])
                .arg(&run)
                .args(["--scenario", "street", "--episodes", "2", "--json"]),
        );
    let rows: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(rows[0]["controller"], "policy (mappo)");
    assert!(rows[0]["avg_rt"].as_f64().unwrap().is_finite());
    // Evaluation draws from the policy with a fixed seed: the same numbers twice.
    let again =
        run_ok(
            bin("bodyguard")
                .args(["eval", "--controller", "policy", "--checkpoint"])
                .arg(&run)
                .args(["--scenario", "street", "--episodes", "2", "--json"]),
        );
    assert_eq!(out, again);
}

#[test]
fn mappo_and_ippo_train_in_serial_mode() {
    let dir = temp_dir("serial-mappo");
    let cfg = tiny_config(&dir, "policy");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, format!("{text}[ppo]\nrollout = 64\nepochs = 2\n")).unwrap();
    for algo in ["mappo", "ippo"] {
        let run = dir.join(algo);
        run_ok(
            bin("bodyguard")
                .args(["train", "--serial", "--algo", algo, "--config"])
                .arg(&cfg)
                .args(["--scenarios", "street", "--budget", "1k", "--quiet", "--no-eval"])
                .arg("--run-dir")
                .arg(&run),
        );
        let meta: Value = serde_json::from_str(
            &std::fs::read_to_string(run.join("checkpoints/latest.json")).unwrap(),
        )
        .unwrap();
        // 1000 env steps: rounds of 64 team steps.
        assert_eq!(meta["algo"], algo);
        assert_eq!(meta["updates"].as_u64(), Some(1000 / 64), "{algo}: {meta}");
    }
}

#[test]
fn swap_changes_the_scenario_of_arriving_transitions() {
    let dir = temp_dir("e2e-swap");
    // QLB drives the actor: the pipeline works without any learned policy.
    let cfg = tiny_config(&dir, "qlb");
    let run = dir.join("run");
    // A generous budget: the test stops the run itself once it has seen what it waits for.
    let child = bin("bodyguard")
        .args(["train", "--config"])
        .arg(&cfg)
        .args(["--actors", "1", "--scenarios", "street", "--budget", "120s", "--quiet"])
        .arg("--run-dir")
        .arg(&run)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Swap once the actor is up and has reported (its control subscriber exists by then).
    wait_for("actor 0's first report", Duration::from_secs(60), || live_actor(&run, 0).is_some());
    let out = run_ok(bin("bodyguard").args(["swap", "--run"]).arg(&run).args([
        "--actor",
        "0",
        "--scenario",
        "shopping-mall",
    ]));
    assert!(out.contains("shopping-mall"), "{out}");
    let mall = |s: Value| s["learner"]["env_steps_by_scenario"]["shopping-mall"].as_u64();
    let took =
        wait_for("shopping-mall transitions at the learner", Duration::from_secs(60), || {
            live_summary(&run).and_then(mall).unwrap_or(0) > 0
        });
    eprintln!(
        "measured: first shopping-mall rows counted {:.1} s after the swap",
        took.as_secs_f64()
    );
    kill(child.id() as i64, libc::SIGINT);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.contains("interrupted"), "{}: {err}", out.status);
    let s = summary(&run);
    let by = &s["learner"]["env_steps_by_scenario"];
    assert!(by["street"].as_u64().unwrap() > 0, "{s}");
    assert!(by["shopping-mall"].as_u64().unwrap() > 0, "no transitions after the swap: {s}");
    assert_eq!(s["actors"][0]["scenarios"], serde_json::json!(["shopping-mall"]));
}

#[test]
fn a_warm_start_begins_from_the_source_run_s_networks() {
    // `--init-from RUN` (`[learn] init_from`): the new run's learner starts from RUN's
    // trained networks, distributed and serial. With updates held off (learning_starts
    // beyond the budget) the new run's checkpoint is exactly the source's actors, on
    // counters of its own.
    use bodyguard_shared::checkpoint::read_actor;
    let dir = temp_dir("e2e-init");
    let cfg = tiny_config(&dir, "policy");
    let src = dir.join("source");
    let train = |cfg: &Path, run: &Path, budget: &str, extra: &[&str]| {
        let mut cmd = bin("bodyguard");
        cmd.arg("train").arg("--config").arg(cfg).args(["--scenarios", "street"]);
        run_ok(
            cmd.args(extra)
                .args(["--budget", budget, "--quiet", "--no-eval", "--run-dir"])
                .arg(run),
        )
    };
    train(&cfg, &src, "3000", &["--actors", "2"]);
    let (src_meta, src_actor) = read_actor(&src).unwrap();
    assert!(src_meta.updates > 0, "the source trained");
    let held = dir.join("held.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&held, text.replace("learning_starts = 256", "learning_starts = 1000000"))
        .unwrap();
    let from = src.display().to_string();
    for serial in [false, true] {
        let run = dir.join(if serial { "serial" } else { "distributed" });
        let mode: &[&str] = if serial { &["--serial"] } else { &["--actors", "2"] };
        train(&held, &run, "600", &[mode, &["--init-from", &from]].concat());
        let (meta, actor) = read_actor(&run).unwrap();
        assert_eq!(meta.updates, 0, "no update ran: serial {serial}");
        assert!(meta.env_steps >= 600, "{}", meta.env_steps);
        assert_eq!(actor, src_actor, "the source's actors: serial {serial}");
        let recorded = std::fs::read_to_string(run.join("config.toml")).unwrap();
        let abs = src.canonicalize().unwrap().display().to_string();
        assert!(recorded.contains(&format!("init_from = \"{abs}\"")), "{recorded}");
    }
    // A source that is not a run, or of another layout, is refused before anything starts.
    let fail = |cfg: &Path, from: &str, needle: &str| {
        let run = dir.join("refused");
        let out = bin("bodyguard")
            .arg("train")
            .arg("--config")
            .arg(cfg)
            .args(["--serial", "--budget", "600", "--init-from", from, "--run-dir"])
            .arg(&run)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{from} should be refused");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "stderr lacks {needle:?}: {err}");
        assert!(!run.exists(), "nothing made");
    };
    let missing = dir.join("nothing").display().to_string();
    fail(&held, &missing, "init_from");
    let wide = dir.join("wide.toml");
    std::fs::write(&wide, text.replace("hidden = 16", "hidden = 32")).unwrap();
    fail(&wide, &from, "cannot initialise from");
}

#[test]
fn a_cloning_teacher_is_another_run_s_actor_loaded_by_the_learner() {
    // `[learn.bc_policy]`: the learner process loads the frozen actor of another run as the
    // cloning teacher of the scenarios named; the run's config.toml records its absolute
    // path; a teacher that is not a run is refused before anything starts.
    use bodyguard_shared::checkpoint::read_actor;
    let dir = temp_dir("e2e-teacher");
    let cfg = tiny_config(&dir, "policy");
    let teacher = dir.join("teacher");
    let train = |cfg: &Path, run: &Path| {
        bin("bodyguard")
            .arg("train")
            .arg("--config")
            .arg(cfg)
            .args(["--scenarios", "street,shopping-mall", "--actors", "2", "--budget", "3000"])
            .args(["--quiet", "--no-eval", "--run-dir"])
            .arg(run)
            .output()
            .unwrap()
    };
    assert!(train(&cfg, &teacher).status.success());
    let with_teacher = |name: &str, from: &Path| {
        let p = dir.join(name);
        let text = std::fs::read_to_string(&cfg).unwrap()
            + &format!(
                "[learn.bc_policy]\ncheckpoint = \"{}\"\nscenarios = [\"street\"]\n",
                from.display()
            );
        std::fs::write(&p, text).unwrap();
        p
    };
    let student = dir.join("student");
    let out = train(&with_teacher("student.toml", &teacher), &student);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (meta, _) = read_actor(&student).unwrap();
    assert!(meta.updates > 0, "the student trained with its teacher");
    let log = std::fs::read_to_string(student.join("logs").join("learner.log")).unwrap();
    assert!(log.contains("cloning teacher of [\"street\"]"), "{log}");
    let recorded = std::fs::read_to_string(student.join("config.toml")).unwrap();
    let abs = teacher.canonicalize().unwrap().display().to_string();
    assert!(recorded.contains(&format!("checkpoint = \"{abs}\"")), "{recorded}");
    let refused = dir.join("refused");
    let out = train(&with_teacher("missing.toml", &dir.join("nothing")), &refused);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("[learn.bc_policy] checkpoint"), "{err}");
    assert!(err.contains("no checkpoint in"), "{err}");
    assert!(!refused.exists(), "nothing made");
}

#[test]
fn a_teacher_stage_trains_mappo_first_and_the_student_clones_it_and_resumes() {
    // `[teacher]`: one `train` trains a universal MAPPO team into RUN/teacher/, compares it
    // with QLB (pick.json), then the run itself clones it; `--resume` continues the student
    // without training the teacher again.
    use bodyguard_shared::checkpoint::read_actor;
    let dir = temp_dir("e2e-pipeline");
    let cfg = tiny_config(&dir, "policy");
    let text = std::fs::read_to_string(&cfg).unwrap();
    let extra = "[ppo]\nrollout = 64\nepochs = 2\n[teacher]\npick = false\npick_episodes = 2\n";
    std::fs::write(&cfg, text + extra).unwrap();
    let run = dir.join("run");
    let out = bin("bodyguard")
        .args(["train", "--config"])
        .arg(&cfg)
        .args(["--scenarios", "street,shopping-mall", "--actors", "2", "--budget", "3000"])
        .args(["--teacher", "mappo", "--teacher-budget", "2000", "--no-eval", "--run-dir"])
        .arg(&run)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let teacher = run.join("teacher");
    let (tmeta, _) = read_actor(&teacher).unwrap();
    assert_eq!(tmeta.algo, "mappo");
    assert!(tmeta.updates > 0, "the teacher trained");
    let t = summary(&teacher);
    assert!(t["learner"]["env_steps_received"].as_u64().unwrap() >= 2000, "{t}");
    // Compared with QLB on both scenarios, reported, and (pick = false) cloned on both.
    let pick: Value =
        serde_json::from_str(&std::fs::read_to_string(teacher.join("pick.json")).unwrap()).unwrap();
    assert_eq!(pick["rows"].as_array().unwrap().len(), 2, "{pick}");
    assert!(pick["rows"][0]["qlb_rt"].as_f64().unwrap() >= 0.0, "{pick}");
    assert_eq!(pick["cloned"], serde_json::json!(["street", "shopping-mall"]), "{pick}");
    assert!(err.contains("clones the teacher"), "{err}");
    // The student: MAUPG on its own budget, cloning the teacher's actor.
    let (smeta, _) = read_actor(&run).unwrap();
    assert_eq!(smeta.algo, "maupg");
    assert!(smeta.updates > 0, "the student trained");
    let recorded = std::fs::read_to_string(run.join("config.toml")).unwrap();
    let abs = teacher.canonicalize().unwrap().display().to_string();
    assert!(recorded.contains(&format!("checkpoint = \"{abs}\"")), "{recorded}");
    assert!(recorded.contains("budget = \"2k\""), "the plan is recorded: {recorded}");
    let log = std::fs::read_to_string(run.join("logs").join("learner.log")).unwrap();
    assert!(log.contains("cloning teacher of"), "{log}");
    let steps = |d: &Path| summary(d)["learner"]["env_steps_received"].as_u64().unwrap();
    assert!(steps(&run) >= 3000);
    // Resumed with a longer budget: the student continues; the teacher is not touched.
    let teacher_steps = steps(&teacher);
    let out = bin("bodyguard")
        .args(["train", "--resume"])
        .arg(&run)
        .args(["--budget", "5000", "--quiet", "--no-eval"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(steps(&run) >= 5000);
    assert_eq!(steps(&teacher), teacher_steps);
    // Resumed with its budget already spent (as a teacher whose pick was lost is): it stops at
    // once, before its learner reports, and its summary still says what it trained.
    let out = bin("bodyguard")
        .args(["train", "--resume"])
        .arg(&teacher)
        .args(["--budget", "1s", "--quiet", "--no-eval"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // (What its checkpoint holds: the summary before counted rows that arrived past the budget.)
    let (kept, _) = read_actor(&teacher).unwrap();
    assert!(kept.env_steps >= 2000, "{kept:?}");
    assert_eq!(steps(&teacher), kept.env_steps, "{}", summary(&teacher));
    let by = &summary(&teacher)["learner"]["env_steps_by_scenario"];
    assert!(by["street"].as_u64().unwrap() > 0, "{by}");
    // A teacher stage cannot run serially; refused before anything is made.
    let serial = dir.join("serial");
    let out = bin("bodyguard")
        .args(["train", "--config"])
        .arg(&cfg)
        .args(["--teacher", "mappo", "--budget", "3000", "--serial", "--run-dir"])
        .arg(&serial)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("drop --serial"), "{err}");
    assert!(!serial.exists());
}

#[test]
fn bad_training_input_is_refused_with_a_clear_error() {
    let dir = temp_dir("e2e-bad");
    let fail = |args: &[&str], needle: &str| {
        let out = bin("bodyguard").args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: stderr lacks {needle:?}: {err}");
    };
    let run = dir.join("r").display().to_string();
    fail(&["train", "--algo", "ppo", "--run-dir", &run], "unknown algorithm `ppo`");
    fail(&["train", "--scenarios", "mall", "--run-dir", &run], "unknown scenario `mall`");
    fail(&["train", "--actors", "0", "--run-dir", &run], "actors");
    fail(&["train", "--budget", "soon", "--run-dir", &run], "budget");
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[learn]\nlearning_rate = 0.1\n").unwrap();
    fail(&["train", "--config", cfg.to_str().unwrap(), "--run-dir", &run], "learning_rate");
    fail(&["eval", "--controller", "policy"], "--checkpoint");
    fail(&["eval", "--acting", "greedy"], "unknown acting `greedy`; valid: mean, sample");
    let missing = dir.join("nothing").display().to_string();
    fail(&["eval", "--controller", "policy", "--checkpoint", &missing], "no checkpoint");
    // A corrupt checkpoint is named as such.
    let ck = dir.join("corrupt/checkpoints");
    std::fs::create_dir_all(&ck).unwrap();
    std::fs::write(ck.join("latest.json"), "{not json").unwrap();
    let corrupt = dir.join("corrupt").display().to_string();
    fail(&["eval", "--controller", "policy", "--checkpoint", &corrupt], "corrupt checkpoint");
    fail(&["swap", "--run", &missing, "--actor", "0", "--scenario", "street"], "run_id");
}

/// The learner learns what it is taught: rung (a) of the learnability ladder, through the
/// real `experiment ladder` command. Ring-keeping alone (alpha = 0: the reward is the
/// individual term, -beta * [guard outside 0.2 <= d <= 0.4]) is the one signal that does not
/// depend on luck: at 200k env steps of serial MADDPG the guards hold the ring >= 90% of the
/// time (seeds 1-3 of a screen: 0.96-0.99; 0.87 at 100k), where random guards and the
/// untrained policy manage 9% and 15%. That keeps bystanders away (they freeze near a
/// guard), so RT falls well below random's too.
///
/// Not asserted: beating random on the full reward at this budget (rung (c)); that gap is
/// the lab notebook's (docs/experiments).
#[test]
fn the_ladder_s_first_rung_passes() {
    let dir = temp_dir("ladder");
    let cfg = dir.join("fast.toml");
    std::fs::write(
        &cfg,
        "envs_per_actor = 8\n[learn]\nbatch_size = 256\nlearning_starts = 4096\n\
         replay_ratio = 4.0\n",
    )
    .unwrap();
    let out = run_ok(
        bin("bodyguard")
            .args(["experiment", "ladder", "--rungs", "a", "--scenario", "pie-in-the-face"])
            .args(["--budget", "200k", "--seed", "3", "--episodes", "40", "--json", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(dir.join("ladder")),
    );
    let report: Value = serde_json::from_str(&out).unwrap();
    let saved: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ladder/ladder.json")).unwrap())
            .unwrap();
    assert_eq!(report, saved, "ladder.json keeps what was printed");
    let rung = &report["rungs"][0];
    assert_eq!(rung["rung"], "a");
    // The rung really trained with the team term off, as MADDPG on the one scenario.
    let used = std::fs::read_to_string(dir.join("ladder/a/run/config.toml")).unwrap();
    assert!(used.contains("alpha = 0.0") && used.contains("algo = \"maddpg\""), "{used}");
    let rows = rung["rows"].as_array().unwrap();
    let get = |c: &str| rows.iter().find(|r| r["controller"] == c).unwrap();
    let (p, r) = (get("maddpg"), get("random"));
    let f = |row: &Value, k: &str| row[k].as_f64().unwrap();
    assert!(rung["passed"].as_bool().unwrap(), "rung (a) failed: {}", rung["measured"]);
    assert!(f(p, "ring_frac") >= 0.9, "the verdict follows the rows: {p}");
    assert!(
        f(p, "avg_rt") + f(p, "avg_rt_ci95") < f(r, "avg_rt") - f(r, "avg_rt_ci95"),
        "policy {p} vs random {r}"
    );
}

/// `experiment probe` reads a trained run's critics: one row per scenario and driver, its
/// shares in [0, 1], and a Monte Carlo check on every guard at the steps it names. A MAPPO run
/// (a value function, no Q(s, a)) and a directory without a run are refused by name.
#[test]
fn the_critic_probe_reads_a_maupg_run_and_refuses_what_has_no_critic() {
    let dir = temp_dir("probe");
    let cfg = tiny_config(&dir, "policy");
    let train = |algo: &str, run: &Path| {
        run_ok(
            bin("bodyguard")
                .args(["train", "--serial", "--algo", algo, "--config"])
                .arg(&cfg)
                .args(["--scenarios", "street,pie-in-the-face", "--budget", "2k", "--quiet"])
                .arg("--no-eval")
                .arg("--run-dir")
                .arg(run),
        )
    };
    let run = dir.join("maupg");
    train("maupg", &run);
    let probe = |run: &Path, extra: &[&str]| {
        let mut c = bin("bodyguard");
        c.args(["experiment", "probe", "--run"]).arg(run);
        c.args(["--episodes", "2", "--every", "10", "--mc-every", "20", "--mc-horizon", "8"]);
        c.args(extra);
        c
    };
    let rows: Value = serde_json::from_str(&run_ok(&mut probe(&run, &["--json"]))).unwrap();
    let rows = rows.as_array().unwrap();
    // The run's two scenarios, QLB then the policy driving each.
    let names: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r["scenario"].as_str().unwrap(), r["driver"].as_str().unwrap()))
        .collect();
    assert_eq!(
        names,
        [
            ("street", "qlb"),
            ("street", "policy"),
            ("pie-in-the-face", "qlb"),
            ("pie-in-the-face", "policy")
        ]
    );
    for r in rows {
        // Episodes of at most 60 steps (the run's sim): steps 0, 10, .., 50 of 2 episodes, 4
        // guards; the Monte Carlo check at steps 0, 20, 40 (fewer where the VIP arrives).
        let (n, mc) = (r["samples"].as_u64().unwrap(), r["mc_samples"].as_u64().unwrap());
        assert!((8..=2 * 6 * 4).contains(&n) && (8..=2 * 3 * 4).contains(&mc), "{r}");
        assert_eq!(n % 4 + mc % 4, 0, "every guard of a probed step: {r}");
        for k in ["prefer_qlb", "prefer_random", "towards_qlb", "prefer_and_towards"] {
            let v = r[k].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&v), "{k} = {v}");
        }
        for k in ["cos_qlb", "mc_sign_agree", "mc_corr", "mc_reliability"] {
            let v = r[k].as_f64().unwrap();
            assert!((-1.0..=1.0).contains(&v), "{k} = {v}");
        }
        assert!(r["mc_dq_ci"].as_f64().unwrap() >= 0.0);
        assert!(r["q_pi"].as_f64().unwrap().is_finite());
    }
    // The same seed gives the same numbers; the table names its columns.
    let again: Value = serde_json::from_str(&run_ok(&mut probe(&run, &["--json"]))).unwrap();
    assert_eq!(rows, again.as_array().unwrap());
    let table = run_ok(&mut probe(&run, &["--driver", "qlb", "--scenarios", "street"]));
    assert!(table.contains("prefers QLB's move") && table.contains("MC reliability"), "{table}");
    assert_eq!(table.lines().count(), 3, "one row: {table}");

    let fails = |mut c: std::process::Command, needle: &str| {
        let out = c.output().unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "stderr lacks {needle:?}: {err}");
    };
    let mappo = dir.join("mappo");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, format!("{text}[ppo]\nrollout = 64\nepochs = 2\n")).unwrap();
    train("mappo", &mappo);
    fails(probe(&mappo, &[]), "value function");
    fails(probe(&dir.join("nothing"), &[]), "config.toml");
    let mut odd = bin("bodyguard");
    odd.args(["experiment", "probe", "--every", "7", "--run"]).arg(&run);
    fails(odd, "must be a multiple of --every (7)");
    fails(probe(&run, &["--driver", "me"]), "unknown driver `me`");
}
