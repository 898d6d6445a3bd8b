//! `bodyguard`: the user-facing command line. Thin by design: parsing and printing here, the
//! work in the libraries.

use clap::Parser;

fn main() {
    bodyguard_shared::logging::init();
    let args = bodyguard::cli::Cli::parse();
    if let Err(e) = bodyguard::cli::run(args) {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
