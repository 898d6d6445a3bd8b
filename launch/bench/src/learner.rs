//! The learner's update, 4 agents, MAUPG layout (obs 41, hidden 64), one libtorch thread as
//! in the learner process, at batch 256 and 1024 in fp32 and bf16: the stacked update
//! (`Maddpg::update`) against the reference implementation's per-agent loop of the same
//! maths (`PerAgentMaddpg::update`), on the same batches, in the same run; the counted
//! GFLOP per update and the roofline measured in the same run (the update's matrix
//! products as plain GEMMs of the same shapes, in each precision); plus sampling; and universal
//! MAPPO's update round at its defaults, with its own counted GFLOP and roofline.

use super::{Opts, Part};
use anyhow::Result;
use bodyguard_learner::maddpg::{update_flops, update_products, Maddpg};
use bodyguard_learner::per_agent::PerAgentMaddpg;
use bodyguard_learner::precision::{cpu_bf16_flags, resolve, time_bmm};
use bodyguard_learner::replay::{Batch, Replay, Transition};
use bodyguard_shared::{LearnConfig, NetLayout, Precision, ACT_DIM, N_GUARDS};
use serde_json::{json, Value};
use std::collections::BTreeMap;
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

/// `n` random transitions; with `cloning`, each row also carries a teacher's action (as QLB's
/// rides along for `bc_coef`) and the one-hot of scenario `row % 4`, so a `[learn]
/// bc_teacher` finds a quarter of a batch to teach.
fn filled_replay(layout: NetLayout, n: usize, cloning: bool) -> Replay {
    let r = Replay::new(n, N_GUARDS, layout.obs_dim, ACT_DIM, 0);
    let mut r = if cloning { r.with_teacher() } else { r };
    tch::manual_seed(5);
    let o = N_GUARDS * layout.obs_dim;
    let mut teach = [0f32; N_GUARDS * ACT_DIM];
    for a in teach.chunks_exact_mut(ACT_DIM) {
        a[1] = 1.0;
    }
    let teach: &[f32] = if cloning { &teach } else { &[] };
    for row in 0..n {
        let mut obs: Vec<f32> =
            Vec::from(&tch::Tensor::rand(&[o as i64], (tch::Kind::Float, tch::Device::Cpu)));
        if cloning {
            for g in obs.chunks_exact_mut(layout.obs_dim) {
                bodyguard_actor::scenario::write_onehot(g, row % bodyguard_actor::N_SCENARIOS);
            }
        }
        r.push(&Transition {
            obs: &obs,
            act: &[0.1; N_GUARDS * ACT_DIM],
            rew: &[-0.1; N_GUARDS],
            ind: &[],
            teach,
            next_obs: &obs,
            terminal: false,
            scenario: (row % bodyguard_actor::N_SCENARIOS) as u8,
        });
    }
    r
}

/// Seconds for the matrix products of one update alone (`update_products`), each timed
/// as a plain batched GEMM of its shape on random data in `kind`: the roofline an update
/// of these shapes could reach on this core.
fn products_seconds(layout: &NetLayout, batch: i64, kind: tch::Kind, reps: usize) -> f64 {
    let a = layout.agents as i64;
    let od = a * layout.obs_dim as i64;
    let h = layout.hidden as i64;
    update_products(layout)
        .iter()
        .map(|&(k, n, times)| {
            let (k, n) = (k as i64, n as i64);
            let s = if k == od && n == h {
                // The observation part runs as one [B, A*D] x [A*D, A*H] product for all
                // agents; it is listed per agent.
                let x = tch::Tensor::rand(&[batch, od], (tch::Kind::Float, tch::Device::Cpu));
                let w = tch::Tensor::rand(&[od, a * h], (tch::Kind::Float, tch::Device::Cpu));
                let (x, w) = (x.to_kind(kind), w.to_kind(kind));
                let t = Instant::now();
                for _ in 0..reps {
                    let _ = x.mm(&w);
                }
                t.elapsed().as_secs_f64() / reps as f64 / a as f64
            } else {
                time_bmm(kind, batch, k, n, reps) / a as f64
            };
            s * times as f64 * a as f64
        })
        .sum()
}

