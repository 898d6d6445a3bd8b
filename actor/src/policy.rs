//! The policy forward in plain Rust over the flat actor weights the learner broadcasts (the
//! layout order of `NetLayout::actor_tensors`), the action draws actors make from its logits
//! (re-exported from `bodyguard_shared::action`, which the learner draws with too), and a
//! checkpoint's policy as a [`Controller`] for evaluation. A 45-64-64-9 MLP over
//! 32 rows is a few hundred thousand multiply-adds: loops the compiler vectorises do it in
//! microseconds, where a libtorch call costs more in dispatch than in arithmetic.

use crate::control::Controller;
use crate::VecEnv;
pub use bodyguard_shared::action::{
    acting_rng, argmax, gumbel_softmax, gumbel_softmax_scaled, sample_from_logits, softmax_parts,
    Pcg64,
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
    /// Hidden activations of every row of the last call (grown once, then reused).
    h1: Vec<f32>,
    h2: Vec<f32>,
}

/// `C = A B + C` for row-major blocks with the given row strides (columns contiguous): `A`
/// `[m, k]`, `B` `[k, n]`, `C` `[m, n]`. At these sizes (m a few dozen rows, k and n up to a
/// few hundred) register tiles that stream B once per 4 rows, with no packing, beat a packing
/// GEMM; they are compiled twice, for the baseline CPU (separate multiply and add) and with
/// AVX2 + FMA (fused), picked at run time.
#[allow(clippy::too_many_arguments)]
fn gemm_acc(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    b: &[f32],
    c: &mut [f32],
    rsc: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(k > 0, "a product over no terms");
    assert!(a.len() > (m - 1) * rsa + k - 1, "A too short");
    assert!(b.len() >= k * n, "B too short");
    assert!(c.len() > (m - 1) * rsc + n - 1, "C too short");
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { gemm_avx2(m, k, n, a, rsa, b, c, rsc) };
    }
    gemm_body::<false>(m, k, n, a, rsa, b, c, rsc)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_avx2(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    b: &[f32],
    c: &mut [f32],
    rsc: usize,
) {
    gemm_body::<true>(m, k, n, a, rsa, b, c, rsc)
}

/// Rows of C the main micro-kernel updates at once.
const MR: usize = 4;

