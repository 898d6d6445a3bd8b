//! The network layout: which named, stacked tensors a policy's weights consist of, in which
//! order and shape. A flat weight vector means the same thing to the learner and every actor
//! exactly when their layouts hash the same.

/// What the second network of a layout estimates, and so what it takes as input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Critic {
    /// MADDPG's centralised action value `Q_i(o_1..o_N, a_1..a_N)`.
    #[default]
    Q,
    /// MAPPO's centralised state value `V(o_1..o_N)` (per agent through the agent index).
    CentralV,
    /// IPPO's local state value `V(o_i)`.
    LocalV,
}

/// Shapes of the networks: per agent an actor `obs -> H -> H -> act` and a critic
/// `input -> H -> H -> 1` (the input as [`Critic`] says), stacked over agents.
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
    /// The critic's kind: MADDPG's Q, or MAPPO's / IPPO's value function.
    pub critic: Critic,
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

    /// Input width of every critic: all observations and all actions (Q), all observations
    /// (central V) or the agent's own (local V); and the agent index.
    pub fn critic_in(&self) -> usize {
        self.index_dim()
            + match self.critic {
                Critic::Q => self.agents * (self.obs_dim + self.act_dim),
                Critic::CentralV => self.agents * self.obs_dim,
                Critic::LocalV => self.obs_dim,
            }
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

    /// The critics' tensors, stacked over agents (`critic.*` for Q, `value.*` for V).
    pub fn critic_tensors(&self) -> Vec<(String, Vec<usize>)> {
        let prefix = if self.critic == Critic::Q { "critic" } else { "value" };
        self.mlp(prefix, self.critic_in(), 1)
    }

    /// DE-MADDPG's local critics `Q_i(o_i, a_i)` (`[learn] decomposed_critics`): the agent's
    /// own observation and action (and the agent index), stacked like the others.
    pub fn local_critic_tensors(&self) -> Vec<(String, Vec<usize>)> {
        self.mlp("local", self.obs_dim + self.act_dim + self.index_dim(), 1)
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

/// The floats of one transition row, as actors write them and the learner (and the serial
/// trainer) reads them: `obs | action | reward | next obs | terminal`, and for on-policy
/// learners `| log-prob | done`. `next obs` is the final observation where an episode ended;
/// `terminal` is 1 only when the VIP reached the goal (a time limit is not terminal), `done`
/// is 1 for either ending.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowLayout {
    /// Agents per row (the team).
    pub agents: usize,
    /// Floats per observation.
    pub obs_dim: usize,
    /// Floats per action.
    pub act_dim: usize,
    /// With the behaviour policy's log-probability of each agent's action and a done flag.
    pub on_policy: bool,
    /// With each agent's individual reward (the ring term) beside its total reward, for
    /// decomposed critics (`[learn] decomposed_critics`); off-policy rows only.
    pub individual: bool,
    /// With QLB's action in the row's state beside the action taken, for behaviour cloning
    /// (`[learn] bc_coef`); off-policy rows only.
    pub teacher: bool,
}

/// One row, split into its fields (views into the row).
#[derive(Debug, Clone, Copy)]
pub struct Row<'a> {
    /// `[agents][obs_dim]`.
    pub obs: &'a [f32],
    /// `[agents][act_dim]`: what the env was given.
    pub act: &'a [f32],
    /// `[agents]`: each agent's whole reward.
    pub rew: &'a [f32],
    /// `[agents]`: the individual part of `rew` (`-beta pen_i`, the ring term; the rest is the
    /// team term), in rows with [`RowLayout::individual`] (empty otherwise).
    pub ind: &'a [f32],
    /// `[agents][act_dim]`: QLB's action in this state, in rows with [`RowLayout::teacher`]
    /// (empty otherwise).
    pub teach: &'a [f32],
    /// `[agents][obs_dim]`: the next observation, or the final one where the episode ended.
    pub next_obs: &'a [f32],
    /// The VIP reached the goal.
    pub terminal: bool,
    /// `[agents]` log pi_behaviour(a_i | o_i) (empty off-policy).
    pub logp: &'a [f32],
    /// The episode ended here, by goal or time limit (on-policy rows only; else `terminal`).
    pub done: bool,
}

impl RowLayout {
    /// The rows of `layout`'s team; `on_policy` for MAPPO and IPPO.
    pub fn new(layout: &NetLayout, on_policy: bool) -> Self {
        Self {
            agents: layout.agents,
            obs_dim: layout.obs_dim,
            act_dim: layout.act_dim,
            on_policy,
            individual: false,
            teacher: false,
        }
    }

    /// These rows with (or without) each agent's individual reward.
    pub fn with_individual(self, individual: bool) -> Self {
        assert!(!(individual && self.on_policy), "individual rewards are for off-policy rows");
        Self { individual, ..self }
    }

    /// These rows with (or without) QLB's action beside the one taken.
    pub fn with_teacher(self, teacher: bool) -> Self {
        assert!(!(teacher && self.on_policy), "teacher actions are for off-policy rows");
        Self { teacher, ..self }
    }

