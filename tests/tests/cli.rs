//! End-to-end: the real `bodyguard` binary, spawned as a user would.

use bodyguard_tests::{bin, run_ok, temp_dir};
use std::process::Command;

#[test]
fn eval_json_has_one_row_per_scenario_and_controller_with_the_documented_keys() {
    let out = run_ok(bin("bodyguard").args([
        "eval",
        "--controller",
        "qlb,none",
        "--scenario",
        "street,pie-in-the-face",
        "--episodes",
        "3",
        "--json",
    ]));
    let rows: serde_json::Value = serde_json::from_str(&out).expect("valid JSON");
    let rows = rows.as_array().expect("array");
    assert_eq!(rows.len(), 4);
    let keys = [
        "scenario",
        "controller",
        "episodes",
        "ci_units",
        "avg_rt",
        "avg_rt_ci95",
        "avg_tt",
        "goal_reached",
        "mean_len",
        "ring_frac",
        "cover_frac",
        "mean_guard_dist",
        "mean_return",
        "mean_return_ci95",
    ];
    for r in rows {
        let obj = r.as_object().expect("object");
        assert_eq!(obj.len(), keys.len());
        for k in keys {
            assert!(obj.contains_key(k), "missing {k} in {r}");
        }
        assert_eq!(r["episodes"], 3);
        assert_eq!(r["ci_units"], 3, "random layouts: the CI is over the episodes");
        let rt = r["avg_rt"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&rt));
    }
    assert_eq!(rows[0]["scenario"], "street");
    assert_eq!(rows[0]["controller"], "qlb");
    assert_eq!(rows[1]["controller"], "none");
    assert_eq!(rows[1]["avg_rt"], rows[1]["avg_tt"], "no bodyguards: RT = TT");
    assert_eq!(rows[1]["cover_frac"], 0.0, "no bodyguards cover nothing");
    assert_eq!(rows[1]["ring_frac"], 0.0);
    for r in [&rows[0], &rows[2]] {
        let cover = r["cover_frac"].as_f64().unwrap();
        assert!(cover > 0.0 && cover <= 1.0, "QLB screens: {r}");
        let ring = r["ring_frac"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&ring), "{r}");
    }
    assert_eq!(rows[3]["scenario"], "pie-in-the-face");
}

