//! The actor process (the `actor` binary; the launcher spawns it). Per step: take the newest weights if any arrived, the policy forward for
//! all K envs and 4 bodyguards (plain Rust over the flat weights, `actor::policy`; exploring:
//! Gumbel-softmax samples for MADDPG, categorical draws with their log-probabilities for
//! MAPPO), one `VecEnv` step, and the K transition rows written into one loaned iceoryx2
//! sample.

use crate::control::{scripted as scripted_controller, Controller, ControllerKind};
use crate::env::write_rows;
use crate::nstep::NStep;
use crate::policy::{acting_rng, gumbel_softmax_scaled, sample_from_logits, Mlp};
use crate::scenario::{parse_scenarios, N_SCENARIOS};
use crate::{VecEnv, VecEnvConfig};
use anyhow::{bail, Context, Result};
use bodyguard_shared::ipc::{
    self as wire, ActorStatus, Control, ControlMsg, CreditMsg, EpisodeMsg, TransitionHeader,
};
use bodyguard_shared::{Behaviour, TrainConfig, TrainSpec, ACT_DIM, N_GUARDS};
use clap::Parser;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `actor` command line (the launcher fills it in).
#[derive(Parser, Debug)]
#[command(name = "actor", about = "bodyguard actor process")]
pub struct ActorArgs {
    /// Run id (service namespace).
    #[arg(long)]
    pub run_id: String,
    /// The run's config.toml.
    #[arg(long)]
    pub config: PathBuf,
    /// This actor's index.
    #[arg(long)]
    pub actor_id: u32,
    /// Scenarios to run (comma-separated names): K envs of each, stepped in turn.
    #[arg(long)]
    pub scenarios: String,
    /// Restart generation (0 for the first life).
    #[arg(long, default_value_t = 0)]
    pub generation: u32,
    /// Fault injection for the fault tests: `wrong-layout` (a different layout hash), `nan`
    /// (a NaN in every batch), `short` (a batch one float short of its header's rows).
    #[arg(long, hide = true)]
    pub fault: Option<String>,
}

/// The run configuration (the run directory's config.toml), and what it trains.
pub fn load_run_config(path: &Path) -> Result<(TrainConfig, TrainSpec)> {
    let cfg = TrainConfig::load(path)?;
    cfg.validate()?;
    let spec = TrainSpec::from_config(&cfg).map_err(anyhow::Error::msg)?;
    Ok((cfg, spec))
}

/// An iceoryx2 error string as an anyhow error, with context.
fn ipc<T>(r: std::result::Result<T, wire::IpcError>, what: &str) -> Result<T> {
    r.with_context(|| what.to_string())
}

/// Batches an actor may send before any grant of the learner reached it.
fn initial_allowance(actors: usize) -> u64 {
    (wire::TRANSITION_BUFFER / 2 / actors.max(1)).max(1) as u64
}

fn make_env(
    scenario: usize,
    k: usize,
    onehot: bool,
    sim: &bodyguard_shared::SimConfig,
    seed: u64,
) -> VecEnv {
    let mut v = VecEnv::new(&VecEnvConfig {
        scenario,
        num_envs: k,
        with_guards: true,
        onehot,
        sim: sim.clone(),
    });
    v.reset(seed, None);
    v
}

