//! Multi-layer perceptrons stacked over agents: tensor `k` of every agent lives in one
//! `[agents, fan_in, fan_out]` tensor, so one `baddbmm` evaluates a layer for all agents.

use tch::{Device, Kind, Tensor};

/// Three linear layers with ReLU between, one set per agent, stacked.
pub struct StackedMlp {
    /// Tensor names, as in the layout (`actor.w0`, `actor.b0`, ...).
    pub names: Vec<String>,
    /// `w0, b0, w1, b1, w2, b2`, each `[agents, ...]`, requiring grad.
    pub params: Vec<Tensor>,
}

impl StackedMlp {
    /// PyTorch's default `Linear` initialisation: weights and biases uniform in
    /// +-1/sqrt(fan_in). Draws from libtorch's global generator (seed it first).
    pub fn new(shapes: &[(String, Vec<usize>)]) -> Self {
        let mut params = Vec::new();
        for pair in shapes.chunks(2) {
            let fan_in = pair[0].1[1] as f64;
            let bound = 1.0 / fan_in.sqrt();
            for (_, shape) in pair {
                let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
                let mut t = Tensor::zeros(&dims, (Kind::Float, Device::Cpu));
                let _ = t.uniform_(-bound, bound);
                params.push(t.set_requires_grad(true));
            }
        }
        Self { names: shapes.iter().map(|(n, _)| n.clone()).collect(), params }
    }

    /// `x`: `[agents, batch, fan_in]` -> `[agents, batch, fan_out]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let p = &self.params;
        let h = p[1].baddbmm(x, &p[0], 1.0, 1.0).relu();
        let h = p[3].baddbmm(&h, &p[2], 1.0, 1.0).relu();
        p[5].baddbmm(&h, &p[4], 1.0, 1.0)
    }

    /// A copy that does not share storage (for target networks).
    pub fn deep_clone(&self) -> Self {
        let params = tch::no_grad(|| {
            self.params.iter().map(|p| p.detach().copy().set_requires_grad(true)).collect()
        });
        Self { names: self.names.clone(), params }
    }

    /// `self <- (1 - tau) self + tau src`.
    pub fn soft_update(&mut self, src: &StackedMlp, tau: f64) {
        tch::no_grad(|| {
            for (t, s) in self.params.iter_mut().zip(&src.params) {
                let new = &*t * (1.0 - tau) + s * tau;
                t.copy_(&new);
            }
        });
    }

    /// All weights, flattened in layout order.
    pub fn to_flat(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.numel());
        for p in &self.params {
            let n = p.numel();
            let start = out.len();
            out.resize(start + n, 0.0);
            p.detach().contiguous().copy_data(&mut out[start..], n);
        }
        out
    }

    /// Overwrite all weights from a flat vector in layout order.
    pub fn load_flat(&mut self, flat: &[f32]) {
        assert_eq!(flat.len(), self.numel(), "flat weight vector of the wrong length");
        let mut off = 0;
        tch::no_grad(|| {
            for p in self.params.iter_mut() {
                let n = p.numel();
                let src = Tensor::of_slice(&flat[off..off + n]).reshape(&p.size());
                p.copy_(&src);
                off += n;
            }
        });
    }

    /// Number of floats.
    pub fn numel(&self) -> usize {
        self.params.iter().map(|p| p.numel()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bodyguard_shared::NetLayout;

    fn layout() -> NetLayout {
        NetLayout { agents: 4, obs_dim: 6, act_dim: 9, hidden: 8 }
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
