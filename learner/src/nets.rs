//! Multi-layer perceptrons stacked over agents: tensor `k` of every agent lives in one
//! `[agents, fan_in, fan_out]` tensor, so one `baddbmm` evaluates a layer for all agents.
//! All tensors of a network are views into one flat buffer in layout order, so the
//! optimiser, the target update and the weight broadcast each touch one tensor, not six.

use tch::{Device, Kind, Tensor};

/// Three linear layers with ReLU between, one set per agent, stacked.
pub struct StackedMlp {
    /// Tensor names, as in the layout (`actor.w0`, `actor.b0`, ...).
    pub names: Vec<String>,
    /// `w0, b0, w1, b1, w2, b2`, each `[agents, ...]`, requiring grad: views into `flat`.
    pub params: Vec<Tensor>,
    /// Every weight in layout order (the storage of `params`; no grad of its own).
    pub flat: Tensor,
    /// For each element of `flat`, the agent it belongs to (per-agent gradient clipping).
    pub agent_of: Tensor,
}

/// Consecutive views of `flat` shaped as `shapes`, in order (they share its storage).
pub(crate) fn views(flat: &Tensor, shapes: &[Vec<i64>]) -> Vec<Tensor> {
    let mut off = 0;
    shapes
        .iter()
        .map(|s| {
            let n: i64 = s.iter().product();
            let v = flat.narrow(0, off, n).view(&s[..]);
            off += n;
            v
        })
        .collect()
}

/// `t` (`[stacks, ...]`) with `a` in its leading dimension: itself, or a shared network's
/// single stack expanded.
pub(crate) fn stack_to(t: &Tensor, a: i64) -> Tensor {
    let s = t.size();
    if s[0] == a {
        t.shallow_clone()
    } else {
        assert_eq!(s[0], 1, "a stacked tensor of {} networks used for {a} agents", s[0]);
        let mut to = s.clone();
        to[0] = a;
        t.expand(&to[..], false)
    }
}

fn agent_index(shapes: &[Vec<i64>]) -> Tensor {
    let parts: Vec<Tensor> = shapes
        .iter()
        .map(|s| {
            let per: i64 = s[1..].iter().product();
            Tensor::arange(s[0], (Kind::Int64, Device::Cpu))
                .repeat_interleave_self_int(per, 0, None)
        })
        .collect();
    Tensor::cat(&parts, 0)
}

impl StackedMlp {
    fn from_flat(names: Vec<String>, shapes: &[Vec<i64>], flat: Tensor) -> Self {
        // Each view is a leaf that requires grad (`flat` itself does not).
        let params = views(&flat, shapes).into_iter().map(|v| v.set_requires_grad(true)).collect();
        Self { names, params, flat, agent_of: agent_index(shapes) }
    }

    /// PyTorch's default `Linear` initialisation: weights and biases uniform in
    /// +-1/sqrt(fan_in). Draws from libtorch's global generator (seed it first).
    pub fn new(shapes: &[(String, Vec<usize>)]) -> Self {
        let dims: Vec<Vec<i64>> =
            shapes.iter().map(|(_, s)| s.iter().map(|&d| d as i64).collect()).collect();
        let n: i64 = dims.iter().map(|s| s.iter().product::<i64>()).sum();
        let flat = Tensor::zeros(&[n], (Kind::Float, Device::Cpu));
        let net = Self::from_flat(shapes.iter().map(|(n, _)| n.clone()).collect(), &dims, flat);
        tch::no_grad(|| {
            for (pair, ps) in shapes.chunks(2).zip(net.params.chunks(2)) {
                let bound = 1.0 / (pair[0].1[1] as f64).sqrt();
                for p in ps {
                    let _ = p.shallow_clone().uniform_(-bound, bound);
                }
            }
        });
        net
    }

    fn shapes(&self) -> Vec<Vec<i64>> {
        self.params.iter().map(|p| p.size()).collect()
    }

