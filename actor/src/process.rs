//! The actor process (the `actor` binary; the launcher spawns it). Per step: take the newest weights if any arrived, the policy forward for
//! all K envs and 4 bodyguards (plain Rust over the flat weights, `actor::policy`; exploring:
//! Gumbel-softmax samples for MADDPG, categorical draws with their log-probabilities for
//! MAPPO), one `VecEnv` step, and the K transition rows written into one loaned iceoryx2
//! sample.

use crate::control::{scripted as scripted_controller, Controller, ControllerKind, QlbController};
use crate::env::write_rows;
use crate::nstep::NStep;
use crate::policy::{acting_rng, gumbel_softmax_scaled, sample_from_logits, Mlp};
use crate::scenario::{parse_scenarios, N_SCENARIOS};
use crate::{VecEnv, VecEnvConfig};
use anyhow::{bail, Result};
use bodyguard_shared::ipc::{
    self as wire, ActorStatus, Control, ControlMsg, CreditMsg, EpisodeMsg, TransitionHeader,
    WeightsHeader,
};
use bodyguard_shared::{
    Behaviour, LearnConfig, RowLayout, SimConfig, TrainConfig, TrainSpec, ACT_DIM, N_GUARDS,
};
use clap::Parser;
use rand_pcg::Pcg64;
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
    let spec = TrainSpec::from_config(&cfg);
    Ok((cfg, spec))
}

/// Batches an actor may send before any grant of the learner reached it.
fn initial_allowance(actors: usize) -> u64 {
    (wire::TRANSITION_BUFFER / 2 / actors.max(1)).max(1) as u64
}

fn make_env(scenario: usize, k: usize, onehot: bool, sim: &SimConfig, seed: u64) -> VecEnv {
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

/// The actor's iceoryx2 ports ([`wire::ActorPorts`]).
type Ports = wire::ActorPorts;

/// The fault an actor injects for the fault tests (`--fault`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    None,
    /// Batches and weights checked against another layout hash.
    WrongLayout,
    /// A NaN in every batch.
    Nan,
    /// Every batch one float short of its header's rows.
    Short,
}

impl Fault {
    fn parse(s: Option<&str>) -> Result<Self> {
        Ok(match s.unwrap_or("") {
            "" => Fault::None,
            "wrong-layout" => Fault::WrongLayout,
            "nan" => Fault::Nan,
            "short" => Fault::Short,
            other => bail!("unknown --fault `{other}`: expected wrong-layout, nan or short"),
        })
    }
}

/// Flow control, the actor's half: the learner grants batch sequence numbers, and batch
/// `seq` goes out only while `seq < allowed`. Until a grant for this generation arrives, an
/// initial allowance (its share of half the learner's receive buffer: a learner still
/// starting, or across a link not up yet, would otherwise get a flood it can only drop).
#[derive(Debug)]
struct Credit {
    id: usize,
    generation: u32,
    allowed: u64,
    /// The next batch's sequence number.
    seq: u64,
    blocked_since: Option<Instant>,
}

/// Ahead of the credit this long, one batch goes out anyway: the batches the learner would
/// have answered may have been lost (a full buffer, a cut link).
const PROBE_AFTER: Duration = Duration::from_millis(500);

impl Credit {
    fn new(id: u32, generation: u32, actors: usize) -> Self {
        let allowed = initial_allowance(actors);
        Self { id: id as usize, generation, allowed, seq: 0, blocked_since: None }
    }

    /// Take a grant: the entry for this actor, if it is for this generation.
    fn grant(&mut self, c: &CreditMsg) {
        if self.id < wire::MAX_ACTORS && c.generation[self.id] == self.generation {
            self.allowed = c.allow[self.id];
        }
    }

    /// May the next batch go out at `now`? No while ahead of the credit, except a probe
    /// once ahead for [`PROBE_AFTER`].
    fn may_send(&mut self, now: Instant) -> bool {
        if self.seq < self.allowed {
            self.blocked_since = None;
            return true;
        }
        let since = *self.blocked_since.get_or_insert(now);
        if now.duration_since(since) > PROBE_AFTER {
            self.blocked_since = None;
            return true;
        }
        false
    }

    /// The sequence number of the batch being sent (and count it).
    fn next_seq(&mut self) -> u64 {
        self.seq += 1;
        self.seq - 1
    }
}

