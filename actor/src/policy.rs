//! The policy forward in plain Rust over the flat actor weights the learner broadcasts (the
//! layout order of `NetLayout::actor_tensors`), and the action draws actors make from its
//! logits: Gumbel-softmax (MADDPG's exploration), the plain softmax (its deterministic
//! policy), and categorical draws with their log-probabilities (MAPPO). A 45-64-64-9 MLP over
//! 32 rows is a few hundred thousand multiply-adds: loops the compiler vectorises do it in
//! microseconds, where a libtorch call costs more in dispatch than in arithmetic.

use bodyguard_shared::{NetLayout, COMM_DIM, MOVE_DIM};
use rand::{Rng, SeedableRng};
/// The generator of every draw.
pub use rand_pcg::Pcg64;

/// The generator of an actor's (or an evaluation's) draws, from its seed.
pub fn acting_rng(seed: u64) -> Pcg64 {
    Pcg64::seed_from_u64(seed ^ 0xAC7_0000)
}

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

/// `softmax` of `logits` into `out`.
fn softmax(logits: &[f32], out: &mut [f32]) {
    let m = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut z = 0.0;
    for (o, &l) in out.iter_mut().zip(logits) {
        *o = (l - m).exp();
        z += *o;
    }
    for o in out.iter_mut() {
        *o /= z;
    }
}

/// In place, per action (`[.., 9]`): the softmax of the movement part and of the message
/// part (MADDPG's deterministic action).
pub fn softmax_parts(actions: &mut [f32]) {
    let mut tmp = [0.0f32; MOVE_DIM + COMM_DIM];
    for a in actions.chunks_exact_mut(MOVE_DIM + COMM_DIM) {
        softmax(&a[..MOVE_DIM], &mut tmp[..MOVE_DIM]);
        softmax(&a[MOVE_DIM..], &mut tmp[MOVE_DIM..]);
        a.copy_from_slice(&tmp);
    }
}

/// In place, per action: a Gumbel-softmax sample at temperature `tau` of each part.
pub fn gumbel_softmax(actions: &mut [f32], tau: f32, rng: &mut Pcg64) {
    for x in actions.iter_mut() {
        let u: f32 = rng.random::<f32>().clamp(1e-10, 1.0 - 1e-7);
        *x = (*x - (-u.ln()).ln()) / tau;
    }
    softmax_parts(actions);
}

/// Index of the largest of `xs` (the first one on ties).
pub fn argmax(xs: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in xs.iter().enumerate() {
        if x > xs[best] {
            best = i;
        }
    }
    best
}

/// One categorical part: draw an index from softmax(`logits`) (or take the most likely one),
/// write its one-hot into `onehot`, return its log-probability.
fn draw(logits: &[f32], explore: bool, rng: &mut Pcg64, onehot: &mut [f32]) -> f32 {
    let m = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let lse = m + logits.iter().map(|&x| (x - m).exp()).sum::<f32>().ln();
    let i = if explore {
        let u: f32 = rng.random();
        let mut acc = 0.0;
        let mut pick = logits.len() - 1;
        for (j, &l) in logits.iter().enumerate() {
            acc += (l - lse).exp();
            if u < acc {
                pick = j;
                break;
            }
        }
        pick
    } else {
        argmax(logits)
    };
    onehot.fill(0.0);
    onehot[i] = 1.0;
    logits[i] - lse
}

/// Actions for every guard from `logits` (`[n][9]`): the one-hot of a movement and a message
/// drawn from their softmax (or the modes, `explore == false`) into `actions` (`[n][9]`),
/// the draws' joint log-probabilities into `logp` (`[n]`).
pub fn sample_from_logits(
    logits: &[f32],
    explore: bool,
    rng: &mut Pcg64,
    actions: &mut [f32],
    logp: &mut [f32],
) {
    let d = MOVE_DIM + COMM_DIM;
    for ((l, a), p) in logits.chunks_exact(d).zip(actions.chunks_exact_mut(d)).zip(logp) {
        let (lm, lc) = l.split_at(MOVE_DIM);
        let (am, ac) = a.split_at_mut(MOVE_DIM);
        *p = draw(lm, explore, rng, am) + draw(lc, explore, rng, ac);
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

    #[test]
    fn gumbel_and_softmax_parts_are_distributions() {
        let mut rng = Pcg64::seed_from_u64(0);
        let mut a: Vec<f32> = (0..18).map(|i| (i as f32 * 0.7).sin() * 3.0).collect();
        gumbel_softmax(&mut a, 1.0, &mut rng);
        for x in a.chunks_exact(9) {
            assert!((x[..5].iter().sum::<f32>() - 1.0).abs() < 1e-5);
            assert!((x[5..].iter().sum::<f32>() - 1.0).abs() < 1e-5);
            assert!(x.iter().all(|&v| v >= 0.0));
        }
    }

    #[test]
    fn sampling_draws_from_the_softmax_and_the_mode_is_deterministic() {
        let mut rng = Pcg64::seed_from_u64(1);
        // Movement strongly prefers index 3, message is uniform.
        let logits = [0.0f32, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let (mut act, mut lp) = ([0.0f32; 9], [0.0f32; 1]);
        let mut hits = 0;
        let mut msg = [0usize; 4];
        for _ in 0..4000 {
            sample_from_logits(&logits, true, &mut rng, &mut act, &mut lp);
            hits += (act[3] == 1.0) as usize;
            msg[argmax(&act[5..])] += 1;
            assert_eq!(act.iter().sum::<f32>(), 2.0, "one-hot movement and message");
        }
        let p3 = 5f32.exp() / (5f32.exp() + 4.0);
        assert!((hits as f32 / 4000.0 - p3).abs() < 0.02, "{hits}");
        assert!(msg.iter().all(|&c| (c as f32 / 4000.0 - 0.25).abs() < 0.03), "{msg:?}");
        sample_from_logits(&logits, false, &mut rng, &mut act, &mut lp);
        assert_eq!(act[3], 1.0);
        assert!((lp[0] - (p3.ln() + 0.25f32.ln())).abs() < 1e-5);
    }
}
