//! MADDPG (Lowe et al. 2017) for the four bodyguards; MAUPG is the same algorithm whose
//! observations carry the scenario one-hot (the layout's `obs_dim` is then 41), trained on
//! transitions from every scenario.
//!
//! Per agent i: an actor mu_i(o_i) giving logits, acting through Gumbel-softmax, and a
//! centralised critic Q_i(o_1..o_4, a_1..a_4). All four agents' networks are stacked, so each
//! layer of each network is one batched matmul for the whole team.

use crate::adam::{clip_flat_per_agent, flatten, Adam};
use crate::gumbel::{gumbel_softmax, gumbel_softmax_scaled, softmax_parts};
use crate::nets::StackedMlp;
use crate::replay::Batch;
use bodyguard_shared::ipc::LearnDiag;
use bodyguard_shared::{LearnConfig, NetLayout, COMM_DIM, MOVE_DIM};
use tch::{Kind, Tensor};

/// What one update did.
#[derive(Debug, Clone, Copy, Default)]
pub struct UpdateStats {
    /// Sum over agents of the mean squared TD error.
    pub critic_loss: f64,
    /// Sum over agents of -Q + the logit regulariser.
    pub actor_loss: f64,
    /// Mean Q over agents and batch.
    pub q_mean: f64,
    /// Entropy of the policy's movement distribution softmax(m), mean over agents and batch.
    pub entropy_move: f64,
    /// Entropy of the message distribution softmax(c).
    pub entropy_msg: f64,
    /// Critics' gradient norm before clipping, mean over agents.
    pub grad_norm_critic: f64,
    /// Actors' gradient norm before clipping, mean over agents (NaN in an update that left
    /// the actors alone: TD3's delayed policy updates).
    pub grad_norm_actor: f64,
    /// On-policy: approximate KL divergence between the acting and the updated policy.
    pub approx_kl: f64,
    /// On-policy: share of samples with the ratio outside the clip range.
    pub clip_frac: f64,
    /// False when a loss was not finite and the update was skipped.
    pub applied: bool,
}

/// Sums of [`UpdateStats`] over the applied updates since the last [`DiagSum::take`], and
/// the means of the last window that had any.
#[derive(Debug, Clone, Copy, Default)]
pub struct DiagSum {
    n: u32,
    /// Updates that moved the actors (the actor gradient norm is their mean).
    n_actor: u32,
    sum: [f64; 9],
    last: LearnDiag,
}

impl DiagSum {
    /// Fold in one update (skipped ones carry no statistics and are left out).
    pub fn add(&mut self, u: &UpdateStats) {
        if !u.applied {
            return;
        }
        let actor_moved = !u.grad_norm_actor.is_nan();
        let v = [
            u.critic_loss,
            u.actor_loss,
            u.q_mean,
            u.entropy_move,
            u.entropy_msg,
            u.grad_norm_critic,
            if actor_moved { u.grad_norm_actor } else { 0.0 },
            u.approx_kl,
            u.clip_frac,
        ];
        for (s, x) in self.sum.iter_mut().zip(v) {
            *s += x;
        }
        self.n += 1;
        self.n_actor += actor_moved as u32;
    }

    /// Updates folded in since the last `take`.
    pub fn updates(&self) -> u32 {
        self.n
    }

    /// The means so far (zeros when no update was applied), and start over.
    pub fn take(&mut self) -> LearnDiag {
        let n = self.n.max(1) as f64;
        let mut m = self.sum.map(|s| (s / n) as f32);
        m[6] = (self.sum[6] / self.n_actor.max(1) as f64) as f32;
        let d = LearnDiag {
            updates: self.n,
            critic_loss: m[0],
            actor_loss: m[1],
            q_mean: m[2],
            entropy_move: m[3],
            entropy_msg: m[4],
            grad_norm_critic: m[5],
            grad_norm_actor: m[6],
            approx_kl: m[7],
            clip_frac: m[8],
        };
        (self.n, self.n_actor, self.sum) = (0, 0, [0.0; 9]);
        d
    }

    /// The means of the window since the last call, or, when it had no update, those of the
    /// last window that had (what a status line or metrics row shows), and start over.
    pub fn latest(&mut self) -> LearnDiag {
        if self.n > 0 {
            self.last = self.take();
        }
        self.last
    }
}

/// The movement part's force per unit of the force limit, `[.., 2]`, of actions `[.., 9]`
/// whose movement part is a distribution (or QLB's action).
fn unit_force(act: &Tensor) -> Tensor {
    let m = |i: i64| act.select(-1, i);
    Tensor::stack(&[m(1) - m(2), m(3) - m(4)], -1)
}

/// Per agent, the mean over the batch of `|f(softmax(m)) - f(teacher)|^2` (forces in units of
/// the force limit) of the actors' `logits` `[A, B, 9]` and the teacher's actions `[A, B,
/// 9]`, differentiable (the behaviour-cloning term).
pub fn bc_distance(logits: &Tensor, teach: &Tensor) -> Tensor {
    row_bc_distance(logits, teach).mean_dim(&[1][..], false, Kind::Float)
}

/// `|f(softmax(m)) - f(teacher)|^2` per agent and row, `[A, B]` (see [`bc_distance`]).
fn row_bc_distance(logits: &Tensor, teach: &Tensor) -> Tensor {
    let s = logits.narrow(-1, 0, MOVE_DIM as i64).softmax(-1, Kind::Float);
    (unit_force(&s) - unit_force(teach)).pow_tensor_scalar(2).sum_dim_intlist(
        &[-1][..],
        false,
        Kind::Float,
    )
}

/// Per agent, the mean over the batch of H(movement) + H(message) of `logits` `[A, B, 9]`,
/// differentiable (the entropy bonus).
fn part_entropy_sum(logits: &Tensor) -> Tensor {
    let parts = logits.split_with_sizes(&[MOVE_DIM as i64, COMM_DIM as i64], -1);
    let h = |p: &Tensor| {
        let lp = p.log_softmax(-1, Kind::Float);
        -(lp.exp() * &lp).sum_dim_intlist(&[-1][..], false, Kind::Float)
    };
    (h(&parts[0]) + h(&parts[1])).mean_dim(&[1][..], false, Kind::Float)
}

/// Entropy (nats) of each categorical part of `logits` `[.., 9]`: (movement, message), means
/// over every leading index.
pub fn part_entropies(logits: &Tensor) -> (f64, f64) {
    tch::no_grad(|| {
        let parts = logits.split_with_sizes(&[MOVE_DIM as i64, COMM_DIM as i64], -1);
        let h = |p: &Tensor| {
            let lp = p.log_softmax(-1, Kind::Float);
            (-(lp.exp() * &lp).sum_dim_intlist(&[-1][..], false, Kind::Float))
                .mean(Kind::Float)
                .double_value(&[])
        };
        (h(&parts[0]), h(&parts[1]))
    })
}

/// The second critic of TD3-style twin critics (`learn.twin_critics`), its target and its
/// optimiser.
pub struct Twin {
    /// Second critics, stacked like the first.
    pub critic: StackedMlp,
    /// Their targets.
    pub target: StackedMlp,
    /// Adam over them (its step counter follows the first critic's).
    pub opt: Adam,
}

/// DE-MADDPG's local critics (`learn.decomposed_critics`, Sheikh & Boloni 2020): per agent
/// `Q_i(o_i, a_i)`, trained on the agent's individual reward, their targets and optimiser.
pub struct Local {
    /// Local critics, stacked like the actors.
    pub critic: StackedMlp,
    /// Their targets.
    pub target: StackedMlp,
    /// Adam over them (its step counter follows the centralised critics').
    pub opt: Adam,
}

/// The learner's networks and optimiser state.
pub struct Maddpg {
    /// Network shapes.
    pub layout: NetLayout,
    /// Hyper-parameters.
    pub cfg: LearnConfig,
    /// Actors (logits), stacked.
    pub actor: StackedMlp,
    /// Critics, stacked.
    pub critic: StackedMlp,
    /// Target actors.
    pub target_actor: StackedMlp,
    /// Target critics.
    pub target_critic: StackedMlp,
    /// Adam over the actors.
    pub actor_opt: Adam,
    /// Adam over the critics.
    pub critic_opt: Adam,
    /// Twin critics (TD3 style), when configured.
    pub twin: Option<Twin>,
    /// Local critics (DE-MADDPG), when configured: the centralised critics then learn the
    /// team part of the reward and these the individual part.
    pub local: Option<Local>,
    /// Updates applied.
    pub updates: u64,
    /// Updates skipped because a loss was not finite.
    pub skipped: u64,
    /// Number format of the matrix products (fp32, or bf16 for mixed precision).
    pub kind: Kind,
    /// The behaviour-cloning weight of the next update (`cfg.bc_weight` at the run's env
    /// steps, which [`crate::learn::Learner::step`] sets; `cfg.bc_coef` at first).
    pub bc_weight: f64,
    /// `[learn] bc_teacher` as tensors, when set: `map` `[S, S]` takes a row's scenario
    /// one-hot to its teacher's (the identity for scenarios that clone QLB), `cloned` `[S]` is
    /// 1 for the scenarios whose teacher is the actor itself.
    self_teacher: Option<SelfTeacher>,
    /// `[learn.bc_policy]`'s frozen actor, once [`Maddpg::set_bc_policy`] has given it.
    policy_teacher: Option<PolicyTeacher>,
    /// `[learn.bc_coef_by_scenario]` as a tensor `[S]`, when set: the factor on `bc_weight`
    /// of each scenario's rows (`LearnConfig::bc_scale`).
    bc_scale: Option<Tensor>,
}

/// Another run's frozen actor as the cloning teacher of some scenarios (`[learn.bc_policy]`).
struct PolicyTeacher {
    actor: StackedMlp,
    layout: NetLayout,
    /// `[S]`: 1 for the scenarios that clone it; None when the student's observations carry
    /// no one-hot (every row then is of a taught scenario: `TrainConfig::validate`).
    cloned: Option<Tensor>,
    /// `[S]`: the one-hot a universal teacher is given with a scenario-specific student's
    /// observations (that run's one scenario); None when the student's rows carry it.
    onehot: Option<Tensor>,
}

