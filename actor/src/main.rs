//! The actor process: K envs of one scenario, the newest policy, transitions out.
use clap::Parser;

fn main() {
    let args = bodyguard_actor::process::ActorArgs::parse();
    if let Err(e) = bodyguard_actor::process::run(args) {
        eprintln!("actor error: {e:#}");
        std::process::exit(2);
    }
}
