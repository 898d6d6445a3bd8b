//! Gumbel-softmax over the two categorical parts of an action: movement (5) and message (4).

use bodyguard_shared::{COMM_DIM, MOVE_DIM};
use tch::{Kind, Tensor};

const PARTS: [i64; 2] = [MOVE_DIM as i64, COMM_DIM as i64];

/// A Gumbel-softmax sample at temperature `tau` of `logits` (last dimension: 5 + 4), each part
/// normalised separately. Differentiable in `logits`.
pub fn gumbel_softmax(logits: &Tensor, tau: f64) -> Tensor {
    gumbel_softmax_scaled(logits, tau, 1.0)
}

/// [`gumbel_softmax`] with the noise scaled by `noise`: `softmax((logits + noise g) / tau)`.
pub fn gumbel_softmax_scaled(logits: &Tensor, tau: f64, noise: f64) -> Tensor {
    let u = logits.rand_like().clamp(1e-10, 1.0 - 1e-7);
    let g = -(-u.log()).log();
    softmax_parts(&((logits + g * noise) / tau))
}

/// Softmax of each part, no noise: the deterministic action used for evaluation.
pub fn softmax_parts(logits: &Tensor) -> Tensor {
    let parts: Vec<Tensor> =
        logits.split_with_sizes(&PARTS, -1).iter().map(|p| p.softmax(-1, Kind::Float)).collect();
    Tensor::cat(&parts, -1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn each_part_sums_to_one() {
        tch::manual_seed(0);
        let logits = Tensor::randn(&[4, 64, 9], (Kind::Float, Device::Cpu)) * 3.0;
        for t in [0.5, 1.0, 2.0] {
            let y = gumbel_softmax(&logits, t);
            assert_eq!(y.size(), vec![4, 64, 9]);
            let m = y.narrow(-1, 0, 5).sum_dim_intlist(&[-1][..], false, Kind::Float);
            let c = y.narrow(-1, 5, 4).sum_dim_intlist(&[-1][..], false, Kind::Float);
            for s in [m, c] {
                let err = (s - 1.0).abs().max().double_value(&[]);
                assert!(err < 1e-5, "sum off by {err}");
            }
            assert!(y.min().double_value(&[]) >= 0.0);
        }
    }

    #[test]
    fn lower_temperature_is_closer_to_one_hot() {
        tch::manual_seed(1);
        let logits = Tensor::randn(&[2048, 9], (Kind::Float, Device::Cpu));
        let peak = |t: f64| {
            let y = gumbel_softmax(&logits, t).narrow(-1, 0, 5);
            y.max_dim(-1, false).0.mean(Kind::Float).double_value(&[])
        };
        let (cold, warm, hot) = (peak(0.1), peak(1.0), peak(10.0));
        assert!(cold > 0.95, "{cold}");
        assert!(cold > warm && warm > hot, "{cold} {warm} {hot}");
        assert!(hot < 0.4, "{hot}");
    }

    #[test]
    fn samples_follow_the_softmax_distribution() {
        // The argmax of a Gumbel-perturbed logit vector is a sample of softmax(logits).
        tch::manual_seed(2);
        let row = Tensor::of_slice(&[2.0f32, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        let logits = row.unsqueeze(0).expand(&[20000, 9], false).contiguous();
        let y = gumbel_softmax(&logits, 1e-3).narrow(-1, 0, 5);
        let freq = y.argmax(-1, false).one_hot(5).to_kind(Kind::Float).mean_dim(
            &[0][..],
            false,
            Kind::Float,
        );
        let want = row.narrow(0, 0, 5).softmax(0, Kind::Float);
        let err = (freq - want).abs().max().double_value(&[]);
        assert!(err < 0.02, "{err}");
    }
}
