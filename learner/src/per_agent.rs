//! The same MADDPG update written the way the reference implementation is: one network per
//! agent, and a loop over agents doing one critic and one actor step each. It exists to
//! measure what stacking buys (`bodyguard bench learner`); training uses [`crate::maddpg`].

use crate::adam::Adam;
use crate::gumbel::gumbel_softmax;
use crate::maddpg::Maddpg;
use crate::nets::StackedMlp;
use crate::replay::Batch;
use bodyguard_shared::{LearnConfig, NetLayout};
use tch::{Kind, Tensor};

/// One agent's three-layer perceptron: `w0 [in, h], b0 [1, h], ...`.
pub struct Mlp {
    /// Weights and biases, requiring grad.
    pub params: Vec<Tensor>,
}

impl Mlp {
    /// Agent `i`'s slice of a stacked network, as independent tensors.
    pub fn from_stacked(s: &StackedMlp, i: i64) -> Self {
        let params = tch::no_grad(|| {
            s.params.iter().map(|p| p.get(i).detach().copy().set_requires_grad(true)).collect()
        });
        Self { params }
    }

    /// `x [B, in] -> [B, out]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let p = &self.params;
        let h = p[1].addmm(x, &p[0]).relu();
        let h = p[3].addmm(&h, &p[2]).relu();
        p[5].addmm(&h, &p[4])
    }

    fn deep_clone(&self) -> Self {
        let params = tch::no_grad(|| {
            self.params.iter().map(|p| p.detach().copy().set_requires_grad(true)).collect()
        });
        Self { params }
    }

    fn soft_update(&mut self, src: &Mlp, tau: f64) {
        tch::no_grad(|| {
            for (t, s) in self.params.iter_mut().zip(&src.params) {
                let new = &*t * (1.0 - tau) + s * tau;
                t.copy_(&new);
            }
        });
    }
}

/// Scale `grads` so their joint norm is at most `max_norm`.
fn clip(grads: &mut [Tensor], max_norm: f64) {
    let sq: Vec<Tensor> = grads.iter().map(|g| g.pow_tensor_scalar(2).sum(Kind::Float)).collect();
    let norm = Tensor::stack(&sq, 0).sum(Kind::Float).sqrt();
    let scale = (max_norm / (norm + 1e-6)).clamp_max(1.0);
    for g in grads.iter_mut() {
        *g = &*g * &scale;
    }
}

/// MADDPG with a network and an optimiser per agent.
pub struct PerAgentMaddpg {
    layout: NetLayout,
    cfg: LearnConfig,
    actors: Vec<Mlp>,
    critics: Vec<Mlp>,
    target_actors: Vec<Mlp>,
    target_critics: Vec<Mlp>,
    actor_opts: Vec<Adam>,
    critic_opts: Vec<Adam>,
    /// Updates done (one per call, all agents).
    pub updates: u64,
}

impl PerAgentMaddpg {
    /// Per-agent copies of `m`'s networks (so both start from the same weights).
    pub fn from_stacked(m: &Maddpg) -> Self {
        let a = m.layout.agents as i64;
        let split = |s: &StackedMlp| (0..a).map(|i| Mlp::from_stacked(s, i)).collect::<Vec<_>>();
        let actors = split(&m.actor);
        let critics = split(&m.critic);
        let target_actors = actors.iter().map(Mlp::deep_clone).collect();
        let target_critics = critics.iter().map(Mlp::deep_clone).collect();
        let actor_opts = actors.iter().map(|n| Adam::new(&n.params, m.cfg.lr)).collect();
        let critic_opts = critics.iter().map(|n| Adam::new(&n.params, m.cfg.lr)).collect();
        Self {
            layout: m.layout,
            cfg: m.cfg.clone(),
            actors,
            critics,
            target_actors,
            target_critics,
            actor_opts,
            critic_opts,
            updates: 0,
        }
    }

    /// Critic `i` on observations `[B, A, D]` and team actions `[B, A, 9]`: `[B]`.
    pub fn q(&self, i: usize, obs: &Tensor, act: &Tensor) -> Tensor {
        let b = obs.size()[0];
        let x = Tensor::cat(&[obs.reshape(&[b, -1]), act.reshape(&[b, -1])], 1);
        self.critics[i].forward(&x).squeeze_dim(1)
    }

    /// Actor `i`'s logits on observations `[B, A, D]`: `[B, 9]`.
    pub fn logits(&self, i: usize, obs: &Tensor) -> Tensor {
        self.actors[i].forward(&obs.select(1, i as i64))
    }

