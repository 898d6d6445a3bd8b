//! `bodyguard compare` end to end: two methods of tiny serial runs on two scenarios. Its cells
//! are `bodyguard eval`'s rows on the same episodes, its scores normalise them between no
//! bodyguards and QLB as `eval` measures those, and it writes marl-eval's raw layout and the
//! profile figure.

use bodyguard_tests::{bin, json, run_ok, temp_dir};
use serde_json::Value;
use std::path::Path;

fn train(dir: &Path, name: &str, seed: u64) -> std::path::PathBuf {
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "algo = \"maddpg\"\nscenarios = \"street,pie-in-the-face\"\n[teacher]\nalgo = \"none\"\n\
         [learn]\nbatch_size = 64\nlearning_starts = 256\nhidden = 16\n[sim]\nmax_steps = 50\n",
    )
    .unwrap();
    let run = dir.join(name);
    run_ok(
        bin("bodyguard")
            .args(["train", "--serial", "--quiet", "--no-eval", "--budget", "2k", "--seed"])
            .arg(seed.to_string())
            .arg("--config")
            .arg(&cfg)
            .arg("--run-dir")
            .arg(&run),
    );
    run
}

fn eval(dir: &Path, run: Option<&Path>, controller: &str) -> Vec<Value> {
    let mut c = bin("bodyguard");
    c.args(["eval", "--controller", controller, "--scenario", "street,pie-in-the-face"]).args([
        "--episodes",
        "5",
        "--seed",
        "3000000",
        "--json",
    ]);
    match run {
        Some(r) => c.arg("--checkpoint").arg(r),
        // The baselines in the runs' simulator.
        None => {
            let sim = dir.join("sim.toml");
            std::fs::write(&sim, "max_steps = 50\n").unwrap();
            c.arg("--config").arg(sim)
        }
    };
    serde_json::from_str(&run_ok(&mut c)).unwrap()
}

#[test]
fn compare_gives_evals_rows_qlb_normalised_scores_and_marl_eval_json() {
    let dir = temp_dir("compare");
    let (r1, r2) = (train(&dir, "s1", 1), train(&dir, "s2", 2));
    let out = dir.join("cmp");
    let tables = run_ok(
        bin("bodyguard")
            .arg("compare")
            .arg(format!("two={},{}", r1.display(), r2.display()))
            .arg(format!("one={}", r1.display()))
            .args(["--scenario", "street,pie-in-the-face", "--episodes", "5", "--reps", "300"])
            .arg("--out")
            .arg(&out),
    );
    assert!(tables.contains("IQM [95% CI]") && tables.contains("P(two > one)"), "{tables}");
    let c = json(&out.join("compare.json"));
    let (qlb, none) = (eval(&dir, None, "qlb"), eval(&dir, None, "none"));
    let (e1, e2) = (eval(&dir, Some(&r1), "policy"), eval(&dir, Some(&r2), "policy"));
    for (t, scenario) in ["street", "pie-in-the-face"].iter().enumerate() {
        let rt = |rows: &[Value]| rows[t]["avg_rt"].as_f64().unwrap();
        assert_eq!(c["rt"]["two"][0][t].as_f64().unwrap(), rt(&e1), "{scenario}: eval's row");
        assert_eq!(c["rt"]["two"][1][t].as_f64().unwrap(), rt(&e2), "{scenario}: eval's row");
        let want = (rt(&none) - rt(&e1)) / (rt(&none) - rt(&qlb));
        let got = c["scores"]["one"][0][t].as_f64().unwrap();
        assert!((got - want).abs() < 1e-12, "{scenario}: score {got}, from eval's rows {want}");
        let cell = c["cells"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["method"] == "two" && x["scenario"] == *scenario)
            .unwrap();
        assert_eq!(cell["runs"], 2);
        assert!((cell["avg_rt"].as_f64().unwrap() - (rt(&e1) + rt(&e2)) / 2.0).abs() < 1e-12);
        assert_eq!(cell["baseline_rt"].as_f64().unwrap(), rt(&qlb));
        // marl-eval: env -> task -> algorithm -> run -> absolute_metrics, per episode.
        let m = &json(&out.join("marl_eval.json"))["bodyguard"][scenario]["two"]["run_1"];
        assert_eq!(m["absolute_metrics"]["avg_rt"].as_array().unwrap().len(), 5, "{m}");
        assert!(m["step_0"]["step_count"].as_u64().unwrap() >= 2000, "{m}");
    }
    // The same run as its own method: P(one > one-of-two) is about a coin flip, and IQM's
    // interval holds its point.
    for a in c["aggregates"].as_array().unwrap() {
        let iqm = a["iqm"].as_array().unwrap();
        let (p, lo, hi) =
            (iqm[0].as_f64().unwrap(), iqm[1].as_f64().unwrap(), iqm[2].as_f64().unwrap());
        assert!(lo <= p && p <= hi, "{a}");
    }
    let png = std::fs::read(out.join("profile.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // Bad input names the problem.
    let o = bin("bodyguard").args(["compare", "x="]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("NAME=RUN_DIR"));
    let o = bin("bodyguard").arg("compare").arg(dir.join("nowhere")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no checkpoint"), "{err}");
}