/// What an actor steps: K envs of each of its scenarios, stepped in turn, each with its
/// n-step windows (`[learn] n_step` > 1).
struct Envs {
    scenarios: Vec<usize>,
    venvs: Vec<(usize, VecEnv)>,
    nsteps: Vec<Option<NStep>>,
    seed: u64,
    k: usize,
    onehot: bool,
    rl: RowLayout,
    sim: SimConfig,
    learn: LearnConfig,
}

impl Envs {
    fn new(scenarios: Vec<usize>, cfg: &TrainConfig, spec: &TrainSpec, seed: u64) -> Self {
        let mut e = Self {
            scenarios,
            venvs: Vec::new(),
            nsteps: Vec::new(),
            seed,
            k: cfg.envs_per_actor,
            onehot: spec.algo.onehot(),
            rl: spec.rows(),
            sim: cfg.sim.clone(),
            learn: cfg.learn.clone(),
        };
        e.rebuild();
        e
    }

    fn rebuild(&mut self) {
        let (k, seed) = (self.k, self.seed);
        self.venvs = (self.scenarios.iter().enumerate())
            .map(|(j, &id)| {
                (id, make_env(id, k, self.onehot, &self.sim, seed.wrapping_add(j as u64 * 7919)))
            })
            .collect();
        self.nsteps =
            (0..self.venvs.len()).map(|_| NStep::for_run(self.rl, &self.learn, k)).collect();
    }

    /// Run scenario `s` only, from fresh episodes (new seeds, empty windows).
    fn swap(&mut self, s: usize) {
        self.scenarios = vec![s];
        self.seed = self.seed.wrapping_add(0x9E37_79B9);
        self.rebuild();
    }

    /// The scenarios as a bit mask (the status message's field).
    fn mask(&self) -> u32 {
        self.scenarios.iter().fold(0u32, |m, &i| m | (1 << i))
    }
}

/// How the actor chooses actions: a scripted controller (`behaviour = "qlb" | "random"`, to
/// exercise the pipeline without learning), or the policy being trained, exploring.
struct Acting {
    policy: Mlp,
    scripted: Option<Box<dyn Controller>>,
    /// QLB for the demonstrating envs (`[learn] demo_fraction` > 0).
    demo: Option<QlbController>,
    /// QLB as the teacher whose action every row carries (`[learn] bc_coef` > 0).
    teacher: Option<QlbController>,
    /// The teacher's actions in the states acted on, `[K][G][ACT_DIM]` (empty without one).
    teach: Vec<f32>,
    rng: Pcg64,
    on_policy: bool,
    /// The observations acted on, `[K][G][obs_dim]`.
    prev: Vec<f32>,
    actions: Vec<f32>,
    logits: Vec<f32>,
    /// On-policy: the log-probability of each guard's draw (a scripted behaviour's rows carry
    /// log 1 = 0 and are only for exercising the pipe).
    logp: Vec<f32>,
}

impl Acting {
    fn new(cfg: &TrainConfig, spec: &TrainSpec, seed: u64) -> Self {
        let layout = spec.layout();
        let k = cfg.envs_per_actor;
        // Until the first broadcast arrives the actor explores with its own random weights.
        let scripted = match cfg.behaviour {
            Behaviour::Policy => None,
            Behaviour::Qlb => Some(scripted_controller(ControllerKind::Qlb, &cfg.sim, seed)),
            Behaviour::Random => Some(scripted_controller(ControllerKind::Random, &cfg.sim, seed)),
        };
        let demo = (cfg.learn.demo_fraction > 0.0).then(|| QlbController::new(&cfg.sim));
        let teacher = spec.rows().teacher.then(|| QlbController::new(&cfg.sim));
        let teach = vec![0.0; if teacher.is_some() { k * N_GUARDS * ACT_DIM } else { 0 }];
        Self {
            policy: Mlp::new(&layout, seed),
            scripted,
            demo,
            teacher,
            teach,
            rng: acting_rng(seed),
            on_policy: spec.algo.on_policy(),
            prev: vec![0.0; k * N_GUARDS * layout.obs_dim],
            actions: vec![0.0; k * N_GUARDS * ACT_DIM],
            logits: vec![0.0; k * N_GUARDS * ACT_DIM],
            logp: vec![0.0; k * N_GUARDS],
        }
    }