    /// `x`: `[agents, batch, fan_in]` -> `[agents, batch, fan_out]`. A network shared by all
    /// agents (leading dimension 1) is broadcast over them (`expand`: a view, whose
    /// gradient sums the agents' contributions).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let a = x.size()[0];
        if self.stacks() == 1 && a > 1 {
            // One network for every agent: the agents are more rows of one product.
            let s = x.size();
            let y = self.forward(&x.reshape(&[1, a * s[1], s[2]]));
            return y.reshape(&[a, s[1], -1]);
        }
        let p: Vec<Tensor> = self.params.iter().map(|t| stack_to(t, a)).collect();
        let h = p[1].baddbmm(x, &p[0], 1.0, 1.0).relu();
        let h = p[3].baddbmm(&h, &p[2], 1.0, 1.0).relu();
        p[5].baddbmm(&h, &p[4], 1.0, 1.0)
    }

    /// Networks stacked in the leading dimension (agents, or 1 if shared).
    pub fn stacks(&self) -> i64 {
        self.params[0].size()[0]
    }

    /// `forward` with the products in `kind` (bf16 for mixed precision): weights and input
    /// are cast, the output is fp32. Gradients flow back to the fp32 weights.
    pub fn forward_as(&self, x: &Tensor, kind: Kind) -> Tensor {
        if kind == Kind::Float {
            return self.forward(x);
        }
        let a = x.size()[0];
        let p: Vec<Tensor> = self.params.iter().map(|t| stack_to(&t.to_kind(kind), a)).collect();
        let h = p[1].baddbmm(&x.to_kind(kind), &p[0], 1.0, 1.0).relu();
        let h = p[3].baddbmm(&h, &p[2], 1.0, 1.0).relu();
        p[5].baddbmm(&h, &p[4], 1.0, 1.0).to_kind(Kind::Float)
    }

    /// A copy that does not share storage (for target networks).
    pub fn deep_clone(&self) -> Self {
        let flat = tch::no_grad(|| self.flat.copy());
        Self::from_flat(self.names.clone(), &self.shapes(), flat)
    }

    /// `self <- (1 - tau) self + tau src`, in one operation over the flat buffer.
    pub fn soft_update(&mut self, src: &StackedMlp, tau: f64) {
        tch::no_grad(|| {
            let _ = self.flat.lerp_(&src.flat, tau);
        });
    }

    /// All weights, flattened in layout order.
    pub fn to_flat(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.numel()];
        self.flat.copy_data(&mut out, self.numel());
        out
    }

    /// Overwrite all weights from a flat vector in layout order.
    pub fn load_flat(&mut self, flat: &[f32]) {
        assert_eq!(flat.len(), self.numel(), "flat weight vector of the wrong length");
        tch::no_grad(|| self.flat.copy_(&Tensor::of_slice(flat)));
    }

    /// Number of floats.
    pub fn numel(&self) -> usize {
        self.flat.numel()
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use bodyguard_shared::NetLayout;

    fn layout() -> NetLayout {
        NetLayout {
            agents: 4,
            obs_dim: 6,
            act_dim: 9,
            hidden: 8,
            shared: false,
            critic: bodyguard_shared::Critic::Q,
        }
    }

    #[test]
    fn stacked_forward_equals_each_agent_alone() {
        tch::manual_seed(3);
        let net = StackedMlp::new(&layout().actor_tensors());
        let x = Tensor::randn(&[4, 5, 6], (Kind::Float, Device::Cpu));
        let y = net.forward(&x);
        assert_eq!(y.size(), vec![4, 5, 9]);
        for a in 0..4 {
            let p: Vec<Tensor> = net.params.iter().map(|t| t.get(a)).collect();
            let h = (x.get(a).matmul(&p[0]) + &p[1]).relu();
            let h = (h.matmul(&p[2]) + &p[3]).relu();
            let ya = h.matmul(&p[4]) + &p[5];
            let err = (ya - y.get(a)).abs().max().double_value(&[]);
            assert!(err < 1e-5, "agent {a}: {err}");
        }
    }

    #[test]
    fn params_are_views_of_the_flat_buffer_and_train_across_in_place_updates() {
        tch::manual_seed(6);
        let mut net = StackedMlp::new(&layout().actor_tensors());
        let x = Tensor::randn(&[4, 3, 6], (Kind::Float, Device::Cpu));
        for round in 0..2 {
            let loss = net.forward(&x).square().sum(Kind::Float);
            let g = Tensor::run_backward(&[loss], &net.params, false, false);
            assert_eq!(g.len(), 6);
            assert!(g[0].abs().sum(Kind::Float).double_value(&[]) > 0.0, "round {round}");
            // An in-place change of the flat buffer is what every parameter sees.
            tch::no_grad(|| {
                let _ = net.flat.g_sub_(&(crate::adam::flatten(&g) * 0.01));
            });
        }
        let before = net.params[4].double_value(&[1, 2, 3]);
        tch::no_grad(|| {
            let _ = net.flat.g_add_scalar_(1.0);
        });
        assert!((net.params[4].double_value(&[1, 2, 3]) - before - 1.0).abs() < 1e-6);
        assert!(net.params.iter().all(|p| p.requires_grad()));
        // Element k of the flat buffer belongs to agent agent_of[k].
        let w0 = &net.params[0];
        let per = w0.numel() as i64 / 4;
        assert_eq!(net.agent_of.int64_value(&[per]), 1);
        assert_eq!(net.agent_of.size(), vec![net.numel() as i64]);
    }

    #[test]
    fn soft_update_moves_tau_of_the_way() {
        tch::manual_seed(4);
        let src = StackedMlp::new(&layout().actor_tensors());
        let mut dst = StackedMlp::new(&layout().actor_tensors());
        let before = dst.to_flat();
        dst.soft_update(&src, 0.25);
        let s = src.to_flat();
        for ((a, b), c) in dst.to_flat().iter().zip(&before).zip(&s) {
            assert!((a - (0.75 * b + 0.25 * c)).abs() < 1e-6);
        }
        dst.soft_update(&src, 1.0);
        assert_eq!(dst.to_flat(), s);
    }

    #[test]
    fn flat_round_trip() {
        tch::manual_seed(5);
        let a = StackedMlp::new(&layout().actor_tensors());
        let mut b = StackedMlp::new(&layout().actor_tensors());
        assert_ne!(a.to_flat(), b.to_flat());
        b.load_flat(&a.to_flat());
        assert_eq!(a.to_flat(), b.to_flat());
        assert_eq!(a.numel(), layout().actor_len());
    }
}
