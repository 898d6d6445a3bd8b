//! MAPPO and IPPO (Yu et al. 2022) for the four bodyguards, universal: one actor
//! pi(a_i | o_i, g, i) shared by the guards (the observation carries the scenario one-hot g,
//! the agent index is appended), and one value function, centralised on every guard's
//! observation (MAPPO) or local to the guard's own (IPPO), also shared and indexed.
//!
//! Actions are two categorical draws per guard, movement (5) and message (4); the env gets
//! their one-hot encodings, so a row's action field says which were drawn. Rows arrive as
//! the actors publish them (K envs per step, in sequence per actor and scenario); the
//! learner keeps one rollout of `ppo.rollout` team steps, and when it is full: values of
//! every observation and next observation (IMPALA-style: actors run the policy only),
//! GAE(lambda) per env along each chain of consecutive steps, value targets normalised by
//! running statistics, then `epochs` passes of `minibatches` clipped-surrogate steps (the
//! ratio taken against the policy at the round's start; rows acted by an older policy
//! importance-weighted, as decoupled PPO does), and the rollout starts over.
//!
//! Endings: a terminal step (the VIP reached the goal) does not bootstrap; a time-limit
//! step bootstraps from V of its final observation (the row's next observation) and cuts
//! the lambda chain; a rollout's last step bootstraps from V of its next observation.

use crate::adam::{clip_flat_per_agent, flatten, Adam};
use crate::maddpg::{part_entropies, with_index, UpdateStats};
use crate::nets::StackedMlp;
use bodyguard_shared::action::argmax;
pub use bodyguard_shared::action::sample_from_logits;
use bodyguard_shared::{Critic, NetLayout, PpoConfig, Row, COMM_DIM, MOVE_DIM};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::collections::HashMap;
use tch::{Kind, Tensor};

/// The policy's actions for `n` teams (`obs` `[n][agents][obs_dim]`, `actions`
/// `[n][agents][act_dim]`, `logp` `[n][agents]`): one batched forward, then categorical
/// draws (or the modes) per guard.
pub fn act_categorical(
    actor: &StackedMlp,
    layout: &NetLayout,
    obs: &[f32],
    explore: bool,
    rng: &mut Pcg64,
    actions: &mut [f32],
    logp: &mut [f32],
) {
    let (a, d) = (layout.agents, layout.obs_dim);
    let n = obs.len() / (a * d);
    assert_eq!(obs.len(), n * a * d, "observations must be [n][agents][obs_dim]");
    assert_eq!(actions.len(), n * a * layout.act_dim, "actions must be [n][agents][act_dim]");
    assert_eq!(logp.len(), n * a, "log-probabilities must be [n][agents]");
    let mut logits = vec![0.0f32; actions.len()];
    tch::no_grad(|| {
        let x = Tensor::of_slice(obs).reshape(&[n as i64, a as i64, d as i64]).permute(&[1, 0, 2]);
        let y = actor.forward(&with_index(&x, layout)).permute(&[1, 0, 2]).contiguous();
        let len = logits.len();
        y.copy_data(&mut logits, len);
    });
    sample_from_logits(&logits, explore, rng, actions, logp);
}

