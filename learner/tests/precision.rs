//! Mixed precision: a bf16 update agrees with the fp32 one on a fixed batch. Its own test
//! binary with one test, so no other test draws from libtorch's global generator between
//! the seeding and the Gumbel noise the update draws.

use bodyguard_learner::maddpg::Maddpg;
use bodyguard_learner::replay::{Replay, Transition};
use bodyguard_shared::{LearnConfig, NetLayout};
use tch::{Kind, Tensor};

#[test]
fn a_bf16_update_agrees_with_the_fp32_one() {
    // The same networks, batch and Gumbel noise; only the products' number format
    // differs. bf16 keeps 8 significant bits (relative error 2^-9 per rounding).
    let layout = NetLayout {
        agents: 4,
        obs_dim: 41,
        act_dim: 9,
        hidden: 64,
        shared: false,
        critic: bodyguard_shared::Critic::Q,
    };
    let cfg = LearnConfig { batch_size: 256, ..LearnConfig::default() };
    let mut r = Replay::new(512, 4, 41, 9, 3);
    tch::manual_seed(21);
    for i in 0..512 {
        let obs: Vec<f32> = Vec::from(&Tensor::randn(&[4 * 41], (Kind::Float, tch::Device::Cpu)));
        let act: Vec<f32> = Vec::from(&Tensor::rand(&[36], (Kind::Float, tch::Device::Cpu)));
        r.push(&Transition {
            obs: &obs,
            act: &act,
            rew: &[-0.3 * (i % 5) as f32; 4],
            ind: &[],
            teach: &[],
            next_obs: &obs,
            terminal: i % 7 == 0,
            scenario: 0,
        });
    }
    let batch = r.sample(256);
    let reference = Maddpg::new(layout, cfg.clone(), 5);
    // Identical networks, whatever else uses libtorch's global generator.
    let copy = |kind: Kind| {
        let mut m = Maddpg::new(layout, cfg.clone(), 6);
        m.actor.load_flat(&reference.actor.to_flat());
        m.critic.load_flat(&reference.critic.to_flat());
        m.target_actor.load_flat(&reference.target_actor.to_flat());
        m.target_critic.load_flat(&reference.target_critic.to_flat());
        m.kind = kind;
        m
    };
    let run = |kind: Kind| {
        let mut m = copy(kind);
        let before = m.critic.flat.copy();
        tch::manual_seed(99);
        let s = m.update(&batch);
        (s, m.critic.flat.copy() - before, m.actor.to_flat())
    };
    let (s32, d32, a32) = run(Kind::Float);
    let (s16, d16, a16) = run(Kind::BFloat16);
    assert!(s32.applied && s16.applied);
    let rel = |x: f64, y: f64| (x - y).abs() / x.abs().max(1e-9);
    assert!(rel(s32.critic_loss, s16.critic_loss) < 0.02, "{s32:?} vs {s16:?}");
    assert!(rel(s32.actor_loss, s16.actor_loss) < 0.02, "{s32:?} vs {s16:?}");
    assert!(rel(s32.q_mean, s16.q_mean) < 0.02, "{s32:?} vs {s16:?}");
    // Adam's first step is about lr * sign(g) per element, so elements whose gradient is
    // within rounding of 0 may flip sign: the steps agree in direction (cosine), and the
    // TD targets agree closely.
    let cos = (&d32 * &d16).sum(Kind::Float).double_value(&[])
        / (d32.norm().double_value(&[]) * d16.norm().double_value(&[]));
    assert!(cos > 0.9, "critic steps' cosine {cos:.3}");
    let moved: f64 =
        a32.iter().zip(&a16).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / a32.len() as f64;
    assert!(moved < 0.2 * cfg.lr, "actor weights differ by {moved} on average");
    let m = |kind| {
        let m = copy(kind);
        tch::manual_seed(99);
        m.td_target(&batch)
    };
    let (y32, y16) = (m(Kind::Float), m(Kind::BFloat16));
    let off = (&y32 - &y16).abs().max().double_value(&[]) / y32.abs().max().double_value(&[]);
    assert!(off < 0.02, "TD targets differ by {off:.4} of their largest");
}
