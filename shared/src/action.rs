//! An action from a policy's logits, as actors and the learner both draw it: the
//! Gumbel-softmax (MADDPG's exploration), the plain softmax of each part (its deterministic
//! policy), and categorical draws of a movement and a message with their joint
//! log-probabilities (MAPPO). The draws are part of the contract: on-policy rows carry the
//! log-probability the actor computed, and the learner's ratio compares its own against it.

use crate::{ACT_DIM, MOVE_DIM};
use rand::{Rng, SeedableRng};
use rand_distr::Exp1;
/// The generator of every draw.
pub use rand_pcg::Pcg64;

/// The generator of an actor's (or an evaluation's) draws, from its seed.
pub fn acting_rng(seed: u64) -> Pcg64 {
    Pcg64::seed_from_u64(seed ^ 0xAC7_0000)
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
    let mut tmp = [0.0f32; ACT_DIM];
    for a in actions.chunks_exact_mut(ACT_DIM) {
        softmax(&a[..MOVE_DIM], &mut tmp[..MOVE_DIM]);
        softmax(&a[MOVE_DIM..], &mut tmp[MOVE_DIM..]);
        a.copy_from_slice(&tmp);
    }
}

/// In place, per action: a Gumbel-softmax sample at temperature `tau` of each part. The
/// Gumbel noise is `g = -ln E` with `E ~ Exp(1)` (a ziggurat draw: no logarithm), so
/// `exp((x + g) / tau) = exp(x / tau) E^(-1/tau)`; at `tau = 1` each weight is `exp(x) / E`,
/// and the sample needs no logarithm at all.
pub fn gumbel_softmax(actions: &mut [f32], tau: f32, rng: &mut Pcg64) {
    gumbel_softmax_scaled(actions, tau, 1.0, rng)
}

/// [`gumbel_softmax`] with the noise scaled by `noise`: `softmax((x + noise g) / tau)` per
/// part (the exploration schedule's behaviour; `noise = 0` is the plain softmax).
pub fn gumbel_softmax_scaled(actions: &mut [f32], tau: f32, noise: f32, rng: &mut Pcg64) {
    // E below this would overflow a weight; its chance is about 1e-30.
    const E_MIN: f32 = 1e-30;
    if noise == 0.0 {
        // No noise: nothing to draw.
        actions.iter_mut().for_each(|x| *x /= tau);
        softmax_parts(actions);
        return;
    }
    if tau != 1.0 || noise != 1.0 {
        for x in actions.iter_mut() {
            let e: f32 = rng.sample::<f32, _>(Exp1).max(E_MIN);
            *x = (*x - noise * e.ln()) / tau;
        }
        softmax_parts(actions);
        return;
    }
    for a in actions.chunks_exact_mut(ACT_DIM) {
        let (mv, msg) = a.split_at_mut(MOVE_DIM);
        for part in [mv, msg] {
            let m = part.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let mut z = 0.0;
            for x in part.iter_mut() {
                let e: f32 = rng.sample::<f32, _>(Exp1).max(E_MIN);
                *x = (*x - m).exp() / e;
                z += *x;
            }
            for x in part.iter_mut() {
                *x /= z;
            }
        }
    }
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
    let d = ACT_DIM;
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
    fn scaled_noise_moves_the_sample_from_the_softmax_to_the_gumbel_sample() {
        let logits: Vec<f32> = (0..18).map(|i| (i as f32 * 0.9).cos() * 2.0).collect();
        let mut plain = logits.clone();
        softmax_parts(&mut plain);
        let mut none = logits.clone();
        let mut rng = Pcg64::seed_from_u64(1);
        gumbel_softmax_scaled(&mut none, 1.0, 0.0, &mut rng);
        assert_eq!(
            rng.random::<u64>(),
            Pcg64::seed_from_u64(1).random::<u64>(),
            "noise 0 draws nothing"
        );
        for (x, y) in none.iter().zip(&plain) {
            assert!((x - y).abs() < 1e-6, "noise 0 is the softmax: {none:?} vs {plain:?}");
        }
        // Scale 1 through the slow path is the same sample as the fast path's.
        let (mut full, mut fast) = (logits.clone(), logits.clone());
        gumbel_softmax_scaled(&mut full, 1.0 + f32::EPSILON, 1.0, &mut Pcg64::seed_from_u64(2));
        gumbel_softmax(&mut fast, 1.0, &mut Pcg64::seed_from_u64(2));
        for (x, y) in full.iter().zip(&fast) {
            assert!((x - y).abs() < 1e-5);
        }
        // Half the noise: samples closer to the softmax on average than full noise.
        let dist = |noise: f32| {
            let mut rng = Pcg64::seed_from_u64(3);
            let mut d = 0.0;
            for _ in 0..2000 {
                let mut a = logits.clone();
                gumbel_softmax_scaled(&mut a, 1.0, noise, &mut rng);
                d += a.iter().zip(&plain).map(|(x, y)| (x - y).abs()).sum::<f32>();
            }
            d
        };
        assert!(dist(0.5) < 0.8 * dist(1.0), "{} vs {}", dist(0.5), dist(1.0));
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
    fn the_gumbel_sample_s_largest_entry_is_a_draw_from_the_softmax() {
        // The Gumbel-max property, at temperature 1 (the no-logarithm path) and another
        // (the general one): argmax of the sample is distributed as softmax(logits).
        let logits = [1.0f32, -0.5, 0.3, 2.0, 0.0, 0.5, -1.0, 0.0, 1.5];
        let mut p = logits;
        softmax_parts(&mut p);
        for tau in [1.0f32, 0.5] {
            let mut rng = Pcg64::seed_from_u64(3);
            let mut freq = [0.0f32; 9];
            let n = 40_000;
            for _ in 0..n {
                let mut a = logits;
                gumbel_softmax(&mut a, tau, &mut rng);
                freq[argmax(&a[..5])] += 1.0 / n as f32;
                freq[5 + argmax(&a[5..])] += 1.0 / n as f32;
            }
            for (i, (f, q)) in freq.iter().zip(&p).enumerate() {
                assert!((f - q).abs() < 0.012, "tau {tau}, entry {i}: {f} vs softmax {q}");
            }
        }
        // Each sample is softmax((x + g) / tau) per part with g = -ln E, E the Exp(1) draws in
        // order: the same numbers computed the long way, from a generator seeded alike.
        for tau in [1.0f32, 0.5] {
            let (mut rng, mut twin) = (Pcg64::seed_from_u64(9), Pcg64::seed_from_u64(9));
            for _ in 0..50 {
                let mut a = logits;
                gumbel_softmax(&mut a, tau, &mut rng);
                let mut b = logits;
                for x in b.iter_mut() {
                    let e: f32 = twin.sample::<f32, _>(Exp1).max(1e-30);
                    *x = (*x - e.ln()) / tau;
                }
                softmax_parts(&mut b);
                for (x, y) in a.iter().zip(&b) {
                    assert!((x - y).abs() < 1e-5, "tau {tau}: {a:?} vs {b:?}");
                }
                assert!((a[..5].iter().sum::<f32>() - 1.0).abs() < 1e-5);
                assert!((a[5..].iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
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
