//! Adam in tensor ops, with its state in plain tensors so a checkpoint can hold it (tch 0.10's
//! optimisers wrap libtorch's and expose no state).

use tch::Tensor;

/// Adam (Kingma and Ba) over a fixed list of parameters. The moments live in two flat
/// buffers (`m` and `v` are views into them, in parameter order, for checkpoints), so a step
/// is a dozen tensor operations whatever the number of parameters.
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
    /// First moments, one per parameter (views into one buffer).
    pub m: Vec<Tensor>,
    /// Second moments, one per parameter (views into one buffer).
    pub v: Vec<Tensor>,
    m_flat: Tensor,
    v_flat: Tensor,
}

/// Views of `flat` shaped like `params`, in order.
fn views_like(flat: &Tensor, params: &[Tensor]) -> Vec<Tensor> {
    let shapes: Vec<Vec<i64>> = params.iter().map(|p| p.size()).collect();
    crate::nets::views(flat, &shapes)
}

/// All of `grads` in one flat tensor, in order.
pub fn flatten(grads: &[Tensor]) -> Tensor {
    let parts: Vec<Tensor> = grads.iter().map(|g| g.reshape(&[-1])).collect();
    Tensor::cat(&parts, 0)
}

impl Adam {
    /// Zero state for `params`.
    pub fn new(params: &[Tensor], lr: f64) -> Self {
        let n: i64 = params.iter().map(|p| p.numel() as i64).sum();
        let zeros = || Tensor::zeros(&[n], (tch::Kind::Float, tch::Device::Cpu));
        let (m_flat, v_flat) = (zeros(), zeros());
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: views_like(&m_flat, params),
            v: views_like(&v_flat, params),
            m_flat,
            v_flat,
        }
    }

    /// Update the moments with flat gradient `g` and return the step to subtract from the
    /// parameters, `lr * m_hat / (sqrt(v_hat) + eps)`.
    fn delta(&mut self, g: &Tensor) -> Tensor {
        self.t += 1;
        let c1 = 1.0 - self.beta1.powi(self.t as i32);
        let c2 = 1.0 - self.beta2.powi(self.t as i32);
        tch::no_grad(|| {
            // m <- beta1 m + (1 - beta1) g, v <- beta2 v + (1 - beta2) g^2
            let _ = self.m_flat.lerp_(g, 1.0 - self.beta1);
            let _ = self.v_flat.g_mul_scalar_(self.beta2);
            let _ = self.v_flat.addcmul_(g, &(g * (1.0 - self.beta2)));
            let mut denom = &self.v_flat * (1.0 / c2);
            let _ = denom.sqrt_();
            let _ = denom.g_add_scalar_(self.eps);
            (&self.m_flat * (self.lr / c1)) / denom
        })
    }

    /// One step over separate parameter tensors: `params[i] -= lr * m_hat / (sqrt(v_hat) +
    /// eps)` with `grads[i]`.
    pub fn step(&mut self, params: &mut [Tensor], grads: &[Tensor]) {
        let d = self.delta(&flatten(grads));
        tch::no_grad(|| {
            let steps = views_like(&d, params);
            for (p, d) in params.iter_mut().zip(steps) {
                let _ = p.g_sub_(&d);
            }
        });
    }

    /// One step over parameters stored as one flat tensor, with their flat gradient.
    pub fn step_flat(&mut self, flat: &mut Tensor, grad: &Tensor) {
        let d = self.delta(grad);
        tch::no_grad(|| {
            let _ = flat.g_sub_(&d);
        });
    }
}

/// Scale each agent's share of flat gradient `g` (`agent_of[k]` is the agent of element
/// `k`) so that agent's norm is at most `max_norm`. Returns the per-agent norms before
/// clipping.
pub fn clip_flat_per_agent(
    g: &mut Tensor,
    agent_of: &Tensor,
    agents: i64,
    max_norm: f64,
) -> Tensor {
    tch::no_grad(|| {
        let zeros = Tensor::zeros(&[agents], (tch::Kind::Float, tch::Device::Cpu));
        let norms = zeros.index_add(0, agent_of, &g.square()).sqrt();
        let scale = (max_norm / (&norms + 1e-6)).clamp_max(1.0);
        let _ = g.g_mul_(&scale.index_select(0, agent_of));
        norms
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// The reference the flat clipping is checked against: scale each agent's gradients
    /// (leading dimension) so that agent's total norm over all tensors is at most
    /// `max_norm`. Returns the per-agent norms before clipping.
    fn clip_per_agent(grads: &mut [Tensor], max_norm: f64) -> Tensor {
        let sq: Vec<Tensor> = grads
            .iter()
            .map(|g| {
                let a = g.size()[0];
                g.reshape(&[a, -1]).pow_tensor_scalar(2).sum_dim_intlist(
                    &[1][..],
                    false,
                    Kind::Float,
                )
            })
            .collect();
        let norms = Tensor::stack(&sq, 0).sum_dim_intlist(&[0][..], false, Kind::Float).sqrt();
        let scale = (max_norm / (&norms + 1e-6)).clamp_max(1.0);
        for g in grads.iter_mut() {
            let mut shape = vec![-1i64];
            shape.extend(std::iter::repeat_n(1, g.dim() - 1));
            *g = &*g * scale.reshape(&shape);
        }
        norms
    }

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
    fn flat_clipping_equals_clipping_per_tensor() {
        let layout = bodyguard_shared::NetLayout {
            agents: 4,
            obs_dim: 6,
            act_dim: 9,
            hidden: 8,
            shared: false,
            critic: bodyguard_shared::Critic::Q,
        };
        tch::manual_seed(11);
        let net = crate::nets::StackedMlp::new(&layout.critic_tensors());
        // Gradients of different sizes per agent, so some agents are clipped and some not.
        let mut per: Vec<Tensor> = net
            .params
            .iter()
            .map(|p| {
                let scale = Tensor::of_slice(&[0.01f32, 0.1, 1.0, 10.0]);
                let mut shape = vec![4i64];
                shape.extend(std::iter::repeat_n(1, p.dim() - 1));
                Tensor::randn(&p.size()[..], (Kind::Float, Device::Cpu)) * scale.reshape(&shape)
            })
            .collect();
        let mut flat = flatten(&per);
        let n1 = clip_per_agent(&mut per, 0.5);
        let n2 = clip_flat_per_agent(&mut flat, &net.agent_of, 4, 0.5);
        assert!((n1 - n2).abs().max().double_value(&[]) < 1e-4);
        let err = (flatten(&per) - flat).abs().max().double_value(&[]);
        assert!(err < 1e-6, "{err}");
    }

    #[test]
    fn flat_and_per_tensor_steps_agree() {
        let mut a = vec![Tensor::of_slice(&[1.0f32, 2.0]), Tensor::of_slice(&[3.0f32, -1.0, 0.5])];
        let mut flat = flatten(&a);
        let mut o1 = Adam::new(&a, 0.05);
        let mut o2 = Adam::new(&a, 0.05);
        for k in 0..5 {
            let g = vec![
                Tensor::of_slice(&[0.3f32 * k as f32, -1.0]),
                Tensor::of_slice(&[2.0f32, 0.1, -0.2 * k as f32]),
            ];
            o1.step(&mut a, &g);
            o2.step_flat(&mut flat, &flatten(&g));
        }
        assert!((flatten(&a) - &flat).abs().max().double_value(&[]) < 1e-6);
        // The moments' views see the flat state.
        assert_eq!(o2.m[1].size(), vec![3]);
        assert!((flatten(&o1.v) - flatten(&o2.v)).abs().max().double_value(&[]) < 1e-9);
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