/// GAE(lambda) over a batch of steps, per element (a step of one agent): `v` and `v_next`
/// are the values of the observation and of the next (or final) observation, `next[i]` the
/// element that continues `i` in its episode within the batch (`None` at an episode's end
/// or the batch's edge), always after it (`next[i] > i`), so one backward pass computes
/// every advantage. Returns (advantages, returns = advantages + v).
pub fn gae(
    rew: &[f32],
    v: &[f32],
    v_next: &[f32],
    terminal: &[bool],
    next: &[Option<usize>],
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = rew.len();
    let mut adv = vec![0.0f32; n];
    for i in (0..n).rev() {
        let boot = if terminal[i] { 0.0 } else { gamma * v_next[i] };
        let delta = rew[i] + boot - v[i];
        let carry = match next[i] {
            Some(j) => {
                debug_assert!(j > i, "a step continues one before it");
                gamma * lambda * adv[j]
            }
            None => 0.0,
        };
        adv[i] = delta + carry;
    }
    let ret = adv.iter().zip(v).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// Running mean and variance of the value targets (parallel Welford over rollouts), kept
/// in one `[mean, var, count]` tensor so checkpoints hold it.
pub struct ValueNorm {
    /// `[mean, var, count]`.
    pub stats: Tensor,
}

impl Default for ValueNorm {
    fn default() -> Self {
        Self { stats: Tensor::of_slice(&[0.0f32, 1.0, 0.0]) }
    }
}

impl ValueNorm {
    fn get(&self) -> (f64, f64, f64) {
        let mut v = [0.0f32; 3];
        self.stats.copy_data(&mut v, 3);
        (v[0] as f64, v[1] as f64, v[2] as f64)
    }

    /// Fold in a batch of targets.
    pub fn update(&mut self, xs: &[f32]) {
        if xs.is_empty() {
            return;
        }
        let (mean, var, count) = self.get();
        let n = xs.len() as f64;
        let bm = xs.iter().map(|&x| x as f64).sum::<f64>() / n;
        let bv = xs.iter().map(|&x| (x as f64 - bm).powi(2)).sum::<f64>() / n;
        let total = count + n;
        let delta = bm - mean;
        let new_mean = mean + delta * n / total;
        let m2 = var * count + bv * n + delta * delta * count * n / total;
        let new = [new_mean as f32, (m2 / total) as f32, total as f32];
        tch::no_grad(|| self.stats.copy_(&Tensor::of_slice(&new)));
    }

    fn std(var: f64) -> f64 {
        var.max(1e-8).sqrt()
    }

    /// `(x - mean) / std`.
    pub fn normalize(&self, x: f32) -> f32 {
        let (m, v, _) = self.get();
        ((x as f64 - m) / Self::std(v)) as f32
    }

    /// `x * std + mean`.
    pub fn denormalize(&self, x: f32) -> f32 {
        let (m, v, _) = self.get();
        (x as f64 * Self::std(v) + m) as f32
    }
}

/// Where rows of one stream (an actor generation's scenario) last ended in the rollout.
#[derive(Debug, Clone, Copy)]
struct StreamEnd {
    base: usize,
    envs: usize,
}

/// The team steps gathered since the last update.
#[derive(Default)]
pub struct Rollout {
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    /// `[steps][agents][2]`: movement and message index drawn.
    act: Vec<i64>,
    logp: Vec<f32>,
    rew: Vec<f32>,
    terminal: Vec<bool>,
    /// The step that continues this one in its env (same stream, next batch), if any.
    next: Vec<Option<usize>>,
    done: Vec<bool>,
    ends: HashMap<u64, StreamEnd>,
    steps: usize,
}

impl Rollout {
    /// Team steps held.
    pub fn len(&self) -> usize {
        self.steps
    }

    /// No step held.
    pub fn is_empty(&self) -> bool {
        self.steps == 0
    }

    /// Add one batch: `rows` are the K envs of one step of `stream` (an actor generation's
    /// scenario). `contiguous`: it is the next step of the envs of the stream's previous
    /// batch, nothing of the stream lost in between; then (same K) it continues their
    /// episodes, otherwise (lost batches) the chains start over.
    pub fn push_batch(&mut self, stream: u64, contiguous: bool, rows: &[Row<'_>]) {
        let base = self.steps;
        if let Some(end) = self.ends.get(&stream) {
            if contiguous && end.envs == rows.len() {
                for k in 0..rows.len() {
                    if !self.done[end.base + k] {
                        self.next[end.base + k] = Some(base + k);
                    }
                }
            }
        }
        for r in rows {
            self.obs.extend_from_slice(r.obs);
            self.next_obs.extend_from_slice(r.next_obs);
            for a in r.act.chunks_exact(MOVE_DIM + COMM_DIM) {
                self.act.push(argmax(&a[..MOVE_DIM]) as i64);
                self.act.push(argmax(&a[MOVE_DIM..]) as i64);
            }
            self.logp.extend_from_slice(r.logp);
            self.rew.extend_from_slice(r.rew);
            self.terminal.push(r.terminal);
            self.done.push(r.done);
            self.next.push(None);
        }
        self.steps += rows.len();
        self.ends.insert(stream, StreamEnd { base, envs: rows.len() });
    }
}

/// The learner's networks, optimiser state and rollout.
pub struct Mappo {
    /// Network shapes (shared networks; the critic is the value function).
    pub layout: NetLayout,
    /// Hyper-parameters.
    pub cfg: PpoConfig,
    /// The shared actor (logits).
    pub actor: StackedMlp,
    /// The shared value function.
    pub value: StackedMlp,
    /// Adam over the actor.
    pub actor_opt: Adam,
    /// Adam over the value function.
    pub value_opt: Adam,
    /// Running statistics of the value targets.
    pub value_norm: ValueNorm,
    /// Update rounds done (one per rollout): the policy version.
    pub updates: u64,
    /// Rounds skipped because a loss was not finite.
    pub skipped: u64,
    /// Rounds ended early by `ppo.target_kl`.
    pub early_stops: u64,
    /// Steps gathered for the next round.
    pub rollout: Rollout,
    round: Option<Round>,
    rng: Pcg64,
}

impl Mappo {
    /// Fresh networks from libtorch's generator seeded with `seed`; the actor's output layer
    /// scaled by 0.01 (MAPPO's small-gain policy head), so the first policy is near uniform.
    pub fn new(layout: NetLayout, cfg: PpoConfig, seed: u64) -> Self {
        assert!(layout.shared && layout.critic != Critic::Q, "MAPPO takes a shared V layout");
        let (actor, value) = crate::seeded(seed, || {
            (StackedMlp::new(&layout.actor_tensors()), StackedMlp::new(&layout.critic_tensors()))
        });
        tch::no_grad(|| {
            for p in &actor.params[4..6] {
                let _ = p.shallow_clone().g_mul_scalar_(0.01);
            }
        });
        let mut actor_opt = Adam::new(&actor.params, cfg.lr);
        let mut value_opt = Adam::new(&value.params, cfg.lr);
        actor_opt.eps = cfg.adam_eps;
        value_opt.eps = cfg.adam_eps;
        Self {
            layout,
            actor,
            value,
            actor_opt,
            value_opt,
            value_norm: ValueNorm::default(),
            updates: 0,
            skipped: 0,
            early_stops: 0,
            rollout: Rollout::default(),
            round: None,
            rng: Pcg64::seed_from_u64(seed ^ 0x5050_0000),
            cfg,
        }
    }

    /// Is a round under way, or the rollout full?
    pub fn due(&self) -> bool {
        self.round.is_some() || self.rollout.len() >= self.cfg.rollout
    }

    /// Is a row of policy version `version` too old to train on?
    pub fn stale(&self, version: u64) -> bool {
        self.updates.saturating_sub(version) > self.cfg.max_policy_lag
    }

    /// The value function's input for observations `[B, agents, D]`: `[agents, B, in]`.
    fn value_input(&self, obs: &Tensor) -> Tensor {
        let s = obs.size();
        let (b, a, d) = (s[0], s[1], s[2]);
        let x = match self.layout.critic {
            Critic::CentralV => obs.reshape(&[1, b, a * d]).expand(&[a, b, a * d], false),
            _ => obs.permute(&[1, 0, 2]),
        };
        with_index(&x, &self.layout)
    }

    /// V (network units) of observations `[B, agents, D]`: `[agents, B]`. The central
    /// value's first layer takes the same observations for every agent, so their part is
    /// one `[B, A*D] x [A*D, H]` product, and each agent's index row adds a bias (a quarter
    /// of the arithmetic of feeding [`Mappo::value_input`] through the network).
    fn values(&self, obs: &Tensor) -> Tensor {
        if self.layout.critic != Critic::CentralV {
            return self.value.forward(&self.value_input(obs)).squeeze_dim(2);
        }
        let s = obs.size();
        let (b, a, d) = (s[0], s[1], s[2]);
        let p = &self.value.params;
        let w0 = p[0].squeeze_dim(0); // [A*D + A, H]
        let x = obs.reshape(&[b, a * d]).mm(&w0.narrow(0, 0, a * d)); // [B, H]
        let idx = w0.narrow(0, a * d, a).unsqueeze(1); // [A, 1, H]
        let h = (x.unsqueeze(0) + idx + &p[1]).relu(); // [A, B, H]
        let h = (h.matmul(&p[2]) + &p[3]).relu();
        (h.matmul(&p[4]) + &p[5]).squeeze_dim(2)
    }

    /// Log-probabilities of the drawn actions and the entropy per sample, for observations
    /// `[B, agents, D]` and action indices `[B, agents, 2]`: `([agents, B], [agents, B])`,
    /// and the logits.
    fn log_probs(&self, obs: &Tensor, act: &Tensor) -> (Tensor, Tensor, Tensor) {
        let logits = self.actor.forward(&with_index(&obs.permute(&[1, 0, 2]), &self.layout));
        let parts = logits.split_with_sizes(&[MOVE_DIM as i64, COMM_DIM as i64], -1);
        let idx = act.permute(&[1, 0, 2]); // [A, B, 2]
                                           // Per part: the drawn index's log-probability, and the entropy.
        let per_part = |j: usize| {
            let lp = parts[j].log_softmax(-1, Kind::Float);
            let chosen = lp.gather(2, &idx.narrow(2, j as i64, 1), false).squeeze_dim(2);
            let h = -(lp.exp() * &lp).sum_dim_intlist(&[-1][..], false, Kind::Float);
            (chosen, h)
        };
        let ((lm, hm), (lc, hc)) = (per_part(0), per_part(1));
        (lm + lc, hm + hc, logits)
    }

    /// Start a round on the full rollout (which then starts over): values of every
    /// observation and next observation, GAE, value targets (normalised), advantages
    /// (normalised over the rollout).
    fn begin_round(&mut self) -> Round {
        let r = std::mem::take(&mut self.rollout);
        let (a, d) = (self.layout.agents as i64, self.layout.obs_dim as i64);
        let n = r.steps as i64;
        let obs = Tensor::of_slice(&r.obs).reshape(&[n, a, d]);
        let next_obs = Tensor::of_slice(&r.next_obs).reshape(&[n, a, d]);
        let (v_raw, v_next_raw) = tch::no_grad(|| (self.values(&obs), self.values(&next_obs)));
        let to_vec = |t: &Tensor| {
            let t = t.transpose(0, 1).contiguous(); // [B, A]
            let mut v = vec![0.0f32; t.numel()];
            let len = v.len();
            t.copy_data(&mut v, len);
            v
        };
        // In return units.
        let (mut v, mut v_next) = (to_vec(&v_raw), to_vec(&v_next_raw));
        if self.cfg.value_norm {
            for x in v.iter_mut().chain(v_next.iter_mut()) {
                *x = self.value_norm.denormalize(*x);
            }
        }
        // Per (step, agent) element: terminal flags and continuations of the step.
        let au = a as usize;
        let terminal: Vec<bool> =
            r.terminal.iter().flat_map(|&t| std::iter::repeat_n(t, au)).collect();
        let next: Vec<Option<usize>> =
            (0..r.steps * au).map(|i| r.next[i / au].map(|j| j * au + i % au)).collect();
        let (g, l) = (self.cfg.gamma as f32, self.cfg.gae_lambda as f32);
        let (adv, ret) = gae(&r.rew, &v, &v_next, &terminal, &next, g, l);
        let targets: Vec<f32> = if self.cfg.value_norm {
            self.value_norm.update(&ret);
            ret.iter().map(|&x| self.value_norm.normalize(x)).collect()
        } else {
            ret
        };
        let mean = adv.iter().sum::<f32>() / adv.len() as f32;
        let var = adv.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / adv.len() as f32;
        let adv_t =
            (Tensor::of_slice(&adv).reshape(&[n, a]) - mean as f64) / (var.sqrt() + 1e-5) as f64;
        // Decoupled PPO (Hilton et al. 2021): the trust region is centred on the policy at the
        // round's start (the proximal policy), and rows acted by an older one (one version
        // behind: acted while the previous round ran) are importance-weighted by
        // pi_prox / pi_acting, truncated at 1 as V-trace truncates (IMPALA). Rows of the
        // current policy get weight 1: plain PPO.
        let act = Tensor::of_slice(&r.act).reshape(&[n, a, 2]);
        let behaviour = Tensor::of_slice(&r.logp).reshape(&[n, a]);
        let prox = tch::no_grad(|| self.log_probs(&obs, &act).0.transpose(0, 1).contiguous());
        let is_weight = (&prox - &behaviour).exp().clamp_max(1.0);
        Round {
            obs,
            act,
            old_logp: prox,
            is_weight,
            adv: adv_t,
            ret: Tensor::of_slice(&targets).reshape(&[n, a]),
            v_old: v_raw.transpose(0, 1).contiguous(),
            order: (0..n).collect(),
            mb: (r.steps / self.cfg.minibatches).max(1),
            done: 0,
            sum: UpdateStats::default(),
            v_mean: v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64,
        }
    }

    /// One minibatch step of the current round (begun first if none is under way). Returns
    /// the round's means over its steps when it ends (`applied == false` when a loss was not
    /// finite and the round was abandoned: the networks keep what earlier steps did), `None`
    /// while it goes on. The learner process polls for transitions between steps.
    pub fn step(&mut self) -> Option<UpdateStats> {
        let mut round = match self.round.take() {
            Some(r) => r,
            None => self.begin_round(),
        };
        let per_epoch = self.cfg.minibatches;
        let j = round.done % per_epoch;
        if j == 0 {
            round.order.shuffle(&mut self.rng);
        }
        let chunk = &round.order[j * round.mb..((j + 1) * round.mb).min(round.order.len())];
        let idx = Tensor::of_slice(chunk);
        let pick = |t: &Tensor| t.index_select(0, &idx);
        let (o, ac, olp) = (pick(&round.obs), pick(&round.act), pick(&round.old_logp));
        let w = pick(&round.is_weight);
        let (adv_b, ret_b, vold_b) = (pick(&round.adv), pick(&round.ret), pick(&round.v_old));
        let (clip, vclip, delta) = (self.cfg.clip, self.cfg.value_clip, self.cfg.huber_delta);

        let (logp, ent, logits) = self.log_probs(&o, &ac);
        let log_ratio = logp.transpose(0, 1) - &olp; // [B, A]
        let ratio = log_ratio.exp();
        // KL(proximal || current), the non-negative estimator E[(r - 1) - log r].
        let kl = tch::no_grad(|| ((&ratio - 1.0) - &log_ratio).mean(Kind::Float).double_value(&[]));
        let tk = self.cfg.target_kl;
        if tk > 0.0 && round.done > 0 && kl > 1.5 * tk {
            // The policy has moved far enough this round: end it here.
            self.early_stops += 1;
            return Some(self.finish_round(round));
        }
        let ent_mean = ent.mean(Kind::Float);
        let policy_loss = -(clipped_surrogate_of_ratio(&ratio, &adv_b, clip) * &w)
            .mean(Kind::Float)
            - &ent_mean * self.cfg.entropy_coef;

        let vals = self.values(&o).transpose(0, 1); // [B, A]
        let huber = |e: &Tensor| {
            let e = e.abs();
            let q = e.clamp_max(delta);
            &q * &q * 0.5 + (e - q) * delta
        };
        let err = huber(&(&vals - &ret_b));
        let vloss = if vclip > 0.0 {
            let clipped = &vold_b + (&vals - &vold_b).clamp(-vclip, vclip);
            err.max_other(&huber(&(clipped - &ret_b)))
        } else {
            err
        }
        .mean(Kind::Float)
            * self.cfg.value_coef;

        let (pl, vl) = (policy_loss.double_value(&[]), vloss.double_value(&[]));
        if !(pl.is_finite() && vl.is_finite()) {
            self.skipped += 1;
            return Some(UpdateStats { critic_loss: vl, actor_loss: pl, ..UpdateStats::default() });
        }
        let ga = Tensor::run_backward(&[&policy_loss], &self.actor.params, false, false);
        let gv = Tensor::run_backward(&[&vloss], &self.value.params, false, false);
        let (mut ga, mut gv) = (flatten(&ga), flatten(&gv));
        let gc = self.cfg.grad_clip;
        let na = clip_flat_per_agent(&mut ga, &self.actor.agent_of, 1, gc);
        let nv = clip_flat_per_agent(&mut gv, &self.value.agent_of, 1, gc);
        self.actor_opt.step_flat(&mut self.actor.flat, &ga);
        self.value_opt.step_flat(&mut self.value.flat, &gv);

        let (em, ec) = part_entropies(&logits);
        let cf = tch::no_grad(|| {
            let out = (&ratio - 1.0).abs().gt(clip).to_kind(Kind::Float);
            out.mean(Kind::Float).double_value(&[])
        });
        let s = &mut round.sum;
        s.actor_loss += pl;
        s.critic_loss += vl;
        s.entropy_move += em;
        s.entropy_msg += ec;
        s.grad_norm_actor += na.double_value(&[0]);
        s.grad_norm_critic += nv.double_value(&[0]);
        s.approx_kl += kl;
        s.clip_frac += cf;
        round.done += 1;
        if round.done < self.cfg.epochs * per_epoch {
            self.round = Some(round);
            return None;
        }
        Some(self.finish_round(round))
    }

    /// End `round`: the version moves on; the means over its steps.
    fn finish_round(&mut self, round: Round) -> UpdateStats {
        self.updates += 1;
        let k = round.done.max(1) as f64;
        let s = round.sum;
        UpdateStats {
            critic_loss: s.critic_loss / k,
            actor_loss: s.actor_loss / k,
            q_mean: round.v_mean,
            entropy_move: s.entropy_move / k,
            entropy_msg: s.entropy_msg / k,
            grad_norm_critic: s.grad_norm_critic / k,
            grad_norm_actor: s.grad_norm_actor / k,
            approx_kl: s.approx_kl / k,
            clip_frac: s.clip_frac / k,
            applied: true,
        }
    }

    /// A whole update round on the full rollout (every step of [`Mappo::step`]).
    pub fn update(&mut self) -> UpdateStats {
        loop {
            if let Some(u) = self.step() {
                return u;
            }
        }
    }
}

/// A round under way: the rollout as tensors with its advantages and targets.
struct Round {
    /// `[B, A, D]`.
    obs: Tensor,
    /// `[B, A, 2]` drawn indices.
    act: Tensor,
    /// `[B, A]` log-probabilities under the policy at the round's start (the proximal one).
    old_logp: Tensor,
    /// `[B, A]` importance weights min(1, pi_prox / pi_acting) of the rows.
    is_weight: Tensor,
    /// `[B, A]` normalised advantages.
    adv: Tensor,
    /// `[B, A]` value targets (normalised when `value_norm`).
    ret: Tensor,
    /// `[B, A]` the value function's outputs at the round's start (network units).
    v_old: Tensor,
    /// Team steps in a random order, reshuffled every epoch.
    order: Vec<i64>,
    /// Team steps per minibatch.
    mb: usize,
    /// Minibatch steps done.
    done: usize,
    sum: UpdateStats,
    /// Mean V (return units) over the rollout.
    v_mean: f64,
}

fn clipped_surrogate_of_ratio(ratio: &Tensor, adv: &Tensor, clip: f64) -> Tensor {
    (ratio * adv).min_other(&(ratio.clamp(1.0 - clip, 1.0 + clip) * adv))
}

/// The clipped surrogate objective per sample, `min(r A, clip(r, 1-e, 1+e) A)` with
/// `r = exp(logp - old_logp)` (what [`Mappo::update`] maximises, written alone for tests).
pub fn clipped_surrogate(logp: &Tensor, old_logp: &Tensor, adv: &Tensor, clip: f64) -> Tensor {
    clipped_surrogate_of_ratio(&(logp - old_logp).exp(), adv, clip)
}

/// A row stream's key: actor, its generation, scenario.
pub fn stream_key(actor: u32, generation: u32, scenario: u32) -> u64 {
    ((actor as u64) << 40) | ((generation as u64) << 8) | scenario as u64
}

pub use bodyguard_shared::action::acting_rng;

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn gae_matches_a_hand_computed_trajectory_with_a_terminal_and_a_truncation() {
        // One env, six steps: 0 -> 1 -> 2 (terminal: goal), 3 -> 4 (truncated: time limit),
        // 5 (the batch's edge). gamma 0.9, lambda 0.5.
        let (g, l) = (0.9f32, 0.5f32);
        let rew = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let v = [0.5, 0.4, 0.3, 0.2, 0.1, 0.6];
        let v_next = [0.4, 0.3, 9.0, 0.1, 0.7, 0.8];
        let terminal = [false, false, true, false, false, false];
        let next = [Some(1), Some(2), None, Some(4), None, None];
        let (adv, ret) = gae(&rew, &v, &v_next, &terminal, &next, g, l);
        // By hand: deltas, then A_t = delta_t + g l A_{t+1} along each chain.
        let d2 = 3.0 - 0.3; // terminal: no bootstrap (v_next 9.0 ignored)
        let d1 = 2.0 + g * 0.3 - 0.4;
        let d0 = 1.0 + g * 0.4 - 0.5;
        let d4 = 5.0 + g * 0.7 - 0.1; // truncated: bootstraps from V(final obs)
        let d3 = 4.0 + g * 0.1 - 0.2;
        let d5 = 6.0 + g * 0.8 - 0.6;
        let a2 = d2;
        let a1 = d1 + g * l * a2;
        let a0 = d0 + g * l * a1;
        let a4 = d4;
        let a3 = d3 + g * l * a4;
        let want = [a0, a1, a2, a3, a4, d5];
        for i in 0..6 {
            assert!((adv[i] - want[i]).abs() < 1e-5, "step {i}: {} vs {}", adv[i], want[i]);
            assert!((ret[i] - (want[i] + v[i])).abs() < 1e-5);
        }
    }

    #[test]
    fn rollout_chains_consecutive_batches_and_cuts_at_endings_and_gaps() {
        let obs = [0.0f32; 4 * 3];
        let act = {
            let mut a = [0.0f32; 4 * 9];
            a[2] = 1.0; // guard 0: movement 2
            a[5 + 3] = 1.0; // guard 0: message 3
            a
        };
        let row = |done: bool| Row {
            obs: &obs,
            act: &act,
            rew: &[0.0; 4],
            ind: &[],
            teach: &[],
            next_obs: &obs,
            terminal: false,
            logp: &[0.0; 4],
            done,
        };
        let mut r = Rollout::default();
        r.push_batch(7, true, &[row(false), row(true)]);
        r.push_batch(7, true, &[row(false), row(false)]); // env 1's episode ended before
        r.push_batch(7, false, &[row(false), row(false)]); // a batch was lost
        r.push_batch(8, true, &[row(false), row(false)]); // another stream's first
        assert_eq!(r.len(), 8);
        assert_eq!(r.next[..4], [Some(2), None, None, None]);
        assert_eq!(r.next[4..], [None; 4]);
        assert_eq!(&r.act[..2], &[2, 3], "the drawn indices recovered from the one-hots");
    }

    #[test]
    fn the_clipped_objective_has_the_plain_gradient_at_ratio_one_and_none_beyond_the_clip() {
        let adv = Tensor::of_slice(&[2.0f32, -1.0]);
        let old = Tensor::of_slice(&[-1.0f32, -1.0]);
        // At ratio 1 the gradient is d(r A)/d logp = A.
        let logp = old.copy().set_requires_grad(true);
        let s = clipped_surrogate(&logp, &old, &adv, 0.2).sum(Kind::Float);
        let g = Tensor::run_backward(&[&s], &[&logp], false, false).remove(0);
        assert!((g - &adv).abs().max().double_value(&[]) < 1e-6);
        // Ratio e^0.5 = 1.65 > 1.2 with A > 0, and e^-0.5 = 0.61 < 0.8 with A < 0: clipped
        // on the side that would gain, so no gradient.
        let logp = Tensor::of_slice(&[-0.5f32, -1.5]).set_requires_grad(true);
        let s = clipped_surrogate(&logp, &old, &adv, 0.2).sum(Kind::Float);
        let g = Tensor::run_backward(&[&s], &[&logp], false, false).remove(0);
        assert!(g.abs().max().double_value(&[]) < 1e-9, "{g:?}");
        // Beyond the clip on the losing side the gradient stays (PPO's pessimistic bound).
        let logp = Tensor::of_slice(&[-1.5f32, -0.5]).set_requires_grad(true);
        let s = clipped_surrogate(&logp, &old, &adv, 0.2).sum(Kind::Float);
        let g = Tensor::run_backward(&[&s], &[&logp], false, false).remove(0);
        let want = (Tensor::of_slice(&[-0.5f32, 0.5]).exp()) * &adv;
        assert!((g - want).abs().max().double_value(&[]) < 1e-5);
    }

    #[test]
    fn value_normalisation_round_trips_and_tracks_the_targets() {
        let mut vn = ValueNorm::default();
        let xs: Vec<f32> = (0..1000).map(|i| -20.0 + 0.01 * i as f32).collect();
        vn.update(&xs[..400]);
        vn.update(&xs[400..]);
        let (m, var, c) = vn.get();
        let want_m = xs.iter().map(|&x| x as f64).sum::<f64>() / 1000.0;
        let want_v = xs.iter().map(|&x| (x as f64 - want_m).powi(2)).sum::<f64>() / 1000.0;
        assert!((m - want_m).abs() < 1e-4 && (var - want_v).abs() < 1e-3 && c == 1000.0);
        for x in [-20.0f32, -15.0, 0.0, 3.5] {
            assert!((vn.denormalize(vn.normalize(x)) - x).abs() < 1e-4);
        }
        assert!(vn.normalize(want_m as f32).abs() < 1e-4);
    }

    #[test]
    fn the_central_value_s_fast_path_equals_the_plain_network() {
        let layout = NetLayout {
            agents: 4,
            obs_dim: 6,
            act_dim: 9,
            hidden: 8,
            shared: true,
            critic: Critic::CentralV,
        };
        let m = Mappo::new(layout, PpoConfig::default(), 2);
        let obs = Tensor::randn(&[5, 4, 6], (Kind::Float, Device::Cpu));
        let plain = m.value.forward(&m.value_input(&obs)).squeeze_dim(2);
        let fast = m.values(&obs);
        assert_eq!(fast.size(), vec![4, 5]);
        assert!((plain - fast).abs().max().double_value(&[]) < 1e-5);
    }

    #[test]
    fn stale_rows_are_those_beyond_the_lag() {
        let layout = NetLayout {
            agents: 4,
            obs_dim: 6,
            act_dim: 9,
            hidden: 8,
            shared: true,
            critic: Critic::CentralV,
        };
        let mut m = Mappo::new(layout, PpoConfig { max_policy_lag: 1, ..PpoConfig::default() }, 0);
        m.updates = 5;
        assert!(!m.stale(5) && !m.stale(4), "current and one behind are trained on");
        assert!(m.stale(3) && m.stale(0));
        assert!(!m.stale(9), "a newer version (a restarted learner) is not stale");
    }

    #[test]
    fn an_update_round_raises_the_advantaged_actions_probability() {
        // Every step: guard 0 is rewarded for movement 1, punished otherwise. After a few
        // rounds the policy prefers movement 1.
        let layout = NetLayout {
            agents: 4,
            obs_dim: 6,
            act_dim: 9,
            hidden: 16,
            shared: true,
            critic: Critic::CentralV,
        };
        // 10 epochs per round (the default is 5): five rounds must move the policy by 0.3.
        let cfg = PpoConfig { rollout: 256, lr: 3e-3, epochs: 10, ..PpoConfig::default() };
        let mut m = Mappo::new(layout, cfg, 3);
        let mut rng = acting_rng(3);
        let obs = vec![0.5f32; 4 * 6];
        let p_move1 = |m: &Mappo| {
            let logits = m.actor.forward(&with_index(
                &Tensor::of_slice(&obs).reshape(&[1, 4, 6]).permute(&[1, 0, 2]),
                &m.layout,
            ));
            logits.narrow(2, 0, 5).softmax(-1, Kind::Float).double_value(&[0, 0, 1])
        };
        let before = p_move1(&m);
        for round in 0..5u64 {
            for s in 0..256u64 {
                let (mut act, mut lp) = (vec![0.0f32; 36], vec![0.0f32; 4]);
                act_categorical(&m.actor, &m.layout, &obs, true, &mut rng, &mut act, &mut lp);
                let r0 = if act[1] == 1.0 { 1.0 } else { -1.0 };
                let rew = [r0, 0.0, 0.0, 0.0];
                let row = Row {
                    obs: &obs,
                    act: &act,
                    rew: &rew,
                    ind: &[],
                    teach: &[],
                    next_obs: &obs,
                    terminal: true,
                    logp: &lp,
                    done: true,
                };
                m.rollout.push_batch(0, s > 0, &[row]);
            }
            assert!(m.due());
            let u = m.update();
            assert!(u.applied && u.approx_kl > 0.0 && u.clip_frac >= 0.0, "{u:?}");
            assert!(m.rollout.is_empty() && m.updates == round + 1);
        }
        let after = p_move1(&m);
        assert!(after > before + 0.3, "p(movement 1) {before:.3} -> {after:.3}");
    }
}
