//! Adam in tensor ops, with its state in plain tensors so a checkpoint can hold it (tch 0.10's
//! optimisers wrap libtorch's and expose no state).

use tch::Tensor;

/// Adam (Kingma and Ba) over a fixed list of parameters.
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator guard.
    pub eps: f64,
    /// Steps taken.
    pub t: i64,
    /// First moments, one per parameter.
    pub m: Vec<Tensor>,
    /// Second moments, one per parameter.
    pub v: Vec<Tensor>,
}

impl Adam {
    /// Zero state for `params`.
    pub fn new(params: &[Tensor], lr: f64) -> Self {
        let zeros = || params.iter().map(|p| p.zeros_like()).collect::<Vec<_>>();
        Self { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: zeros(), v: zeros() }
    }

    /// One step: `params[i] -= lr * m_hat / (sqrt(v_hat) + eps)` with `grads[i]`.
    pub fn step(&mut self, params: &mut [Tensor], grads: &[Tensor]) {
        self.t += 1;
        let c1 = 1.0 - self.beta1.powi(self.t as i32);
        let c2 = 1.0 - self.beta2.powi(self.t as i32);
        tch::no_grad(|| {
            for i in 0..params.len() {
                let g = &grads[i];
                self.m[i] = &self.m[i] * self.beta1 + g * (1.0 - self.beta1);
                self.v[i] = &self.v[i] * self.beta2 + (g * g) * (1.0 - self.beta2);
                let step = (&self.m[i] / c1) / ((&self.v[i] / c2).sqrt() + self.eps) * self.lr;
                let new = &params[i] - step;
                params[i].copy_(&new);
            }
        });
    }
}

/// Scale each agent's gradients (leading dimension) so that agent's total norm over all
/// tensors is at most `max_norm`. Returns the per-agent norms before clipping.
pub fn clip_per_agent(grads: &mut [Tensor], max_norm: f64) -> Tensor {
    let sq: Vec<Tensor> = grads
        .iter()
        .map(|g| {
            let a = g.size()[0];
            g.reshape(&[a, -1]).pow_tensor_scalar(2).sum_dim_intlist(
                &[1][..],
                false,
                tch::Kind::Float,
            )
        })
        .collect();
    let norms = Tensor::stack(&sq, 0).sum_dim_intlist(&[0][..], false, tch::Kind::Float).sqrt();
    let scale = (max_norm / (&norms + 1e-6)).clamp_max(1.0);
    for g in grads.iter_mut() {
        let mut shape = vec![-1i64];
        shape.extend(std::iter::repeat_n(1, g.dim() - 1));
        *g = &*g * scale.reshape(&shape);
    }
    norms
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn adam_minimises_a_quadratic() {
        let mut p = vec![Tensor::of_slice(&[3.0f32, -2.0]).set_requires_grad(true)];
        let mut opt = Adam::new(&p, 0.1);
        for _ in 0..300 {
            let loss = p[0].pow_tensor_scalar(2).sum(Kind::Float);
            let g = Tensor::run_backward(&[loss], &p, false, false);
            opt.step(&mut p, &g);
        }
        assert!(p[0].abs().max().double_value(&[]) < 0.05);
        assert_eq!(opt.t, 300);
    }

    #[test]
    fn first_adam_step_is_lr_times_sign() {
        let mut p = vec![Tensor::of_slice(&[1.0f32, 1.0]).set_requires_grad(true)];
        let mut opt = Adam::new(&p, 0.01);
        let g = vec![Tensor::of_slice(&[5.0f32, -0.001])];
        opt.step(&mut p, &g);
        let v: Vec<f32> = Vec::from(&p[0]);
        assert!((v[0] - 0.99).abs() < 1e-5 && (v[1] - 1.01).abs() < 1e-4, "{v:?}");
    }

    #[test]
    fn clipping_is_per_agent() {
        let mut g = vec![
            Tensor::of_slice(&[3.0f32, 4.0, 0.3, 0.4]).reshape(&[2, 2]),
            Tensor::zeros(&[2, 1, 3], (Kind::Float, Device::Cpu)),
        ];
        let norms = clip_per_agent(&mut g, 1.0);
        let n: Vec<f32> = Vec::from(&norms);
        assert!((n[0] - 5.0).abs() < 1e-5 && (n[1] - 0.5).abs() < 1e-5);
        let v: Vec<f32> = Vec::from(&g[0].reshape(&[-1]));
        // Agent 0 scaled to norm 1, agent 1 (norm 0.5) untouched.
        assert!((v[0] - 0.6).abs() < 1e-4 && (v[1] - 0.8).abs() < 1e-4);
        assert!((v[2] - 0.3).abs() < 1e-6 && (v[3] - 0.4).abs() < 1e-6);
    }
}