    /// One update of every agent in turn on `batch`.
    pub fn update(&mut self, batch: &Batch) {
        let a = self.layout.agents;
        let t = self.cfg.gumbel_temperature;
        let next_act = tch::no_grad(|| {
            let acts: Vec<Tensor> = (0..a)
                .map(|j| {
                    gumbel_softmax(
                        &self.target_actors[j].forward(&batch.next_obs.select(1, j as i64)),
                        t,
                    )
                })
                .collect();
            Tensor::stack(&acts, 1)
        });
        let not_done = -&batch.done + 1.0;
        for i in 0..a {
            let y = tch::no_grad(|| {
                let b = batch.obs.size()[0];
                let x =
                    Tensor::cat(&[batch.next_obs.reshape(&[b, -1]), next_act.reshape(&[b, -1])], 1);
                let q_next = self.target_critics[i].forward(&x).squeeze_dim(1);
                batch.rew.select(1, i as i64) + q_next * &not_done * self.cfg.bootstrap_discount()
            });
            let q = self.q(i, &batch.obs, &batch.act);
            let critic_loss = (&q - &y).pow_tensor_scalar(2).mean(Kind::Float);

            let logits = self.logits(i, &batch.obs);
            let own = gumbel_softmax(&logits, t);
            let cols: Vec<Tensor> = (0..a)
                .map(|j| if j == i { own.shallow_clone() } else { batch.act.select(1, j as i64) })
                .collect();
            let mixed = Tensor::stack(&cols, 1);
            let q_pi = self.q(i, &batch.obs, &mixed);
            let reg = logits.pow_tensor_scalar(2).mean(Kind::Float);
            let actor_loss = -q_pi.mean(Kind::Float) + reg * self.cfg.logit_reg;

            let mut gc =
                Tensor::run_backward(&[&critic_loss], &self.critics[i].params, false, false);
            let mut ga = Tensor::run_backward(&[&actor_loss], &self.actors[i].params, false, false);
            clip(&mut gc, self.cfg.grad_clip);
            clip(&mut ga, self.cfg.grad_clip);
            self.critic_opts[i].step(&mut self.critics[i].params, &gc);
            self.actor_opts[i].step(&mut self.actors[i].params, &ga);
            self.target_critics[i].soft_update(&self.critics[i], self.cfg.tau);
            self.target_actors[i].soft_update(&self.actors[i], self.cfg.tau);
        }
        self.updates += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::{Replay, Transition};

    #[test]
    fn per_agent_networks_compute_what_the_stacked_ones_do() {
        let layout = NetLayout {
            agents: 4,
            obs_dim: 6,
            act_dim: 9,
            hidden: 16,
            shared: false,
            critic: bodyguard_shared::Critic::Q,
        };
        let m = Maddpg::new(layout, LearnConfig::default(), 3);
        let p = PerAgentMaddpg::from_stacked(&m);
        let mut r = Replay::new(64, 4, 6, 9, 0);
        tch::manual_seed(1);
        for _ in 0..64 {
            let obs: Vec<f32> = Vec::from(&Tensor::rand(&[24], (Kind::Float, tch::Device::Cpu)));
            let act: Vec<f32> = Vec::from(&Tensor::rand(&[36], (Kind::Float, tch::Device::Cpu)));
            r.push(&Transition {
                obs: &obs,
                act: &act,
                rew: &[0.0; 4],
                ind: &[],
                teach: &[],
                next_obs: &obs,
                terminal: false,
                scenario: 0,
            });
        }
        let b = r.sample(32);
        let logits = m.actor.forward(&b.obs.permute(&[1, 0, 2]));
        for i in 0..4 {
            let diff = (p.logits(i, &b.obs) - logits.get(i as i64)).abs().max();
            assert!(diff.double_value(&[]) < 1e-5, "actor {i}");
        }
        // The stacked critic of agent i on the batch's team actions.
        let bsz = 32;
        let o = b.obs.reshape(&[1, bsz, -1]).expand(&[4, bsz, -1], false);
        let acts = b.act.reshape(&[1, bsz, -1]).expand(&[4, bsz, -1], false);
        let q = m.critic.forward(&Tensor::cat(&[o, acts], 2)).squeeze_dim(2);
        for i in 0..4 {
            let diff = (p.q(i, &b.obs, &b.act) - q.get(i as i64)).abs().max();
            assert!(diff.double_value(&[]) < 1e-5, "critic {i}");
        }
        let mut p = p;
        p.update(&b);
        assert_eq!(p.updates, 1);
    }
}