    /// Choose the actions for `venv`'s current observations (kept in `prev`); exploring
    /// MADDPG scales its Gumbel noise by `noise`; QLB acts in the first `demos` envs. With a
    /// teacher, QLB's actions in these states go to `teach`.
    fn act(&mut self, venv: &VecEnv, noise: f64, tau: f32, demos: usize) {
        self.prev.copy_from_slice(venv.obs());
        if let Some(t) = self.teacher.as_mut() {
            t.act(venv, &mut self.teach);
        }
        match self.scripted.as_mut() {
            Some(c) => c.act(venv, &mut self.actions),
            None if self.on_policy => {
                self.policy.logits(&self.prev, &mut self.logits);
                let (rng, actions, logp) = (&mut self.rng, &mut self.actions, &mut self.logp);
                sample_from_logits(&self.logits, true, rng, actions, logp);
            }
            None => {
                self.policy.logits(&self.prev, &mut self.actions);
                gumbel_softmax_scaled(&mut self.actions, tau, noise as f32, &mut self.rng);
                if let Some(q) = self.demo.as_ref() {
                    q.act_first(venv, demos, &mut self.actions);
                }
            }
        }
    }
}

/// Which broadcast weights an actor takes: those of its layout, whole and finite, newer than
/// its own or from another learner incarnation (a restarted learner may start from an older
/// checkpoint, so its weights are taken whatever their version).
struct WeightsGate {
    hash: u64,
    len: usize,
    epoch: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Take {
    Load,
    Stale,
    Reject,
}

impl WeightsGate {
    fn check(&self, h: &WeightsHeader, p: &[f32], have_version: u64) -> Take {
        if h.layout_hash != self.hash || p.len() != self.len || p.iter().any(|x| !x.is_finite()) {
            Take::Reject
        } else if h.version >= have_version || h.epoch != self.epoch {
            Take::Load
        } else {
            Take::Stale
        }
    }
}

/// One actor process: its ports, envs, acting, flow control and counters.
struct Actor {
    ports: Ports,
    envs: Envs,
    acting: Acting,
    credit: Credit,
    gate: WeightsGate,
    fault: Fault,
    id: u32,
    generation: u32,
    actors: u64,
    learn: LearnConfig,
    obs_dim: usize,
    st: ActorStatus,
    paused: bool,
    started: Instant,
    last_status: Instant,
}

/// What the control messages said.
enum Flow {
    Go,
    Stop,
}

impl Actor {
    fn new(a: &ActorArgs) -> Result<Self> {
        let (cfg, spec) = load_run_config(&a.config)?;
        let layout = spec.layout();
        let rl = spec.rows();
        let scenarios = parse_scenarios(&a.scenarios)?;
        let k = cfg.envs_per_actor;
        let fault = Fault::parse(a.fault.as_deref())?;
        // n-step windows (`[learn] n_step` > 1, off-policy): a step writes 0 to n rows per env.
        let windows = NStep::for_run(rl, &cfg.learn, k);
        if windows.is_some() && fault == Fault::Short {
            bail!("--fault short needs [learn] n_step = 1");
        }
        let max_floats = NStep::step_capacity(windows.as_ref(), k) * rl.len();
        let ports = Ports::open(&a.run_id, a.actor_id, cfg.actors, max_floats)?;
        let seed = cfg.seed ^ (0x00AC_7000 + ((a.actor_id as u64) << 8) + a.generation as u64);
        let hash = layout.hash() ^ u64::from(fault == Fault::WrongLayout);
        let st = ActorStatus {
            id: a.actor_id,
            generation: a.generation as u64,
            ..ActorStatus::default()
        };
        Ok(Self {
            ports,
            envs: Envs::new(scenarios, &cfg, &spec, seed),
            acting: Acting::new(&cfg, &spec, seed),
            credit: Credit::new(a.actor_id, a.generation, cfg.actors),
            gate: WeightsGate { hash, len: layout.actor_len(), epoch: u64::MAX },
            fault,
            id: a.actor_id,
            generation: a.generation,
            actors: cfg.actors as u64,
            learn: cfg.learn.clone(),
            obs_dim: layout.obs_dim,
            st,
            paused: false,
            started: Instant::now(),
            last_status: Instant::now(),
        })
    }