impl PolicyTeacher {
    /// The cloning targets `[agents, K, 9]` of the student's observations `[agents, K, D]`:
    /// a teacher without the one-hot sees them without it, a universal teacher of a
    /// scenario-specific student sees them with that scenario's.
    fn targets(&self, obs: &Tensor) -> Tensor {
        let d = self.layout.obs_dim as i64;
        let x = match &self.onehot {
            Some(g) => {
                let (a, k) = (obs.size()[0], obs.size()[1]);
                Tensor::cat(
                    &[obs.shallow_clone(), g.view([1, 1, -1]).expand(&[a, k, -1], false)],
                    -1,
                )
            }
            None if obs.size()[2] > d => obs.narrow(-1, 0, d),
            None => obs.shallow_clone(),
        };
        movement_target(&self.actor.forward(&with_index(&x, &self.layout)))
    }
}

/// A teacher's logits `[.., 9]` as a cloning target: the movement softmax, the message part
/// 0 (cloning compares forces).
fn movement_target(logits: &Tensor) -> Tensor {
    let m = logits.narrow(-1, 0, MOVE_DIM as i64).softmax(-1, Kind::Float);
    Tensor::cat(&[m, Tensor::zeros_like(&logits.narrow(-1, MOVE_DIM as i64, COMM_DIM as i64))], -1)
}

/// Whether observations of `layout` end in the scenario one-hot (MAUPG, universal MAPPO).
fn has_onehot(layout: &NetLayout) -> bool {
    layout.obs_dim == bodyguard_shared::OBS_DIM + bodyguard_shared::scenario::N_SCENARIOS
}

/// Per row of `own_obs` `[agents, B, D]`, the entry of `per_scenario` `[S]` for the row's
/// scenario, `[B]`: read from guard 0's one-hot, the last S floats (a row's scenario is the
/// same for every guard).
fn by_row_scenario(own_obs: &Tensor, per_scenario: &Tensor) -> Tensor {
    let s = per_scenario.size()[0];
    let plain = own_obs.size()[2] - s;
    own_obs.select(0, 0).narrow(-1, plain, s).matmul(per_scenario)
}

/// `out` `[agents, B, 9]` with the rows whose scenario `mask` `[S]` marks (read from guard
/// 0's one-hot, the last S floats of `own_obs` `[agents, B, D]`; every row when `mask` is
/// None) replaced by `teacher` of their observations `[agents, K, D]`. Only those rows go
/// through the teacher, without gradient.
fn replace_taught(
    out: Tensor,
    own_obs: &Tensor,
    mask: Option<&Tensor>,
    teacher: impl FnOnce(&Tensor) -> Tensor,
) -> Tensor {
    let Some(mask) = mask else {
        return tch::no_grad(|| teacher(own_obs));
    };
    let rows = by_row_scenario(own_obs, mask).nonzero().view(-1);
    if rows.size()[0] == 0 {
        return out;
    }
    let taught = tch::no_grad(|| teacher(&own_obs.index_select(1, &rows)));
    out.index_copy(1, &rows, &taught)
}

/// `[learn.bc_coef_by_scenario]` as the factors `[S]` on the cloning weight of each
/// scenario's rows; `None` when the table is empty. Panics on a layout without the one-hot
/// (`TrainConfig::validate` refuses it first).
fn scenario_bc_scale(cfg: &LearnConfig, layout: &NetLayout) -> Option<Tensor> {
    use bodyguard_shared::scenario::SCENARIO_NAMES;
    if cfg.bc_coef_by_scenario.is_empty() {
        return None;
    }
    assert!(has_onehot(layout), "[learn.bc_coef_by_scenario] needs the scenario one-hot");
    let scale: Vec<f32> = SCENARIO_NAMES.iter().map(|s| cfg.bc_scale(s) as f32).collect();
    Some(Tensor::of_slice(&scale))
}

/// Which scenarios clone the universal actor under another scenario's one-hot
/// (`[learn] bc_teacher`), as the update applies it.
struct SelfTeacher {
    map: Tensor,
    cloned: Tensor,
}

impl SelfTeacher {
    /// `None` when no scenario has a teacher; panics on an unknown name or a layout without
    /// the one-hot (`TrainConfig::validate` refuses both first).
    fn new(cfg: &LearnConfig, layout: &NetLayout) -> Option<Self> {
        use bodyguard_shared::scenario::{scenario_id, N_SCENARIOS};
        if cfg.bc_teacher.is_empty() {
            return None;
        }
        assert!(has_onehot(layout), "[learn] bc_teacher needs the scenario one-hot");
        let n = N_SCENARIOS;
        let mut map: Vec<f32> = (0..n * n).map(|k| f32::from(k / n == k % n)).collect();
        let mut cloned = vec![0f32; n];
        for (student, teacher) in &cfg.bc_teacher {
            let (s, t) = (scenario_id(student).unwrap(), scenario_id(teacher).unwrap());
            map[s * n..][..n].fill(0.0);
            map[s * n + t] = 1.0;
            cloned[s] = 1.0;
        }
        let n = n as i64;
        Some(Self {
            map: Tensor::of_slice(&map).reshape(&[n, n]),
            cloned: Tensor::of_slice(&cloned),
        })
    }
}

impl Maddpg {
    /// Fresh networks, initialised from libtorch's generator seeded with `seed`.
    pub fn new(layout: NetLayout, cfg: LearnConfig, seed: u64) -> Self {
        let (actor, critic, twin, local) = crate::seeded(seed, || {
            let actor = StackedMlp::new(&layout.actor_tensors());
            let critic = StackedMlp::new(&layout.critic_tensors());
            // Drawn after the other networks, so a run without twins is initialised as before.
            let twin = cfg.twin_critics.then(|| StackedMlp::new(&layout.critic_tensors()));
            let local =
                cfg.decomposed_critics.then(|| StackedMlp::new(&layout.local_critic_tensors()));
            (actor, critic, twin, local)
        });
        let target_actor = actor.deep_clone();
        let target_critic = critic.deep_clone();
        let actor_opt = Adam::new(&actor.params, cfg.lr);
        let critic_opt = Adam::new(&critic.params, cfg.lr);
        let twin = twin.map(|critic| {
            let target = critic.deep_clone();
            let opt = Adam::new(&critic.params, cfg.lr);
            Twin { critic, target, opt }
        });
        let local = local.map(|critic| {
            let target = critic.deep_clone();
            let opt = Adam::new(&critic.params, cfg.lr);
            Local { critic, target, opt }
        });
        let kind = crate::precision::kind(cfg.precision);
        let bc_weight = cfg.bc_coef;
        let self_teacher = SelfTeacher::new(&cfg, &layout);
        let bc_scale = scenario_bc_scale(&cfg, &layout);
        Self {
            layout,
            cfg,
            actor,
            critic,
            target_actor,
            target_critic,
            actor_opt,
            critic_opt,
            twin,
            local,
            updates: 0,
            skipped: 0,
            kind,
            bc_weight,
            self_teacher,
            policy_teacher: None,
            bc_scale,
        }
    }

    /// Give `[learn.bc_policy]`'s teacher: the frozen `actor` of layout `layout` (loaded by
    /// `checkpoint::load_teacher`, which checked that it reads this learner's observations:
    /// a universal teacher of a student without the one-hot only when the student's run has
    /// one scenario, which `[learn.bc_policy] scenarios` then names). Panics without
    /// `[learn.bc_policy]` in the config.
    pub fn set_bc_policy(&mut self, actor: StackedMlp, layout: NetLayout) {
        use bodyguard_shared::scenario::{scenario_id, N_SCENARIOS};
        let p = self.cfg.bc_policy.as_ref().expect("[learn.bc_policy] is set");
        let ids: Vec<usize> =
            p.scenarios.iter().map(|n| scenario_id(n).expect("validated scenario name")).collect();
        let mask = |ids: &[usize]| {
            let mut m = vec![0f32; N_SCENARIOS];
            ids.iter().for_each(|&i| m[i] = 1.0);
            Tensor::of_slice(&m)
        };
        let cloned = has_onehot(&self.layout).then(|| mask(&ids));
        let onehot = (!has_onehot(&self.layout) && has_onehot(&layout)).then(|| {
            assert!(ids.iter().all(|&i| i == ids[0]), "one scenario for a universal teacher");
            mask(&ids[..1])
        });
        self.policy_teacher = Some(PolicyTeacher { actor, layout, cloned, onehot });
    }

    /// The cloning targets `[agents, B, 9]` of a batch: QLB's actions `teach` `[B, agents,
    /// 9]`, except on the rows of a scenario with a `[learn] bc_teacher`, where they are the
    /// actor's own movement softmax on the same observations `own_obs` `[agents, B, D]` with
    /// the teacher scenario's one-hot, and on those of a `[learn.bc_policy]` scenario, where
    /// they are that frozen actor's movement softmax. Only the taught rows go through a
    /// teacher (a row's scenario is the same for every guard, so guard 0's one-hot picks
    /// them).
    fn bc_targets(&self, own_obs: &Tensor, teach: &Tensor) -> Tensor {
        let mut out = teach.permute(&[1, 0, 2]);
        if let Some(t) = &self.self_teacher {
            out = replace_taught(out, own_obs, Some(&t.cloned), |obs| {
                let s = t.map.size()[0];
                let plain = obs.size()[2] - s;
                let onehot = obs.narrow(-1, plain, s).matmul(&t.map);
                let as_teacher = Tensor::cat(&[obs.narrow(-1, 0, plain), onehot], -1);
                movement_target(&self.actor.forward_as(&self.actor_input(&as_teacher), self.kind))
            });
        }
        if let Some(p) = &self.policy_teacher {
            out = replace_taught(out, own_obs, p.cloned.as_ref(), |obs| p.targets(obs));
        }
        out
    }

    /// Per agent `[A]`, the cloning term of the actor loss before `bc_weight`: the mean over
    /// the batch of each row's distance to its target ([`bc_distance`]), a row of scenario
    /// `s` weighted by `[learn.bc_coef_by_scenario]`'s factor (read from guard 0's one-hot,
    /// as in [`replace_taught`]).
    fn bc_loss(&self, logits: &Tensor, own_obs: &Tensor, teach: &Tensor) -> Tensor {
        let targets = self.bc_targets(own_obs, teach);
        let Some(scale) = &self.bc_scale else {
            return bc_distance(logits, &targets);
        };
        (row_bc_distance(logits, &targets) * by_row_scenario(own_obs, scale)).mean_dim(
            &[1][..],
            false,
            Kind::Float,
        )
    }

