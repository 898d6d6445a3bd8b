//! The policy forward in plain Rust over the flat actor weights the learner broadcasts (the
//! layout order of `NetLayout::actor_tensors`), the action draws actors make from its logits
//! (re-exported from `bodyguard_shared::action`, which the learner draws with too), and a
//! checkpoint's policy as a [`Controller`] for evaluation. A 45-64-64-9 MLP over
//! 32 rows is a few hundred thousand multiply-adds: loops the compiler vectorises do it in
//! microseconds, where a libtorch call costs more in dispatch than in arithmetic.

use crate::control::Controller;
use crate::VecEnv;
pub use bodyguard_shared::action::{
    acting_rng, argmax, gumbel_softmax, sample_from_logits, softmax_parts, Pcg64,
};
use bodyguard_shared::checkpoint::{read_actor, CheckpointError, CheckpointMeta};
use bodyguard_shared::{Algo, NetLayout};
use rand::{Rng, SeedableRng};
use std::path::Path;

/// The actor networks of a layout: stacked per agent, or one shared by all (with the agent's
/// index one-hot appended to its input).
pub struct Mlp {
    layout: NetLayout,
    flat: Vec<f32>,
    /// Offsets of w0, b0, w1, b1, w2, b2 in `flat` (each `[stacks, ...]`).
    offsets: [usize; 6],
    dims: [usize; 4],
    x: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
}

impl Mlp {
    /// Weights initialised as PyTorch's `Linear` does (uniform in +-1/sqrt(fan_in)), from a
    /// generator seeded with `seed`: what an actor explores with before the first broadcast.
    pub fn new(layout: &NetLayout, seed: u64) -> Self {
        let shapes = layout.actor_tensors();
        let mut offsets = [0usize; 6];
        let mut off = 0;
        for (i, (_, s)) in shapes.iter().enumerate() {
            offsets[i] = off;
            off += s.iter().product::<usize>();
        }
        let mut flat = vec![0.0f32; off];
        let mut rng = Pcg64::seed_from_u64(seed);
        for (i, (_, s)) in shapes.iter().enumerate() {
            let fan_in = shapes[i & !1].1[1];
            let bound = 1.0 / (fan_in as f32).sqrt();
            let n: usize = s.iter().product();
            for w in &mut flat[offsets[i]..offsets[i] + n] {
                *w = rng.random_range(-bound..bound);
            }
        }
        let h = layout.hidden;
        Self {
            layout: *layout,
            flat,
            offsets,
            dims: [layout.actor_in(), h, h, layout.act_dim],
            x: vec![0.0; layout.actor_in()],
            h1: vec![0.0; h],
            h2: vec![0.0; h],
        }
    }

    /// Floats in the flat weight vector.
    pub fn len(&self) -> usize {
        self.flat.len()
    }

    /// Never empty (a layout has weights).
    pub fn is_empty(&self) -> bool {
        self.flat.is_empty()
    }

    /// Take a broadcast weight vector (layout order).
    pub fn load_flat(&mut self, flat: &[f32]) {
        assert_eq!(flat.len(), self.flat.len(), "flat weight vector of the wrong length");
        self.flat.copy_from_slice(flat);
    }

    /// `out = b + x W` for layer `l` of stack `s` (ReLU after the hidden layers).
    fn layer(
        flat: &[f32],
        offsets: &[usize; 6],
        dims: &[usize; 4],
        l: usize,
        s: usize,
        x: &[f32],
        out: &mut [f32],
    ) {
        let (fi, fo) = (dims[l], dims[l + 1]);
        let w = &flat[offsets[2 * l] + s * fi * fo..][..fi * fo];
        let b = &flat[offsets[2 * l + 1] + s * fo..][..fo];
        out.copy_from_slice(b);
        for (xi, row) in x.iter().zip(w.chunks_exact(fo)) {
            for (o, wij) in out.iter_mut().zip(row) {
                *o += xi * wij;
            }
        }
        if l < 2 {
            for o in out.iter_mut() {
                *o = o.max(0.0);
            }
        }
    }

    /// Logits for `n` teams: `obs` `[n][agents][obs_dim]`, `out` `[n][agents][act_dim]`.
    pub fn logits(&mut self, obs: &[f32], out: &mut [f32]) {
        let (a, d, act) = (self.layout.agents, self.layout.obs_dim, self.layout.act_dim);
        assert_eq!(obs.len() % (a * d), 0, "observations must be [n][agents][obs_dim]");
        assert_eq!(out.len() / act, obs.len() / d, "actions must be [n][agents][act_dim]");
        for (i, (o, y)) in obs.chunks_exact(d).zip(out.chunks_exact_mut(act)).enumerate() {
            let agent = i % a;
            let stack = if self.layout.shared { 0 } else { agent };
            self.x[..d].copy_from_slice(o);
            if self.layout.shared {
                self.x[d..].fill(0.0);
                self.x[d + agent] = 1.0;
            }
            let (f, off, dims) = (&self.flat, &self.offsets, &self.dims);
            Self::layer(f, off, dims, 0, stack, &self.x, &mut self.h1);
            Self::layer(f, off, dims, 1, stack, &self.h1, &mut self.h2);
            Self::layer(f, off, dims, 2, stack, &self.h2, y);
        }
    }
}

/// A trained policy as a [`Controller`]: a checkpoint's actor weights (read from its
/// safetensors file, no libtorch) run by [`Mlp`]. MADDPG's policy is deterministic (the
/// softmax of the logits, no Gumbel noise). MAPPO's is the stochastic policy it was trained
/// as: movement and message drawn from their softmax by a generator seeded at load, so an
/// evaluation is reproducible (its mode, the most likely action every step, is a different
/// and worse policy: see docs/experiments).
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
        let (meta, weights) = read_actor(run_dir)?;
        let layout = meta.layout();
        let mut actor = Mlp::new(&layout, 0);
        actor.load_flat(&weights);
        let on_policy = Algo::parse(&meta.algo).is_ok_and(|a| a.on_policy());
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
    use super::*;

    #[test]
    fn shared_and_stacked_networks_take_their_own_weights() {
        for shared in [false, true] {
            let layout = NetLayout {
                agents: 2,
                obs_dim: 3,
                act_dim: 9,
                hidden: 4,
                shared,
                critic: bodyguard_shared::Critic::Q,
            };
            let mut m = Mlp::new(&layout, 1);
            assert_eq!(m.len(), layout.actor_len());
            // Zero weights, biases of the output layer = stack index + 1: logits tell which
            // network ran.
            let mut flat = vec![0.0f32; m.len()];
            let b2 = m.offsets[5];
            for s in 0..layout.stacks() {
                flat[b2 + s * 9..b2 + (s + 1) * 9].fill(s as f32 + 1.0);
            }
            m.load_flat(&flat);
            let (obs, mut out) = (vec![0.5f32; 2 * 3], vec![0.0f32; 2 * 9]);
            m.logits(&obs, &mut out);
            assert_eq!(out[0], 1.0);
            assert_eq!(out[9], if shared { 1.0 } else { 2.0 });
        }
    }
}
