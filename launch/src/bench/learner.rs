//! The learner's update, batch 1024, 4 agents, MAUPG layout (obs 41, hidden 64), one libtorch
//! thread as in the learner process: the stacked update (`Maddpg::update`, one `baddbmm` per
//! layer for all agents) against the reference implementation's per-agent loop of the same
//! maths (`PerAgentMaddpg::update`), on the same batches, in the same run; plus sampling.

use super::{Opts, Part};
use anyhow::Result;
use bodyguard_learner::maddpg::Maddpg;
use bodyguard_learner::per_agent::PerAgentMaddpg;
use bodyguard_learner::replay::{Replay, Transition};
use bodyguard_shared::{LearnConfig, NetLayout, ACT_DIM, N_GUARDS, OBS_DIM};
use serde_json::{json, Value};
use std::ffi::CStr;
use std::time::Instant;

/// Which BLAS runs the matrix products, and OpenBLAS's kernel, read from the loaded library.
pub fn blas() -> Value {
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap_or_default();
    let mut libs: Vec<String> = maps
        .lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .filter(|p| p.contains("blas") || p.contains("mkl"))
        .map(String::from)
        .collect();
    libs.sort();
    libs.dedup();
    // SAFETY: dlsym on the global namespace; the symbols, when present, are OpenBLAS's
    // `char *openblas_get_corename(void)` / `openblas_get_config(void)`, returning static
    // NUL-terminated strings.
    let call = |name: &CStr| unsafe {
        let f = libc::dlsym(libc::RTLD_DEFAULT, name.as_ptr());
        if f.is_null() {
            None
        } else {
            let f: extern "C" fn() -> *const libc::c_char = std::mem::transmute(f);
            let s = f();
            (!s.is_null()).then(|| CStr::from_ptr(s).to_string_lossy().into_owned())
        }
    };
    json!({
        "libraries": libs,
        "openblas_core": call(c"openblas_get_corename"),
        "openblas_config": call(c"openblas_get_config"),
        "OPENBLAS_CORETYPE": std::env::var("OPENBLAS_CORETYPE").ok(),
    })
}

fn filled_replay(layout: NetLayout, n: usize) -> Replay {
    let mut r = Replay::new(n, N_GUARDS, layout.obs_dim, ACT_DIM, 0);
    tch::manual_seed(5);
    let o = N_GUARDS * layout.obs_dim;
    for _ in 0..n {
        let obs: Vec<f32> =
            Vec::from(&tch::Tensor::rand(&[o as i64], (tch::Kind::Float, tch::Device::Cpu)));
        r.push(&Transition {
            obs: &obs,
            act: &[0.1; N_GUARDS * ACT_DIM],
            rew: &[-0.1; N_GUARDS],
            next_obs: &obs,
            terminal: false,
            scenario: 0,
        });
    }
    r
}

/// The learner part.
pub fn run(o: Opts) -> Result<Part> {
    bodyguard_learner::init_torch_threads();
    let batch = if o.quick { 64 } else { 1024 };
    let (warm, n) = if o.quick { (1, 3) } else { (3, 40) };
    let layout = NetLayout {
        agents: N_GUARDS,
        obs_dim: OBS_DIM + bodyguard_actor::N_SCENARIOS,
        act_dim: ACT_DIM,
        hidden: 64,
    };
    let cfg = LearnConfig { batch_size: batch, ..LearnConfig::default() };
    let mut replay = filled_replay(layout, if o.quick { 512 } else { 20_000 });
    let mut m = Maddpg::new(layout, cfg.clone(), 0);
    let mut p = PerAgentMaddpg::from_stacked(&m);
    let batches: Vec<_> = (0..warm + n).map(|_| replay.sample(batch)).collect();
    let t = Instant::now();
    for _ in 0..20 {
        let _ = replay.sample(batch);
    }
    let sample_s = t.elapsed().as_secs_f64() / 20.0;
    let time = |f: &mut dyn FnMut(&bodyguard_learner::replay::Batch)| {
        for b in &batches[..warm] {
            f(b);
        }
        let t = Instant::now();
        for b in &batches[warm..] {
            f(b);
        }
        t.elapsed().as_secs_f64() / n as f64
    };
    let stacked = time(&mut |b| {
        m.update(b);
    });
    let per_agent = time(&mut |b| p.update(b));
    let ups = |s: f64| 1.0 / (s + sample_s);
    let table = format!(
        "learner: batch {batch}, 4 agents, obs 41, hidden 64, one thread; update = one critic and one actor step of every agent; transitions sampled/s = updates/s x batch\n\
         stacked update     {:7.2} ms  -> {:6.1} updates/s incl. sampling ({:.0} sampled transitions/s)\n\
         per-agent loop     {:7.2} ms  -> {:6.1} updates/s incl. sampling\n\
         sampling a batch   {:7.2} ms\n\
         stacked / per-agent: {:.2}x\n",
        stacked * 1e3,
        ups(stacked),
        ups(stacked) * batch as f64,
        per_agent * 1e3,
        ups(per_agent),
        sample_s * 1e3,
        per_agent / stacked,
    );
    Ok(Part {
        key: "learner",
        json: json!({
            "unit": "updates per second (one update = one critic and one actor gradient step of all 4 agents on one batch, plus sampling it); sampled transitions per second = updates/s x batch",
            "batch_size": batch,
            "agents": N_GUARDS,
            "hidden": 64,
            "threads": 1,
            "batched_update_ms": stacked * 1e3,
            "per_agent_loop_update_ms": per_agent * 1e3,
            "sample_ms": sample_s * 1e3,
            "batched_updates_per_s": ups(stacked),
            "per_agent_loop_updates_per_s": ups(per_agent),
            "batched_sampled_transitions_per_s": ups(stacked) * batch as f64,
            "speedup": ups(stacked) / ups(per_agent),
            "blas": blas(),
        }),
        table,
    })
}