    /// Actions for `n` teams: `obs` is `[n][agents][obs_dim]`, `out` `[n][agents][act_dim]`.
    /// `Some(s)` samples the Gumbel-softmax with the noise scaled by `s` (1: the plain sample);
    /// `None` is the plain softmax (deterministic, as evaluated).
    pub fn act(&self, obs: &[f32], noise: Option<f64>, out: &mut [f32]) {
        act_with(&self.actor, &self.layout, self.cfg.gumbel_temperature, obs, noise, out)
    }

    /// The observation half of every critic's first layer, `[agents, B, H]`: the critics'
    /// input is `[o_1..o_A, a_1..a_A]`, so `x W0 = o W0[obs rows] + a W0[action rows]`, and
    /// the observation part (82% of the first layer at the reference sizes) is computed once
    /// per batch and shared by Q(o, a) and Q(o, mu(o)). One `[B, A*D] x [A*D, A*H]` GEMM
    /// does it for all agents.
    fn critic_obs_part(&self, net: &StackedMlp, obs: &Tensor) -> Tensor {
        let (a, b) = (self.layout.agents as i64, obs.size()[0]);
        let s = net.stacks();
        let od = a * self.layout.obs_dim as i64;
        let h = self.layout.hidden as i64;
        let w_obs = net.params[0].narrow(1, 0, od).permute(&[1, 0, 2]).reshape(&[od, s * h]);
        let x = obs.reshape(&[b, od]).to_kind(self.kind);
        // `[stacks, B, H]`: a shared critic's observation part is the same for every agent.
        x.mm(&w_obs.to_kind(self.kind)).reshape(&[b, s, h]).permute(&[1, 0, 2])
    }

    /// Observations `[agents, B, D]` as the actor takes them: with shared networks, each
    /// agent's index one-hot appended.
    fn actor_input(&self, x: &Tensor) -> Tensor {
        with_index(x, &self.layout)
    }

    /// `Q_i` for every agent, `[agents, B]`, from the observation part of the first layer
    /// (`critic_obs_part`) and, per agent, the team's actions `[agents, B, A, 9]`.
    fn critic_rest(&self, net: &StackedMlp, obs_part: &Tensor, acts: &Tensor) -> Tensor {
        let k = self.kind;
        let (a, b) = (self.layout.agents as i64, obs_part.size()[1]);
        let p: Vec<Tensor> =
            net.params.iter().map(|t| crate::nets::stack_to(&t.to_kind(k), a)).collect();
        let od = a * self.layout.obs_dim as i64;
        let ad = a * self.layout.act_dim as i64;
        let w_act = p[0].narrow(1, od, ad);
        let x = acts.reshape(&[a, b, -1]).to_kind(k);
        let pre = obs_part + p[1].baddbmm(&x, &w_act, 1.0, 1.0);
        let pre = if self.layout.shared {
            // Agent i's one-hot index input selects row i of the index rows: a per-agent
            // bias of the first layer.
            let idx = net.params[0].narrow(1, od + ad, a).to_kind(k); // [1, A, H]
            pre + idx.reshape(&[a, 1, -1])
        } else {
            pre
        };
        let h = pre.relu();
        let h = p[3].baddbmm(&h, &p[2], 1.0, 1.0).relu();
        p[5].baddbmm(&h, &p[4], 1.0, 1.0).squeeze_dim(2).to_kind(Kind::Float)
    }

    /// `Q_i(o, acts)` of every agent under the critics `net`, `[agents, B]`.
    fn q_of(&self, net: &StackedMlp, obs: &Tensor, acts: &Tensor) -> Tensor {
        self.critic_rest(net, &self.critic_obs_part(net, obs), acts)
    }

    /// The centralised critics' TD target ([`Maddpg::td_targets`]'s first).
    pub fn td_target(&self, batch: &Batch) -> Tensor {
        self.td_targets(batch).0
    }

    /// The TD targets, `[agents, B]`: y_i = r_i + gamma^n (1 - done) Q'_i(o', mu'(o')) for
    /// the centralised critics (a row's r_i sums n = `n_step` discounted rewards, o' is n steps
    /// on), with target actions drawn by Gumbel-softmax from the target actors (with twin
    /// critics, Q' is the smaller of the two target critics' values on the same target
    /// actions). With local critics (DE-MADDPG) the centralised ones learn the team part
    /// r_i - ind_i and the second target is the local critics': ind_i + gamma (1 - done)
    /// Q'loc_i(o'_i, mu'_i(o'_i)), on the same target actions.
    pub fn td_targets(&self, batch: &Batch) -> (Tensor, Option<Tensor>) {
        tch::no_grad(|| {
            let a = self.layout.agents as i64;
            let b = batch.obs.size()[0];
            let next_obs = batch.next_obs.permute(&[1, 0, 2]);
            let next_logits = self.target_actor.forward_as(&self.actor_input(&next_obs), self.kind);
            let own_next = gumbel_softmax(&next_logits, self.cfg.gumbel_temperature);
            let next_act =
                own_next.permute(&[1, 0, 2]).reshape(&[1, b, a, -1]).expand(&[a, b, a, -1], false);
            let mut q_next = self.q_of(&self.target_critic, &batch.next_obs, &next_act);
            if let Some(t) = &self.twin {
                q_next = q_next.minimum(&self.q_of(&t.target, &batch.next_obs, &next_act));
            }
            let not_done = (-&batch.done + 1.0).reshape(&[1, b]);
            let (scale, discount) = (self.cfg.reward_scale, self.cfg.bootstrap_discount());
            let rew = batch.rew.transpose(0, 1);
            match (&self.local, &batch.ind) {
                (None, _) => (rew * scale + q_next * not_done * discount, None),
                (Some(l), Some(ind)) => {
                    let ind = ind.transpose(0, 1);
                    let team = (rew - &ind) * scale + q_next * &not_done * discount;
                    let q_loc = self.local_q(&l.target, &next_obs, &own_next);
                    (team, Some(ind * scale + q_loc * not_done * discount))
                }
                (Some(_), None) => {
                    panic!("decomposed critics train on batches with individual rewards")
                }
            }
        })
    }

    /// The local critics `net`'s `Q_i(o_i, a_i)`, `[agents, B]`, of observations `obs` and
    /// actions `acts` (`[agents, B, ..]`).
    fn local_q(&self, net: &StackedMlp, obs: &Tensor, acts: &Tensor) -> Tensor {
        let x = Tensor::cat(&[obs.shallow_clone(), acts.to_kind(obs.kind())], 2);
        net.forward_as(&with_index(&x, &self.layout), self.kind).squeeze_dim(2).to_kind(Kind::Float)
    }

