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
/// (libtorch refuses a second interop setting). Also keeps freed tensors' memory in the heap
/// ([`keep_freed_memory`]).
pub fn init_torch_threads() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        tch::set_num_threads(1);
        tch::set_num_interop_threads(1);
        let _ = keep_freed_memory();
    });
}

/// glibc's allocator hands a tensor of more than 128 KiB its own `mmap` and gives it back to
/// the kernel when it is freed, and trims the heap's free top; an update allocates and frees
/// the same activations and gradients every time, so each update page-faulted its buffers
/// back in and the kernel zeroed them (about 1500 faults per batch-1024 update, 7% of its
/// time in `perf`). Raising the mmap threshold to its maximum (32 MiB) and the trim threshold
/// to 1 GiB keeps them in the heap for reuse: 10x fewer page faults (`perf stat -e
/// page-faults` on the `timing` example). Only glibc has `mallopt`; elsewhere a no-op.
/// Whether the allocator took both settings.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters, and takes its own lock.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30) == 1
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    false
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

#[cfg(test)]
mod tests {
    /// Minor page faults of the calling thread so far.
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn thread_faults() -> i64 {
        // SAFETY: rusage is plain integers, for which all zeros is valid; getrusage writes
        // the struct it is given.
        unsafe {
            let mut u: libc::rusage = std::mem::zeroed();
            assert_eq!(libc::getrusage(libc::RUSAGE_THREAD, &mut u), 0);
            u.ru_minflt
        }
    }

    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn freed_buffers_are_reused_without_page_faults() {
        assert!(super::keep_freed_memory(), "glibc refused the settings");
        // A 4 MiB buffer (1024 pages), written, freed and allocated again 50 times: under
        // glibc's defaults the kernel gets it back and it faults in again (1024 faults in
        // this loop without the settings); kept in the heap, it does not.
        let touch = || {
            let mut v: Vec<u8> = Vec::with_capacity(4 << 20);
            v.resize(4 << 20, 1);
            std::hint::black_box(&v);
        };
        touch();
        let before = thread_faults();
        for _ in 0..50 {
            touch();
        }
        let faults = thread_faults() - before;
        assert!(faults < 512, "{faults} page faults in 50 reuses of a 4 MiB buffer");
    }
}
