//! The actor process: K envs of one scenario, the newest policy, transitions out.
use clap::Parser;

fn main() {
    bodyguard_shared::logging::init();
    let args = bodyguard_actor::process::ActorArgs::parse();
    if let Err(e) = bodyguard_actor::process::run(args) {
        tracing::error!("actor error: {e:#}");
        std::process::exit(2);
    }
}
