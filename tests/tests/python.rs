//! The Python package (`bodyguard_env`, built from python/ into the virtual environment
//! `target/py` by `deploy/setup.sh`): its own checks (PettingZoo's API and seed tests on
//! every scenario, the VecEnv's arrays, seeding, errors, the GIL), and what it must share
//! with the `bodyguard` binary: evaluation figures (QLB, random, none) bit for bit, error
//! messages, the rendered frames. The Python examples of the book and the benchmark run too.

use bodyguard_tests::{bin, run_ok, temp_dir, venv_python};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

/// The venv's Python, in the workspace root, once `bodyguard_env` imports there.
fn python() -> Command {
    let py = venv_python();
    let probe = Command::new(&py).args(["-c", "import bodyguard_env"]).output().expect("spawn");
    assert!(
        probe.status.success(),
        "bodyguard_env does not import in target/py: run ./deploy/setup.sh (it builds python/ \
         into the virtual environment)\n{}",
        String::from_utf8_lossy(&probe.stderr)
    );
    let mut c = Command::new(py);
    c.current_dir(root());
    c
}

/// Run `cmd`; on failure show both streams (the Python scripts report on stdout).
fn run_script(cmd: &mut Command) -> String {
    let out = cmd.output().expect("spawn");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\n{text}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

fn stderr_of_failing(cmd: &mut Command) -> String {
    let out: Output = cmd.output().expect("spawn");
    assert!(!out.status.success(), "{cmd:?} should have failed");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `python python/tests/check.py`: PettingZoo's `parallel_api_test`, `parallel_seed_test`,
/// `seed_test` and `api_test` on every scenario, and the package's own checks.
#[test]
fn python_package_checks_pass() {
    let out = run_script(python().arg("python/tests/check.py"));
    println!("{out}");
    assert!(out.contains(" passed, 0 failed"), "{out}");
    assert!(out.contains("ok   check_pettingzoo_parallel_api_test_every_scenario"), "{out}");
    assert!(out.contains("ok   check_pettingzoo_seed_tests_every_scenario"), "{out}");
}

/// QLB, random and none evaluated from Python (VecEnv; QLB also through the PettingZoo env
/// and another number of envs) give `bodyguard eval`'s rows exactly, on random layouts and
/// on fixed ones.
#[test]
fn python_evaluation_gives_bodyguard_evals_figures_exactly() {
    let dir = temp_dir("py-eval");
    let rows = run_ok(bin("bodyguard").args([
        "eval",
        "--controller",
        "qlb,random,none",
        "--scenario",
        "all",
        "--episodes",
        "12",
        "--seed",
        "5",
        "--json",
    ]));
    let path = dir.join("rows.json");
    std::fs::write(&path, rows).expect("write rows");
    let out = run_script(python().arg("python/tests/match_eval.py").arg(&path).arg("5"));
    println!("{out}");
    assert!(out.contains("16 passed, 0 failed"), "{out}");
    // The authors' protocol: 12 episodes replay 3 fixed layouts, and both sides summarise
    // them over the 3 layouts.
    let sim = dir.join("fixed.toml");
    std::fs::write(&sim, "layouts = 3\nmax_steps = 100\n").expect("write");
    let rows = run_ok(
        bin("bodyguard")
            .args(["eval", "--controller", "qlb,random,none"])
            .args(["--scenario", "all", "--episodes", "12", "--seed", "5", "--json", "--config"])
            .arg(&sim),
    );
    let parsed: serde_json::Value = serde_json::from_str(&rows).expect("rows");
    assert!(parsed.as_array().unwrap().iter().all(|r| r["ci_units"] == 3), "{rows}");
    std::fs::write(&path, rows).expect("write rows");
    let out = run_script(python().arg("python/tests/match_eval.py").arg(&path).arg("5").arg(&sim));
    println!("{out}");
    assert!(out.contains("16 passed, 0 failed"), "{out}");
}

/// A trained team loaded in Python (`Policy.load`, the same plain-Rust forward as the actors)
/// plays as `bodyguard eval --controller policy` plays it: a MAPPO team and a MAUPG team
/// (with the scenario one-hot, in a simulator of its own), each trained for a few thousand env
/// steps here, with their training draws and with the softmax, and MAUPG as another scenario.
#[test]
fn a_trained_team_loaded_in_python_gives_bodyguard_evals_rows() {
    let dir = temp_dir("py-policy");
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "envs_per_actor = 4\n[learn]\nbatch_size = 64\nlearning_starts = 256\nhidden = 16\n\
         [ppo]\nrollout = 128\nepochs = 2\nminibatches = 2\n[sim]\nmax_steps = 40\n\
         ring_inner = 0.15\n",
    )
    .expect("write");
    let cases: &[(&str, &[&[&str]])] =
        &[("mappo", &[&[], &["mean"]]), ("maupg", &[&[], &["mean"], &["sample", "street"]])];
    for &(algo, actings) in cases {
        let run = dir.join(algo);
        run_ok(
            bin("bodyguard")
                .args(["train", "--serial", "--quiet", "--no-eval", "--teacher", "none"])
                .args(["--algo", algo, "--budget", "3k", "--seed", "4", "--config"])
                .arg(&cfg)
                .arg("--run-dir")
                .arg(&run),
        );
        let meta = std::fs::read_to_string(run.join("checkpoints/latest.json")).expect("meta");
        let meta: serde_json::Value = serde_json::from_str(&meta).expect("meta JSON");
        assert!(meta["updates"].as_u64().unwrap() > 0, "{algo}: no update trained: {meta}");
        for acting in actings {
            let mut eval = bin("bodyguard");
            eval.args(["eval", "--controller", "policy", "--checkpoint"]).arg(&run);
            eval.args(["--scenario", "all", "--episodes", "10", "--seed", "6", "--json"]);
            if let Some(a) = acting.first() {
                eval.args(["--acting", a]);
            }
            if let Some(s) = acting.get(1) {
                eval.args(["--as-scenario", s]);
            }
            let rows = run_ok(&mut eval);
            let path = dir.join(format!("{algo}-{}.json", acting.join("-")));
            std::fs::write(&path, &rows).expect("write rows");
            let mut py = python();
            py.arg("python/tests/match_policy.py").arg(&path).arg("6").arg(&run).args(*acting);
            let out = run_script(&mut py);
            println!("{out}");
            assert!(out.contains("10 passed, 0 failed"), "{algo} {acting:?}: {out}");
        }
    }
}

/// A new user's path: `pip install ./python` into a fresh virtual environment (the package's
/// own maturin build, in the dev profile and a target directory of its own; pip fetches maturin
/// and the package's dependencies), then `Policy.load` on the committed team
/// `teams/maupg-2m-seed1` and `evaluate` give `bodyguard eval --controller policy`'s rows.
#[test]
fn a_fresh_venv_pip_installs_the_package_and_plays_the_committed_team_as_bodyguard_eval() {
    let dir = temp_dir("py-fresh");
    let venv = dir.join("venv");
    run_ok(Command::new("python3").args(["-m", "venv"]).arg(&venv));
    let mut pip = Command::new(venv.join("bin/pip"));
    pip.args(["install", "--quiet", "./python"])
        .current_dir(root())
        .env("MATURIN_PEP517_ARGS", "--profile dev")
        .env("CARGO_TARGET_DIR", root().join("target/pip-venv"));
    // The test build's settings are for the workspace's own build, not this one.
    for var in
        ["RUSTC_WORKSPACE_WRAPPER", "CLIPPY_ARGS", "PYO3_PYTHON", "PYO3_BUILD_EXTENSION_MODULE"]
    {
        pip.env_remove(var);
    }
    run_ok(&mut pip);
    let team = root().join("teams/maupg-2m-seed1");
    let rows = run_ok(
        bin("bodyguard")
            .args(["eval", "--controller", "policy", "--checkpoint"])
            .arg(&team)
            .args(["--scenario", "all", "--episodes", "8", "--seed", "5", "--json"]),
    );
    let path = dir.join("rows.json");
    std::fs::write(&path, rows).expect("write rows");
    // Not from the repository root: the installed package, not python/'s sources.
    let out = run_script(
        Command::new(venv.join("bin/python"))
            .current_dir(&dir)
            .arg(root().join("python/tests/match_policy.py"))
            .arg(&path)
            .arg("5")
            .arg(&team),
    );
    println!("{out}");
    assert!(out.contains("10 passed, 0 failed"), "{out}");
    let origin = run_script(
        Command::new(venv.join("bin/python"))
            .current_dir(&dir)
            .args(["-c", "import bodyguard_env; print(bodyguard_env.__file__)"]),
    );
    assert!(origin.contains(&venv.display().to_string()), "imported from {origin}");
}

/// An unknown scenario and bad config keys or values raise Python exceptions whose
/// messages are the ones the CLI prints.
#[test]
fn python_errors_carry_the_cli_messages() {
    let dir = temp_dir("py-errors");
    let unknown = dir.join("unknown.toml");
    std::fs::write(&unknown, "bogus = 1\n").expect("write");
    let range = dir.join("range.toml");
    std::fs::write(&range, "[street]\nvicsek_eta = -1.0\n").expect("write");
    let script = r#"
import json, sys, bodyguard_env as be
def msg(f):
    try:
        f()
    except ValueError as e:
        return type(e).__name__, str(e)
    raise SystemExit("no error")
print(json.dumps([
    msg(lambda: be.VecEnv("mall", 1)),
    msg(lambda: be.parallel_env("mall")),
    msg(lambda: be.VecEnv("street", 1, config=sys.argv[1])),
    msg(lambda: be.parallel_env("street", config=sys.argv[2])),
    msg(lambda: be.VecEnv("street", 1, config={"street": {"vicsek_eta": -1.0}})),
    msg(lambda: be.VecEnv("street", 1, config={"bogus": 1})),
]))
"#;
    let out = run_script(python().arg("-c").arg(script).arg(&unknown).arg(&range));
    let got: Vec<(String, String)> = serde_json::from_str(&out).expect("JSON");
    let cli = |args: &[&str]| stderr_of_failing(bin("bodyguard").args(args));
    let scenario = cli(&["eval", "--scenario", "mall", "--episodes", "1"]);
    let with_config = |f: &Path| {
        cli(&["eval", "--scenario", "street", "--episodes", "1", "--config", f.to_str().unwrap()])
    };
    let (key, value) = (with_config(&unknown), with_config(&range));
    let want = [
        ("UnknownScenario", &scenario),
        ("UnknownScenario", &scenario),
        ("ConfigError", &key),
        ("ConfigError", &value),
        ("ConfigError", &value),
    ];
    for ((kind, msg), (want_kind, stderr)) in got.iter().zip(want) {
        assert_eq!(kind, want_kind);
        assert!(msg.len() > 20 && stderr.contains(msg.as_str()), "{msg:?} not in CLI's {stderr:?}");
    }
    assert!(scenario.contains("unknown scenario `mall`; valid scenarios: random-landmark"));
    assert!(key.contains("unknown field `bogus`"), "{key}");
    assert!(value.contains("invalid config value `street.vicsek_eta`"), "{value}");
    // A dict has no file name, but the parser's message is the file's.
    let (kind, dict_msg) = &got[5];
    assert_eq!(kind, "ConfigError");
    let tail = |m: &str| m[m.find("unknown field").expect("parser message")..].trim().to_string();
    assert_eq!(tail(dict_msg), tail(&key));
}

/// `render_mode="rgb_array"` frames are the frames of `bodyguard render --every 1`'s GIF.
#[test]
fn python_rgb_frames_are_bodyguard_renders_frames() {
    let dir = temp_dir("py-render");
    for scenario in ["street", "pie-in-the-face"] {
        let gif_path = dir.join(format!("{scenario}.gif"));
        run_ok(
            bin("bodyguard")
                .args(["render", "--scenario", scenario, "--controller", "qlb"])
                .args(["--seed", "2", "--every", "1", "--out", gif_path.to_str().unwrap()]),
        );
        let frames = 30;
        let raw = dir.join(format!("{scenario}.rgb"));
        let script = r#"
import sys, numpy as np, bodyguard_env as be
scenario, n, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
e = be.parallel_env(scenario, seed=2, render_mode="rgb_array", render_label=f"{scenario} qlb")
e.reset()
frames = [e.render()]
while len(frames) < n:
    e.step(be.qlb_actions(e))
    frames.append(e.render())
np.stack(frames).tofile(out)
"#;
        run_script(python().arg("-c").arg(script).arg(scenario).arg(frames.to_string()).arg(&raw));
        let ours = std::fs::read(&raw).expect("frames");
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = opts.read_info(std::fs::File::open(&gif_path).expect("gif")).expect("gif");
        let (w, h) = (dec.width() as usize, dec.height() as usize);
        assert_eq!(ours.len(), frames * w * h * 3, "Python frames are {h}x{w} RGB");
        for (i, want) in ours.chunks_exact(w * h * 3).enumerate() {
            let f = dec.read_next_frame().expect("decode").expect("a frame");
            assert_eq!((f.width as usize, f.height as usize), (w, h));
            let rgb: Vec<u8> = f.buffer.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
            assert!(rgb == want, "{scenario}: frame {i} differs from the GIF's");
        }
    }
}

/// The ```python blocks of the book's Python page (docs/book/src/guide/python.md) and of the
/// README run as they stand.
#[test]
fn the_book_s_python_examples_run() {
    let page = std::fs::read_to_string(root().join("docs/book/src/guide/python.md"))
        .expect("the book's Python page");
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let section = format!("{page}\n{readme}");
    let blocks: Vec<&str> = section
        .split("```python\n")
        .skip(1)
        .map(|b| &b[..b.find("```").expect("closed code block")])
        .collect();
    assert!(
        blocks.len() >= 4,
        "the Python page shows a rollout, a gymnasium-style loop and a team; the README a team"
    );
    for code in blocks {
        let out = run_script(python().arg("-c").arg(code));
        println!("{out}");
    }
}

/// `python/bench.py` runs (tiny sizes; its numbers are for the book's Python page, not for a test).
#[test]
fn python_benchmark_runs() {
    let out = run_script(python().args(["python/bench.py", "--quick", "--json"]));
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 8, "4 scenarios x 2 controllers");
    for r in rows {
        assert!(r["rust_env_steps_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["python_env_steps_per_s"].as_f64().unwrap() > 0.0, "{r}");
    }
}
