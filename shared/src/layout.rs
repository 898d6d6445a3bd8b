//! The network layout: which named, stacked tensors a policy's weights consist of, in which
//! order and shape. A flat weight vector means the same thing to the learner and every actor
//! exactly when their layouts hash the same.

/// Shapes of the MADDPG / MAUPG networks: per agent an actor `obs -> H -> H -> act` and a
/// centralised critic `(all obs, all actions) -> H -> H -> 1`, stacked over agents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetLayout {
    /// Number of agents (bodyguards).
    pub agents: usize,
    /// Floats per observation (37, or 41 with the scenario one-hot).
    pub obs_dim: usize,
    /// Floats per action (9).
    pub act_dim: usize,
    /// Hidden units per layer.
    pub hidden: usize,
    /// One actor and one critic shared by every agent, with the agent's index (one-hot)
    /// appended to their inputs, instead of one of each per agent.
    pub shared: bool,
}

impl NetLayout {
    /// Width of the agent-index one-hot appended to shared networks' inputs (0 otherwise).
    pub fn index_dim(&self) -> usize {
        if self.shared {
            self.agents
        } else {
            0
        }
    }

    /// Networks stacked in each tensor's leading dimension: one per agent, or 1 if shared.
    pub fn stacks(&self) -> usize {
        if self.shared {
            1
        } else {
            self.agents
        }
    }

    /// Input width of every critic: all observations, all actions (and the agent index).
    pub fn critic_in(&self) -> usize {
        self.agents * (self.obs_dim + self.act_dim) + self.index_dim()
    }

    /// Input width of the actor: the observation (and the agent index).
    pub fn actor_in(&self) -> usize {
        self.obs_dim + self.index_dim()
    }

    /// The actor's tensors (name, shape), stacked: `[stacks, fan_in, fan_out]` weights and
    /// `[stacks, 1, fan_out]` biases.
    pub fn actor_tensors(&self) -> Vec<(String, Vec<usize>)> {
        self.mlp("actor", self.actor_in(), self.act_dim)
    }

    /// The critics' tensors, stacked over agents.
    pub fn critic_tensors(&self) -> Vec<(String, Vec<usize>)> {
        self.mlp("critic", self.critic_in(), 1)
    }

    fn mlp(&self, prefix: &str, input: usize, output: usize) -> Vec<(String, Vec<usize>)> {
        let dims = [input, self.hidden, self.hidden, output];
        let mut v = Vec::new();
        for l in 0..3 {
            v.push((format!("{prefix}.w{l}"), vec![self.stacks(), dims[l], dims[l + 1]]));
            v.push((format!("{prefix}.b{l}"), vec![self.stacks(), 1, dims[l + 1]]));
        }
        v
    }

    /// Number of floats in the actor's flat weight vector (what actors receive).
    pub fn actor_len(&self) -> usize {
        self.actor_tensors().iter().map(|(_, s)| s.iter().product::<usize>()).sum()
    }

    /// FNV-1a over the actor and critic tensor names and shapes: equal hashes mean equal
    /// layouts, so a weight vector or a checkpoint from another shape is refused.
    pub fn hash(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for &b in bytes {
                h ^= b as u64;
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for (name, shape) in self.actor_tensors().into_iter().chain(self.critic_tensors()) {
            eat(name.as_bytes());
            for d in shape {
                eat(&(d as u64).to_le_bytes());
            }
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> NetLayout {
        NetLayout { agents: 4, obs_dim: 41, act_dim: 9, hidden: 64, shared: false }
    }

    #[test]
    fn hash_changes_with_any_dimension() {
        let b = base();
        assert_eq!(b.hash(), base().hash());
        for other in [
            NetLayout { agents: 3, ..b },
            NetLayout { obs_dim: 37, ..b },
            NetLayout { act_dim: 8, ..b },
            NetLayout { hidden: 128, ..b },
            NetLayout { shared: true, ..b },
        ] {
            assert_ne!(b.hash(), other.hash(), "{other:?}");
        }
    }

    #[test]
    fn actor_length_counts_every_weight() {
        let b = base();
        let per_agent = 41 * 64 + 64 + 64 * 64 + 64 + 64 * 9 + 9;
        assert_eq!(b.actor_len(), 4 * per_agent);
        assert_eq!(b.critic_in(), 4 * 50);
        // Shared: one network of each, taking the agent index as 4 more inputs.
        let s = NetLayout { shared: true, ..b };
        assert_eq!(s.actor_len(), per_agent + 4 * 64);
        assert_eq!(s.critic_in(), 4 * 50 + 4);
        assert_eq!(s.critic_tensors()[0].1, vec![1, 204, 64]);
    }
}
