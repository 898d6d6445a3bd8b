//! MADDPG (Lowe et al. 2017) for the four bodyguards; MAUPG is the same algorithm whose
//! observations carry the scenario one-hot (the layout's `obs_dim` is then 41), trained on
//! transitions from every scenario.
//!
//! Per agent i: an actor mu_i(o_i) giving logits, acting through Gumbel-softmax, and a
//! centralised critic Q_i(o_1..o_4, a_1..a_4). All four agents' networks are stacked, so each
//! layer of each network is one batched matmul for the whole team.

use crate::adam::{clip_per_agent, Adam};
use crate::gumbel::{gumbel_softmax, softmax_parts};
use crate::nets::StackedMlp;
use crate::replay::Batch;
use bodyguard_shared::{LearnConfig, NetLayout};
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
    /// False when a loss was not finite and the update was skipped.
    pub applied: bool,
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
    /// Updates applied.
    pub updates: u64,
    /// Updates skipped because a loss was not finite.
    pub skipped: u64,
}

impl Maddpg {
    /// Fresh networks, initialised from libtorch's generator seeded with `seed`.
    pub fn new(layout: NetLayout, cfg: LearnConfig, seed: u64) -> Self {
        tch::manual_seed(seed as i64);
        let actor = StackedMlp::new(&layout.actor_tensors());
        let critic = StackedMlp::new(&layout.critic_tensors());
        let target_actor = actor.deep_clone();
        let target_critic = critic.deep_clone();
        let actor_opt = Adam::new(&actor.params, cfg.lr);
        let critic_opt = Adam::new(&critic.params, cfg.lr);
        Self {
            layout,
            cfg,
            actor,
            critic,
            target_actor,
            target_critic,
            actor_opt,
            critic_opt,
            updates: 0,
            skipped: 0,
        }
    }

    /// Actions for `n` teams: `obs` is `[n][agents][obs_dim]`, `out` `[n][agents][act_dim]`.
    /// Exploring samples the Gumbel-softmax; otherwise the plain softmax (deterministic).
    pub fn act(&self, obs: &[f32], explore: bool, out: &mut [f32]) {
        act_with(&self.actor, &self.layout, self.cfg.gumbel_temperature, obs, explore, out)
    }

    /// Critic input `[agents, B, A*(D+9)]` from observations `[B, A, D]` and, per agent, the
    /// team's actions `[agents, B, A, 9]`.
    fn critic_input(&self, obs: &Tensor, acts: &Tensor) -> Tensor {
        let (a, b) = (self.layout.agents as i64, obs.size()[0]);
        let o = obs.reshape(&[1, b, -1]).expand(&[a, b, -1], false);
        Tensor::cat(&[o, acts.reshape(&[a, b, -1])], 2)
    }

    /// The TD target y_i = r_i + gamma (1 - done) Q'_i(o', mu'(o')), `[agents, B]`, with
    /// target actions drawn by Gumbel-softmax from the target actors.
    pub fn td_target(&self, batch: &Batch) -> Tensor {
        tch::no_grad(|| {
            let a = self.layout.agents as i64;
            let b = batch.obs.size()[0];
            let next_logits = self.target_actor.forward(&batch.next_obs.permute(&[1, 0, 2]));
            let next_act = gumbel_softmax(&next_logits, self.cfg.gumbel_temperature)
                .permute(&[1, 0, 2])
                .reshape(&[1, b, a, -1])
                .expand(&[a, b, a, -1], false);
            let q_next = self
                .target_critic
                .forward(&self.critic_input(&batch.next_obs, &next_act))
                .squeeze_dim(2);
            let not_done = (-&batch.done + 1.0).reshape(&[1, b]);
            batch.rew.transpose(0, 1) + q_next * not_done * self.cfg.gamma
        })
    }

