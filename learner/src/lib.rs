//! MADDPG / MAUPG and MAPPO / IPPO on tch (libtorch 1.13): the replay buffer, the four
//! agents' networks stacked into batched tensors, the updates, target networks, a
//! hand-written Adam (so its moments can be checkpointed), safetensors checkpoints, and the
//! learner process (`process`, the `learner` binary). It depends on `bodyguard-shared` only,
//! never on the simulator: rows arrive as `shared::RowLayout` floats.
//!
//! The algorithm reads top to bottom in [`maddpg::Maddpg::update`].

pub mod adam;
pub mod checkpoint;
pub mod credit;
pub mod gumbel;
pub mod learn;
pub mod maddpg;
pub mod nets;
pub mod per_agent;
pub mod ppo;
pub mod precision;
pub mod process;
pub mod replay;

/// Use one intra-op thread: on 2 cores, parallelism comes from processes. Idempotent
/// (libtorch refuses a second interop setting).
pub fn init_torch_threads() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        tch::set_num_threads(1);
        tch::set_num_interop_threads(1);
    });
}

/// Run `draw` on libtorch's generator seeded with `seed`, holding a process-wide lock from
/// the seed to the last draw. The generator is global: two learners built at once in one
/// process (tests run in threads) would otherwise interleave their draws, and neither would
/// get its seed's networks.
pub fn seeded<T>(seed: u64, draw: impl FnOnce() -> T) -> T {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _held = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    tch::manual_seed(seed as i64);
    draw()
}