/// Run until stopped (control message or SIGINT/SIGTERM).
pub fn run(a: ActorArgs) -> Result<()> {
    wire::quiet_logs();
    let (cfg, spec) = load_run_config(&a.config)?;
    let layout = spec.layout();
    let rl = spec.rows();
    let mut scenarios = parse_scenarios(&a.scenarios)?;
    let k = cfg.envs_per_actor;
    // n-step windows (`[learn] n_step` > 1, off-policy): a step writes 0 to n rows per env.
    let windows = NStep::for_run(rl, &cfg.learn, k);
    let sizing = wire::Sizing { actors: cfg.actors };
    let node = ipc(wire::run_node(&a.run_id, &format!("actor-{}", a.actor_id)), "actor node")?;
    let tx = ipc(wire::transitions(&node, &a.run_id, sizing), "open transitions")?;
    let publisher = tx
        .publisher_builder()
        .initial_max_slice_len(NStep::step_capacity(windows.as_ref(), k) * rl.len())
        .backpressure_strategy(wire::BACKPRESSURE)
        .create()
        .map_err(|e| anyhow::anyhow!("transitions publisher: {e:?}"))?;
    let w = ipc(wire::weights(&node, &a.run_id, sizing), "open weights")?;
    let weights = w
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("weights subscriber: {e:?}"))?;
    let c = ipc(wire::control(&node, &a.run_id, sizing), "open control")?;
    let control = c
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("control subscriber: {e:?}"))?;
    let e = ipc(wire::episodes(&node, &a.run_id, sizing), "open episodes")?;
    let episodes = e
        .publisher_builder()
        .backpressure_strategy(wire::BACKPRESSURE)
        .create()
        .map_err(|e| anyhow::anyhow!("episodes publisher: {e:?}"))?;
    let cr = ipc(wire::credit(&node, &a.run_id, sizing), "open credit")?;
    let credit = cr
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("credit subscriber: {e:?}"))?;
    let s = ipc(wire::actor_status(&node, &a.run_id, sizing), "open actor status")?;
    let status = s
        .publisher_builder()
        .backpressure_strategy(wire::BACKPRESSURE)
        .create()
        .map_err(|e| anyhow::anyhow!("status publisher: {e:?}"))?;

    // Until the first broadcast arrives the actor explores with its own random weights.
    let seed = cfg.seed ^ (0x00AC_7000 + ((a.actor_id as u64) << 8) + a.generation as u64);
    let mut policy = Mlp::new(&layout, seed);
    // `behaviour = "qlb" | "random"` lets a scripted controller act instead of the policy, so
    // the pipeline can be exercised (and the replay seeded) without any learning.
    let mut scripted: Option<Box<dyn Controller>> = match cfg.behaviour {
        Behaviour::Policy => None,
        Behaviour::Qlb => Some(scripted_controller(ControllerKind::Qlb, &cfg.sim, seed)),
        Behaviour::Random => Some(scripted_controller(ControllerKind::Random, &cfg.sim, seed)),
    };
    let fault = a.fault.as_deref().unwrap_or("");
    if !["", "wrong-layout", "nan", "short"].contains(&fault) {
        bail!("unknown --fault `{fault}`: expected wrong-layout, nan or short");
    }
    let hash = layout.hash() ^ if fault == "wrong-layout" { 1 } else { 0 };
    let short = if fault == "short" { 1 } else { 0 };
    // One set of windows per VecEnv (an actor steps one per scenario, in turn).
    let make_windows = |n: usize| -> Vec<Option<NStep>> {
        (0..n).map(|_| NStep::for_run(rl, &cfg.learn, k)).collect()
    };
    if windows.is_some() && short > 0 {
        bail!("--fault short needs [learn] n_step = 1");
    }
    let onehot = spec.algo.onehot();
    let mut env_seed = seed;
    let make_all = |ids: &[usize], seed: u64| -> Vec<(usize, VecEnv)> {
        ids.iter()
            .enumerate()
            .map(|(j, &id)| {
                (id, make_env(id, k, onehot, &cfg.sim, seed.wrapping_add(j as u64 * 7919)))
            })
            .collect()
    };
    let mut venvs = make_all(&scenarios, env_seed);
    let mut nsteps = make_windows(venvs.len());
    let mask = |ids: &[usize]| ids.iter().fold(0u32, |m, &i| m | (1 << i));
    // Flow control: the learner grants batch sequence numbers; this actor sends batch `seq`
    // only while `seq < allowed`. Until a grant for this generation arrives, an initial
    // allowance: its share of half the learner's receive buffer (a learner still starting, or
    // across a link not up yet, would otherwise get a flood it can only drop).
    let mut allowed = initial_allowance(cfg.actors);
    let mut blocked_since: Option<Instant> = None;
    // Learner incarnation the weights come from: a restarted learner may start from an older
    // checkpoint, so its weights are taken whatever their version.
    let mut weights_epoch = u64::MAX;
    let d = layout.obs_dim;
    let row = rl.len();
    let mut prev = vec![0.0f32; k * N_GUARDS * d];
    let mut actions = vec![0.0f32; k * N_GUARDS * ACT_DIM];
    // On-policy: the log-probability of each guard's draw (a scripted behaviour's actions are
    // one-hot-free floats; their rows carry log 1 = 0 and are only for exercising the pipe).
    let mut logp = vec![0.0f32; k * N_GUARDS];
    let mut logits = vec![0.0f32; k * N_GUARDS * ACT_DIM];
    let mut rng = acting_rng(seed);

    let mut st =
        ActorStatus { id: a.actor_id, generation: a.generation as u64, ..ActorStatus::default() };
    let started = Instant::now();
    let mut last_status = Instant::now();
    let mut paused = false;
    let mut seq = 0u64;
    'run: while node.wait(Duration::ZERO).is_ok() {
        while let Ok(Some(m)) = control.receive() {
            let m: ControlMsg = *m.payload();
            if !m.is_for(a.actor_id) {
                continue;
            }
            match m.control() {
                Some(Control::Stop) => break 'run,
                Some(Control::Pause) => paused = true,
                Some(Control::Resume) => paused = false,
                Some(Control::Swap(s)) if (s as usize) < N_SCENARIOS => {
                    scenarios = vec![s as usize];
                    env_seed = env_seed.wrapping_add(0x9E37_79B9);
                    venvs = make_all(&scenarios, env_seed);
                    nsteps = make_windows(venvs.len());
                    tracing::info!("actor {}: swapped to scenario {s}", a.actor_id);
                }
                _ => {}
            }
        }
        let mut newest = None;
        while let Ok(Some(s)) = weights.receive() {
            newest = Some(s);
        }
        if let Some(s) = newest {
            let h = *s.user_header();
            let p = s.payload();
            if h.layout_hash != hash
                || p.len() != layout.actor_len()
                || p.iter().any(|x| !x.is_finite())
            {
                st.weights_rejected += 1;
                tracing::warn!(
                    "actor {}: rejected weights v{} (layout {:016x} vs {hash:016x}, len {})",
                    a.actor_id,
                    h.version,
                    h.layout_hash,
                    p.len()
                );
            } else if h.version >= st.weights_version || h.epoch != weights_epoch {
                policy.load_flat(p);
                st.weights_version = h.version;
                weights_epoch = h.epoch;
            }
        }
        if let Ok(Some(c)) = credit.receive() {
            let c: &CreditMsg = c.payload();
            let i = a.actor_id as usize;
            if i < wire::MAX_ACTORS && c.generation[i] == a.generation {
                allowed = c.allow[i];
            }
        }
        let ahead = seq >= allowed;
        // Ahead for 500 ms: the batches the learner would have answered may have been lost
        // (a full buffer, a cut link), so one more goes out as a probe.
        let probe =
            ahead && blocked_since.is_some_and(|t| t.elapsed() > Duration::from_millis(500));
        if paused || (ahead && !probe) {
            // Paused, or ahead of what the learner can train on: leave the CPU to it.
            if ahead {
                blocked_since.get_or_insert_with(Instant::now);
            }
            let wait = if paused { 20 } else { 1 };
            if node.wait(Duration::from_millis(wait)).is_err() {
                break;
            }
            continue;
        }
        blocked_since = None;
        let busy = Instant::now();
        for ((scenario, venv), nstep) in venvs.iter_mut().zip(nsteps.iter_mut()) {
            let scenario = *scenario;

            prev.copy_from_slice(venv.obs());
            match scripted.as_mut() {
                Some(c) => c.act(venv, &mut actions),
                None if rl.on_policy => {
                    policy.logits(&prev, &mut logits);
                    sample_from_logits(&logits, true, &mut rng, &mut actions, &mut logp);
                }
                None => {
                    policy.logits(&prev, &mut actions);
                    // The schedule's clock: the team's env steps, as this actor's share of them.
                    let noise = cfg.learn.explore_noise(st.env_steps * cfg.actors as u64);
                    let tau = cfg.learn.gumbel_temperature as f32;
                    gumbel_softmax_scaled(&mut actions, tau, noise as f32, &mut rng);
                }
            }
            let out = venv.step(&actions);
            let publish = Instant::now();
            st.env_steps += k as u64;
            let rows = nstep.as_ref().map_or(k, |ns| ns.rows_for(&out));
            if rows == 0 {
                // Every window still open (the first n - 1 steps of the run): nothing to send.
                if let Some(ns) = nstep.as_mut() {
                    ns.push(&prev, &actions, &out, &mut []);
                }
                report_episodes(&mut st, a.actor_id, out.finished, |m| {
                    let _ = episodes.send_copy(m);
                });
                continue;
            }
            let mut sample = match publisher.loan_slice(rows * row - short) {
                Ok(s) => s,
                Err(e) => bail!("cannot loan a transitions sample: {e:?}"),
            };
            *sample.user_header_mut() = TransitionHeader {
                layout_hash: hash,
                seq,
                policy_version: st.weights_version,
                actor_id: a.actor_id,
                scenario: scenario as u32,
                rows: rows as u32,
                row_len: row as u32,
                obs_dim: d as u32,
                generation: a.generation,
            };
            let buf = sample.payload_mut();
            match nstep.as_mut() {
                Some(ns) => {
                    ns.push(&prev, &actions, &out, buf);
                }
                None => write_rows(&rl, &mut buf[..], &prev, &actions, &logp, &out),
            }
            if fault == "nan" {
                buf[0] = f32::NAN;
            }
            let receivers =
                sample.send().map_err(|e| anyhow::anyhow!("send transitions: {e:?}"))?;
            seq += 1;
            st.batches_sent += 1;
            if receivers == 0 {
                st.batches_dropped += 1;
            }
            st.publish_s += publish.elapsed().as_secs_f64();
            report_episodes(&mut st, a.actor_id, out.finished, |m| {
                let _ = episodes.send_copy(m);
            });
        }
        st.busy_s += busy.elapsed().as_secs_f64();
        if last_status.elapsed() >= Duration::from_millis(500) {
            st.scenarios = mask(&scenarios);
            st.uptime_s = started.elapsed().as_secs_f64();
            let _ = status.send_copy(st);
            last_status = Instant::now();
        }
    }
    st.scenarios = mask(&scenarios);
    st.final_msg = 1;
    st.uptime_s = started.elapsed().as_secs_f64();
    let _ = status.send_copy(st);
    Ok(())
}

/// Count the episodes that ended at a step and hand each, as the learner's message, to `send`.
fn report_episodes(
    st: &mut ActorStatus,
    actor_id: u32,
    finished: &[crate::EpisodeStats],
    mut send: impl FnMut(EpisodeMsg),
) {
    for ep in finished {
        st.episodes += 1;
        let m = EpisodeMsg {
            policy_version: st.weights_version,
            actor_id,
            scenario: ep.scenario as u32,
            len: ep.len,
            goal_reached: ep.goal_reached as u32,
            avg_rt: ep.avg_rt,
            avg_tt: ep.avg_tt,
            team_return: ep.team_return,
            ring_frac: ep.ring_frac(),
            cover_frac: ep.cover_frac(),
            mean_guard_dist: ep.mean_guard_dist(),
            _pad: 0,
        };
        send(m);
    }
}
