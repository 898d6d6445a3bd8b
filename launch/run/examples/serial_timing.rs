//! Time the serial trainer's env steps without updates (the simulator, the learner's acting
//! forward and the row hand-over): `cargo run --release -p bodyguard-run --example serial_timing`.
use bodyguard_run::train::serial::Trainer;
use bodyguard_shared::{Algo, LearnConfig, PpoConfig, SimConfig, TrainSpec};
use std::time::Instant;

fn main() {
    bodyguard_learner::init_torch_threads();
    let spec = TrainSpec {
        algo: Algo::Maddpg,
        scenarios: vec![3],
        envs_per_actor: 8,
        seed: 0,
        learn: LearnConfig { learning_starts: usize::MAX, ..LearnConfig::default() },
        ppo: PpoConfig::default(),
        sim: SimConfig::default(),
    };
    let mut tr = Trainer::new(spec);
    let t = Instant::now();
    for _ in 0..500 {
        tr.step();
    }
    println!("trainer: {:.0} env steps/s", tr.env_steps as f64 / t.elapsed().as_secs_f64());
}