    fn offsets(&self) -> [usize; 8] {
        let (o, a) = (self.agents * self.obs_dim, self.agents * self.act_dim);
        let act = o;
        let rew = act + a;
        let ind = rew + self.agents;
        let teach = ind + if self.individual { self.agents } else { 0 };
        let next = teach + if self.teacher { a } else { 0 };
        let terminal = next + o;
        let logp = terminal + 1;
        let done = logp + if self.on_policy { self.agents } else { 0 };
        [act, rew, ind, teach, next, terminal, logp, done]
    }

    /// Floats per row.
    pub fn len(&self) -> usize {
        let [.., done] = self.offsets();
        done + usize::from(self.on_policy)
    }

    /// A row always holds at least the observation: never empty.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The fields of row `r` (exactly [`RowLayout::len`] floats).
    pub fn split<'a>(&self, r: &'a [f32]) -> Row<'a> {
        assert_eq!(r.len(), self.len(), "a transition row of the wrong length");
        let [act, rew, ind, teach, next, terminal, logp, done] = self.offsets();
        Row {
            obs: &r[..act],
            act: &r[act..rew],
            rew: &r[rew..ind],
            ind: &r[ind..teach],
            teach: &r[teach..next],
            next_obs: &r[next..terminal],
            terminal: r[terminal] > 0.5,
            logp: &r[logp..done],
            done: if self.on_policy { r[done] > 0.5 } else { r[terminal] > 0.5 },
        }
    }

    /// Write `row`'s fields into `out` (exactly [`RowLayout::len`] floats); off-policy rows
    /// leave out `logp` and `done`.
    pub fn write(&self, out: &mut [f32], row: &Row<'_>) {
        assert_eq!(out.len(), self.len(), "a transition row of the wrong length");
        let [act, rew, ind, teach, next, terminal, logp, done] = self.offsets();
        out[..act].copy_from_slice(row.obs);
        out[act..rew].copy_from_slice(row.act);
        out[rew..ind].copy_from_slice(row.rew);
        out[ind..teach].copy_from_slice(row.ind);
        out[teach..next].copy_from_slice(row.teach);
        out[next..terminal].copy_from_slice(row.next_obs);
        out[terminal] = f32::from(u8::from(row.terminal));
        if self.on_policy {
            out[logp..done].copy_from_slice(row.logp);
            out[done] = f32::from(u8::from(row.done));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> NetLayout {
        NetLayout {
            agents: 4,
            obs_dim: 41,
            act_dim: 9,
            hidden: 64,
            shared: false,
            critic: Critic::Q,
        }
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
            NetLayout { critic: Critic::CentralV, ..b },
            NetLayout { critic: Critic::LocalV, ..b },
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
        // MAPPO's value: all observations and the index; IPPO's: its own and the index.
        let v = NetLayout { critic: Critic::CentralV, ..s };
        assert_eq!(v.critic_tensors()[0], ("value.w0".to_string(), vec![1, 4 * 41 + 4, 64]));
        assert_eq!(NetLayout { critic: Critic::LocalV, ..s }.critic_in(), 41 + 4);
        assert_eq!(v.actor_len(), s.actor_len());
    }

    #[test]
    fn rows_round_trip_through_write_and_split() {
        let l = base();
        for (on_policy, individual, teacher) in [
            (false, false, false),
            (true, false, false),
            (false, true, false),
            (false, false, true),
            (false, true, true),
        ] {
            let rl =
                RowLayout::new(&l, on_policy).with_individual(individual).with_teacher(teacher);
            let extra = if on_policy { 5 } else { 0 }
                + if individual { 4 } else { 0 }
                + if teacher { 36 } else { 0 };
            assert_eq!(rl.len(), 4 * (2 * 41 + 9 + 1) + 1 + extra);
            let obs: Vec<f32> = (0..164).map(|i| i as f32).collect();
            let next: Vec<f32> = (0..164).map(|i| -(i as f32)).collect();
            let act = [0.5f32; 36];
            let (rew, logp) = ([1.0f32, 2.0, 3.0, 4.0], [-0.1f32, -0.2, -0.3, -0.4]);
            let ind = [-0.5f32, -0.6, -0.7, -0.8];
            let teach: Vec<f32> = (0..36).map(|i| 0.01 * i as f32).collect();
            let row = Row {
                obs: &obs,
                act: &act,
                rew: &rew,
                ind: if individual { &ind } else { &[] },
                teach: if teacher { &teach } else { &[] },
                next_obs: &next,
                terminal: false,
                logp: if on_policy { &logp } else { &[] },
                done: on_policy,
            };
            let mut buf = vec![f32::NAN; rl.len()];
            rl.write(&mut buf, &row);
            assert!(buf.iter().all(|x| x.is_finite()), "every float written");
            let back = rl.split(&buf);
            assert_eq!((back.obs, back.act, back.rew), (&obs[..], &act[..], &rew[..]));
            assert_eq!(back.next_obs, &next[..]);
            assert!(!back.terminal);
            assert_eq!(back.done, on_policy, "off-policy rows know only terminal endings");
            assert_eq!(back.logp, row.logp);
            assert_eq!(back.ind, row.ind);
            assert_eq!(back.teach, row.teach);
        }
    }
}
