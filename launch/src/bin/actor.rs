//! The actor process: K envs of one scenario, the newest policy, transitions out.
use clap::Parser;

fn main() {
    let args = bodyguard::roles::actor::ActorArgs::parse();
    if let Err(e) = bodyguard::roles::actor::run(args) {
        eprintln!("actor error: {e:#}");
        std::process::exit(2);
    }
}