/// Universal MAPPO's update round at `bodyguard train --algo mappo`'s defaults (`[ppo]`:
/// rollout, epochs, minibatches), one libtorch thread: a rollout of random rows (K = 8 envs
/// per batch, episodes that do not end) through `Mappo::update`, its team steps per second
/// through an epoch, the counted GFLOP and the fp32 roofline of its matrix products measured
/// in the same run (and bf16's, for what a bf16 path could reach: MAPPO trains in fp32).
fn mappo(o: &Opts) -> Result<(String, Value)> {
    use bodyguard_learner::ppo::Mappo;
    use bodyguard_shared::{Algo, TrainConfig, TrainSpec};
    let mut cfg = TrainConfig::defaults_for(Algo::Mappo);
    if o.quick {
        (cfg.ppo_mut().rollout, cfg.ppo_mut().epochs) = (256, 1);
    }
    let layout = TrainSpec::from_config(&cfg).layout();
    let ppo = cfg.ppo().clone();
    let (a, d, h) = (layout.agents, layout.obs_dim, layout.hidden);
    let envs = 8;
    let fill = |m: &mut Mappo| {
        tch::manual_seed(7);
        let n = a * d;
        let act = {
            let mut v = vec![0f32; a * ACT_DIM];
            for g in v.chunks_exact_mut(ACT_DIM) {
                (g[1], g[5]) = (1.0, 1.0);
            }
            v
        };
        let (rew, logp) = ([-0.1f32; N_GUARDS], [-2.0f32; N_GUARDS]);
        let mut step = 0;
        while m.rollout.len() < ppo.rollout {
            let obs: Vec<f32> = Vec::from(&tch::Tensor::rand(
                &[(envs * n) as i64],
                (tch::Kind::Float, tch::Device::Cpu),
            ));
            let rows: Vec<bodyguard_shared::Row<'_>> = obs
                .chunks_exact(n)
                .map(|o| bodyguard_shared::Row {
                    obs: o,
                    act: &act,
                    rew: &rew,
                    ind: &[],
                    teach: &[],
                    next_obs: o,
                    terminal: false,
                    logp: &logp,
                    done: false,
                })
                .collect();
            m.rollout.push_batch(0, step > 0, &rows);
            step += 1;
        }
    };
    let mut m = Mappo::new(layout, ppo.clone(), 0);
    let rounds = if o.quick { 1 } else { 3 };
    let mut round_s = f64::INFINITY;
    for r in 0..=rounds {
        fill(&mut m);
        let t = Instant::now();
        let u = m.update();
        anyhow::ensure!(u.applied, "the MAPPO round was not applied: {u:?}");
        if r > 0 {
            // The first round warms up; the best of the others.
            round_s = round_s.min(t.elapsed().as_secs_f64());
        }
    }
    let steps = ppo.epochs * ppo.minibatches;
    let mb = ppo.rollout.div_ceil(ppo.minibatches);
    // Multiply-adds per team step: the shared actor on each guard's (observation, index) and
    // the central value (the observations of the team as one product, then each guard's rows).
    let actor_macs = a * ((d + a) * h + h * h + h * ACT_DIM);
    let value_macs = a * d * h + a * (h * h + h);
    // An epoch step: forward and backward, counted as three forward products; the round's
    // start: the actor and the value of every row and the value of the next observations.
    let flops = 2.0
        * (steps as f64 * 3.0 * ((actor_macs + value_macs) * mb) as f64
            + ((actor_macs + 2 * value_macs) * ppo.rollout) as f64);
    // The same products as plain GEMMs of the minibatch's shapes.
    let rows = (a * mb) as i64;
    let shapes: [(i64, i64, i64); 6] = [
        (rows, (d + a) as i64, h as i64),
        (rows, h as i64, h as i64),
        (rows, h as i64, ACT_DIM as i64),
        (mb as i64, (a * d) as i64, h as i64),
        (rows, h as i64, h as i64),
        (rows, h as i64, 1),
    ];
    let reps = if o.quick { 2 } else { 20 };
    let roof = |kind: tch::Kind| {
        let (mut f, mut t) = (0.0, 0.0);
        for &(mm, k, n) in &shapes {
            let x = tch::Tensor::rand(&[mm, k], (tch::Kind::Float, tch::Device::Cpu)).to_kind(kind);
            let w = tch::Tensor::rand(&[k, n], (tch::Kind::Float, tch::Device::Cpu)).to_kind(kind);
            let _ = x.mm(&w);
            let start = Instant::now();
            for _ in 0..reps {
                let _ = x.mm(&w);
            }
            t += start.elapsed().as_secs_f64() / reps as f64;
            f += 2.0 * (mm * k * n) as f64;
        }
        f / t / 1e9
    };
    let (roof32, roof16) = (roof(tch::Kind::Float), roof(tch::Kind::BFloat16));
    let g = flops / round_s / 1e9;
    let team_steps_per_s = (ppo.rollout * ppo.epochs) as f64 / round_s;
    let table = format!(
        "mappo: shared actor + central value, hidden {h}, one thread, fp32; a round = {} epochs x {} \
         minibatch(es) over a {}-team-step rollout\n\
         round {:.0} ms ({:.1} ms per minibatch step), {team_steps_per_s:.0} team steps/s through \
         an epoch ({:.0} guard samples/s); counted {:.3} GFLOP per round: {g:.1} GFLOP/s, fp32 \
         roofline {roof32:.1} ({:.0}%); the bf16 roofline of the same products {roof16:.1}\n",
        ppo.epochs,
        ppo.minibatches,
        ppo.rollout,
        round_s * 1e3,
        round_s * 1e3 / steps as f64,
        team_steps_per_s * a as f64,
        flops / 1e9,
        100.0 * g / roof32,
    );
    let json = json!({
        "unit": "team steps per second through an epoch (rollout x epochs / round seconds); GFLOP counts the matrix products, forward and backward as three forward products",
        "rollout": ppo.rollout,
        "epochs": ppo.epochs,
        "minibatches": ppo.minibatches,
        "precision": "fp32",
        "round_ms": round_s * 1e3,
        "minibatch_step_ms": round_s * 1e3 / steps as f64,
        "team_steps_per_s": team_steps_per_s,
        "guard_samples_per_s": team_steps_per_s * a as f64,
        "gflop_per_round": flops / 1e9,
        "achieved_gflop_per_s": g,
        "roofline_gflop_per_s": { "fp32": roof32, "bf16": roof16 },
        "fraction_of_roofline": g / roof32,
    });
    Ok((table, json))
}

