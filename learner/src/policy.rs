//! A trained policy as a [`Controller`]: deterministic (softmax of the logits, no Gumbel
//! noise), one batched forward for every env and bodyguard.

use crate::checkpoint::{load_actor, CheckpointError, CheckpointMeta};
use crate::maddpg::act_with;
use crate::nets::StackedMlp;
use bodyguard_actor::control::Controller;
use bodyguard_actor::VecEnv;
use bodyguard_shared::NetLayout;
use std::path::Path;

/// The actors of a checkpoint.
pub struct PolicyController {
    actor: StackedMlp,
    layout: NetLayout,
    /// The checkpoint's metadata.
    pub meta: CheckpointMeta,
}

impl PolicyController {
    /// Load the latest checkpoint of `run_dir`.
    pub fn load(run_dir: &Path) -> Result<Self, CheckpointError> {
        let (meta, actor) = load_actor(run_dir)?;
        Ok(Self { actor, layout: meta.layout(), meta })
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
        act_with(&self.actor, &self.layout, 1.0, envs.obs(), false, actions);
    }
}