    /// One MADDPG update of every agent on `batch`.
    pub fn update(&mut self, batch: &Batch) -> UpdateStats {
        let a = self.layout.agents as i64;
        let b = batch.obs.size()[0];

        // Critics: regress Q_i(o, a) on the TD target (and the local critics on theirs).
        let (y, y_local) = self.td_targets(batch);
        let team_act = batch.act.reshape(&[1, b, a, -1]).expand(&[a, b, a, -1], false);
        let obs_part = self.critic_obs_part(&self.critic, &batch.obs);
        let q = self.critic_rest(&self.critic, &obs_part, &team_act);
        let mse = |q: &Tensor| {
            (q - &y).pow_tensor_scalar(2).mean_dim(&[1][..], false, Kind::Float).sum(Kind::Float)
        };
        let critic_loss = mse(&q);
        let twin_loss =
            self.twin.as_ref().map(|t| mse(&self.q_of(&t.critic, &batch.obs, &team_act)));
        let own_obs = batch.obs.permute(&[1, 0, 2]);
        let local = self.local.as_ref().zip(y_local.as_ref()).map(|(l, y)| {
            let q = self.local_q(&l.critic, &own_obs, &batch.act.permute(&[1, 0, 2]));
            let loss = (&q - y)
                .pow_tensor_scalar(2)
                .mean_dim(&[1][..], false, Kind::Float)
                .sum(Kind::Float);
            (q, loss)
        });
        // TD3's delayed policy updates: the actors (and the targets) move once per
        // `policy_delay` critic updates.
        let actor_step = (self.updates + 1).is_multiple_of(self.cfg.policy_delay.max(1) as u64);

        // Actors: agent i's own action is re-drawn from mu_i, the others come from the batch.
        // The actor loss only needs gradients with respect to the actions, so the shared
        // observation part enters it as a constant.
        let logits = self.actor.forward_as(&self.actor_input(&own_obs), self.kind);
        let own = gumbel_softmax(&logits, self.cfg.gumbel_temperature); // [A, B, 9]
        let mask = Tensor::eye(a, (Kind::Float, tch::Device::Cpu)).reshape(&[a, 1, a, 1]);
        let mixed = &team_act * (-&mask + 1.0) + own.unsqueeze(2) * &mask;
        let q_pi = self.critic_rest(&self.critic, &obs_part.detach(), &mixed);
        // DE-MADDPG: the actor ascends the team critic's value plus its local critic's.
        let q_pi = match &self.local {
            Some(l) => q_pi + self.local_q(&l.critic, &own_obs, &own),
            None => q_pi,
        };
        let reg = logits.pow_tensor_scalar(2).mean_dim(&[1, 2][..], false, Kind::Float);
        // `q_coef` 0 (the cloning-only ablation) leaves the cloning term alone.
        let q_term = -q_pi.mean_dim(&[1][..], false, Kind::Float) * self.cfg.q_coef
            + reg * self.cfg.logit_reg;
        // Behaviour cloning towards QLB (or a scenario's `bc_teacher`): the squared distance
        // between the forces the policy's movement softmax (its evaluated action) and the
        // teacher's action give, / 25.
        let q_term = match batch.teach.as_ref().filter(|_| self.bc_weight > 0.0) {
            Some(t) => q_term + self.bc_loss(&logits, &own_obs, t) * self.bc_weight,
            None => q_term,
        };
        let actor_loss = if self.cfg.entropy_coef > 0.0 {
            q_term - part_entropy_sum(&logits) * self.cfg.entropy_coef
        } else {
            q_term
        }
        .sum(Kind::Float);

        let (entropy_move, entropy_msg) = part_entropies(&logits);
        // The twins' loss is in `critic_loss`, so a non-finite one skips the update below.
        let twin_value = twin_loss.as_ref().map_or(0.0, |l| l.double_value(&[]));
        let local_value = local.as_ref().map_or(0.0, |(_, l)| l.double_value(&[]));
        // With local critics an agent's value is the sum of its two critics'.
        let q_local = local.as_ref().map_or(0.0, |(q, _)| q.mean(Kind::Float).double_value(&[]));
        let stats = UpdateStats {
            critic_loss: critic_loss.double_value(&[]) + twin_value + local_value,
            actor_loss: actor_loss.double_value(&[]),
            q_mean: q.mean(Kind::Float).double_value(&[]) + q_local,
            entropy_move,
            entropy_msg,
            ..UpdateStats::default()
        };
        if !(stats.critic_loss.is_finite() && stats.actor_loss.is_finite()) {
            self.skipped += 1;
            return stats;
        }
        // Both losses are differentiated before either network changes, as in the
        // reference implementation's per-agent update.
        let clip = self.cfg.grad_clip;
        let g_critic = Tensor::run_backward(&[&critic_loss], &self.critic.params, false, false);
        let g_twin = match (&self.twin, &twin_loss) {
            (Some(t), Some(l)) => {
                Some(flatten(&Tensor::run_backward(&[l], &t.critic.params, false, false)))
            }
            _ => None,
        };
        let g_local = match (&self.local, &local) {
            (Some(l), Some((_, loss))) => {
                Some(flatten(&Tensor::run_backward(&[loss], &l.critic.params, false, false)))
            }
            _ => None,
        };
        let g_actor = actor_step.then(|| {
            flatten(&Tensor::run_backward(&[&actor_loss], &self.actor.params, false, false))
        });
        let mut g_critic = flatten(&g_critic);
        // Per network: per agent, or the one shared network as a whole.
        let sc = self.critic.stacks();
        let nc = clip_flat_per_agent(&mut g_critic, &self.critic.agent_of, sc, clip);
        self.critic_opt.step_flat(&mut self.critic.flat, &g_critic);
        if let (Some(t), Some(mut g)) = (self.twin.as_mut(), g_twin) {
            let _ = clip_flat_per_agent(&mut g, &t.critic.agent_of, sc, clip);
            t.opt.step_flat(&mut t.critic.flat, &g);
        }
        if let (Some(l), Some(mut g)) = (self.local.as_mut(), g_local) {
            let _ = clip_flat_per_agent(&mut g, &l.critic.agent_of, l.critic.stacks(), clip);
            l.opt.step_flat(&mut l.critic.flat, &g);
        }
        let mut grad_norm_actor = f64::NAN;
        if let Some(mut g_actor) = g_actor {
            let sa = self.actor.stacks();
            let na = clip_flat_per_agent(&mut g_actor, &self.actor.agent_of, sa, clip);
            grad_norm_actor = na.mean(Kind::Float).double_value(&[]);
            self.actor_opt.step_flat(&mut self.actor.flat, &g_actor);
            self.target_critic.soft_update(&self.critic, self.cfg.tau);
            self.target_actor.soft_update(&self.actor, self.cfg.tau);
            if let Some(t) = self.twin.as_mut() {
                t.target.soft_update(&t.critic, self.cfg.tau);
            }
            if let Some(l) = self.local.as_mut() {
                l.target.soft_update(&l.critic, self.cfg.tau);
            }
        }
        self.updates += 1;
        UpdateStats {
            grad_norm_critic: nc.mean(Kind::Float).double_value(&[]),
            grad_norm_actor,
            applied: true,
            ..stats
        }
    }
}

/// What the critics make of other actions than the policy's, per agent and row (`[agents,
/// B]`): the diagnostic of `bodyguard experiment probe` ([`Maddpg::probe`]).
pub struct CriticProbe {
    /// The value agent i's actor ascends (its critic, plus its local critic with decomposed
    /// critics) with agent i acting the alternative, minus that value at the policy's own
    /// action. The other agents' actions are the team's in both.
    pub dq_alt: Tensor,
    /// The same for another action (e.g. a uniformly random move): how much any other action
    /// changes the value, the scale `dq_alt` is read against.
    pub dq_other: Tensor,
    /// Cosine between the actor's ascent direction (the value's gradient with respect to the
    /// movement probabilities at the policy's action) and the step from the policy's movement
    /// to the alternative's, both projected onto the probability simplex's tangent (sum zero):
    /// does the deterministic policy gradient lead towards the alternative?
    pub cos_alt: Tensor,
    /// The value at the policy's own action.
    pub q_pi: Tensor,
}

impl Maddpg {
    /// The value agent i's actor ascends, `[agents, B]`, with agent i acting `own` `[agents, B,
    /// 9]` and the others as in `team` `[B, agents, 9]`; `obs` is `[B, agents, D]`.
    pub fn own_values(&self, obs: &Tensor, team: &Tensor, own: &Tensor) -> Tensor {
        let (a, b) = (self.layout.agents as i64, obs.size()[0]);
        let team_act = team.reshape(&[1, b, a, -1]).expand(&[a, b, a, -1], false);
        let mask = Tensor::eye(a, (Kind::Float, tch::Device::Cpu)).reshape(&[a, 1, a, 1]);
        let mixed = &team_act * (-&mask + 1.0) + own.unsqueeze(2) * &mask;
        let obs_part = self.critic_obs_part(&self.critic, obs).detach();
        let q = self.critic_rest(&self.critic, &obs_part, &mixed);
        match &self.local {
            Some(l) => q + self.local_q(&l.critic, &obs.permute(&[1, 0, 2]), own),
            None => q,
        }
    }

    /// Probe the critics at the states `obs` `[B, agents, D]` with the team acting `team` `[B,
    /// agents, 9]`: against the policy's deterministic action (the softmax of its logits, as
    /// evaluated), how do they value agent i acting as in `alt` `[B, agents, 9]` (e.g. QLB's
    /// action) or as in `other` (the same shape, e.g. a random action), and where does the
    /// actor's gradient point?
    pub fn probe(&self, obs: &Tensor, team: &Tensor, alt: &Tensor, other: &Tensor) -> CriticProbe {
        let mv = MOVE_DIM as i64;
        let own_obs = obs.permute(&[1, 0, 2]);
        let mu = tch::no_grad(|| {
            softmax_parts(&self.actor.forward_as(&self.actor_input(&own_obs), self.kind))
        })
        .detach()
        .set_requires_grad(true);
        let q_pi = self.own_values(obs, team, &mu);
        let g = Tensor::run_backward(&[&q_pi.sum(Kind::Float)], &[&mu], false, false)
            .pop()
            .expect("one gradient");
        let mu = mu.detach();
        let alt_own = alt.permute(&[1, 0, 2]);
        let (q_alt, q_other) = tch::no_grad(|| {
            let other_own = other.permute(&[1, 0, 2]);
            (self.own_values(obs, team, &alt_own), self.own_values(obs, team, &other_own))
        });
        let q_pi = q_pi.detach();
        let tangent = |t: &Tensor| t - t.mean_dim(&[2][..], true, Kind::Float);
        let gm = tangent(&g.narrow(2, 0, mv));
        let d = tangent(&(alt_own.narrow(2, 0, mv) - mu.narrow(2, 0, mv)));
        let norm = |t: &Tensor| {
            t.pow_tensor_scalar(2).sum_dim_intlist(&[2][..], false, Kind::Float).sqrt()
        };
        let dot = (&gm * &d).sum_dim_intlist(&[2][..], false, Kind::Float);
        let cos_alt = dot / (norm(&gm) * norm(&d) + 1e-12);
        CriticProbe { dq_alt: &q_alt - &q_pi, dq_other: &q_other - &q_pi, cos_alt, q_pi }
    }
}

/// The matrix products of one update, per agent, as `(k, n, times)`: a `[B, k] x [k, n]`
/// product (or its transposed twins in the backward pass, which cost the same) done `times`
/// times. The critic's observation part is listed per agent (`A*D x H`) though it runs as one
/// wide product for all agents. Element-wise work (Gumbel-softmax, Adam, ...) is left out:
/// at the reference sizes it is a few percent of the arithmetic.
pub fn update_products(l: &NetLayout) -> Vec<(usize, usize, usize)> {
    let (a, d, h, act) = (l.agents, l.obs_dim, l.hidden, l.act_dim);
    vec![
        // Actors: target forward, forward, weight gradients (3) and the backward pass's
        // hidden-layer input gradients (1 more for layers 1 and 2).
        (d, h, 3),
        (h, h, 4),
        (h, act, 4),
        // Critics' observation part: target forward, forward, weight gradient; Q(o, mu(o))
        // reuses the forward.
        (a * d, h, 3),
        // Critics' action part and hidden layers: target forward, forward, weight gradients,
        // Q(o, mu(o)) forward and its input gradient (5), plus the critic loss's input
        // gradients of layers 1 and 2 (1 more).
        (a * act, h, 5),
        (h, h, 6),
        (h, 1, 6),
    ]
}

/// Floating-point operations in the matrix products of one update at batch `batch`
/// (2 per multiply-add).
pub fn update_flops(l: &NetLayout, batch: usize) -> f64 {
    let macs: usize = update_products(l).iter().map(|&(k, n, t)| k * n * t).sum();
    2.0 * (macs * l.agents * batch) as f64
}

/// `x` `[agents, B, D]` with, for shared networks, each agent's index one-hot appended
/// (`[agents, B, D + agents]`); unchanged otherwise.
pub fn with_index(x: &Tensor, layout: &NetLayout) -> Tensor {
    if !layout.shared {
        return x.shallow_clone();
    }
    let s = x.size();
    let (a, b) = (s[0], s[1]);
    let eye = Tensor::eye(a, (x.kind(), x.device())).reshape(&[a, 1, a]).expand(&[a, b, a], false);
    Tensor::cat(&[x.shallow_clone(), eye], 2)
}