    /// One MADDPG update of every agent on `batch`.
    pub fn update(&mut self, batch: &Batch) -> UpdateStats {
        let a = self.layout.agents as i64;
        let b = batch.obs.size()[0];

        // Critics: regress Q_i(o, a) on the TD target.
        let y = self.td_target(batch);
        let team_act = batch.act.reshape(&[1, b, a, -1]).expand(&[a, b, a, -1], false);
        let q = self.critic.forward(&self.critic_input(&batch.obs, &team_act)).squeeze_dim(2);
        let critic_loss =
            (&q - &y).pow_tensor_scalar(2).mean_dim(&[1][..], false, Kind::Float).sum(Kind::Float);

        // Actors: agent i's own action is re-drawn from mu_i, the others come from the batch.
        let logits = self.actor.forward(&batch.obs.permute(&[1, 0, 2]));
        let own = gumbel_softmax(&logits, self.cfg.gumbel_temperature); // [A, B, 9]
        let mask = Tensor::eye(a, (Kind::Float, tch::Device::Cpu)).reshape(&[a, 1, a, 1]);
        let mixed = &team_act * (-&mask + 1.0) + own.unsqueeze(2) * &mask;
        let q_pi = self.critic.forward(&self.critic_input(&batch.obs, &mixed)).squeeze_dim(2);
        let reg = logits.pow_tensor_scalar(2).mean_dim(&[1, 2][..], false, Kind::Float);
        let actor_loss = (-q_pi.mean_dim(&[1][..], false, Kind::Float) + reg * self.cfg.logit_reg)
            .sum(Kind::Float);

        let stats = UpdateStats {
            critic_loss: critic_loss.double_value(&[]),
            actor_loss: actor_loss.double_value(&[]),
            q_mean: q.mean(Kind::Float).double_value(&[]),
            applied: false,
        };
        if !(stats.critic_loss.is_finite() && stats.actor_loss.is_finite()) {
            self.skipped += 1;
            return stats;
        }
        // Both losses are differentiated before either network changes, as in the
        // reference implementation's per-agent update.
        let mut g_critic = Tensor::run_backward(&[&critic_loss], &self.critic.params, false, false);
        let mut g_actor = Tensor::run_backward(&[&actor_loss], &self.actor.params, false, false);
        let _ = clip_per_agent(&mut g_critic, self.cfg.grad_clip);
        let _ = clip_per_agent(&mut g_actor, self.cfg.grad_clip);
        self.critic_opt.step(&mut self.critic.params, &g_critic);
        self.actor_opt.step(&mut self.actor.params, &g_actor);
        self.target_critic.soft_update(&self.critic, self.cfg.tau);
        self.target_actor.soft_update(&self.actor, self.cfg.tau);
        self.updates += 1;
        UpdateStats { applied: true, ..stats }
    }
}

/// Batched policy forward shared by the learner and the evaluation controller.
pub fn act_with(
    actor: &StackedMlp,
    layout: &NetLayout,
    temperature: f64,
    obs: &[f32],
    explore: bool,
    out: &mut [f32],
) {
    let (a, d) = (layout.agents, layout.obs_dim);
    let n = obs.len() / (a * d);
    assert_eq!(obs.len(), n * a * d, "observations must be [n][agents][obs_dim]");
    assert_eq!(out.len(), n * a * layout.act_dim, "actions must be [n][agents][act_dim]");
    tch::no_grad(|| {
        let x = Tensor::of_slice(obs).reshape(&[n as i64, a as i64, d as i64]).permute(&[1, 0, 2]);
        let logits = actor.forward(&x);
        let y = if explore { gumbel_softmax(&logits, temperature) } else { softmax_parts(&logits) };
        let y = y.permute(&[1, 0, 2]).contiguous();
        y.copy_data(out, out.len());
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::{Replay, Transition};

    fn tiny() -> (NetLayout, LearnConfig) {
        let layout = NetLayout { agents: 4, obs_dim: 6, act_dim: 9, hidden: 16 };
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
    fn updates_fit_a_constant_reward() {
        // All rewards -1, every transition terminal: Q must converge to -1.
        let (layout, cfg) = tiny();
        let mut m = Maddpg::new(layout, LearnConfig { lr: 1e-2, ..cfg }, 1);
        let mut r = Replay::new(256, 4, 6, 9, 1);
        tch::manual_seed(9);
        for _ in 0..256 {
            let obs: Vec<f32> = Vec::from(&Tensor::rand(&[24], (Kind::Float, tch::Device::Cpu)));
            r.push(&Transition {
                obs: &obs,
                act: &[0.2; 36],
                rew: &[-1.0; 4],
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
        assert!((last.q_mean + 1.0).abs() < 0.1, "Q = {}", last.q_mean);
        assert_eq!(m.updates, 300);
    }

    #[test]
    fn acting_writes_valid_actions() {
        let (layout, cfg) = tiny();
        let m = Maddpg::new(layout, cfg, 2);
        let obs = vec![0.5f32; 3 * 4 * 6];
        let mut out = vec![0.0f32; 3 * 4 * 9];
        for explore in [false, true] {
            m.act(&obs, explore, &mut out);
            for row in out.chunks_exact(9) {
                assert!((row[..5].iter().sum::<f32>() - 1.0).abs() < 1e-5);
                assert!((row[5..].iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
        }
    }
}
