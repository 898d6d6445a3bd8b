//! `bodyguard`: the user-facing command line. Thin by design: clap's parsing and the dispatch
//! into the libraries (`bodyguard-run`, `-net`, `-lab`, `-bench`), where the work is.

mod cli;

use clap::Parser;

fn main() {
    bodyguard_shared::logging::init();
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
