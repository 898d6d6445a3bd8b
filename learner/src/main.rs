//! The learner process: transitions in, updates, weights and checkpoints out.
use clap::Parser;

fn main() {
    bodyguard_shared::logging::init();
    let args = bodyguard_learner::process::LearnerArgs::parse();
    if let Err(e) = bodyguard_learner::process::run(args) {
        tracing::error!("learner error: {e:#}");
        std::process::exit(2);
    }
}
