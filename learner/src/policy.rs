//! A trained policy as a [`Controller`], one batched forward for every env and bodyguard.
//! MADDPG's is deterministic (the softmax of the logits, no Gumbel noise). MAPPO's is the
//! stochastic policy it was trained as: movement and message drawn from their softmax by a
//! generator seeded at load, so an evaluation is reproducible (its mode, the most likely
//! action every step, is a different and worse policy: see docs/experiments).

use crate::checkpoint::{load_actor, CheckpointError, CheckpointMeta};
use crate::learn::act_deterministic;
use crate::nets::StackedMlp;
use crate::ppo::{act_categorical, acting_rng};
use bodyguard_actor::control::Controller;
use bodyguard_actor::VecEnv;
use bodyguard_shared::NetLayout;
use rand_pcg::Pcg64;
use std::path::Path;

/// The actors of a checkpoint.
pub struct PolicyController {
    actor: StackedMlp,
    layout: NetLayout,
    /// The checkpoint's metadata.
    pub meta: CheckpointMeta,
    /// On-policy checkpoints: the generator of the draws (and their log-probabilities).
    sampled: Option<(Pcg64, Vec<f32>)>,
}

impl PolicyController {
    /// Load the latest checkpoint of `run_dir`.
    pub fn load(run_dir: &Path) -> Result<Self, CheckpointError> {
        let (meta, actor) = load_actor(run_dir)?;
        let on_policy = crate::serial::Algo::parse(&meta.algo).is_ok_and(|a| a.on_policy());
        let sampled = on_policy.then(|| (acting_rng(meta.seed), Vec::new()));
        Ok(Self { actor, layout: meta.layout(), meta, sampled })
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
            Some((rng, logp)) => {
                logp.resize(actions.len() / self.layout.act_dim, 0.0);
                act_categorical(&self.actor, &self.layout, envs.obs(), true, rng, actions, logp);
            }
            None => act_deterministic(&self.actor, &self.layout, false, envs.obs(), actions),
        }
    }
}
