//! One way every process logs: `tracing` events to stderr (which the launcher sends to the
//! process's file in the run directory, `logs/<process>.log`), one line per event with its
//! time and level. `RUST_LOG` (tracing-subscriber's `EnvFilter` syntax, e.g.
//! `RUST_LOG=debug` or `RUST_LOG=bodyguard_learner=debug`) picks what is logged; without it,
//! this project's crates log at `info` and everything else (Zenoh, ...) at `warn`. Tables and
//! results meant for the user go to stdout and are not logged.

use tracing_subscriber::EnvFilter;

/// What is logged without `RUST_LOG`.
pub const DEFAULT_FILTER: &str =
    "warn,bodyguard=info,bodyguard_actor=info,bodyguard_learner=info,bodyguard_shared=info";

/// Install the process's logger (once; later calls do nothing). A `RUST_LOG` that does not
/// parse is reported on stderr and the default used.
pub fn init() {
    let filter = match std::env::var("RUST_LOG") {
        Ok(s) if !s.trim().is_empty() => EnvFilter::try_new(&s).unwrap_or_else(|e| {
            eprintln!("RUST_LOG `{s}` is not a valid filter ({e}); using `{DEFAULT_FILTER}`");
            EnvFilter::new(DEFAULT_FILTER)
        }),
        _ => EnvFilter::new(DEFAULT_FILTER),
    };
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}
