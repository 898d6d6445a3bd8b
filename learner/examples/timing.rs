//! Time one policy forward and one update: `cargo run --release -p bodyguard-learner --example timing`
//! (`UPDATES=N` times N updates instead of 20, e.g. under `perf record`).
use bodyguard_learner::maddpg::Maddpg;
use bodyguard_learner::replay::{Replay, Transition};
use bodyguard_shared::{LearnConfig, NetLayout};
use std::time::Instant;

fn main() {
    bodyguard_learner::init_torch_threads();
    let layout = NetLayout {
        agents: 4,
        obs_dim: 41,
        act_dim: 9,
        hidden: 64,
        shared: false,
        critic: bodyguard_shared::Critic::Q,
    };
    let mut m = Maddpg::new(layout, LearnConfig::default(), 0);
    let mut r = Replay::new(10_000, 4, 41, 9, 0);
    for _ in 0..5000 {
        r.push(&Transition {
            obs: &[0.1; 164],
            act: &[0.1; 36],
            rew: &[0.0; 4],
            ind: &[],
            teach: &[],
            next_obs: &[0.1; 164],
            terminal: false,
            scenario: 0,
        });
    }
    let obs = vec![0.1f32; 8 * 164];
    let mut out = vec![0.0f32; 8 * 36];
    let t = Instant::now();
    for _ in 0..1000 {
        m.act(&obs, Some(1.0), &mut out);
    }
    println!("act K=8: {:.1} us", t.elapsed().as_secs_f64() * 1e3);
    let t = Instant::now();
    for _ in 0..20 {
        let _b = r.sample(1024);
    }
    println!("sample: {:.2} ms", t.elapsed().as_secs_f64() * 1e3 / 20.0);
    let b = r.sample(1024);
    let n: usize = std::env::var("UPDATES").ok().and_then(|s| s.parse().ok()).unwrap_or(20);
    let t = Instant::now();
    for _ in 0..n {
        m.update(&b);
    }
    println!("update: {:.2} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
}
