//! The learner process: transitions in, updates, weights and checkpoints out.
use clap::Parser;

fn main() {
    let args = bodyguard_learner::process::LearnerArgs::parse();
    if let Err(e) = bodyguard_learner::process::run(args) {
        eprintln!("learner error: {e:#}");
        std::process::exit(2);
    }
}
