//! Time one MAPPO update round at the default sizes on random rows:
//! `cargo run --release -p bodyguard-learner --example ppo_timing`.
use bodyguard_learner::ppo::Mappo;
use bodyguard_shared::{Critic, NetLayout, PpoConfig, Row};
use std::time::Instant;

fn main() {
    bodyguard_learner::init_torch_threads();
    let layout = NetLayout {
        agents: 4,
        obs_dim: 41,
        act_dim: 9,
        hidden: 64,
        shared: true,
        critic: Critic::CentralV,
    };
    let cfg = PpoConfig::default();
    let mut m = Mappo::new(layout, cfg.clone(), 0);
    let obs: Vec<f32> = (0..164).map(|i| (i as f32 * 0.37).sin()).collect();
    let mut act = [0.0f32; 36];
    for g in 0..4 {
        act[g * 9 + g % 5] = 1.0;
        act[g * 9 + 5 + g % 4] = 1.0;
    }
    for round in 0..4 {
        for s in 0..cfg.rollout as u64 / 8 {
            let row = Row {
                obs: &obs,
                act: &act,
                rew: &[-0.1; 4],
                ind: &[],
                teach: &[],
                next_obs: &obs,
                terminal: false,
                logp: &[-3.0; 4],
                done: false,
            };
            m.rollout.push_batch(0, s > 0, &[row; 8]);
        }
        let t = Instant::now();
        let mut steps = 0;
        let mut step_t = Vec::new();
        loop {
            let t1 = Instant::now();
            let done = m.step().is_some();
            step_t.push(t1.elapsed().as_secs_f64() * 1e3);
            steps += 1;
            if done {
                break;
            }
        }
        println!(
            "round {round}: {:.3} s, {steps} steps, first {:.1} ms, rest {:.1} ms each",
            t.elapsed().as_secs_f64(),
            step_t[0],
            step_t[1..].iter().sum::<f64>() / (steps - 1) as f64
        );
    }
}