    /// Apply the queued control messages for this actor.
    fn control(&mut self) -> Flow {
        while let Ok(Some(m)) = self.ports.control.receive() {
            let m: ControlMsg = *m.payload();
            if !m.is_for(self.id) {
                continue;
            }
            match m.control() {
                Some(Control::Stop) => return Flow::Stop,
                Some(Control::Pause) => self.paused = true,
                Some(Control::Resume) => self.paused = false,
                Some(Control::Swap(s)) if (s as usize) < N_SCENARIOS => {
                    self.envs.swap(s as usize);
                    tracing::info!("actor {}: swapped to scenario {s}", self.id);
                }
                _ => {}
            }
        }
        Flow::Go
    }

    /// Take the newest broadcast weights, if any arrived and the gate lets them in.
    fn take_weights(&mut self) {
        let mut newest = None;
        while let Ok(Some(s)) = self.ports.weights.receive() {
            newest = Some(s);
        }
        let Some(s) = newest else { return };
        let (h, p) = (*s.user_header(), s.payload());
        match self.gate.check(&h, p, self.st.weights_version) {
            Take::Reject => {
                self.st.weights_rejected += 1;
                tracing::warn!(
                    "actor {}: rejected weights v{} (layout {:016x} vs {:016x}, len {})",
                    self.id,
                    h.version,
                    h.layout_hash,
                    self.gate.hash,
                    p.len()
                );
            }
            Take::Load => {
                self.acting.policy.load_flat(p);
                self.st.weights_version = h.version;
                self.gate.epoch = h.epoch;
            }
            Take::Stale => {}
        }
    }

    /// Step every scenario's envs once and publish what they produced.
    fn step(&mut self) -> Result<()> {
        let busy = Instant::now();
        let tau = self.learn.gumbel_temperature as f32;
        for j in 0..self.envs.venvs.len() {
            // The schedule's clock: the team's env steps, as this actor's share of them.
            let noise = self.learn.explore_noise(self.st.env_steps * self.actors);
            let demos = self.learn.demo_envs(self.st.env_steps * self.actors, self.envs.k);
            let (scenario, venv) = &mut self.envs.venvs[j];
            let scenario = *scenario;
            self.acting.act(venv, noise, tau, demos);
            let out = venv.step(&self.acting.actions);
            let publish = Instant::now();
            self.st.env_steps += self.envs.k as u64;
            let nstep = &mut self.envs.nsteps[j];
            let rows = nstep.as_ref().map_or(self.envs.k, |ns| ns.rows_for(&out));
            if rows > 0 {
                let ports = &self.ports;
                let rl = self.envs.rl;
                let short = usize::from(self.fault == Fault::Short);
                let mut sample = match ports.transitions.loan_slice(rows * rl.len() - short) {
                    Ok(s) => s,
                    Err(e) => bail!("cannot loan a transitions sample: {e:?}"),
                };
                *sample.user_header_mut() = TransitionHeader {
                    layout_hash: self.gate.hash,
                    seq: self.credit.next_seq(),
                    policy_version: self.st.weights_version,
                    actor_id: self.id,
                    scenario: scenario as u32,
                    rows: rows as u32,
                    row_len: rl.len() as u32,
                    obs_dim: self.obs_dim as u32,
                    generation: self.generation,
                };
                let buf = sample.payload_mut();
                let a = &self.acting;
                match nstep.as_mut() {
                    Some(ns) => {
                        ns.push(&a.prev, &a.actions, &out, buf);
                    }
                    None => {
                        write_rows(&rl, &mut buf[..], &a.prev, &a.actions, &a.logp, &a.teach, &out)
                    }
                }
                if self.fault == Fault::Nan {
                    buf[0] = f32::NAN;
                }
                let receivers =
                    sample.send().map_err(|e| anyhow::anyhow!("send transitions: {e:?}"))?;
                self.st.batches_sent += 1;
                if receivers == 0 {
                    self.st.batches_dropped += 1;
                }
                self.st.publish_s += publish.elapsed().as_secs_f64();
            } else if let Some(ns) = nstep.as_mut() {
                // Every window still open (the first n - 1 steps of the run): nothing to send.
                ns.push(&self.acting.prev, &self.acting.actions, &out, &mut []);
            }
            let episodes = &self.ports.episodes;
            // The demonstrators' episodes are QLB's, not the policy's: left out of its curves.
            let policy_eps = out.finished.iter().filter(|e| e.env >= demos);
            report_episodes(&mut self.st, self.id, policy_eps, |m| {
                let _ = episodes.send_copy(m);
            });
        }
        self.st.busy_s += busy.elapsed().as_secs_f64();
        Ok(())
    }