/// The learner part.
pub fn run(o: Opts) -> Result<Part> {
    bodyguard_learner::init_torch_threads();
    let batches: &[usize] = if o.quick { &[64] } else { &[256, 1024] };
    let big = *batches.last().unwrap();
    let (warm, n) = if o.quick { (1, 3) } else { (3, 30) };
    let layout = super::ipc::layout();
    let (default, why) = resolve(LearnConfig::default().precision);
    let (_, auto_why) = resolve(Precision::Auto);
    let mut replay = filled_replay(layout, if o.quick { 512 } else { 20_000 }, false);
    let t = Instant::now();
    for _ in 0..20 {
        let _ = replay.sample(big);
    }
    let sample_s = t.elapsed().as_secs_f64() / 20.0;
    let time = |f: &mut dyn FnMut(&Batch), bs: &[Batch]| {
        for b in &bs[..warm] {
            f(b);
        }
        let t = Instant::now();
        for b in &bs[warm..] {
            f(b);
        }
        t.elapsed().as_secs_f64() / n as f64
    };
    let ups = |s: f64| 1.0 / (s + sample_s);
    // Update seconds by (precision, batch).
    let mut secs: BTreeMap<(&str, usize), f64> = BTreeMap::new();
    let mut big_batches = Vec::new();
    for &bsz in batches {
        let bs: Vec<Batch> = (0..warm + n).map(|_| replay.sample(bsz)).collect();
        for (name, p) in [("fp32", Precision::Fp32), ("bf16", Precision::Bf16)] {
            let cfg = LearnConfig { batch_size: bsz, precision: p, ..LearnConfig::default() };
            let mut m = Maddpg::new(layout, cfg, 0);
            secs.insert(
                (name, bsz),
                time(
                    &mut |b| {
                        m.update(b);
                    },
                    &bs,
                ),
            );
        }
        if bsz == big {
            big_batches = bs;
        }
    }
    let cfg = LearnConfig { batch_size: big, precision: Precision::Fp32, ..LearnConfig::default() };
    let mut p = PerAgentMaddpg::from_stacked(&Maddpg::new(layout, cfg, 0));
    let per_agent = time(&mut |b| p.update(b), &big_batches);

    // Behaviour cloning (fp32, the big batch): towards QLB's actions carried in the rows (the
    // defaults' `bc_coef`), and with Random Landmark's quarter of the rows cloning the actor
    // under Pie-in-the-Face's one-hot (`[learn.bc_teacher]`). The rows above carry no teacher.
    let mut cloning = filled_replay(layout, if o.quick { 512 } else { 20_000 }, true);
    let bs: Vec<Batch> = (0..warm + n).map(|_| cloning.sample(big)).collect();
    let fp32 =
        LearnConfig { batch_size: big, precision: Precision::Fp32, ..LearnConfig::default() };
    let teacher = [("random-landmark".to_string(), "pie-in-the-face".to_string())];
    let taught = LearnConfig { bc_teacher: teacher.into_iter().collect(), ..fp32.clone() };
    let mut bc_ms = BTreeMap::new();
    for (name, cfg) in [("qlb", fp32), ("bc_teacher", taught)] {
        let mut m = Maddpg::new(layout, cfg, 0);
        bc_ms.insert(
            name,
            1e3 * time(
                &mut |b| {
                    m.update(b);
                },
                &bs,
            ),
        );
    }

    let flops = update_flops(&layout, big);
    let reps = if o.quick { 2 } else { 20 };
    let roof: BTreeMap<&str, f64> = [("fp32", tch::Kind::Float), ("bf16", tch::Kind::BFloat16)]
        .into_iter()
        .map(|(name, k)| (name, flops / products_seconds(&layout, big as i64, k, reps) / 1e9))
        .collect();
    let def = if default == Precision::Bf16 { "bf16" } else { "fp32" };
    let stacked = secs[&(def, big)];
    let gflops = |name: &str| flops / secs[&(name, big)] / 1e9;
    let mut table = format!(
        "learner: 4 agents, obs 41, hidden 64, one thread; update = one critic and one actor step of every agent\n\
         default precision: {why}; {auto_why}\n\
         counted: {:.3} GFLOP per update at batch {big} (matrix products)\n\
         {:<10} {:>6} {:>10} {:>12} {:>11} {:>12} {:>9}\n",
        flops / 1e9,
        "precision",
        "batch",
        "update ms",
        "updates/s*",
        "GFLOP/s",
        "roofline",
        "fraction"
    );
    let mut by = serde_json::Map::new();
    for name in ["fp32", "bf16"] {
        let mut per = serde_json::Map::new();
        for &bsz in batches {
            let s = secs[&(name, bsz)];
            let g = update_flops(&layout, bsz) / s / 1e9;
            let (r, f) = if bsz == big {
                (format!("{:.1}", roof[name]), format!("{:.0}%", 100.0 * g / roof[name]))
            } else {
                ("".into(), "".into())
            };
            table += &format!(
                "{name:<10} {bsz:>6} {:>10.2} {:>12.1} {g:>11.1} {r:>12} {f:>9}\n",
                s * 1e3,
                ups(s)
            );
            per.insert(
                bsz.to_string(),
                json!({"update_ms": s * 1e3, "updates_per_s": ups(s), "gflop_per_s": g}),
            );
        }
        by.insert(name.into(), Value::Object(per));
    }
    table += &format!(
        "per-agent loop (fp32, batch {big}): {:.2} ms -> {:.1} updates/s*; stacked / per-agent: {:.2}x\n\
         sampling a batch of {big}: {:.2} ms (* updates/s include it)\n\
         cloning (fp32, batch {big}, rows carrying a teacher's action): towards QLB {:.2} ms, \
         with [learn.bc_teacher] on a quarter of the rows {:.2} ms\n",
        per_agent * 1e3,
        ups(per_agent),
        per_agent / stacked,
        sample_s * 1e3,
        bc_ms["qlb"],
        bc_ms["bc_teacher"],
    );
    let (mappo_table, mappo_json) = mappo(&o)?;
    table += &mappo_table;
    Ok(Part {
        key: "learner",
        json: json!({
            "mappo": mappo_json,
            "unit": "updates per second (one update = one critic and one actor gradient step of all 4 agents on one batch, plus sampling it); sampled transitions per second = updates/s x batch; GFLOP/s counts the matrix products only",
            "batch_size": big,
            "agents": N_GUARDS,
            "hidden": 64,
            "threads": 1,
            "precision": def,
            "precision_reason": why,
            "auto_would_choose": auto_why,
            "cpu_bf16_flags": cpu_bf16_flags(),
            "batched_update_ms": stacked * 1e3,
            "per_agent_loop_update_ms": per_agent * 1e3,
            "sample_ms": sample_s * 1e3,
            "cloning_update_ms": { "qlb": bc_ms["qlb"], "bc_teacher": bc_ms["bc_teacher"] },
            "batched_updates_per_s": ups(stacked),
            "per_agent_loop_updates_per_s": ups(per_agent),
            "batched_sampled_transitions_per_s": ups(stacked) * big as f64,
            "speedup": ups(stacked) / ups(per_agent),
            "gflop_per_update": flops / 1e9,
            "achieved_gflop_per_s": { "fp32": gflops("fp32"), "bf16": gflops("bf16") },
            "roofline_gflop_per_s": roof,
            "fraction_of_roofline": { "fp32": gflops("fp32") / roof["fp32"], "bf16": gflops("bf16") / roof["bf16"] },
            "by_precision": by,
            "blas": blas(),
        }),
        table,
    })
}