#[test]
fn eval_is_reproducible_from_its_seed() {
    let args = ["eval", "--controller", "random", "--scenario", "shopping-mall", "--episodes", "4"];
    let a = run_ok(bin("bodyguard").args(args).args(["--seed", "5", "--json"]));
    let b = run_ok(bin("bodyguard").args(args).args(["--seed", "5", "--json"]));
    let c = run_ok(bin("bodyguard").args(args).args(["--seed", "6", "--json"]));
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn eval_layouts_overrides_the_simulators_layouts() {
    let dir = temp_dir("eval-layouts");
    let sim = dir.join("sim.toml");
    std::fs::write(&sim, "layouts = 3\nmax_steps = 60\n").expect("write");
    let plain = dir.join("plain.toml");
    std::fs::write(&plain, "max_steps = 60\n").expect("write");
    let args = ["eval", "--controller", "qlb", "--scenario", "street", "--episodes", "6"];
    let json = |extra: &[&str]| -> serde_json::Value {
        let out = run_ok(bin("bodyguard").args(args).args(extra).arg("--json"));
        serde_json::from_str::<serde_json::Value>(&out).expect("valid JSON")[0].clone()
    };
    let from_file = json(&["--config", sim.to_str().unwrap()]);
    let from_flag = json(&["--config", plain.to_str().unwrap(), "--layouts", "3"]);
    assert_eq!(from_file["ci_units"], 3, "6 episodes replay 3 layouts: {from_file}");
    assert_eq!(from_flag, from_file, "--layouts 3 is `layouts = 3`");
    let random = json(&["--config", sim.to_str().unwrap(), "--layouts", "0"]);
    assert_eq!(random["ci_units"], 6, "--layouts 0: a new layout every episode: {random}");
    assert_eq!(random, json(&["--config", plain.to_str().unwrap()]));
}

#[test]
fn table_output_names_every_scenario() {
    let out = run_ok(bin("bodyguard").args(["eval", "--episodes", "1"]));
    for s in ["random-landmark", "shopping-mall", "street", "pie-in-the-face"] {
        assert!(out.contains(s), "{out}");
    }
    assert!(out.contains("avg RT (95% CI)"));
}

fn fails_with(cmd: &mut Command, needles: &[&str]) {
    let out = cmd.output().expect("spawn");
    assert!(!out.status.success(), "should fail");
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
}

#[test]
fn bad_input_gets_a_clear_error() {
    fails_with(
        bin("bodyguard").args(["eval", "--scenario", "mall"]),
        &[
            "unknown scenario `mall`",
            "random-landmark",
            "shopping-mall",
            "street",
            "pie-in-the-face",
        ],
    );
    fails_with(bin("bodyguard").args(["eval", "--controller", "qbl"]), &["unknown controller"]);
    fails_with(bin("bodyguard").args(["eval", "--episodes", "0"]), &["--episodes"]);
    let dir = temp_dir("badcfg");
    let cfg = dir.join("sim.toml");
    std::fs::write(&cfg, "max_stepz = 10\n").unwrap();
    fails_with(bin("bodyguard").args(["eval", "--config"]).arg(&cfg), &["max_stepz"]);
    fails_with(
        bin("bodyguard").args(["eval", "--config"]).arg(dir.join("missing.toml")),
        &["cannot read config file"],
    );
}

#[test]
fn config_file_changes_the_simulation() {
    let dir = temp_dir("cfg");
    let cfg = dir.join("sim.toml");
    std::fs::write(&cfg, "max_steps = 20\n").unwrap();
    let out = run_ok(
        bin("bodyguard")
            .args(["eval", "--scenario", "street", "--episodes", "2", "--json", "--config"])
            .arg(&cfg),
    );
    let rows: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(rows[0]["mean_len"], 20.0);
}

#[test]
fn render_writes_an_animated_gif() {
    let dir = temp_dir("render");
    let gif = dir.join("pie.gif");
    let out = run_ok(
        bin("bodyguard")
            .args(["render", "--scenario", "pie-in-the-face", "--seed", "2", "--every", "10"])
            .arg("--out")
            .arg(&gif),
    );
    assert!(out.contains("frames"), "{out}");
    let bytes = std::fs::read(&gif).unwrap();
    assert_eq!(&bytes[..6], b"GIF89a");
    // Several image descriptors (0x2C after a graphic control extension) = an animation.
    let frames = bytes.windows(2).filter(|w| w == &[0x00, 0x2C]).count();
    assert!(frames > 5, "only {frames} frames");
}

#[test]
fn bench_sim_emits_the_documented_json() {
    let out = run_ok(bin("bodyguard").args([
        "bench",
        "sim",
        "--envs",
        "2",
        "--steps",
        "20",
        "--scenario",
        "all",
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let rows = v["sim"]["scenarios"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for r in rows {
        assert!(r["env_steps_per_s"].as_f64().unwrap() > 0.0);
        assert!(r["bare_rapier_env_steps_per_s"].as_f64().unwrap() > 0.0);
        let split = r["split"].as_object().unwrap();
        for k in ["physics", "behaviours", "observation_threat_reward", "controller"] {
            assert!(split.contains_key(k), "{k}");
        }
        let total: f64 = split.values().map(|x| x.as_f64().unwrap()).sum();
        assert!((total - 1.0).abs() < 1e-9);
    }
}

#[test]
fn bench_all_runs_every_part_and_emits_one_json_object() {
    let dir = temp_dir("bench-all");
    let out =
        run_ok(bin("bodyguard").args(["bench", "all", "--quick", "--json", "--out"]).arg(&dir));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    for k in ["sim", "actor", "ipc", "learner", "e2e"] {
        assert!(v[k].is_object(), "no {k}: {v}");
        assert!(v[k]["unit"].as_str().is_some_and(|u| !u.is_empty()), "{k} names its unit");
    }
    let f = v["actor"]["publish_fraction"].as_f64().unwrap();
    assert!(f > 0.0 && f < 1.0, "{f}");
    assert!(v["learner"]["batched_updates_per_s"].as_f64().unwrap() > 0.0);
    assert!(v["learner"]["per_agent_loop_updates_per_s"].as_f64().unwrap() > 0.0);
    let blas = &v["learner"]["blas"];
    assert!(blas["libraries"].as_array().is_some_and(|l| !l.is_empty()), "{blas}");
    for r in v["e2e"]["runs"].as_array().unwrap() {
        assert!(r["env_steps_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["max_actor_rss_mb"].as_f64().unwrap() > 0.0, "RSS is read: {r}");
        let u = r["learner_update_fraction"].as_f64().unwrap();
        let parts = r["learner_time_fractions"].as_object().unwrap();
        let sum: f64 = parts.values().map(|v| v.as_f64().unwrap()).sum();
        assert!((sum - 1.0).abs() < 0.02, "the learner's uptime adds up: {parts:?}");
        assert!(parts["updates"].as_f64().unwrap() > 0.0, "{parts:?}");
        assert!(parts.contains_key("waiting_for_data"), "{parts:?}");
        assert!((0.0..=1.0).contains(&u), "the learner's share of the run in updates: {r}");
    }
    assert!(v["e2e"]["serial"]["env_steps_per_s"].as_f64().unwrap() > 0.0);
    assert!(v["ipc"]["throughput"][2]["transitions_per_s"].as_f64().unwrap() > 0.0);
    assert!(dir.join("bench.json").exists() && dir.join("scaling.png").exists());
    // One part alone prints the same object with only that part in it.
    let out = run_ok(bin("bodyguard").args(["bench", "learner", "--quick", "--json"]));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["learner"].is_object() && v.get("sim").is_none() && v.get("e2e").is_none());
    // MAPPO's round beside MADDPG's update, with its counted work and roofline.
    let m = &v["learner"]["mappo"];
    for k in ["team_steps_per_s", "achieved_gflop_per_s", "fraction_of_roofline"] {
        assert!(m[k].as_f64().unwrap() > 0.0, "{k}: {m}");
    }
    assert!(m["roofline_gflop_per_s"]["fp32"].as_f64().unwrap() > 0.0, "{m}");
    // The cloning updates ran: towards QLB, and with a learned teacher on a quarter of the rows.
    for k in ["qlb", "bc_teacher"] {
        assert!(v["learner"]["cloning_update_ms"][k].as_f64().unwrap() > 0.0, "{k}: {v}");
    }
}

#[test]
fn the_paper_experiment_runs_small_resumes_and_reports() {
    let dir = temp_dir("paper");
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "# tiny: for the test\nenvs_per_actor = 2\ncheckpoint_every_s = 1.0\n[learn]\n\
         batch_size = 64\nlearning_starts = 256\nreplay_ratio = 1.0\nhidden = 16\n\
         [ppo]\nrollout = 256\nepochs = 2\n[sim]\nmax_steps = 40\n\
         [teacher]\nalgo = \"mappo\"\nbudget = \"2000\"\npick = false\npick_episodes = 4\n",
    )
    .unwrap();
    let out = dir.join("exp");
    let run = |extra: &[&str]| {
        let o = bin("bodyguard")
            .args(["experiment", "paper", "--seeds", "1", "--budget-per-run", "1500"])
            .args(["--episodes", "2", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (ok, err) = run(&[]);
    assert!(ok, "{err}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "Experiment 1",
        "Experiment 2",
        "`learn.hidden`",
        "tiny: for the test",
        "beside QLB",
        "MAPPO < QLB",
        "universal MAPPO",
        "Aggregates over seeds and scenarios (rliable's statistics)",
        "P(MAUPG > MADDPG (OWN)) = ",
        "P(MAUPG > QLB) = ",
        "## Headline",
        "Held-out episodes: 2 per scenario per seed",
        "MAUPG-CLONING",
        "MAUPG-REFERENCE",
        "MAUPG - MADDPG (own) [95% CI] | verdict",
        "changes from SPEC",
    ] {
        assert!(report.contains(needle), "report lacks {needle}:\n{report}");
    }
    for png in ["confusion.png", "comparison.png", "learning_curves.png", "frames.png"] {
        assert!(out.join(png).exists(), "{png}");
    }
    // The matched budget rule (the default): each MADDPG run was given as many env steps of
    // its scenario as the same seed's MAUPG run received of it.
    assert!(report.contains("budget rule `matched`"), "{report}");
    let maupg: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("runs/maupg-all-seed0/summary.json")).unwrap(),
    )
    .unwrap();
    for sc in bodyguard_shared::SCENARIO_NAMES {
        let n = maupg["learner"]["env_steps_by_scenario"][sc].as_u64().unwrap();
        assert!(n > 0 && n < 1500, "{sc}: {n} of MAUPG's 1500");
        let run = out.join(format!("runs/maddpg-{sc}-seed0/config.toml"));
        let c = bodyguard_shared::TrainConfig::load(&run).unwrap();
        assert_eq!(c.budget, bodyguard_shared::Budget::EnvSteps(n), "{sc}");
    }
    // Each specialist learned its scenario alone, with a MAPPO teacher of its own on it
    // (matched to the env steps of its scenario the MAUPG teacher received): nothing
    // universal was cloned or loaded.
    let maupg_teacher: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("runs/maupg-all-seed0/teacher/summary.json")).unwrap(),
    )
    .unwrap();
    for sc in bodyguard_shared::SCENARIO_NAMES {
        let run = out.join(format!("runs/maddpg-{sc}-seed0"));
        let c = bodyguard_shared::TrainConfig::load(&run.join("config.toml")).unwrap();
        assert_eq!(c.scenarios.to_string(), sc);
        assert!(c.learn.init_from.is_none(), "{sc}");
        if let Some(p) = &c.learn.bc_policy {
            assert_eq!(p.checkpoint, run.join("teacher").canonicalize().unwrap(), "{sc}");
        }
        let t = bodyguard_shared::TrainConfig::load(&run.join("teacher/config.toml")).unwrap();
        assert_eq!((t.algo, t.scenarios.to_string().as_str()), (bodyguard_shared::Algo::Mappo, sc));
        let n = maupg_teacher["learner"]["env_steps_by_scenario"][sc].as_u64().unwrap();
        assert_eq!(t.budget, bodyguard_shared::Budget::EnvSteps(n), "{sc}");
    }
    // The cloning row is the MAUPG student with the critic's term off.
    let cloning =
        bodyguard_shared::TrainConfig::load(&out.join("runs/maupg-cloning-seed0/config.toml"))
            .unwrap();
    assert_eq!(cloning.learn.q_coef, 0.0);
    // 9 runs (MAUPG, 4 MADDPG, the cloning row, MAUPG without a teacher and as SPEC states
    // it, MAPPO) and 12 controllers x 4 scenarios of cells, on the held-out episodes.
    let cells: Vec<_> =
        std::fs::read_dir(out.join("eval/seed0")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(cells.len(), 48);
    let cell: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("eval/seed0/maupg-reference__street.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(cell["eval_seed"].as_u64(), Some(5_000_000_000));
    assert_eq!(cell["episode_rt"].as_array().unwrap().len(), 2);
    let mappo: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("runs/mappo-all-seed0/summary.json")).unwrap(),
    )
    .unwrap();
    assert!(mappo["learner"]["updates"].as_u64().unwrap() >= 1, "MAPPO updated: {mappo}");
    // A rerun repeats nothing; a run whose completion was lost continues from its checkpoint.
    let done = out.join("runs/maupg-all-seed0/done.json");
    std::fs::remove_file(&done).unwrap();
    let cell = out.join("eval/seed0/qlb__street.json");
    let before = std::fs::metadata(&cell).unwrap().modified().unwrap();
    let (ok, err) = run(&[]);
    assert!(ok, "{err}");
    assert!(err.contains("continuing from its checkpoint"), "{err}");
    assert_eq!(err.matches("training on").count(), 0, "nothing trained afresh: {err}");
    assert!(done.exists());
    assert_eq!(std::fs::metadata(&cell).unwrap().modified().unwrap(), before);
    // Other arguments for the same directory are refused, naming the difference.
    let o = bin("bodyguard")
        .args(["experiment", "paper", "--seeds", "1", "--budget-per-run", "2k", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--budget-per-run 1500"));
    let (ok, err) = run(&["--budget-rule", "equal"]);
    assert!(!ok && err.contains("--budget-rule matched (now equal)"), "{err}");
    // The report alone.
    std::fs::remove_file(out.join("report.md")).unwrap();
    run_ok(bin("bodyguard").arg("report").arg(&out));
    assert!(out.join("report.md").exists());
    // And as `experiment report`, the same file from the same results.
    let first = std::fs::read_to_string(out.join("report.md")).unwrap();
    run_ok(bin("bodyguard").args(["experiment", "report"]).arg(&out));
    assert_eq!(std::fs::read_to_string(out.join("report.md")).unwrap(), first);
    // Exported: the same report from the copy, and its teams play without their critics.
    let copy = dir.join("copy");
    run_ok(bin("bodyguard").args(["experiment", "export"]).arg(&out).arg("--to").arg(&copy));
    run_ok(bin("bodyguard").args(["experiment", "report"]).arg(&copy));
    let again = std::fs::read_to_string(copy.join("report.md")).unwrap();
    assert_eq!(again, first, "the exported results make the same report");
    let team = copy.join("runs/maupg-all-seed0");
    let full = std::fs::metadata(out.join("runs/maupg-all-seed0/checkpoints/latest.json"));
    assert!(full.is_ok() && team.join("checkpoints/latest.json").exists());
    let cfg = std::fs::read_to_string(team.join("config.toml")).unwrap();
    assert!(!cfg.contains(&*dir.to_string_lossy()), "no path of this machine: {cfg}");
    let eval = |run: &std::path::Path| {
        run_ok(
            bin("bodyguard")
                .args(["eval", "--controller", "policy", "--scenario", "street"])
                .args(["--episodes", "3", "--seed", "11", "--checkpoint"])
                .arg(run),
        )
    };
    assert_eq!(eval(&team), eval(&out.join("runs/maupg-all-seed0")));
    // Into an existing directory: refused, nothing touched.
    let o = bin("bodyguard")
        .args(["experiment", "export"])
        .arg(&out)
        .arg("--to")
        .arg(&copy)
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("exists"));
    // Carried on from the copy, as from a fresh clone of committed results: a run missing
    // there trains again from the exported runs it needs (the MAUPG student's config and its
    // teacher's actor), and nothing else trains or is evaluated again.
    std::fs::remove_dir_all(copy.join("runs/maupg-cloning-seed0")).unwrap();
    let cloning_cells: Vec<_> = bodyguard_shared::SCENARIO_NAMES
        .iter()
        .map(|sc| copy.join(format!("eval/seed0/maupg-cloning__{sc}.json")))
        .collect();
    for c in &cloning_cells {
        std::fs::remove_file(c).unwrap();
    }
    let kept = copy.join("eval/seed0/qlb__street.json");
    let before = std::fs::metadata(&kept).unwrap().modified().unwrap();
    let o = bin("bodyguard")
        .args(["experiment", "paper", "--seeds", "1", "--budget-per-run", "1500"])
        .args(["--episodes", "2", "--config"])
        .arg(dir.join("tiny.toml"))
        .arg("--out")
        .arg(&copy)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert_eq!(err.matches("training on").count(), 1, "only the missing run: {err}");
    assert!(err.contains("maupg-cloning seed 0: training"), "{err}");
    assert!(copy.join("runs/maupg-cloning-seed0/done.json").exists());
    assert!(cloning_cells.iter().all(|c| c.exists()), "its cells evaluated again");
    assert_eq!(std::fs::metadata(&kept).unwrap().modified().unwrap(), before);
    let c = bodyguard_shared::TrainConfig::load(&copy.join("runs/maupg-cloning-seed0/config.toml"))
        .unwrap();
    let student =
        bodyguard_shared::TrainConfig::load(&copy.join("runs/maupg-all-seed0/config.toml"))
            .unwrap();
    // Where the MAUPG student cloned its teacher (the tiny pick may choose none), the cloning
    // row clones the exported teacher.
    match (student.learn.bc_policy, c.learn.bc_policy) {
        (None, None) => {}
        (Some(s), Some(p)) => {
            assert_eq!(s.checkpoint, std::path::Path::new("runs/maupg-all-seed0/teacher"));
            assert_eq!(p.checkpoint, copy.join("runs/maupg-all-seed0/teacher"));
        }
        (s, p) => panic!("the cloning row clones what its student cloned: {s:?}, {p:?}"),
    }
}

/// The committed teams of the paper's report play as reported, from a fresh clone with no
/// training: `bodyguard eval` of the committed MAUPG seed-0 team (its actor alone) on its
/// held-out cell's episodes gives that cell's mean residual threat.
#[test]
fn a_committed_team_replays_its_reported_cell() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let exp = root.join("docs/results/paper");
    let path = exp.join("eval/seed0/maupg__shopping-mall.json");
    let cell: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let (n, seed) = (cell["episodes"].as_u64().unwrap(), cell["eval_seed"].as_u64().unwrap());
    let out = run_ok(
        bin("bodyguard")
            .args(["eval", "--controller", "policy", "--scenario", "shopping-mall", "--json"])
            .args(["--episodes", &n.to_string(), "--seed", &seed.to_string(), "--checkpoint"])
            .arg(exp.join("runs/maupg-all-seed0")),
    );
    let rows: serde_json::Value = serde_json::from_str(&out).unwrap();
    let (got, want) = (rows[0]["avg_rt"].as_f64().unwrap(), cell["avg_rt"].as_f64().unwrap());
    assert!((got - want).abs() <= 1e-9 * want.abs().max(1e-12), "{got} against {want}");
}