    /// Publish the counters (every 500 ms, and a last time with `final_msg`).
    fn status(&mut self, last: bool) {
        if !last && self.last_status.elapsed() < Duration::from_millis(500) {
            return;
        }
        self.st.scenarios = self.envs.mask();
        self.st.uptime_s = self.started.elapsed().as_secs_f64();
        self.st.final_msg = u32::from(last);
        let _ = self.ports.status.send_copy(self.st);
        self.last_status = Instant::now();
    }

    /// Until stopped: control, weights, credit, then a step of every env if the credit
    /// allows (else leave the CPU to the learner).
    fn run(&mut self) -> Result<()> {
        while self.ports.node.wait(Duration::ZERO).is_ok() {
            if let Flow::Stop = self.control() {
                break;
            }
            self.take_weights();
            if let Ok(Some(c)) = self.ports.credit.receive() {
                self.credit.grant(c.payload());
            }
            if self.paused || !self.credit.may_send(Instant::now()) {
                // Paused, or ahead of what the learner can train on.
                let wait = if self.paused { 20 } else { 1 };
                if self.ports.node.wait(Duration::from_millis(wait)).is_err() {
                    break;
                }
                continue;
            }
            self.step()?;
            self.status(false);
        }
        self.status(true);
        Ok(())
    }
}

/// Run until stopped (control message or SIGINT/SIGTERM).
pub fn run(a: ActorArgs) -> Result<()> {
    wire::quiet_logs();
    Actor::new(&a)?.run()
}

/// Count the episodes that ended at a step and hand each, as the learner's message, to `send`.
fn report_episodes<'a>(
    st: &mut ActorStatus,
    actor_id: u32,
    finished: impl IntoIterator<Item = &'a crate::EpisodeStats>,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn grant(id: usize, generation: u32, allow: u64) -> CreditMsg {
        let mut c = CreditMsg::default();
        c.generation[id] = generation;
        c.allow[id] = allow;
        c
    }

    #[test]
    fn credit_sends_within_its_grant_then_probes_every_half_second() {
        let t0 = Instant::now();
        let mut c = Credit::new(1, 2, 4);
        let initial = c.allowed;
        assert!(initial >= 1);
        for _ in 0..initial {
            assert!(c.may_send(t0));
            c.next_seq();
        }
        assert!(!c.may_send(t0), "ahead of the initial allowance");
        assert!(!c.may_send(t0 + PROBE_AFTER), "not before the probe time has passed");
        let probe = t0 + PROBE_AFTER + Duration::from_millis(1);
        assert!(c.may_send(probe), "one probe after 500 ms ahead");
        c.next_seq();
        assert!(!c.may_send(probe), "and the clock starts again");
        // A grant for another generation (a dead predecessor's) or another actor is ignored.
        c.grant(&grant(1, 1, 1000));
        c.grant(&grant(0, 2, 1000));
        assert!(!c.may_send(probe));
        c.grant(&grant(1, 2, c.seq + 2));
        assert!(c.may_send(probe) && c.blocked_since.is_none());
        assert_eq!(c.next_seq(), initial + 1);
    }

    #[test]
    fn the_weights_gate_takes_newer_or_new_incarnation_weights_of_its_layout_only() {
        let mut g = WeightsGate { hash: 7, len: 3, epoch: u64::MAX };
        let h = |layout_hash, version, epoch| WeightsHeader { layout_hash, version, len: 3, epoch };
        let ok = [0.5f32; 3];
        assert_eq!(g.check(&h(7, 1, 0), &ok, 0), Take::Load, "the first weights");
        g.epoch = 0;
        assert_eq!(g.check(&h(7, 4, 0), &ok, 5), Take::Stale, "older, same learner");
        assert_eq!(g.check(&h(7, 4, 1), &ok, 5), Take::Load, "a restarted learner's");
        assert_eq!(g.check(&h(8, 9, 0), &ok, 5), Take::Reject, "another layout");
        assert_eq!(g.check(&h(7, 9, 0), &ok[..2], 5), Take::Reject, "short");
        assert_eq!(g.check(&h(7, 9, 0), &[0.0, f32::NAN, 0.0], 5), Take::Reject, "non-finite");
    }

    #[test]
    fn with_a_teacher_the_rows_carry_qlbs_actions_beside_the_policys() {
        let cfg = TrainConfig {
            learn: LearnConfig { bc_coef: 1.0, ..LearnConfig::default() },
            ..TrainConfig::default()
        };
        cfg.validate().unwrap();
        let spec = TrainSpec::from_config(&cfg);
        let rl = spec.rows();
        let k = cfg.envs_per_actor;
        let mut acting = Acting::new(&cfg, &spec, 3);
        let mut venv = make_env(3, k, spec.algo.onehot(), &cfg.sim, 11);
        let mut want = vec![0.0; acting.actions.len()];
        QlbController::new(&cfg.sim).act(&venv, &mut want);
        acting.act(&venv, 1.0, 1.0, 0);
        assert_eq!(acting.teach, want, "QLB's actions in the states acted on");
        assert_ne!(acting.actions, want, "while the policy acts");
        let out = venv.step(&acting.actions);
        let mut buf = vec![f32::NAN; k * rl.len()];
        write_rows(&rl, &mut buf, &acting.prev, &acting.actions, &[], &acting.teach, &out);
        let a = N_GUARDS * ACT_DIM;
        for (e, r) in buf.chunks_exact(rl.len()).enumerate() {
            let row = rl.split(r);
            assert_eq!(row.teach, &want[e * a..(e + 1) * a]);
            assert_eq!(row.act, &acting.actions[e * a..(e + 1) * a]);
        }
        // Without bc_coef there is no teacher and nothing extra in a row.
        let learn = LearnConfig { bc_coef: 0.0, ..LearnConfig::default() };
        let plain_cfg = TrainConfig { learn, ..TrainConfig::default() };
        let plain = Acting::new(&plain_cfg, &TrainSpec::from_config(&plain_cfg), 3);
        assert!(plain.teacher.is_none() && plain.teach.is_empty());
    }

    #[test]
    fn demonstrating_envs_act_by_qlb_beside_the_exploring_policy() {
        let cfg = TrainConfig {
            learn: LearnConfig { demo_fraction: 0.25, ..LearnConfig::default() },
            ..TrainConfig::default()
        };
        cfg.validate().unwrap();
        let spec = TrainSpec::from_config(&cfg);
        let k = cfg.envs_per_actor;
        let demos = cfg.learn.demo_envs(0, k);
        assert!(demos > 0 && demos < k);
        let mut acting = Acting::new(&cfg, &spec, 3);
        let venv = make_env(2, k, spec.algo.onehot(), &cfg.sim, 11);
        let mut want = vec![0.0; acting.actions.len()];
        QlbController::new(&cfg.sim).act(&venv, &mut want);
        acting.act(&venv, 1.0, 1.0, demos);
        let split = demos * N_GUARDS * ACT_DIM;
        assert_eq!(&acting.actions[..split], &want[..split], "QLB in the first envs");
        // The others are the policy's Gumbel-softmax samples: each part sums to 1.
        for a in acting.actions[split..].chunks_exact(ACT_DIM) {
            assert!((a[..5].iter().sum::<f32>() - 1.0).abs() < 1e-4, "{a:?}");
        }
        acting.act(&venv, 1.0, 1.0, 0);
        assert_ne!(&acting.actions[..split], &want[..split], "no demonstrators: the policy");
    }

    #[test]
    fn faults_parse_and_unknown_ones_are_named() {
        assert_eq!(Fault::parse(None).unwrap(), Fault::None);
        assert_eq!(Fault::parse(Some("short")).unwrap(), Fault::Short);
        let err = Fault::parse(Some("bogus")).unwrap_err().to_string();
        assert!(err.contains("bogus") && err.contains("wrong-layout"), "{err}");
    }
}
