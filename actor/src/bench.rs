//! Simulator throughput: env-steps/s per scenario under QLB actions, the split between
//! physics, behaviours, observation/threat/reward and the controller, and the rate of a bare
//! rapier2d world holding the same bodies with no logic at all.
//!
//! Unit: one env step = one environment advanced by one time step (a VecEnv step of K envs
//! counts K env steps). Everything runs on the calling thread.

use crate::control::{Controller, QlbController};
use crate::env::{VecEnv, VecEnvConfig};
use crate::geom::{unit, V2};
use crate::scenario::{REGISTRY, WALK_FORCE};
use bodyguard_shared::{SimConfig, ACT_DIM};
use std::time::{Duration, Instant};

/// The figures of one scenario.
#[derive(Debug, Clone)]
pub struct SimBench {
    /// Scenario name.
    pub scenario: &'static str,
    /// Environments per VecEnv.
    pub num_envs: usize,
    /// Env steps timed.
    pub env_steps: u64,
    /// Env steps per second, full simulator with QLB choosing the actions.
    pub env_steps_per_s: f64,
    /// Env steps per second of a bare rapier2d world with the same bodies.
    pub bare_rapier_env_steps_per_s: f64,
    /// Fraction of the step time per stage: physics, behaviours, observation_threat_reward,
    /// controller. Sums to 1.
    pub split: Vec<(&'static str, f64)>,
}

/// Time `steps` VecEnv steps of `num_envs` envs of scenario `scenario` under QLB, after
/// `steps / 10` warm-up steps, and the bare-rapier equivalent.
pub fn bench_sim(scenario: usize, num_envs: usize, steps: u64, sim: &SimConfig) -> SimBench {
    let cfg =
        VecEnvConfig { scenario, num_envs, with_guards: true, onehot: false, sim: sim.clone() };
    let mut envs = VecEnv::new(&cfg);
    envs.reset(1, None);
    let mut qlb = QlbController::new(sim);
    let mut actions = vec![0.0; num_envs * envs.n_guards() * ACT_DIM];
    for _ in 0..steps / 10 {
        qlb.act(&envs, &mut actions);
        envs.step(&actions);
    }
    let before = envs.stage_times();
    let mut controller = Duration::ZERO;
    let start = Instant::now();
    for _ in 0..steps {
        let t = Instant::now();
        qlb.act(&envs, &mut actions);
        controller += t.elapsed();
        envs.step(&actions);
    }
    let wall = start.elapsed().as_secs_f64();
    let after = envs.stage_times();
    let parts = [
        ("physics", (after.physics - before.physics).as_secs_f64()),
        ("behaviours", (after.behaviours - before.behaviours).as_secs_f64()),
        ("observation_threat_reward", (after.observe - before.observe).as_secs_f64()),
        ("controller", controller.as_secs_f64()),
    ];
    let total: f64 = parts.iter().map(|p| p.1).sum();
    let env_steps = steps * num_envs as u64;
    SimBench {
        scenario: REGISTRY[scenario].name,
        num_envs,
        env_steps,
        env_steps_per_s: env_steps as f64 / wall,
        bare_rapier_env_steps_per_s: bench_bare(&cfg, steps),
        split: parts.iter().map(|&(k, v)| (k, v / total)).collect(),
    }
}

/// The same bodies (and walls, rope) in rapier2d, from the state the full simulator reached
/// after warm-up, each held near where it stood by the walkers' force towards that point: no
/// behaviours, threat, observations, respawns or resets. The physics cost of this many bodies
/// with little contact, i.e. an upper bound for the simulator.
fn bench_bare(cfg: &VecEnvConfig, steps: u64) -> f64 {
    let mut venv = VecEnv::new(cfg);
    venv.reset(1, None);
    let mut qlb = QlbController::new(&cfg.sim);
    let mut actions = vec![0.0; cfg.num_envs * venv.n_guards() * ACT_DIM];
    for _ in 0..steps / 10 {
        qlb.act(&venv, &mut actions);
        venv.step(&actions);
    }
    let mut envs = venv.into_envs();
    let anchors: Vec<Vec<V2>> = envs.iter().map(|e| e.scene.pos.clone()).collect();
    let mut out = Vec::with_capacity(32);
    let mut run = |n: u64, envs: &mut [crate::env::Env]| {
        for _ in 0..n {
            for (e, a) in envs.iter_mut().zip(&anchors) {
                let s = &mut e.scene;
                for ((f, p), a) in s.force.iter_mut().zip(&s.pos).zip(a) {
                    *f = WALK_FORCE * unit(*a - *p);
                }
                s.physics_step(&mut out);
            }
        }
    };
    run(steps / 10, &mut envs);
    let start = Instant::now();
    run(steps, &mut envs);
    (steps * envs.len() as u64) as f64 / start.elapsed().as_secs_f64()
}
