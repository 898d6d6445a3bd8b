//! The learner process: transitions in, updates, weights and checkpoints out.
use clap::Parser;

fn main() {
    let args = bodyguard::roles::learner::LearnerArgs::parse();
    if let Err(e) = bodyguard::roles::learner::run(args) {
        eprintln!("learner error: {e:#}");
        std::process::exit(2);
    }
}