/// Batched policy forward shared by the learner and the evaluation controller: exploring
/// (`noise = Some(s)`) samples the Gumbel-softmax with its noise scaled by s, else the plain
/// softmax.
pub fn act_with(
    actor: &StackedMlp,
    layout: &NetLayout,
    temperature: f64,
    obs: &[f32],
    noise: Option<f64>,
    out: &mut [f32],
) {
    let (a, d) = (layout.agents, layout.obs_dim);
    let n = obs.len() / (a * d);
    assert_eq!(obs.len(), n * a * d, "observations must be [n][agents][obs_dim]");
    assert_eq!(out.len(), n * a * layout.act_dim, "actions must be [n][agents][act_dim]");
    tch::no_grad(|| {
        let x = Tensor::of_slice(obs).reshape(&[n as i64, a as i64, d as i64]).permute(&[1, 0, 2]);
        let logits = actor.forward(&with_index(&x, layout));
        let y = match noise {
            Some(s) => gumbel_softmax_scaled(&logits, temperature, s),
            None => softmax_parts(&logits),
        };
        let y = y.permute(&[1, 0, 2]).contiguous();
        y.copy_data(out, out.len());
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::{Replay, Transition};

    fn tiny() -> (NetLayout, LearnConfig) {
        let layout = NetLayout {
            agents: 4,
            obs_dim: 6,
            act_dim: 9,
            hidden: 16,
            shared: false,
            critic: bodyguard_shared::Critic::Q,
        };
        let cfg = LearnConfig { batch_size: 32, ..LearnConfig::default() };
        (layout, cfg)
    }

    fn batch_with_done(done: f32) -> Batch {
        let mut r = Replay::new(16, 4, 6, 9, 0);
        let obs = [0.3f32; 24];
        let act = [0.1f32; 36];
        r.push(&Transition {
            obs: &obs,
            act: &act,
            rew: &[1.0, 2.0, 3.0, 4.0],
            ind: &[],
            teach: &[],
            next_obs: &obs,
            terminal: done == 1.0,
            scenario: 0,
        });
        r.sample(8)
    }

    #[test]
    fn terminal_transitions_do_not_bootstrap() {
        let (layout, cfg) = tiny();
        let m = Maddpg::new(layout, cfg, 0);
        let y = m.td_target(&batch_with_done(1.0));
        let want = Tensor::of_slice(&[1.0f32, 2.0, 3.0, 4.0]).reshape(&[4, 1]);
        assert!((y - want).abs().max().double_value(&[]) < 1e-6);
    }

    #[test]
    fn truncated_transitions_bootstrap_through_the_target_critic() {
        let (layout, cfg) = tiny();
        let gamma = cfg.gamma;
        let m = Maddpg::new(layout, cfg, 0);
        let y = m.td_target(&batch_with_done(0.0));
        let r = Tensor::of_slice(&[1.0f32, 2.0, 3.0, 4.0]).reshape(&[4, 1]);
        // The bootstrap term is gamma * Q' (non-zero for random weights).
        let boot = (y - r) / gamma;
        assert!(boot.abs().min().double_value(&[]) > 1e-6);
    }

    #[test]
    fn n_step_rows_bootstrap_with_gamma_to_the_n() {
        let (layout, cfg) = tiny();
        let gamma = cfg.gamma;
        let r = Tensor::of_slice(&[1.0f32, 2.0, 3.0, 4.0]).reshape(&[4, 1]);
        // One set of networks, and a temperature so high that the target actions are uniform
        // whatever the Gumbel draws (other tests draw from the same generator meanwhile).
        let mut m = Maddpg::new(layout, LearnConfig { gumbel_temperature: 1e7, ..cfg }, 0);
        let one = m.td_target(&batch_with_done(0.0)) - &r;
        m.cfg.n_step = 3;
        let three = m.td_target(&batch_with_done(0.0)) - &r;
        assert!(one.abs().min().double_value(&[]) > 1e-6);
        let err = (three - one * (gamma * gamma)).abs().max().double_value(&[]);
        assert!(err < 1e-5, "{err}");
    }

    /// 300 updates on a replay of 256 terminal transitions with reward -1 everywhere (random
    /// observations): Q must converge to -1. Every update must apply.
    fn fit_constant_reward(layout: NetLayout, cfg: LearnConfig) -> (Maddpg, UpdateStats) {
        let m = Maddpg::new(layout, LearnConfig { lr: 1e-2, ..cfg }, 1);
        let (m, last, _) = fit_constant(m, None);
        (m, last)
    }

    /// 300 updates of `m` on a replay of 256 terminal transitions with reward -1 everywhere
    /// (random observations), of which `ind` is the individual part (a replay that keeps it);
    /// every update must apply. Returns the replay too.
    fn fit_constant(mut m: Maddpg, ind: Option<f32>) -> (Maddpg, UpdateStats, Replay) {
        let r = Replay::new(256, 4, 6, 9, 1);
        let mut r = if ind.is_some() { r.with_individual() } else { r };
        let ind = ind.map(|v| [v; 4]);
        tch::manual_seed(9);
        for _ in 0..256 {
            let obs: Vec<f32> = Vec::from(&Tensor::rand(&[24], (Kind::Float, tch::Device::Cpu)));
            r.push(&Transition {
                obs: &obs,
                act: &[0.2; 36],
                rew: &[-1.0; 4],
                ind: ind.as_ref().map_or(&[][..], |v| &v[..]),
                teach: &[],
                next_obs: &obs,
                terminal: true,
                scenario: 0,
            });
        }
        let mut last = UpdateStats::default();
        for _ in 0..300 {
            last = m.update(&r.sample(32));
            assert!(last.applied);
        }
        (m, last, r)
    }

    #[test]
    fn updates_fit_a_constant_reward() {
        // All rewards -1, every transition terminal: Q must converge to -1.
        let (layout, cfg) = tiny();
        let (m, last) = fit_constant_reward(layout, cfg);
        assert!((last.q_mean + 1.0).abs() < 0.1, "Q = {}", last.q_mean);
        assert_eq!(m.updates, 300);
    }

    fn decomposed() -> Maddpg {
        let (layout, cfg) = tiny();
        Maddpg::new(layout, LearnConfig { decomposed_critics: true, ..cfg }, 4)
    }

    #[test]
    fn decomposed_critics_split_the_target_into_the_team_part_and_the_individual_part() {
        let mut r = Replay::new(16, 4, 6, 9, 0).with_individual();
        let obs = [0.3f32; 24];
        r.push(&Transition {
            obs: &obs,
            act: &[0.1; 36],
            rew: &[1.0, 2.0, 3.0, 4.0],
            ind: &[0.25, 0.5, 0.75, 1.0],
            teach: &[],
            next_obs: &obs,
            terminal: true,
            scenario: 0,
        });
        let (team, local) = decomposed().td_targets(&r.sample(8));
        let col = |v: [f32; 4]| Tensor::of_slice(&v).reshape(&[4, 1]);
        let err = |y: Tensor, want: Tensor| (y - want).abs().max().double_value(&[]);
        assert!(err(team, col([0.75, 1.5, 2.25, 3.0])) < 1e-6, "team: the rest of the reward");
        let local = local.expect("local critics have a target");
        assert!(err(local, col([0.25, 0.5, 0.75, 1.0])) < 1e-6, "local: the individual part");
        // Without local critics the same batch trains one critic on the whole reward.
        let (layout, cfg) = tiny();
        let (whole, none) = Maddpg::new(layout, cfg, 4).td_targets(&r.sample(8));
        assert!(none.is_none());
        assert!(err(whole, col([1.0, 2.0, 3.0, 4.0])) < 1e-6);
    }

    #[test]
    fn decomposed_critics_each_fit_their_part_of_a_constant_reward() {
        // Reward -1 of which -0.25 individual, every transition terminal: the team critics
        // must converge to -0.75 and the local ones to -0.25 (q_mean reports their sum).
        let (m, last, mut r) = fit_constant(decomposed(), Some(-0.25));
        assert!((last.q_mean + 1.0).abs() < 0.1, "Q_team + Q_local = {}", last.q_mean);
        let b = r.sample(64);
        let own_obs = b.obs.permute(&[1, 0, 2]);
        let l = m.local.as_ref().unwrap();
        let q_loc = m.local_q(&l.critic, &own_obs, &b.act.permute(&[1, 0, 2]));
        let q_loc = q_loc.mean(Kind::Float).double_value(&[]);
        assert!((q_loc + 0.25).abs() < 0.05, "Q_local = {q_loc}");
    }

    fn twin(policy_delay: u32) -> Maddpg {
        let (layout, cfg) = tiny();
        Maddpg::new(layout, LearnConfig { twin_critics: true, policy_delay, ..cfg }, 3)
    }

    /// Shift the last bias of a stacked critic, i.e. its Q, by `d`.
    fn shift_q(net: &mut StackedMlp, d: f64) {
        tch::no_grad(|| {
            let _ = net.params[5].g_add_scalar_(d);
        });
    }

    #[test]
    fn twin_critics_bootstrap_from_the_smaller_target_value() {
        let gamma = tiny().1.gamma;
        let batch = batch_with_done(0.0);
        let mut m = twin(1);
        // The target critic ignores the actions (their first-layer rows zeroed), so the
        // Gumbel draws of the target actions, from libtorch's global generator that tests
        // on other threads share, do not enter the comparison.
        let (od, ad) = (4 * 6, 4 * 9);
        tch::no_grad(|| {
            let _ = m.target_critic.params[0].narrow(1, od, ad).zero_();
        });
        // The twin's target is a copy of the first target critic, shifted.
        let copy = m.target_critic.deep_clone();
        let t = m.twin.as_mut().unwrap();
        t.target = copy;
        let target = |m: &Maddpg| m.td_target(&batch);
        shift_q(&mut m.twin.as_mut().unwrap().target, 5.0);
        let above = target(&m);
        let no_twin = {
            let t = m.twin.take();
            let y = target(&m);
            m.twin = t;
            y
        };
        assert!((&above - &no_twin).abs().max().double_value(&[]) < 1e-5, "min takes Q1'");
        shift_q(&mut m.twin.as_mut().unwrap().target, -10.0);
        let below = target(&m);
        let want = &no_twin - 5.0 * gamma;
        assert!((below - want).abs().max().double_value(&[]) < 1e-4, "min takes Q2' = Q1' - 5");
    }

    #[test]
    fn delayed_policy_updates_move_the_actors_every_second_update_only() {
        let mut r = Replay::new(64, 4, 6, 9, 2);
        for k in 0..64 {
            let obs = [k as f32 / 64.0; 24];
            let t = Transition {
                obs: &obs,
                act: &[0.1; 36],
                rew: &[-0.5; 4],
                ind: &[],
                teach: &[],
                next_obs: &obs,
                terminal: k % 7 == 0,
                scenario: 0,
            };
            r.push(&t);
        }
        let mut m = twin(2);
        let snap = |m: &Maddpg| {
            let t = m.twin.as_ref().unwrap();
            [&m.actor, &m.critic, &t.critic, &m.target_actor, &m.target_critic, &t.target]
                .map(|n| n.to_flat())
        };
        let before = snap(&m);
        let u1 = m.update(&r.sample(32));
        let after1 = snap(&m);
        // Update 1: both critics move; actors and every target stay.
        let moved = |a: &[Vec<f32>; 6], b: &[Vec<f32>; 6]| {
            a.iter().zip(b).map(|(x, y)| x != y).collect::<Vec<_>>()
        };
        assert_eq!(moved(&before, &after1), [false, true, true, false, false, false]);
        assert!(u1.applied && u1.grad_norm_actor.is_nan());
        let u2 = m.update(&r.sample(32));
        let after2 = snap(&m);
        assert_eq!(moved(&after1, &after2), [true; 6]);
        assert!(u2.grad_norm_actor.is_finite() && u2.grad_norm_actor > 0.0);
        // The diagnostics average the actor gradient norm over the updates that had one.
        let mut d = DiagSum::default();
        d.add(&u1);
        d.add(&u2);
        let diag = d.take();
        assert!((diag.grad_norm_actor as f64 - u2.grad_norm_actor).abs() < 1e-4);
        assert_eq!(diag.updates, 2);
    }

    #[test]
    fn twin_critics_fit_a_constant_reward() {
        let (layout, cfg) = tiny();
        let (m, last) = fit_constant_reward(layout, LearnConfig { twin_critics: true, ..cfg });
        assert!((last.q_mean + 1.0).abs() < 0.1, "Q = {}", last.q_mean);
        assert!(last.critic_loss.is_finite());
        let t = m.twin.as_ref().unwrap();
        assert_ne!(t.critic.to_flat(), m.critic.to_flat(), "the twin is a second network");
    }

    #[test]
    fn a_checkpoint_holds_the_twin_critics_and_a_twinless_one_is_refused() {
        use crate::checkpoint::{self, CheckpointMeta, Checkpointed, FORMAT_VERSION};
        let dir =
            tempfile::Builder::new().prefix("bg-twin-ckpt-").tempdir().unwrap().keep().join("ckpt");
        let mut m = twin(2);
        m.updates = 7;
        let meta = |m: &Maddpg| CheckpointMeta {
            format_version: FORMAT_VERSION,
            algo: "maddpg".into(),
            scenarios: vec!["street".into()],
            agents: m.layout.agents,
            obs_dim: m.layout.obs_dim,
            act_dim: m.layout.act_dim,
            hidden: m.layout.hidden,
            shared: m.layout.shared,
            layout_hash: format!("{:016x}", m.layout.hash()),
            onehot: false,
            updates: m.updates,
            skipped_updates: 0,
            env_steps: 0,
            adam_steps: [3, 4],
            seed: 0,
            wall_s: 0.0,
            learn: m.cfg.clone(),
            ppo: Default::default(),
            sim: Default::default(),
            tensors: String::new(),
            batches_received: 0,
            env_steps_by_scenario: vec![],
            epoch: 0,
        };
        checkpoint::save(&dir, &m, &meta(&m)).unwrap();
        let mut back = twin(2);
        checkpoint::resume(&dir, &mut back).unwrap();
        let t = (m.twin.as_ref().unwrap(), back.twin.as_ref().unwrap());
        assert_eq!(t.0.critic.to_flat(), t.1.critic.to_flat());
        assert_eq!(t.0.target.to_flat(), t.1.target.to_flat());
        assert_eq!((back.updates, back.critic_opt.t, t.1.opt.t), (7, 4, 4));
        // A checkpoint without twins does not load into a learner with them.
        let (layout, cfg) = tiny();
        let plain = Maddpg::new(layout, cfg, 3);
        checkpoint::save(&dir, &plain, &meta(&plain)).unwrap();
        let err = checkpoint::load_into(&dir, &mut back, false).unwrap_err().to_string();
        assert!(err.contains("twin.critic"), "{err}");
        assert_eq!(plain.named_tensors().len() + 24, back.named_tensors().len());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_split_first_layer_equals_the_concatenated_critic_input() {
        let (layout, cfg) = tiny();
        let m = Maddpg::new(layout, cfg, 7);
        let (a, b) = (4i64, 5i64);
        let obs = Tensor::randn(&[b, a, 6], (Kind::Float, tch::Device::Cpu));
        let acts = Tensor::rand(&[a, b, a, 9], (Kind::Float, tch::Device::Cpu));
        let split = m.critic_rest(&m.critic, &m.critic_obs_part(&m.critic, &obs), &acts);
        // SPEC's critic: one MLP over [o_1..o_A, a_1..a_A] for each agent.
        let o = obs.reshape(&[1, b, -1]).expand(&[a, b, -1], false);
        let x = Tensor::cat(&[o, acts.reshape(&[a, b, -1])], 2);
        let whole = m.critic.forward(&x).squeeze_dim(2);
        assert_eq!(split.size(), vec![a, b]);
        let err = (split - whole).abs().max().double_value(&[]);
        assert!(err < 1e-5, "{err}");
    }

    #[test]
    fn a_shared_critic_is_one_mlp_over_the_inputs_and_the_agent_index() {
        let (layout, cfg) = tiny();
        let layout = NetLayout { shared: true, ..layout };
        let m = Maddpg::new(layout, cfg, 7);
        assert_eq!(m.critic.stacks(), 1);
        let (a, b) = (4i64, 5i64);
        let obs = Tensor::randn(&[b, a, 6], (Kind::Float, tch::Device::Cpu));
        let acts = Tensor::rand(&[a, b, a, 9], (Kind::Float, tch::Device::Cpu));
        let split = m.critic_rest(&m.critic, &m.critic_obs_part(&m.critic, &obs), &acts);
        let o = obs.reshape(&[1, b, -1]).expand(&[a, b, -1], false);
        let idx = Tensor::eye(a, (Kind::Float, tch::Device::Cpu))
            .reshape(&[a, 1, a])
            .expand(&[a, b, a], false);
        let x = Tensor::cat(&[o, acts.reshape(&[a, b, -1]), idx], 2);
        let whole = m.critic.forward(&x).squeeze_dim(2);
        let err = (split - whole).abs().max().double_value(&[]);
        assert!(err < 1e-5, "{err}");
    }

    #[test]
    fn a_shared_actor_tells_the_agents_apart_by_their_index() {
        let (layout, cfg) = tiny();
        let layout = NetLayout { shared: true, ..layout };
        let m = Maddpg::new(layout, cfg.clone(), 3);
        assert_eq!(m.actor.numel(), layout.actor_len());
        let obs = vec![0.5f32; 4 * 6];
        let mut out = vec![0.0f32; 4 * 9];
        m.act(&obs, None, &mut out);
        assert_ne!(out[..9], out[9..18], "same observation, other index, other action");
        // And it learns: the constant-reward fit works through the shared networks.
        let (_, last) = fit_constant_reward(layout, cfg);
        assert!(last.applied && (last.q_mean + 1.0).abs() < 0.1, "Q = {}", last.q_mean);
        assert!(last.grad_norm_critic.is_finite());
    }

    #[test]
    fn the_counted_flops_match_the_reference_sizes() {
        // 94528 multiply-adds per agent and row at obs 41, hidden 64: 0.774 GFLOP at batch
        // 1024 (SPEC's critic over one concatenated input would need 0.946).
        let l = NetLayout {
            agents: 4,
            obs_dim: 41,
            act_dim: 9,
            hidden: 64,
            shared: false,
            critic: bodyguard_shared::Critic::Q,
        };
        assert_eq!(update_flops(&l, 1024), 2.0 * 94_528.0 * 4.0 * 1024.0);
    }

    /// A probe's inputs at random states: observations `[B, 4, 6]`, the team's actions, an
    /// alternative and another action `[B, 4, 9]` (softmax distributions per part). Drawn from
    /// their own generator: libtorch's is shared by the tests running in parallel.
    fn probe_inputs(b: i64) -> (Tensor, Tensor, Tensor, Tensor) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let mut draw = |shape: &[i64], scale: f32| {
            let n = shape.iter().product::<i64>() as usize;
            let v: Vec<f32> = (0..n).map(|_| rng.random_range(-scale..scale)).collect();
            Tensor::of_slice(&v).reshape(shape)
        };
        let obs = draw(&[b, 4, 6], 1.7);
        let (team, alt, other) =
            (draw(&[b, 4, 9], 3.5), draw(&[b, 4, 9], 3.5), draw(&[b, 4, 9], 3.5));
        (obs, softmax_parts(&team), softmax_parts(&alt), softmax_parts(&other))
    }

    #[test]
    fn the_probe_sees_no_change_at_the_policys_own_move() {
        let (layout, cfg) = tiny();
        let m = Maddpg::new(layout, cfg, 3);
        let (obs, team, _, other) = probe_inputs(32);
        // The policy's own action as the alternative (and as the other move).
        let mu = tch::no_grad(|| softmax_parts(&m.actor.forward(&obs.permute(&[1, 0, 2]))))
            .permute(&[1, 0, 2]);
        let p = m.probe(&obs, &team, &mu, &mu);
        assert!(p.dq_alt.abs().max().double_value(&[]) < 1e-5);
        assert!(p.dq_other.abs().max().double_value(&[]) < 1e-5);
        assert!(p.cos_alt.abs().max().double_value(&[]) < 1e-6, "no step, no direction");
        // Another move does change the value.
        let p = m.probe(&obs, &team, &mu, &other);
        assert!(p.dq_other.abs().mean(Kind::Float).double_value(&[]) > 1e-4);
        assert_eq!(p.q_pi.size(), [4, 32]);
    }

    #[test]
    fn the_probes_direction_is_the_sign_of_a_finite_difference_towards_the_alternative() {
        for decomposed in [false, true] {
            let (layout, cfg) = tiny();
            let m = Maddpg::new(layout, LearnConfig { decomposed_critics: decomposed, ..cfg }, 5);
            let (obs, team, alt, other) = probe_inputs(256);
            let p = m.probe(&obs, &team, &alt, &other);
            let mu = tch::no_grad(|| softmax_parts(&m.actor.forward(&obs.permute(&[1, 0, 2]))));
            // A small step of agent i's movement towards the alternative's, message unchanged.
            let step = Tensor::cat(
                &[
                    alt.permute(&[1, 0, 2]).narrow(2, 0, 5) - mu.narrow(2, 0, 5),
                    mu.narrow(2, 5, 4) * 0.0,
                ],
                2,
            );
            let fd = tch::no_grad(|| {
                m.own_values(&obs, &team, &(&mu + &step * 1e-3)) - m.own_values(&obs, &team, &mu)
            });
            let (fd, cos) =
                (Vec::<f32>::from(fd.reshape(&[-1])), Vec::<f32>::from(p.cos_alt.reshape(&[-1])));
            let clear: Vec<_> = fd.iter().zip(&cos).filter(|(f, _)| f.abs() > 1e-6).collect();
            // Whatever the weights (libtorch's generator is shared by parallel tests), most
            // of the 1024 guard-rows have a difference well above rounding.
            assert!(clear.len() > 512, "{} rows with a clear difference", clear.len());
            let agree = clear.iter().filter(|(f, c)| (**f > 0.0) == (**c > 0.0)).count();
            assert!(agree as f64 >= 0.98 * clear.len() as f64, "{agree} of {} agree", clear.len());
            // The cosine is one: at most 1 in size, and both signs occur at random states.
            assert!(cos.iter().all(|c| c.abs() <= 1.0 + 1e-5));
            assert!(cos.iter().any(|c| *c > 0.1) && cos.iter().any(|c| *c < -0.1));
        }
    }

    /// Guard g's evaluated force per unit of the force limit after 200 updates on a replay
    /// whose teacher always pushes guard g along +x (g even) or -y (g odd), rewards 0, with
    /// behaviour-cloning weight `bc`.
    fn cloned_forces(bc: f64) -> Vec<[f32; 2]> {
        trained(LearnConfig { bc_coef: bc, ..tiny().1 }, 0.0).0
    }

    /// [`cloned_forces`] under `cfg` with every reward `rew`: the forces, and the actor loss
    /// of each update.
    fn trained(cfg: LearnConfig, rew: f32) -> (Vec<[f32; 2]>, Vec<f64>) {
        use rand::{Rng, SeedableRng};
        let (layout, _) = tiny();
        let mut m = Maddpg::new(layout, LearnConfig { lr: 1e-2, ..cfg }, 2);
        let mut r = Replay::new(256, 4, 6, 9, 1).with_teacher();
        let mut teach = [0.0f32; 36];
        for g in 0..4 {
            teach[g * 9 + if g % 2 == 0 { 1 } else { 4 }] = 1.0;
        }
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        for _ in 0..256 {
            let obs: Vec<f32> = (0..24).map(|_| rng.random_range(-1.0..1.0)).collect();
            let act: Vec<f32> = (0..36).map(|_| rng.random_range(0.0..0.25)).collect();
            r.push(&Transition {
                obs: &obs,
                act: &act,
                rew: &[rew; 4],
                ind: &[],
                teach: &teach,
                next_obs: &obs,
                terminal: true,
                scenario: 0,
            });
        }
        let mut losses = Vec::new();
        for _ in 0..200 {
            let u = m.update(&r.sample(32));
            assert!(u.applied);
            losses.push(u.actor_loss);
        }
        let obs: Vec<f32> = (0..24).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut out = [0.0f32; 36];
        m.act(&obs, None, &mut out);
        (out.chunks_exact(9).map(|a| [a[1] - a[2], a[3] - a[4]]).collect(), losses)
    }

    #[test]
    fn without_the_critic_s_term_the_actors_only_clone() {
        // Rewards of 50 make every Q large; with the critic's term the actor loss follows -Q.
        let with_q = trained(LearnConfig { bc_coef: 5.0, ..tiny().1 }, 50.0).1;
        assert!(*with_q.last().unwrap() < -1.0, "{:?}", &with_q[190..]);
        // With q_coef = 0 the loss is the cloning distance and the logit regulariser alone
        // (never negative), and the actors still learn the teacher's forces.
        let cfg = LearnConfig { bc_coef: 5.0, q_coef: 0.0, ..tiny().1 };
        let (forces, losses) = trained(cfg, 50.0);
        assert!(losses.iter().all(|l| *l >= 0.0), "{losses:?}");
        for (g, f) in forces.iter().enumerate() {
            let want = if g % 2 == 0 { [1.0, 0.0] } else { [0.0, -1.0] };
            let err = (f[0] - want[0]).abs() + (f[1] - want[1]).abs();
            assert!(err < 0.3, "guard {g}: force {f:?}, teacher {want:?}");
        }
    }

    #[test]
    fn behaviour_cloning_pulls_the_evaluated_force_to_the_teachers() {
        let cloned = cloned_forces(5.0);
        for (g, f) in cloned.iter().enumerate() {
            let want = if g % 2 == 0 { [1.0, 0.0] } else { [0.0, -1.0] };
            let err = (f[0] - want[0]).abs() + (f[1] - want[1]).abs();
            assert!(err < 0.3, "guard {g}: force {f:?}, teacher {want:?}");
        }
        // Without the term nothing pulls it there (the rewards are all 0).
        let free = cloned_forces(0.0);
        assert!(free.iter().all(|f| f[0].abs() + f[1].abs() < 0.7), "{free:?}");
    }

    #[test]
    fn a_scenario_with_a_bc_teacher_clones_the_actor_under_the_teacher_s_one_hot() {
        use bodyguard_shared::{N_SCENARIOS, OBS_DIM};
        use rand::{Rng, SeedableRng};
        let d = OBS_DIM + N_SCENARIOS;
        let layout = NetLayout { obs_dim: d, ..tiny().0 };
        let teacher = [("random-landmark".to_string(), "pie-in-the-face".to_string())];
        let cfg = LearnConfig { bc_teacher: teacher.into_iter().collect(), ..tiny().1 };
        let m = Maddpg::new(layout, cfg, 3);
        // Row 0 of Random Landmark (taught by Pie-in-the-Face), row 1 of Shopping Mall (QLB).
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        let mut obs: Vec<f32> = (0..2 * 4 * d).map(|_| rng.random_range(-1.0..1.0)).collect();
        for (row, id) in [(0, 0), (1, 1)] {
            for o in obs[row * 4 * d..][..4 * d].chunks_exact_mut(d) {
                bodyguard_shared::scenario::write_onehot(o, id);
            }
        }
        let qlb: Vec<f32> = (0..2 * 4 * 9).map(|k| f32::from(k % 9 == 1 + k % 4)).collect();
        // Rows of `[B, 4, w]` in, the targets `[4, B, 9]` back as rows.
        let t = |v: &[f32], w: usize| Tensor::of_slice(v).reshape(&[-1, 4, w as i64]);
        let targets = |obs: &[f32], qlb: &[f32]| {
            let got = m.bc_targets(&t(obs, d).permute(&[1, 0, 2]), &t(qlb, 9));
            Vec::<f32>::from(got.permute(&[1, 0, 2]).contiguous().view(-1))
        };
        let got = targets(&obs, &qlb);
        // Shopping Mall's row: QLB's actions, unchanged.
        assert_eq!(&got[36..], &qlb[36..]);
        // Only the taught rows go through the actor: the rows swapped give the targets
        // swapped, and a batch of Shopping Mall alone is QLB's actions.
        let swap = |v: &[f32], w: usize| [&v[4 * w..], &v[..4 * w]].concat();
        assert_eq!(targets(&swap(&obs, d), &swap(&qlb, 9)), swap(&got, 9));
        assert_eq!(&targets(&obs[4 * d..], &qlb[36..])[..], &qlb[36..]);
        // Random Landmark's row: the actor's movement softmax on that row's observation with
        // Pie-in-the-Face's one-hot (what `act` evaluates), its message part 0.
        let mut as_pf = obs[..4 * d].to_vec();
        for o in as_pf.chunks_exact_mut(d) {
            bodyguard_shared::scenario::write_onehot(o, 3);
        }
        let (mut want, mut own) = ([0f32; 36], [0f32; 36]);
        m.act(&as_pf, None, &mut want);
        m.act(&obs[..4 * d], None, &mut own);
        for g in 0..4 {
            let (w, o, x) = (&want[g * 9..][..5], &own[g * 9..][..5], &got[g * 9..][..9]);
            let err = x[..5].iter().zip(w).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
            assert!(err < 1e-5, "guard {g}: {x:?} against {w:?}");
            assert!(x[5..].iter().all(|&c| c == 0.0), "{x:?}");
            // The one-hot matters: the scenario's own softmax differs from the teacher's.
            assert!(w.iter().zip(o).any(|(a, b)| (a - b).abs() > 1e-4), "{w:?} {o:?}");
        }
    }

    #[test]
    fn a_cloning_weight_per_scenario_weights_each_row_by_its_scenario_s_factor() {
        use bodyguard_shared::{N_SCENARIOS, OBS_DIM};
        use rand::{Rng, SeedableRng};
        let d = OBS_DIM + N_SCENARIOS;
        let layout = NetLayout { obs_dim: d, ..tiny().0 };
        let table = [("random-landmark".to_string(), 20.0), ("street".to_string(), 0.0)];
        let cfg = LearnConfig { bc_coef: 10.0, ..tiny().1 };
        let scaled =
            LearnConfig { bc_coef_by_scenario: table.into_iter().collect(), ..cfg.clone() };
        let (plain, m) = (Maddpg::new(layout, cfg, 3), Maddpg::new(layout, scaled, 3));
        // Rows of Random Landmark (x2), Shopping Mall (x1, unnamed) and Street (x0).
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let mut obs: Vec<f32> = (0..3 * 4 * d).map(|_| rng.random_range(-1.0..1.0)).collect();
        for (row, id) in [(0, 0), (1, 1), (2, 2)] {
            for o in obs[row * 4 * d..][..4 * d].chunks_exact_mut(d) {
                bodyguard_shared::scenario::write_onehot(o, id);
            }
        }
        let qlb: Vec<f32> = (0..3 * 4 * 9).map(|k| f32::from(k % 9 == 1 + k % 4)).collect();
        let t = |v: &[f32], w: usize| Tensor::of_slice(v).reshape(&[-1, 4, w as i64]);
        let own_obs = t(&obs, d).permute(&[1, 0, 2]); // [4, 3, d]
        let teach = t(&qlb, 9);
        let logits = tch::no_grad(|| m.actor.forward(&m.actor_input(&own_obs))); // same seed: same actors
        let rows = Vec::<f32>::from(row_bc_distance(&logits, &teach.permute(&[1, 0, 2])).view(-1));
        let got = Vec::<f32>::from(m.bc_loss(&logits, &own_obs, &teach));
        let unscaled = Vec::<f32>::from(plain.bc_loss(&logits, &own_obs, &teach));
        for g in 0..4 {
            let r = &rows[g * 3..][..3];
            assert!(r.iter().all(|&x| x > 1e-4), "guard {g}: every row is off its target");
            let want = (2.0 * r[0] + r[1] + 0.0 * r[2]) / 3.0;
            assert!((got[g] - want).abs() < 1e-6, "guard {g}: {} against {want}", got[g]);
            let mean = r.iter().sum::<f32>() / 3.0;
            assert!((unscaled[g] - mean).abs() < 1e-6, "no table: the plain mean");
        }
    }

    #[test]
    fn a_bc_policy_teaches_its_scenarios_rows_with_its_own_movement_softmax() {
        use bodyguard_shared::{BcPolicy, Critic, PpoConfig, N_SCENARIOS, OBS_DIM};
        use rand::{Rng, SeedableRng};
        let d = OBS_DIM + N_SCENARIOS;
        let student = NetLayout { obs_dim: d, ..tiny().0 };
        let cfg = LearnConfig {
            bc_policy: Some(BcPolicy {
                checkpoint: "unused".into(),
                scenarios: vec!["street".into()],
            }),
            ..tiny().1
        };
        // Rows of `[B, 4, w]` in, the targets `[4, B, 9]` back as rows. Row 0 is Street's
        // (taught), row 1 Shopping Mall's (QLB).
        let t = |v: &[f32], w: usize| Tensor::of_slice(v).reshape(&[-1, 4, w as i64]);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(4);
        let mut obs: Vec<f32> = (0..2 * 4 * d).map(|_| rng.random_range(-1.0..1.0)).collect();
        for (row, id) in [(0, 2), (1, 1)] {
            for o in obs[row * 4 * d..][..4 * d].chunks_exact_mut(d) {
                bodyguard_shared::scenario::write_onehot(o, id);
            }
        }
        let qlb: Vec<f32> = (0..2 * 4 * 9).map(|k| f32::from(k % 9 == 1 + k % 4)).collect();
        let street = t(&obs[..4 * d], d).permute(&[1, 0, 2]); // [4, 1, d]
                                                              // A universal MAPPO teacher (one shared actor on observation + one-hot + guard index)
                                                              // and a MADDPG specialist, which sees the observation without the one-hot.
        let mappo_layout = NetLayout { shared: true, critic: Critic::CentralV, ..student };
        let mappo = crate::ppo::Mappo::new(mappo_layout, PpoConfig::default(), 5);
        let plain = NetLayout { obs_dim: OBS_DIM, ..tiny().0 };
        let maddpg = Maddpg::new(plain, tiny().1, 6);
        let plain_obs = street.narrow(-1, 0, OBS_DIM as i64);
        let mappo_want = mappo.actor.forward(&with_index(&street, &mappo_layout));
        let maddpg_want = maddpg.actor.forward(&plain_obs);
        for (actor, layout, want) in
            [(&mappo.actor, mappo_layout, mappo_want), (&maddpg.actor, plain, maddpg_want)]
        {
            let mut m = Maddpg::new(student, cfg.clone(), 3);
            m.set_bc_policy(actor.deep_clone(), layout);
            let got = m.bc_targets(&t(&obs, d).permute(&[1, 0, 2]), &t(&qlb, 9));
            let got = Vec::<f32>::from(got.permute(&[1, 0, 2]).contiguous().view(-1));
            assert_eq!(&got[36..], &qlb[36..], "Shopping Mall's row clones QLB");
            let want = movement_target(&want); // [4, 1, 9]
            let want = Vec::<f32>::from(want.squeeze_dim(1).contiguous().view(-1));
            for g in 0..4 {
                let (x, w) = (&got[g * 9..][..9], &want[g * 9..][..9]);
                let err = x.iter().zip(w).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
                assert!(err < 1e-5, "guard {g}: {x:?} against the teacher's {w:?}");
                assert!(x[5..].iter().all(|&c| c == 0.0) && x[..5] != qlb[g * 9..][..5]);
            }
        }
        // A Street specialist (no one-hot in its rows) cloning the universal teacher: the
        // teacher sees the specialist's observations with Street's one-hot.
        let mut m = Maddpg::new(plain, cfg.clone(), 3);
        m.set_bc_policy(mappo.actor.deep_clone(), mappo_layout);
        let got = m.bc_targets(&plain_obs, &t(&qlb[..36], 9));
        let got = Vec::<f32>::from(got.squeeze_dim(1).contiguous().view(-1));
        let want = movement_target(&mappo.actor.forward(&with_index(&street, &mappo_layout)));
        let want = Vec::<f32>::from(want.squeeze_dim(1).contiguous().view(-1));
        let err = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(err < 1e-5, "{got:?} against the teacher's {want:?}");
        assert_ne!(&got[..5], &qlb[..5]);
    }

    #[test]
    fn the_cloning_distance_is_zero_at_the_teachers_force_and_grows_away_from_it() {
        // Logits whose softmax puts 1/2 on +x and 1/2 on no-op: force (0.5, 0).
        let big = 20.0f32;
        let l =
            Tensor::of_slice(&[big, big, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).reshape(&[1, 1, 9]);
        let at = Tensor::of_slice(&[0.5f32, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let off = Tensor::of_slice(&[0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let d = |t: &Tensor| bc_distance(&l, &t.reshape(&[1, 1, 9])).double_value(&[0]);
        assert!(d(&at) < 1e-6, "{}", d(&at));
        // From (0.5, 0) to (0, 1): 0.25 + 1.
        assert!((d(&off) - 1.25).abs() < 1e-5, "{}", d(&off));
    }

    #[test]
    fn entropies_of_uniform_and_peaked_logits() {
        let zeros = Tensor::zeros(&[4, 8, 9], (Kind::Float, tch::Device::Cpu));
        let (hm, hc) = part_entropies(&zeros);
        assert!((hm - 5f64.ln()).abs() < 1e-5 && (hc - 4f64.ln()).abs() < 1e-5, "{hm} {hc}");
        let peaked = Tensor::of_slice(&[50.0f32, 0., 0., 0., 0., 0., 0., 0., 0.]).reshape(&[1, 9]);
        let (hm, hc) = part_entropies(&peaked);
        assert!(hm < 1e-6 && (hc - 4f64.ln()).abs() < 1e-5, "{hm} {hc}");
        let sum = part_entropy_sum(&zeros);
        assert_eq!(sum.size(), vec![4]);
        assert!((sum.double_value(&[0]) - 20f64.ln()).abs() < 1e-5);
    }

    #[test]
    fn diagnostics_are_means_over_applied_updates() {
        let mut d = DiagSum::default();
        let u = |q: f64, applied| UpdateStats {
            q_mean: q,
            entropy_move: 1.0,
            applied,
            ..Default::default()
        };
        d.add(&u(-1.0, true));
        d.add(&u(-3.0, true));
        d.add(&u(-100.0, false));
        assert_eq!(d.updates(), 2);
        let m = d.take();
        assert_eq!((m.updates, m.q_mean, m.entropy_move), (2, -2.0, 1.0));
        assert_eq!(d.take(), LearnDiag::default(), "take starts over");
        d.add(&u(-5.0, true));
        assert_eq!(d.latest().q_mean, -5.0);
        assert_eq!(d.latest().q_mean, -5.0, "a window without updates repeats the last one");
    }

    #[test]
    fn the_entropy_bonus_keeps_the_policy_from_collapsing() {
        // A critic that rewards one movement: without the bonus the policy sharpens, with a
        // large one it stays closer to uniform.
        let run = |coef: f64| {
            let (layout, cfg) = tiny();
            let mut m = Maddpg::new(layout, LearnConfig { entropy_coef: coef, ..cfg }, 4);
            let mut r = Replay::new(256, 4, 6, 9, 4);
            tch::manual_seed(5);
            for _ in 0..256 {
                let obs: Vec<f32> =
                    Vec::from(&Tensor::rand(&[24], (Kind::Float, tch::Device::Cpu)));
                let act: Vec<f32> =
                    Vec::from(&Tensor::rand(&[36], (Kind::Float, tch::Device::Cpu)));
                // Reward = each agent's +x movement weight.
                let rew: Vec<f32> = (0..4).map(|i| act[i * 9 + 1]).collect();
                r.push(&Transition {
                    obs: &obs,
                    act: &act,
                    rew: &rew,
                    ind: &[],
                    teach: &[],
                    next_obs: &obs,
                    terminal: true,
                    scenario: 0,
                });
            }
            let mut last = UpdateStats::default();
            for _ in 0..300 {
                last = m.update(&r.sample(32));
            }
            last.entropy_move
        };
        let (plain, bonus) = (run(0.0), run(1.0));
        assert!(bonus > plain + 0.1, "entropy with bonus {bonus} vs without {plain}");
    }

    #[test]
    fn acting_writes_valid_actions() {
        let (layout, cfg) = tiny();
        let m = Maddpg::new(layout, cfg, 2);
        let obs = vec![0.5f32; 3 * 4 * 6];
        let mut out = vec![0.0f32; 3 * 4 * 9];
        for noise in [None, Some(1.0), Some(0.5), Some(0.0)] {
            m.act(&obs, noise, &mut out);
            for row in out.chunks_exact(9) {
                assert!((row[..5].iter().sum::<f32>() - 1.0).abs() < 1e-5);
                assert!((row[5..].iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
        }
    }
}
