//! An actor's loop, in this process, as the `actor` process runs it: the policy forward for K
//! envs x 4 bodyguards (plain Rust over the flat weights, Gumbel-softmax exploration), one
//! VecEnv step, and the K transitions written into a loaned iceoryx2 sample and sent to a subscriber
//! (here in the same process, drained outside the timed region). Street, MAUPG layout.

use super::{Opts, Part};
use anyhow::{Context, Result};
use bodyguard_actor::env::write_rows;
use bodyguard_actor::policy::{acting_rng, gumbel_softmax, Mlp, Pcg64};
use bodyguard_actor::scenario::scenario_id;
use bodyguard_actor::{VecEnv, VecEnvConfig};
use bodyguard_run::table;
use bodyguard_shared::ipc::{self as wire, TransitionHeader};
use bodyguard_shared::{LearnConfig, NetLayout, SimConfig, ACT_DIM, N_GUARDS, OBS_DIM};
use serde_json::json;
use std::time::{Duration, Instant};

/// Env counts per actor measured.
pub const SIZES: [usize; 4] = [1, 8, 32, 128];

/// The K envs of `bench all` whose publish fraction is the headline (the default
/// `envs_per_actor`).
pub const HEADLINE_K: usize = 8;

/// Time split of one actor configuration.
struct Row {
    k: usize,
    env_steps_per_s: f64,
    parts: [(&'static str, f64); 5],
}

type Publisher = bodyguard_shared::ipc::Pub<[f32], TransitionHeader>;

/// The actor's per-step work.
struct Loop {
    venv: VecEnv,
    policy: Mlp,
    rng: Pcg64,
    layout: NetLayout,
    scenario: usize,
    prev: Vec<f32>,
    actions: Vec<f32>,
}

impl Loop {
    /// One step; adds inference, env step and publishing time to `t`.
    fn step(&mut self, publisher: &Publisher, t: &mut [Duration; 3]) -> Result<()> {
        let k = self.venv.num_envs();
        let d = self.layout.obs_dim;
        let row = wire::row_len(N_GUARDS, d, ACT_DIM);
        let t0 = Instant::now();
        self.prev.copy_from_slice(self.venv.obs());
        self.policy.logits(&self.prev, &mut self.actions);
        gumbel_softmax(&mut self.actions, 1.0, &mut self.rng);
        let t1 = Instant::now();
        let out = self.venv.step(&self.actions);
        let t2 = Instant::now();
        let mut sample = publisher.loan_slice(k * row).context("loaning a sample")?;
        *sample.user_header_mut() = TransitionHeader {
            layout_hash: self.layout.hash(),
            rows: k as u32,
            row_len: row as u32,
            obs_dim: d as u32,
            scenario: self.scenario as u32,
            ..TransitionHeader::default()
        };
        let rl = bodyguard_shared::RowLayout::new(&self.layout, false);
        write_rows(&rl, sample.payload_mut(), &self.prev, &self.actions, &[], &[], &out);
        sample.send().context("sending a sample")?;
        let t3 = Instant::now();
        t[0] += t1 - t0;
        t[1] += t2 - t1;
        t[2] += t3 - t2;
        Ok(())
    }
}

fn measure(k: usize, steps: u64, run_id: &str) -> Result<Row> {
    let sim = SimConfig::default();
    let id = scenario_id("street")?;
    let mut venv = VecEnv::new(&VecEnvConfig {
        scenario: id,
        num_envs: k,
        with_guards: true,
        onehot: true,
        sim,
    });
    venv.reset(7, None);
    let layout = NetLayout {
        agents: N_GUARDS,
        obs_dim: OBS_DIM + bodyguard_actor::N_SCENARIOS,
        act_dim: ACT_DIM,
        hidden: LearnConfig::default().hidden,
        shared: false,
        critic: bodyguard_shared::Critic::Q,
    };
    let policy = Mlp::new(&layout, 0);
    let d = layout.obs_dim;
    let _ = &venv;
    let row = wire::row_len(N_GUARDS, d, ACT_DIM);
    let node = wire::run_node(run_id, &format!("bench-actor-{k}"))?;
    let svc = wire::transitions(&node, &format!("{run_id}-k{k}"), wire::Sizing { actors: 1 })?;
    let publisher = svc
        .publisher_builder()
        .initial_max_slice_len(k * row)
        .backpressure_strategy(wire::BACKPRESSURE)
        .create()
        .context("creating a publisher")?;
    let subscriber = svc.subscriber_builder().create().context("creating a subscriber")?;
    let mut lp = Loop {
        prev: vec![0.0f32; k * N_GUARDS * d],
        actions: vec![0.0f32; k * N_GUARDS * ACT_DIM],
        venv,
        policy,
        rng: acting_rng(0),
        layout,
        scenario: id,
    };
    let mut t = [Duration::ZERO; 3];
    for _ in 0..steps / 10 + 1 {
        lp.step(&publisher, &mut t)?;
        while let Ok(Some(_)) = subscriber.receive() {}
    }
    t = [Duration::ZERO; 3];
    let before = lp.venv.stage_times();
    // The subscriber's drain is not timed: the rate is what an actor's own loop costs.
    for _ in 0..steps {
        lp.step(&publisher, &mut t)?;
        while let Ok(Some(_)) = subscriber.receive() {}
    }
    let after = lp.venv.stage_times();
    let physics = (after.physics - before.physics).as_secs_f64();
    let behaviours = (after.behaviours - before.behaviours).as_secs_f64();
    let observe = (after.observe - before.observe).as_secs_f64();
    let env = t[1].as_secs_f64();
    let total = t[0].as_secs_f64() + env + t[2].as_secs_f64();
    // What VecEnv::step spends outside its three stages (copies, bookkeeping) goes with
    // the observation stage.
    let rest = (env - physics - behaviours - observe).max(0.0);
    Ok(Row {
        k,
        env_steps_per_s: (steps * k as u64) as f64 / total,
        parts: [
            ("physics", physics / total),
            ("behaviours", behaviours / total),
            ("observation_threat_reward", (observe + rest) / total),
            ("inference", t[0].as_secs_f64() / total),
            ("publishing", t[2].as_secs_f64() / total),
        ],
    })
}

/// The actor part.
pub fn run(o: Opts) -> Result<Part> {
    wire::quiet_logs();
    let run_id = format!("bench-actor-{}", std::process::id());
    let sizes: &[usize] = if o.quick { &SIZES[..2] } else { &SIZES };
    let mut rows = Vec::new();
    for &k in sizes {
        let steps = if o.quick { 10 } else { (16_000 / k as u64).max(400) };
        rows.push(measure(k, steps, &run_id)?);
    }
    let headline = rows.iter().find(|r| r.k == HEADLINE_K).unwrap_or(&rows[0]);
    let publish_fraction = headline.parts[4].1;
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            let mut v = vec![r.k.to_string(), format!("{:.0}", r.env_steps_per_s)];
            v.extend(r.parts.iter().map(|(_, f)| format!("{:.1}%", 100.0 * f)));
            v
        })
        .collect();
    let table = format!(
        "actor: one process, one core, Street, MAUPG policy (obs 41, hidden 64); env step = one env \
         advanced one 0.1 s step\n{}",
        table::render(
            &["K envs", "env steps/s", "physics", "behaviours", "obs+threat+reward", "inference", "publishing"],
            &body
        )
    );
    Ok(Part {
        key: "actor",
        json: json!({
            "unit": "env steps per second of one actor process on one core (env step = one env advanced one 0.1 s step); fractions of the actor's step time",
            "publish_fraction": publish_fraction,
            "publish_fraction_at_k": headline.k,
            "sizes": rows.iter().map(|r| json!({
                "num_envs": r.k,
                "env_steps_per_s": r.env_steps_per_s,
                "split": r.parts.iter().map(|(k, v)| (k.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
            })).collect::<Vec<_>>(),
        }),
        table,
    })
}
