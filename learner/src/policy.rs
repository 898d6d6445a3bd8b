//! A trained policy as a [`Controller`]: the checkpoint's actor weights run by the plain-Rust
//! forward actors use (`bodyguard_actor::policy::Mlp`). MADDPG's policy is deterministic (the
//! softmax of the logits, no Gumbel noise). MAPPO's is the stochastic policy it was trained
//! as: movement and message drawn from their softmax by a generator seeded at load, so an
//! evaluation is reproducible (its mode, the most likely action every step, is a different
//! and worse policy: see docs/experiments).

use crate::checkpoint::{load_actor, CheckpointError, CheckpointMeta};
use crate::ppo::acting_rng;
use bodyguard_actor::control::Controller;
use bodyguard_actor::policy::{sample_from_logits, softmax_parts, Mlp};
use bodyguard_actor::VecEnv;
use bodyguard_shared::NetLayout;
use rand_pcg::Pcg64;
use std::path::Path;

/// The actors of a checkpoint.
pub struct PolicyController {
    actor: Mlp,
    layout: NetLayout,
    /// The checkpoint's metadata.
    pub meta: CheckpointMeta,
    /// On-policy checkpoints: the generator of the draws, and scratch logits and
    /// log-probabilities.
    sampled: Option<(Pcg64, Vec<f32>, Vec<f32>)>,
}

impl PolicyController {
    /// Load the latest checkpoint of `run_dir`.
    pub fn load(run_dir: &Path) -> Result<Self, CheckpointError> {
        let (meta, weights) = load_actor(run_dir)?;
        let layout = meta.layout();
        let mut actor = Mlp::new(&layout, 0);
        actor.load_flat(&weights.to_flat());
        let on_policy = crate::serial::Algo::parse(&meta.algo).is_ok_and(|a| a.on_policy());
        let sampled = on_policy.then(|| (acting_rng(meta.seed), Vec::new(), Vec::new()));
        Ok(Self { actor, layout, meta, sampled })
    }

    /// Does the policy want the scenario one-hot in its observations?
    pub fn onehot(&self) -> bool {
        self.meta.onehot
    }
}

impl Controller for PolicyController {
    fn act(&mut self, envs: &VecEnv, actions: &mut [f32]) {
        assert_eq!(
            envs.obs_dim(),
            self.layout.obs_dim,
            "observation width differs from the policy's"
        );
        match &mut self.sampled {
            Some((rng, logits, logp)) => {
                logits.resize(actions.len(), 0.0);
                logp.resize(actions.len() / self.layout.act_dim, 0.0);
                self.actor.logits(envs.obs(), logits);
                sample_from_logits(logits, true, rng, actions, logp);
            }
            None => {
                self.actor.logits(envs.obs(), actions);
                softmax_parts(actions);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::nets::StackedMlp;
    use bodyguard_actor::policy::Mlp;
    use bodyguard_shared::{Critic, NetLayout};
    use tch::Tensor;

    #[test]
    fn the_plain_rust_forward_equals_the_learner_s_networks() {
        for shared in [false, true] {
            let layout = NetLayout {
                agents: 4,
                obs_dim: 41,
                act_dim: 9,
                hidden: 64,
                shared,
                critic: Critic::Q,
            };
            tch::manual_seed(5);
            let net = StackedMlp::new(&layout.actor_tensors());
            let mut mlp = Mlp::new(&layout, 9);
            mlp.load_flat(&net.to_flat());
            let obs: Vec<f32> = (0..3 * 4 * 41).map(|i| (i as f32 * 0.31).sin()).collect();
            let mut ours = vec![0.0f32; 3 * 4 * 9];
            mlp.logits(&obs, &mut ours);
            let x = Tensor::of_slice(&obs).reshape(&[3, 4, 41]).permute(&[1, 0, 2]);
            let y = tch::no_grad(|| net.forward(&crate::maddpg::with_index(&x, &layout)));
            let y = y.permute(&[1, 0, 2]).contiguous();
            let mut theirs = vec![0.0f32; ours.len()];
            let n = theirs.len();
            y.copy_data(&mut theirs, n);
            let err = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(err < 1e-5, "shared {shared}: max difference {err}");
        }
    }
}
