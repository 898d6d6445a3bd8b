//! `[ppo]`: MAPPO and IPPO's hyper-parameters.

use super::*;

/// The longest n-step window `[learn] n_step` takes (an actor keeps n steps per env).
pub const MAX_N_STEP: usize = 64;

/// The team term's weight MAPPO and IPPO train with unless the config sets `[sim] alpha`.
pub const MAPPO_ALPHA: f32 = 20.0;

/// MAPPO / IPPO hyper-parameters (`[ppo]`; `algo = "mappo"` or `"ippo"`). Defaults are the
/// MAPPO paper's MPE values (Yu et al. 2022, SPEC section 8); the rollout is sized for this
/// project's longer episodes. The networks' width is `learn.hidden`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Adam learning rate (actor and value function).
    pub lr: f64,
    /// Adam epsilon (MAPPO's 1e-5).
    pub adam_eps: f64,
    /// Discount factor.
    pub gamma: f64,
    /// GAE(lambda).
    pub gae_lambda: f64,
    /// Surrogate clip: the ratio is clipped to [1 - clip, 1 + clip].
    pub clip: f64,
    /// Value clip: a new value prediction may move at most this far (in normalised units)
    /// from the rollout's before its loss stops growing (0: no value clipping).
    pub value_clip: f64,
    /// Huber loss threshold of the value loss (normalised units).
    pub huber_delta: f64,
    /// Weight of the value loss.
    pub value_coef: f64,
    /// Passes over each rollout. The MAPPO paper uses 5 to 15 (10 on MPE, 5 on its hard
    /// SMAC maps); 5 here halves the learner's time per env step (it is the learner that
    /// bounds MAPPO's throughput on 2 cores), and learned about as well in the same wall
    /// time (one 10-minute seed: docs/experiments, 2026-12-15).
    pub epochs: usize,
    /// Minibatches per pass (the rollout's team steps split at random).
    pub minibatches: usize,
    /// Weight of the entropy bonus (movement + message parts).
    pub entropy_coef: f64,
    /// Gradient norm clip, per network.
    pub grad_clip: f64,
    /// Value targets normalised by running statistics of the returns.
    pub value_norm: bool,
    /// Team env steps per rollout (one update round of `epochs` x `minibatches` steps).
    pub rollout: usize,
    /// A round ends early once the KL divergence between the policy that acted and the
    /// updated one exceeds 1.5 x this (0: never; Stable-Baselines3's `target_kl`).
    pub target_kl: f64,
    /// Rows whose acting policy is more than this many versions older than the learner's are
    /// dropped (counted as `stale_rows`); the rest enter the clipped ratio with the log-prob
    /// of the policy that acted.
    pub max_policy_lag: u64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            lr: 7e-4,
            adam_eps: 1e-5,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            value_clip: 0.2,
            huber_delta: 10.0,
            value_coef: 1.0,
            epochs: 5,
            minibatches: 1,
            entropy_coef: 0.01,
            grad_clip: 10.0,
            value_norm: true,
            rollout: 4096,
            target_kl: 0.0,
            max_policy_lag: 1,
        }
    }
}

impl PpoConfig {
    /// Reject values no update can run with.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid { key, message: format!("must be > 0, got {v}") })
            }
        };
        positive("ppo.lr", self.lr)?;
        positive("ppo.adam_eps", self.adam_eps)?;
        positive("ppo.clip", self.clip)?;
        positive("ppo.huber_delta", self.huber_delta)?;
        positive("ppo.grad_clip", self.grad_clip)?;
        for (key, v) in [("ppo.gamma", self.gamma), ("ppo.gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(ConfigError::Invalid {
                    key,
                    message: format!("must be in [0, 1], got {v}"),
                });
            }
        }
        for (key, v) in [
            ("ppo.target_kl", self.target_kl),
            ("ppo.value_clip", self.value_clip),
            ("ppo.value_coef", self.value_coef),
            ("ppo.entropy_coef", self.entropy_coef),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError::Invalid {
                    key,
                    message: format!("must be >= 0, got {v}"),
                });
            }
        }
        for (key, v) in [("ppo.epochs", self.epochs), ("ppo.minibatches", self.minibatches)] {
            if v == 0 {
                return Err(ConfigError::Invalid { key, message: "must be at least 1".into() });
            }
        }
        if self.rollout < self.minibatches {
            return Err(ConfigError::Invalid {
                key: "ppo.rollout",
                message: format!(
                    "{} team steps cannot be split into {} minibatches",
                    self.rollout, self.minibatches
                ),
            });
        }
        Ok(())
    }
}