/// `C[i..i + MR, j..j + NR] += A[i..i + MR, :] B[:, j..j + NR]`: MR x NR accumulators stay in
/// registers across k (NR = 16: two AVX registers per row, 8 independent FMA chains, enough
/// to hide the FMA latency), each NR-wide piece of a B row loaded once per MR rows.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile<const MR: usize, const NR: usize, const FMA: bool>(
    i: usize,
    j: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    b: &[f32],
    c: &mut [f32],
    rsc: usize,
) {
    let mut acc = [[0.0f32; NR]; MR];
    for (r, acc) in acc.iter_mut().enumerate() {
        acc.copy_from_slice(&c[(i + r) * rsc + j..][..NR]);
    }
    let rows: [&[f32]; MR] = std::array::from_fn(|r| &a[(i + r) * rsa..][..k]);
    for (p, brow) in b.chunks_exact(n).take(k).enumerate() {
        let w: &[f32; NR] = brow[j..j + NR].try_into().unwrap();
        for (acc, row) in acc.iter_mut().zip(&rows) {
            // SAFETY: p < k, the length of every row slice.
            let x = unsafe { *row.get_unchecked(p) };
            for t in 0..NR {
                // Fused only where the CPU has FMA: elsewhere `mul_add` is a libm call.
                acc[t] = if FMA { x.mul_add(w[t], acc[t]) } else { acc[t] + x * w[t] };
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        c[(i + r) * rsc + j..][..NR].copy_from_slice(acc);
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm_body<const FMA: bool>(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    b: &[f32],
    c: &mut [f32],
    rsc: usize,
) {
    let m_full = m / MR * MR;
    // Columns: 16-wide tiles, then one 8-wide, then single columns; rows: MR at a time, then
    // one at a time.
    let (n16, n8) = (n / 16 * 16, n / 8 * 8);
    for i in (0..m_full).step_by(MR) {
        for j in (0..n16).step_by(16) {
            tile::<MR, 16, FMA>(i, j, k, n, a, rsa, b, c, rsc);
        }
        if n8 > n16 {
            tile::<MR, 8, FMA>(i, n16, k, n, a, rsa, b, c, rsc);
        }
    }
    let mut i = m_full;
    while i + 2 <= m {
        for j in (0..n16).step_by(16) {
            tile::<2, 16, FMA>(i, j, k, n, a, rsa, b, c, rsc);
        }
        if n8 > n16 {
            tile::<2, 8, FMA>(i, n16, k, n, a, rsa, b, c, rsc);
        }
        i += 2;
    }
    if i < m {
        for j in (0..n16).step_by(16) {
            tile::<1, 16, FMA>(i, j, k, n, a, rsa, b, c, rsc);
        }
        if n8 > n16 {
            tile::<1, 8, FMA>(i, n16, k, n, a, rsa, b, c, rsc);
        }
    }
    // The last columns (fewer than 8), for 8 rows at a time: 8 independent sums (one
    // running sum would wait on its own latency every step). Plain multiply-adds: `mul_add`
    // outside a vector kernel may be a libm call.
    for j in n8..n {
        for i0 in (0..m).step_by(8) {
            let rows = (m - i0).min(8);
            let mut acc = [0.0f32; 8];
            for p in 0..k {
                let w = b[p * n + j];
                for (r, y) in acc.iter_mut().enumerate().take(rows) {
                    *y += a[(i0 + r) * rsa + p] * w;
                }
            }
            for (r, y) in acc.iter().enumerate().take(rows) {
                c[(i0 + r) * rsc + j] += y;
            }
        }
    }
}

fn relu(xs: &mut [f32]) {
    for x in xs {
        *x = x.max(0.0);
    }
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
        Self { layout: *layout, flat, offsets, h1: Vec::new(), h2: Vec::new() }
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

    /// Weight `[fan_in, fan_out]` and bias `[fan_out]` of layer `l` of stack `s`.
    fn params(&self, l: usize, s: usize, fi: usize, fo: usize) -> (&[f32], &[f32]) {
        let w = &self.flat[self.offsets[2 * l] + s * fi * fo..][..fi * fo];
        let b = &self.flat[self.offsets[2 * l + 1] + s * fo..][..fo];
        (w, b)
    }

    /// Logits for `n` teams: `obs` `[n][agents][obs_dim]`, `out` `[n][agents][act_dim]`.
    /// Batched: one matrix product per layer and stack over all the rows it serves (a shared
    /// actor: every row; stacked actors: each agent's rows, strided), where one row at a time
    /// would stream the weights once per row.
    pub fn logits(&mut self, obs: &[f32], out: &mut [f32]) {
        let (a, d, act, h) =
            (self.layout.agents, self.layout.obs_dim, self.layout.act_dim, self.layout.hidden);
        assert_eq!(obs.len() % (a * d), 0, "observations must be [n][agents][obs_dim]");
        let rows = obs.len() / d;
        assert_eq!(out.len(), rows * act, "actions must be [n][agents][act_dim]");
        if rows == 0 {
            return;
        }
        if self.h1.len() < rows * h {
            self.h1.resize(rows * h, 0.0);
            self.h2.resize(rows * h, 0.0);
        }
        let (mut h1, mut h2) = (std::mem::take(&mut self.h1), std::mem::take(&mut self.h2));
        let fi0 = self.layout.actor_in();
        if self.layout.shared {
            // The index one-hot selects a row of W0: it joins the bias, and the product runs
            // over the observation part only.
            let (w0, b0) = self.params(0, 0, fi0, h);
            for (i, y) in h1[..rows * h].chunks_exact_mut(h).enumerate() {
                let onehot_row = &w0[(d + i % a) * h..][..h];
                for ((y, b), w) in y.iter_mut().zip(b0).zip(onehot_row) {
                    *y = b + w;
                }
            }
            gemm_acc(rows, d, h, obs, d, &w0[..d * h], &mut h1, h);
            relu(&mut h1[..rows * h]);
            let (w1, b1) = self.params(1, 0, h, h);
            for y in h2[..rows * h].chunks_exact_mut(h) {
                y.copy_from_slice(b1);
            }
            gemm_acc(rows, h, h, &h1, h, w1, &mut h2, h);
            relu(&mut h2[..rows * h]);
            let (w2, b2) = self.params(2, 0, h, act);
            for y in out.chunks_exact_mut(act) {
                y.copy_from_slice(b2);
            }
            gemm_acc(rows, h, act, &h2, h, w2, out, act);
        } else {
            // Agent s's rows are every a-th row from row s.
            let n = rows / a;
            for s in 0..a {
                let (w0, b0) = self.params(0, s, fi0, h);
                for y in h1[s * h..rows * h].chunks_mut(a * h) {
                    y[..h].copy_from_slice(b0);
                }
                gemm_acc(n, d, h, &obs[s * d..], a * d, w0, &mut h1[s * h..], a * h);
                let (w1, b1) = self.params(1, s, h, h);
                for y in h2[s * h..rows * h].chunks_mut(a * h) {
                    y[..h].copy_from_slice(b1);
                }
                // ReLU of agent s's first layer, then its second.
                for y in h1[s * h..rows * h].chunks_mut(a * h) {
                    relu(&mut y[..h]);
                }
                gemm_acc(n, h, h, &h1[s * h..], a * h, w1, &mut h2[s * h..], a * h);
                for y in h2[s * h..rows * h].chunks_mut(a * h) {
                    relu(&mut y[..h]);
                }
                let (w2, b2) = self.params(2, s, h, act);
                for y in out[s * act..].chunks_mut(a * act) {
                    y[..act].copy_from_slice(b2);
                }
                gemm_acc(n, h, act, &h2[s * h..], a * h, w2, &mut out[s * act..], a * act);
            }
        }
        self.h1 = h1;
        self.h2 = h2;
    }
}

/// How a trained policy turns its logits into actions in evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActingMode {
    /// The softmax of the logits, no noise (the expected action).
    Mean,
    /// The draw the policy acted with in training, from a generator seeded at load (so an
    /// evaluation is reproducible): MAPPO's movement and message drawn from their softmax;
    /// MADDPG's Gumbel-softmax sample (SPEC section 6: "Gumbel-softmax at temperature 1 for
    /// acting"; the reference MADDPG acts so at evaluation too) at the run's temperature and
    /// with its exploration noise at the end of training.
    Sample,
}

impl ActingMode {
    /// `mean` or `sample`.
    pub fn parse(s: &str) -> Result<Self, bodyguard_shared::UnknownName> {
        match s {
            "mean" => Ok(Self::Mean),
            "sample" => Ok(Self::Sample),
            _ => Err(bodyguard_shared::UnknownName::new("acting", s, &["mean", "sample"])),
        }
    }
}

/// A trained policy as a [`Controller`]: a checkpoint's actor weights (read from its
/// safetensors file, no libtorch) run by [`Mlp`]. By default every policy acts as it was
/// trained to act, with its draws ([`ActingMode::Sample`]); [`PolicyController::with_acting`]
/// picks the noise-free softmax instead. MAPPO's mode (the most likely action every step) is a
/// different and worse policy; MADDPG's softmax is a different policy from its Gumbel draw too
/// (worse on Random Landmark and Street, better on Shopping Mall: see docs/experiments).
pub struct PolicyController {
    actor: Mlp,
    layout: NetLayout,
    /// The checkpoint's metadata.
    pub meta: CheckpointMeta,
    acting: ActingMode,
    on_policy: bool,
    /// The generator of the draws, and scratch logits and log-probabilities.
    rng: Pcg64,
    logits: Vec<f32>,
    logp: Vec<f32>,
    /// `with_scenario_onehot`: the scenario whose one-hot replaces every observation's, and
    /// the observations so rewritten.
    as_scenario: Option<usize>,
    obs: Vec<f32>,
}

impl PolicyController {
    /// Load the latest checkpoint of `run_dir`.
    pub fn load(run_dir: &Path) -> Result<Self, CheckpointError> {
        let (meta, weights) = read_actor(run_dir)?;
        let layout = meta.layout();
        let mut actor = Mlp::new(&layout, 0);
        actor.load_flat(&weights);
        let on_policy = Algo::parse(&meta.algo).is_ok_and(|a| a.on_policy());
        let rng = acting_rng(meta.seed);
        let (logits, logp) = (Vec::new(), Vec::new());
        let acting = ActingMode::Sample;
        let (as_scenario, obs) = (None, Vec::new());
        Ok(Self { actor, layout, meta, acting, on_policy, rng, logits, logp, as_scenario, obs })
    }

    /// Act with `acting` instead of the training draw.
    pub fn with_acting(mut self, acting: ActingMode) -> Self {
        self.acting = acting;
        self
    }

    /// Act on every scenario as on `scenario`: the scenario one-hot of each observation is
    /// replaced by `scenario`'s before the actor sees it (a universal policy's behaviour of
    /// one scenario played in another; `eval --as-scenario`). Refused for a policy trained
    /// without the one-hot.
    pub fn with_scenario_onehot(mut self, scenario: usize) -> Result<Self, crate::Error> {
        if !self.meta.onehot {
            return Err(crate::Error::NoOnehot { algo: self.meta.algo.clone() });
        }
        if scenario >= bodyguard_shared::N_SCENARIOS {
            return Err(crate::Error::NoScenario(scenario));
        }
        self.as_scenario = Some(scenario);
        Ok(self)
    }

    /// The scenario whose one-hot this policy acts with everywhere, if any.
    pub fn as_scenario(&self) -> Option<usize> {
        self.as_scenario
    }

    /// Restart the draws from `seed` (the checkpoint's seed at load). An evaluation restarts
    /// them per scenario ([`crate::eval::evaluate`]), so a scenario's row does not depend on
    /// the scenarios evaluated before it in the same command.
    pub fn reseed(&mut self, seed: u64) {
        self.rng = acting_rng(seed);
    }

    /// How this policy acts.
    pub fn acting(&self) -> ActingMode {
        self.acting
    }

    /// Does the policy want the scenario one-hot in its observations?
    pub fn onehot(&self) -> bool {
        self.meta.onehot
    }

    /// Its controller name in an evaluation table: `policy (ALGO)`, with `, mean` when it
    /// acts with the softmax and `, as SCENARIO` under [`Self::with_scenario_onehot`].
    pub fn label(&self) -> String {
        let mean = if self.acting == ActingMode::Mean { ", mean" } else { "" };
        let of = self.as_scenario.map(|s| format!(", as {}", crate::scenario::REGISTRY[s].name));
        format!("policy ({}{mean}{})", self.meta.algo, of.unwrap_or_default())
    }
}

impl PolicyController {
    /// The observation width the policy reads (the simulator's, plus the one-hot if trained
    /// with it).
    pub fn obs_dim(&self) -> usize {
        self.layout.obs_dim
    }

    /// Actions for `obs`: rows of [`Self::obs_dim`] floats, one per bodyguard, in groups of
    /// the layout's agents (a `[K, agents, obs_dim]` array flattened); `actions` gets `[K,
    /// agents, act_dim]`. What [`Controller::act`] does with a VecEnv's observations, for
    /// observations from anywhere (the Python `Policy.act`).
    pub fn act_on(&mut self, obs: &[f32], actions: &mut [f32]) {
        let (d, a) = (self.layout.obs_dim, self.layout.act_dim);
        assert_eq!(obs.len() % (d * self.layout.agents), 0, "observations of whole teams");
        assert_eq!(obs.len() / d * a, actions.len(), "one action row per observation row");
        let obs = match self.as_scenario {
            None => obs,
            Some(s) => {
                self.obs.clear();
                self.obs.extend_from_slice(obs);
                for o in self.obs.chunks_exact_mut(self.layout.obs_dim) {
                    crate::scenario::write_onehot(o, s);
                }
                &self.obs
            }
        };
        match (self.acting, self.on_policy) {
            (ActingMode::Sample, true) => {
                self.logits.resize(actions.len(), 0.0);
                self.logp.resize(actions.len() / self.layout.act_dim, 0.0);
                self.actor.logits(obs, &mut self.logits);
                sample_from_logits(&self.logits, true, &mut self.rng, actions, &mut self.logp);
            }
            (ActingMode::Sample, false) => {
                // As the actors acted at the end of training: the run's temperature, and its
                // exploration noise at the env steps trained (1 without a schedule).
                let learn = &self.meta.learn;
                let tau = learn.gumbel_temperature as f32;
                let noise = learn.explore_noise(self.meta.env_steps) as f32;
                self.actor.logits(obs, actions);
                gumbel_softmax_scaled(actions, tau, noise, &mut self.rng);
            }
            (ActingMode::Mean, _) => {
                self.actor.logits(obs, actions);
                softmax_parts(actions);
            }
        }
    }
}

impl Controller for PolicyController {
    fn act(&mut self, envs: &VecEnv, actions: &mut [f32]) {
        assert_eq!(
            envs.obs_dim(),
            self.layout.obs_dim,
            "observation width differs from the policy's"
        );
        self.act_on(envs.obs(), actions);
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
